//! MCAP recordings, rosbag2-compatible: the recorder (its own thread, fed
//! through a bounded queue that counts drops) and, in [`replay`], the reader
//! that turns a recording back into the same outputs.
//!
//! Layout of a file (DESIGN.md, "MCAP recordings"):
//! - profile `ros2`; one `ros2msg` schema per type, the `.msg` text followed by
//!   its dependencies ([`crate::msgs::schema_text`]); `cdr` channels whose
//!   metadata carries rosbag2's `offered_qos_profiles` YAML;
//! - `log_time` = when the node received (inputs) or handed out (outputs) the
//!   message, `publish_time` = the message stamp;
//! - every input as received (accepted or not), every input as it took effect
//!   ([`crate::msgs::InputEvent`] on [`INPUT_EVENTS_TOPIC`], with its step),
//!   every state / flutter status / LCO flag / diagnostics message;
//! - a `freeplay` metadata record: the whole configuration (TOML), the model
//!   constants, the integrator, the software version, the run's start time
//!   and the part number. That is all replay needs.
//! - zstd chunks, closed at least every `flush_interval_s` (so SIGKILL loses
//!   at most that much); rotation to a new part by size or duration;
//!   `finish()` on stop, its error returned, never dropped.

pub mod replay;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TryRecvError, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

use byteorder::LittleEndian;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::msgs::{self, AeroelasticState, Airspeed, Bool, DiagnosticArray, FlutterStatus, InputEvent, SurfaceCommand};

/// Name of the metadata record that makes a file a freeplay recording.
pub const METADATA_NAME: &str = "freeplay";
/// Format of the recording, bumped on an incompatible change of layout.
pub const FORMAT: &str = "freeplay-recording/1";
/// The record-only topic of inputs as they took effect.
pub const INPUT_EVENTS_TOPIC: &str = "/freeplay/input_events";

/// Errors of the recorder and the reader.
#[derive(Debug, Error)]
pub enum RecordError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: MCAP: {source}")]
    Mcap { path: PathBuf, source: mcap::McapError },
    #[error("encoding a message: {0}")]
    Encode(String),
    #[error("recording settings: {0}")]
    Settings(String),
    #[error("the recorder thread panicked")]
    Panicked,
}

/// Recording settings (the `[record]` table of the node's configuration).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordSettings {
    /// Directory of the recordings (created if missing).
    pub dir: PathBuf,
    /// Start a new part when a file reaches this size, MiB.
    pub max_file_mib: f64,
    /// Start a new part after this long, seconds of wall time.
    pub max_file_s: f64,
    /// Close the open chunk at least this often, seconds (what a crash can lose).
    pub flush_interval_s: f64,
    /// Capacity of the queue into the recorder thread, messages.
    pub queue_capacity: usize,
    /// zstd level (1 fast … 19 small).
    pub zstd_level: u32,
}

impl Default for RecordSettings {
    fn default() -> Self {
        Self { dir: PathBuf::from("recordings"), max_file_mib: 512.0, max_file_s: 3600.0, flush_interval_s: 0.5, queue_capacity: 1 << 17, zstd_level: 3 }
    }
}

impl RecordSettings {
    pub fn validate(&self) -> Result<(), RecordError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !ok(self.max_file_mib) || !ok(self.max_file_s) || !ok(self.flush_interval_s) || self.flush_interval_s > 1.0 || self.queue_capacity == 0 {
            return Err(RecordError::Settings(
                "max_file_mib, max_file_s and queue_capacity must be positive, flush_interval_s in (0, 1]".into(),
            ));
        }
        if !(1..=19).contains(&self.zstd_level) {
            return Err(RecordError::Settings(format!("zstd_level {} is outside 1..=19", self.zstd_level)));
        }
        Ok(())
    }
}

/// What the run is, written into every part's metadata record.
#[derive(Debug, Clone)]
pub struct RunInfo {
    /// File name prefix: the surface (one) or the node name (several).
    pub run_name: String,
    /// Surface names in fleet order (channels are made for each).
    pub surfaces: Vec<String>,
    pub airspeed_topic: String,
    pub start_unix_ns: i64,
    /// Further metadata: config (TOML), model, integrator, software version…
    pub metadata: BTreeMap<String, String>,
}

/// One message for the recorder.
#[derive(Debug, Clone)]
pub enum Payload {
    Airspeed(Airspeed),
    Command(usize, SurfaceCommand),
    Applied(InputEvent),
    State(usize, AeroelasticState),
    Status(usize, FlutterStatus),
    Flag(usize, Bool),
    Diagnostics(DiagnosticArray),
}

/// A message with its MCAP times (ns since the Unix epoch).
#[derive(Debug, Clone)]
pub struct Entry {
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    pub payload: Payload,
}

/// What a recording run wrote.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RecordReport {
    pub files: Vec<PathBuf>,
    pub messages: u64,
    pub bytes: u64,
    pub drops: u64,
}

/// The rosbag2 QoS a channel was offered with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Qos {
    BestEffort,
    Latched,
    Reliable,
}

impl Qos {
    /// rosbag2's `offered_qos_profiles` YAML (Jazzy layout; enums as numbers:
    /// history 1 = keep last, reliability 1 = reliable / 2 = best effort,
    /// durability 1 = transient local / 2 = volatile).
    pub fn yaml(self) -> String {
        let (reliability, durability, depth) = match self {
            Qos::BestEffort => (2, 2, 10),
            Qos::Latched => (1, 1, 1),
            Qos::Reliable => (1, 2, 10),
        };
        let infinite = "\n    sec: 2147483647\n    nsec: 4294967295";
        format!(
            "- history: 1\n  depth: {depth}\n  reliability: {reliability}\n  durability: {durability}\n  deadline:{infinite}\n  lifespan:{infinite}\n  liveliness: 1\n  liveliness_lease_duration:{infinite}\n  avoid_ros_namespace_conventions: false\n"
        )
    }
}

/// A recorded topic: name, type (`pkg/msg/Type`), QoS.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicSpec {
    pub topic: String,
    pub type_name: &'static str,
    pub qos: Qos,
}

/// Every topic of a run, in channel order: air data, input events,
/// diagnostics, then per surface command, state, flutter status, LCO flag.
pub fn topics(surfaces: &[String], airspeed_topic: &str) -> Vec<TopicSpec> {
    let mut out = vec![
        TopicSpec { topic: airspeed_topic.to_string(), type_name: "freeplay_msgs/msg/Airspeed", qos: Qos::BestEffort },
        TopicSpec { topic: INPUT_EVENTS_TOPIC.to_string(), type_name: "freeplay_msgs/msg/InputEvent", qos: Qos::Reliable },
        TopicSpec { topic: "/diagnostics".to_string(), type_name: "diagnostic_msgs/msg/DiagnosticArray", qos: Qos::Reliable },
    ];
    for name in surfaces {
        out.push(TopicSpec { topic: format!("/{name}/command"), type_name: "freeplay_msgs/msg/SurfaceCommand", qos: Qos::BestEffort });
        out.push(TopicSpec { topic: format!("/{name}/state"), type_name: "freeplay_msgs/msg/AeroelasticState", qos: Qos::BestEffort });
        out.push(TopicSpec { topic: format!("/{name}/flutter_status"), type_name: "freeplay_msgs/msg/FlutterStatus", qos: Qos::Latched });
        out.push(TopicSpec { topic: format!("/{name}/lco_flag"), type_name: "std_msgs/msg/Bool", qos: Qos::Latched });
    }
    out
}

/// Index into [`topics`] of a payload.
fn channel_index(payload: &Payload) -> usize {
    match payload {
        Payload::Airspeed(_) => 0,
        Payload::Applied(_) => 1,
        Payload::Diagnostics(_) => 2,
        Payload::Command(i, _) => 3 + 4 * i,
        Payload::State(i, _) => 4 + 4 * i,
        Payload::Status(i, _) => 5 + 4 * i,
        Payload::Flag(i, _) => 6 + 4 * i,
    }
}

/// CDR with the 4-byte encapsulation header (little endian), as on the wire.
pub fn encode<T: Serialize>(message: &T, out: &mut Vec<u8>) -> Result<(), RecordError> {
    out.clear();
    out.extend_from_slice(&[0, 1, 0, 0]);
    cdr_encoding::to_writer::<_, LittleEndian, _>(&mut *out, message).map_err(|e| RecordError::Encode(e.to_string()))
}

/// The inverse of [`encode`]: a little-endian CDR payload with its
/// encapsulation header, or None if it is not one or does not decode.
pub fn decode<T: serde::de::DeserializeOwned>(data: &[u8]) -> Option<T> {
    if data.len() < 4 || data[..2] != [0, 1] {
        return None;
    }
    cdr_encoding::from_bytes::<T, LittleEndian>(&data[4..]).ok().map(|(m, _)| m)
}

fn encode_payload(payload: &Payload, out: &mut Vec<u8>) -> Result<(), RecordError> {
    match payload {
        Payload::Airspeed(m) => encode(m, out),
        Payload::Command(_, m) => encode(m, out),
        Payload::Applied(m) => encode(m, out),
        Payload::State(_, m) => encode(m, out),
        Payload::Status(_, m) => encode(m, out),
        Payload::Flag(_, m) => encode(m, out),
        Payload::Diagnostics(m) => encode(m, out),
    }
}

/// `2026-12-12T09:45:12Z` → `20261212T094512Z`, for file names.
fn utc_compact(time: SystemTime) -> String {
    humantime::format_rfc3339_seconds(time).to_string().replace(['-', ':'], "")
}

/// One open part.
struct Part {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channel_ids: Vec<u16>,
    opened: Instant,
    sequence: u32,
}

fn open_part(dir: &Path, info: &RunInfo, topics: &[TopicSpec], part: u32, settings: &RecordSettings, previous: Option<&Path>) -> Result<Part, RecordError> {
    let stem = format!("{}-{}", info.run_name, utc_compact(SystemTime::now()));
    let mut path = dir.join(format!("{stem}.mcap"));
    let mut n = 1;
    while path.exists() {
        path = dir.join(format!("{stem}-{n}.mcap"));
        n += 1;
    }
    let io = |source| RecordError::Io { path: path.clone(), source };
    let file = File::create(&path).map_err(io)?;
    let mc = |source| RecordError::Mcap { path: path.clone(), source };
    let options = mcap::WriteOptions::new()
        .profile("ros2")
        .library(format!("freeplay {}", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(settings.zstd_level)
        // zstd's default here is a worker thread per physical CPU: they would
        // compete with the real-time thread. Compress in the recorder thread.
        .compression_threads(0)
        .chunk_size(Some(4 << 20));
    let mut writer = options.create(BufWriter::with_capacity(1 << 16, file)).map_err(mc)?;
    let mut metadata = info.metadata.clone();
    metadata.insert("format".into(), FORMAT.into());
    metadata.insert("start_unix_ns".into(), info.start_unix_ns.to_string());
    metadata.insert("surfaces".into(), info.surfaces.join(","));
    metadata.insert("part".into(), part.to_string());
    if let Some(p) = previous.and_then(|p| p.file_name()) {
        metadata.insert("previous_part".into(), p.to_string_lossy().into_owned());
    }
    writer.write_metadata(&mcap::records::Metadata { name: METADATA_NAME.into(), metadata }).map_err(mc)?;
    let mut schema_ids: BTreeMap<&str, u16> = BTreeMap::new();
    let mut channel_ids = Vec::with_capacity(topics.len());
    for t in topics {
        let schema = match schema_ids.get(t.type_name) {
            Some(&id) => id,
            None => {
                let text = msgs::schema_text(t.type_name).ok_or_else(|| RecordError::Encode(format!("no definition of {}", t.type_name)))?;
                let id = writer.add_schema(t.type_name, "ros2msg", text.as_bytes()).map_err(mc)?;
                schema_ids.insert(t.type_name, id);
                id
            }
        };
        let meta = BTreeMap::from([("offered_qos_profiles".to_string(), t.qos.yaml())]);
        channel_ids.push(writer.add_channel(schema, &t.topic, "cdr", &meta).map_err(mc)?);
    }
    writer.flush().map_err(mc)?;
    Ok(Part { path, writer, channel_ids, opened: Instant::now(), sequence: 0 })
}

fn finish_part(part: &mut Part) -> Result<u64, RecordError> {
    part.writer.finish().map_err(|source| RecordError::Mcap { path: part.path.clone(), source })?;
    std::fs::metadata(&part.path).map(|m| m.len()).map_err(|source| RecordError::Io { path: part.path.clone(), source })
}

/// The recorder: a thread that owns the MCAP writer, and the bounded queue
/// into it. [`Recorder::record`] never blocks; a full queue counts a drop.
pub struct Recorder {
    tx: Option<SyncSender<Entry>>,
    drops: Arc<AtomicU64>,
    thread: Option<JoinHandle<Result<RecordReport, RecordError>>>,
    first_path: PathBuf,
}

impl Recorder {
    /// Creates the directory and the first part (errors here are reported
    /// before the node starts stepping), then starts the thread.
    pub fn start(settings: RecordSettings, info: RunInfo) -> Result<Self, RecordError> {
        settings.validate()?;
        std::fs::create_dir_all(&settings.dir).map_err(|source| RecordError::Io { path: settings.dir.clone(), source })?;
        let topics = topics(&info.surfaces, &info.airspeed_topic);
        let part = open_part(&settings.dir, &info, &topics, 0, &settings, None)?;
        let first_path = part.path.clone();
        let (tx, rx) = sync_channel(settings.queue_capacity);
        let drops = Arc::new(AtomicU64::new(0));
        let thread = std::thread::Builder::new()
            .name("freeplay-record".into())
            .spawn(move || writer_loop(rx, part, settings, info, topics))
            .map_err(|source| RecordError::Io { path: first_path.clone(), source })?;
        Ok(Self { tx: Some(tx), drops, thread: Some(thread), first_path })
    }

    /// The first file of the recording.
    pub fn path(&self) -> &Path {
        &self.first_path
    }

    /// Hands a message to the recorder thread (never blocks).
    pub fn record(&self, entry: Entry) {
        if let Some(tx) = &self.tx {
            if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = tx.try_send(entry) {
                self.drops.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Hands a message over, waiting while the queue is full: for offline
    /// producers ([`synthesize`]), never for the node.
    pub fn record_blocking(&self, entry: Entry) {
        if let Some(tx) = &self.tx {
            if tx.send(entry).is_err() {
                self.drops.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Messages refused so far because the queue was full (or the writer failed).
    pub fn drops(&self) -> u64 {
        self.drops.load(Ordering::Relaxed)
    }

    /// Drains the queue, finishes the file (summary, index) and returns what
    /// was written, or the first error.
    pub fn finish(mut self) -> Result<RecordReport, RecordError> {
        self.tx = None;
        let thread = self.thread.take().expect("finish is called once");
        let mut report = thread.join().map_err(|_| RecordError::Panicked)??;
        report.drops += self.drops();
        Ok(report)
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // A recorder dropped without finish() (an early error return) still
        // closes its file properly; the error is printed since no one can
        // receive it any more.
        self.tx = None;
        if let Some(thread) = self.thread.take() {
            match thread.join() {
                Ok(Err(e)) => eprintln!("freeplay: error: finishing the recording: {e}"),
                Err(_) => eprintln!("freeplay: error: the recorder thread panicked"),
                Ok(Ok(_)) => {}
            }
        }
    }
}

fn writer_loop(rx: Receiver<Entry>, first: Part, settings: RecordSettings, info: RunInfo, topics: Vec<TopicSpec>) -> Result<RecordReport, RecordError> {
    let mut report = RecordReport { files: vec![first.path.clone()], ..Default::default() };
    let mut part = first;
    let mut part_index = 0u32;
    let mut buffer = Vec::with_capacity(1024);
    let flush_every = Duration::from_secs_f64(settings.flush_interval_s);
    let max_bytes = (settings.max_file_mib * 1024.0 * 1024.0) as u64;
    let max_age = Duration::from_secs_f64(settings.max_file_s);
    let mut last_flush = Instant::now();
    let mut written_since_flush = false;
    let mc = |path: &Path, source| RecordError::Mcap { path: path.to_path_buf(), source };
    // Drain in batches on a short timer instead of blocking in recv: a
    // blocked receiver makes every send a futex wake-up (a system call per
    // message on the I/O thread); polling every 2 ms costs neither side that.
    const POLL: Duration = Duration::from_millis(2);
    let mut disconnected = false;
    while !disconnected {
        let entry = match rx.try_recv() {
            Ok(e) => Some(e),
            Err(TryRecvError::Empty) => {
                std::thread::sleep(POLL);
                None
            }
            Err(TryRecvError::Disconnected) => {
                disconnected = true;
                None
            }
        };
        if let Some(entry) = entry {
            encode_payload(&entry.payload, &mut buffer)?;
            let header = mcap::records::MessageHeader {
                channel_id: part.channel_ids[channel_index(&entry.payload)],
                sequence: part.sequence,
                log_time: entry.log_time_ns,
                publish_time: entry.publish_time_ns,
            };
            part.sequence = part.sequence.wrapping_add(1);
            part.writer.write_to_known_channel(&header, &buffer).map_err(|e| mc(&part.path, e))?;
            report.messages += 1;
            written_since_flush = true;
        }
        if written_since_flush && last_flush.elapsed() >= flush_every {
            part.writer.flush().map_err(|e| mc(&part.path, e))?;
            last_flush = Instant::now();
            written_since_flush = false;
            let size = std::fs::metadata(&part.path).map(|m| m.len()).unwrap_or(0);
            if size >= max_bytes || part.opened.elapsed() >= max_age {
                part_index += 1;
                let next = open_part(&settings.dir, &info, &topics, part_index, &settings, Some(&part.path))?;
                report.bytes += finish_part(&mut part)?;
                part = next;
                report.files.push(part.path.clone());
            }
        }
    }
    report.bytes += finish_part(&mut part)?;
    Ok(report)
}

/// Writes, without DDS and as fast as the machine goes, the recording the
/// node would make of `steps` steps of `config` with air data `airspeed_at(k)`
/// applied at the steps where it returns a value (for benchmarks: a long
/// recording in seconds). It runs the same [`crate::surface::Fleet`] and
/// [`crate::output::OutputStage`] as the node; log times are the step times.
/// Diagnostics are not synthesised.
pub fn synthesize(
    config: &crate::node::Config,
    steps: u64,
    mut airspeed_at: impl FnMut(u64) -> Option<f64>,
    start_unix_ns: i64,
) -> Result<RecordReport, RecordError> {
    use crate::msgs::{Header, Time};
    use crate::output::{stamp, OutputStage};
    let mut fleet = crate::surface::Fleet::new(config.fleet.clone()).map_err(|e| RecordError::Settings(e.to_string()))?;
    let names: Vec<String> = fleet.surfaces().iter().map(|s| s.name.clone()).collect();
    let step_s = 1.0 / config.fleet.step_rate_hz;
    let metadata = crate::node::run_metadata(config, &fleet).map_err(|e| RecordError::Settings(e.to_string()))?;
    let info = RunInfo {
        run_name: format!("synthetic-{}", names[0]),
        surfaces: names.clone(),
        airspeed_topic: config.node.airspeed_topic.clone(),
        start_unix_ns,
        metadata,
    };
    let recorder = Recorder::start(config.record.clone(), info)?;
    let mut stage = OutputStage::new(names.clone(), start_unix_ns, config.node.state_decimation as u64, crate::node::status_every(&config.node, step_s));
    let density = config.fleet.scaling.reference_density_kg_m3;
    let ns = |t: Time| t.to_nanos().max(0) as u64;
    for k in 0..steps {
        let t = stamp(start_unix_ns, k as f64 * step_s);
        if let Some(u) = airspeed_at(k) {
            let header = Header { stamp: t, frame_id: String::new() };
            recorder.record_blocking(Entry { log_time_ns: ns(t), publish_time_ns: ns(t), payload: Payload::Airspeed(Airspeed { header: header.clone(), true_airspeed_m_s: u, air_density_kg_m3: 0.0 }) });
            fleet.apply_air_data(u, density);
            recorder.record_blocking(Entry {
                log_time_ns: ns(t),
                publish_time_ns: ns(t),
                payload: Payload::Applied(InputEvent { header, step: k, kind: InputEvent::AIR_DATA, true_airspeed_m_s: u, air_density_kg_m3: density, deflection_rad: 0.0 }),
            });
        }
        fleet.step(k, |sample| {
            let out = stage.on_sample(sample);
            let i = sample.surface;
            if let Some(m) = out.state {
                recorder.record_blocking(Entry { log_time_ns: ns(t), publish_time_ns: ns(t), payload: Payload::State(i, m) });
            }
            if let Some(m) = out.status {
                recorder.record_blocking(Entry { log_time_ns: ns(t), publish_time_ns: ns(t), payload: Payload::Status(i, m) });
            }
            if let Some(m) = out.flag {
                recorder.record_blocking(Entry { log_time_ns: ns(t), publish_time_ns: ns(t), payload: Payload::Flag(i, m) });
            }
        });
    }
    recorder.finish()
}
