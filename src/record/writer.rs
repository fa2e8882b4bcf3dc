//! The recorder: a thread that owns the MCAP writer, fed through a bounded
//! queue that counts drops, so the node's I/O thread never waits on a disk.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TryRecvError, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

use serde::Serialize;

use crate::config::RecordSettings;
use crate::msgs::{self, Airspeed, DiagnosticArray, SurfaceCommand};
use crate::record::format::{encode, RecordError, FORMAT, METADATA_NAME};
use crate::step::Output;
use crate::topics::{Role, TopicSpec, TopicTable};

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

/// One message for the recorder: an input as received, diagnostics, or
/// one of the run's outputs ([`Output`], inputs as they took effect included).
#[derive(Debug, Clone)]
pub enum Payload {
    Airspeed(Airspeed),
    Command(usize, SurfaceCommand),
    Diagnostics(DiagnosticArray),
    Output(Output),
}

impl Payload {
    /// The topic it is recorded on.
    pub fn role(&self) -> Role {
        match self {
            Payload::Airspeed(_) => Role::AirData,
            Payload::Command(i, _) => Role::Command(*i),
            Payload::Diagnostics(_) => Role::Diagnostics,
            Payload::Output(Output::InputEvent(_)) => Role::InputEvents,
            Payload::Output(Output::State(i, _)) => Role::State(*i),
            Payload::Output(Output::Status(i, _)) => Role::Status(*i),
            Payload::Output(Output::Flag(i, ..)) => Role::Flag(*i),
        }
    }

    fn encode(&self, out: &mut Vec<u8>) -> Result<(), RecordError> {
        match self {
            Payload::Airspeed(m) => encode(m, out),
            Payload::Command(_, m) => encode(m, out),
            Payload::Diagnostics(m) => encode(m, out),
            Payload::Output(Output::InputEvent(m)) => encode(m, out),
            Payload::Output(Output::State(_, m)) => encode(m, out),
            Payload::Output(Output::Status(_, m)) => encode(m, out),
            Payload::Output(Output::Flag(_, m, _)) => encode(m, out),
        }
    }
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
                let text = msgs::schema_text(t.type_name).ok_or(RecordError::NoDefinition(t.type_name))?;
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
        let topics = TopicTable::new(&info.surfaces, &info.airspeed_topic);
        let part = open_part(&settings.dir, &info, topics.specs(), 0, &settings, None)?;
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

fn writer_loop(rx: Receiver<Entry>, first: Part, settings: RecordSettings, info: RunInfo, topics: TopicTable) -> Result<RecordReport, RecordError> {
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
            entry.payload.encode(&mut buffer)?;
            let header = mcap::records::MessageHeader {
                channel_id: part.channel_ids[topics.index(entry.payload.role())],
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
                let next = open_part(&settings.dir, &info, topics.specs(), part_index, &settings, Some(&part.path))?;
                report.bytes += finish_part(&mut part)?;
                part = next;
                report.files.push(part.path.clone());
            }
        }
    }
    report.bytes += finish_part(&mut part)?;
    Ok(report)
}

