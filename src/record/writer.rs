//! The recorder: a thread that owns the MCAP writer, fed through a bounded
//! queue that counts drops, so the node's I/O thread never waits on a disk.
//!
//! When a write fails (a full disk, an I/O error) the recorder stops, and
//! says so at once ([`Recorder::failure`], which the node puts in
//! /diagnostics at level ERROR), and the node steps on. The part it was
//! writing is sealed: cut back to its last flush (complete records only),
//! then ended with a [`STOPPED_NAME`] metadata record that gives the reason,
//! a data end and a footer, so that a reader finds a valid file that says why
//! it ends, instead of one that looks like a crash. A full disk leaves no room
//! for those few bytes, so the recorder holds a reserve file
//! ([`RESERVE_BYTES`] in the recording directory, `.<first part>.reserve`)
//! that it deletes before sealing, and at the end of every run. A node killed
//! with SIGKILL leaves its reserve behind (a hidden file, removable).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TryRecvError, TrySendError};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

use serde::Serialize;

use crate::config::RecordSettings;
use crate::msgs::{self, Airspeed, DiagnosticArray, SurfaceCommand};
use crate::record::format::{encode, RecordError, FORMAT, METADATA_NAME, STOPPED_NAME};
use crate::record::rosbag2::{self, FileStats};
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
    pub gust_topic: String,
    pub start_unix_ns: i64,
    /// Further metadata: config (TOML), model, integrator, software version…
    pub metadata: BTreeMap<String, String>,
}

/// One message for the recorder: an input as received, diagnostics, or
/// one of the run's outputs ([`Output`], inputs as they took effect included).
#[derive(Debug, Clone)]
pub enum Payload {
    Airspeed(Airspeed),
    Gust(crate::msgs::Gust),
    Command(usize, SurfaceCommand),
    Diagnostics(DiagnosticArray),
    Output(Output),
}

impl Payload {
    /// The topic it is recorded on.
    pub fn role(&self) -> Role {
        match self {
            Payload::Airspeed(_) => Role::AirData,
            Payload::Gust(_) => Role::Gust,
            Payload::Command(i, _) => Role::Command(*i),
            Payload::Diagnostics(_) => Role::Diagnostics,
            Payload::Output(Output::InputEvent(_)) => Role::InputEvents,
            Payload::Output(Output::State(i, _)) => Role::State(*i),
            Payload::Output(Output::Status(i, _)) => Role::Status(*i),
            Payload::Output(Output::Flag(i, ..)) => Role::Flag(*i),
        }
    }

    /// CDR as the recorder writes it (the view sends the same bytes).
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), RecordError> {
        match self {
            Payload::Airspeed(m) => encode(m, out),
            Payload::Gust(m) => encode(m, out),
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
    /// Why the recorder stopped before the end of the run (a full disk),
    /// if it did; the last file is sealed there and says so.
    pub stopped: Option<String>,
    /// The bag directory (`[record] bag_directory`), holding `files` and
    /// their metadata.yaml.
    pub bag: Option<PathBuf>,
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
    /// rosbag2's view of the file (its `rosbag2` record, the bag's metadata.yaml).
    stats: FileStats,
}

fn open_part(dir: &Path, info: &RunInfo, topics: &[TopicSpec], part: u32, settings: &RecordSettings, previous: Option<&Path>) -> Result<Part, RecordError> {
    let io = |path: &Path, source| RecordError::Io { path: path.to_path_buf(), source };
    let stem = format!("{}-{}", info.run_name, utc_compact(SystemTime::now()));
    let path = match (settings.bag_directory, previous.and_then(Path::parent)) {
        // A bag directory, as rosbag2 makes one: `<bag>/<bag>_<n>.mcap`.
        (true, Some(bag)) => {
            let name = bag.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            bag.join(format!("{name}_{part}.mcap"))
        }
        (true, None) => {
            let bag = unique(dir, &stem, "");
            std::fs::create_dir_all(&bag).map_err(|e| io(&bag, e))?;
            let name = bag.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            bag.join(format!("{name}_{part}.mcap"))
        }
        (false, _) => unique(dir, &stem, ".mcap"),
    };
    let file = File::create(&path).map_err(|e| io(&path, e))?;
    // A part whose head cannot be written (a full disk at rotation) is
    // removed, not left behind as a file no reader can use.
    write_head(path.clone(), file, info, topics, part, settings, previous).inspect_err(|_| {
        let _ = std::fs::remove_file(&path);
    })
}

/// `dir/<stem><ext>`, or `dir/<stem>-<n><ext>` if that is taken.
fn unique(dir: &Path, stem: &str, ext: &str) -> PathBuf {
    let mut path = dir.join(format!("{stem}{ext}"));
    let mut n = 1;
    while path.exists() {
        path = dir.join(format!("{stem}-{n}{ext}"));
        n += 1;
    }
    path
}

fn write_head(path: PathBuf, file: File, info: &RunInfo, topics: &[TopicSpec], part: u32, settings: &RecordSettings, previous: Option<&Path>) -> Result<Part, RecordError> {
    let mc = |source| RecordError::Mcap { path: path.clone(), source };
    let options = mcap::WriteOptions::new()
        .profile("ros2")
        .library(format!("freeplay {}", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(settings.zstd_level)
        // zstd's default here is a worker thread per physical CPU: they would
        // compete with the real-time thread. Compress in the recorder thread.
        .compression_threads(0)
        // No message index records: the writer holds every chunk's index
        // (an offset per channel) in memory until the part ends, for the
        // summary. At 100 surfaces (400 channels, a chunk per 0.5 s flush)
        // that grew the node by 1.3 MiB a minute, 84 MiB per hour-long part
        // (`bench --soak`). They are optional in MCAP; readers (ours, PyPI's
        // and rosbag2's) scan a chunk without them, and the chunk indexes,
        // which seeking readers use, are still written. A bag directory
        // has them: rosbags (PyPI) finds a chunk's messages only by them.
        .emit_message_indexes(settings.bag_directory)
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
        // As Jazzy's rosbag2 writes them: the QoS, and the REP-2016 type hash.
        let mut meta = BTreeMap::from([("offered_qos_profiles".to_string(), t.qos.yaml())]);
        if let Some(hash) = crate::typehash::rihs01(t.type_name) {
            meta.insert("topic_type_hash".to_string(), hash);
        }
        channel_ids.push(writer.add_channel(schema, &t.topic, "cdr", &meta).map_err(mc)?);
    }
    writer.flush().map_err(mc)?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(Part { path, writer, channel_ids, opened: Instant::now(), sequence: 0, stats: FileStats::new(name, topics.len()) })
}

/// Ends a part: its `rosbag2` record (what rosbag2's storage plugin writes
/// on closing a file), then the summary. Returns its size and its stats.
fn finish_part(mut part: Part, topics: &[TopicSpec]) -> Result<(u64, FileStats), RecordError> {
    let mc = |source| RecordError::Mcap { path: part.path.clone(), source };
    let record = BTreeMap::from([(rosbag2::RECORD_KEY.to_string(), rosbag2::serialized_metadata(topics, &part.stats))]);
    part.writer.write_metadata(&mcap::records::Metadata { name: rosbag2::RECORD_NAME.into(), metadata: record }).map_err(mc)?;
    part.writer.finish().map_err(mc)?;
    let bytes = std::fs::metadata(&part.path).map(|m| m.len()).map_err(|source| RecordError::Io { path: part.path.clone(), source })?;
    Ok((bytes, part.stats))
}

/// Rewrites the bag directory's metadata.yaml over the parts finished so
/// far (written beside, then renamed: a reader never sees half a file).
fn write_bag_metadata(bag: &Path, topics: &[TopicSpec], finished: &[FileStats]) -> Result<(), RecordError> {
    let path = bag.join(rosbag2::METADATA_FILE);
    let partial = bag.join(format!(".{}.partial", rosbag2::METADATA_FILE));
    std::fs::write(&partial, rosbag2::metadata_yaml(topics, finished))
        .and_then(|()| std::fs::rename(&partial, &path))
        .map_err(|source| RecordError::Io { path, source })
}

/// Hands the heap's free pages back to the system (glibc keeps them, and
/// with a writer's buffers freed at each rotation the node's RSS then only
/// ever grows; `bench --soak` measures it). Elsewhere a no-op.
fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only walks the allocator's own free lists.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Space held back for sealing a part after the disk fills (see the module
/// documentation): far more than the few hundred bytes the seal writes, so
/// that it still fits when other writers share the disk.
pub const RESERVE_BYTES: usize = 1 << 20;

/// The I/O error under a recording error, if there is one.
fn io_source(error: &RecordError) -> Option<(&Path, &std::io::Error)> {
    match error {
        RecordError::Io { path, source } => Some((path, source)),
        RecordError::Mcap { path, source: mcap::McapError::Io(source) } => Some((path, source)),
        _ => None,
    }
}

/// Whether a recording error is the disk (or the quota) being full.
pub fn is_disk_full(error: &RecordError) -> bool {
    io_source(error).and_then(|(_, e)| e.raw_os_error()).is_some_and(|code| code == libc::ENOSPC || code == libc::EDQUOT)
}

/// The words for a stopped recorder: what happened, the system's error
/// (which mcap's own message leaves out), and the file.
pub fn stop_reason(error: &RecordError) -> String {
    match io_source(error) {
        Some((path, io)) if is_disk_full(error) => format!("the disk is full ({io}) writing {}", path.display()),
        Some((path, io)) => format!("I/O error ({io}) writing {}", path.display()),
        None => error.to_string(),
    }
}

/// The recorder: a thread that owns the MCAP writer, and the bounded queue
/// into it. [`Recorder::record`] never blocks; a full queue counts a drop.
pub struct Recorder {
    tx: Option<SyncSender<Entry>>,
    drops: Arc<AtomicU64>,
    failure: Arc<OnceLock<String>>,
    thread: Option<JoinHandle<(RecordReport, Option<RecordError>)>>,
    first_path: PathBuf,
}

/// The reserve's path for a recording whose first part is `first`.
fn reserve_path(first: &Path) -> PathBuf {
    let name = first.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    first.with_file_name(format!(".{name}.reserve"))
}

/// Writes the reserve (real bytes: a sparse file would hold no space).
fn make_reserve(path: &Path) -> std::io::Result<()> {
    let mut file = File::create(path)?;
    file.write_all(&vec![0u8; RESERVE_BYTES])?;
    file.sync_all()
}

impl Recorder {
    /// Creates the directory and the first part (errors here are reported
    /// before the node starts stepping), then starts the thread.
    pub fn start(settings: RecordSettings, info: RunInfo) -> Result<Self, RecordError> {
        settings.validate()?;
        std::fs::create_dir_all(&settings.dir).map_err(|source| RecordError::Io { path: settings.dir.clone(), source })?;
        let topics = TopicTable::with_gust(&info.surfaces, &info.airspeed_topic, &info.gust_topic);
        let part = open_part(&settings.dir, &info, topics.specs(), 0, &settings, None)?;
        let first_path = part.path.clone();
        let reserve = reserve_path(&first_path);
        if let Err(source) = make_reserve(&reserve) {
            // Refused at the start (a disk too full for the reserve): leave
            // nothing behind, neither the partial reserve nor the empty part
            // (nor its bag directory).
            let _ = std::fs::remove_file(&reserve);
            drop(part);
            let _ = std::fs::remove_file(&first_path);
            if settings.bag_directory {
                if let Some(bag) = first_path.parent() {
                    let _ = std::fs::remove_dir(bag);
                }
            }
            return Err(RecordError::Io { path: reserve, source });
        }
        let (tx, rx) = sync_channel(settings.queue_capacity);
        let drops = Arc::new(AtomicU64::new(0));
        let failure = Arc::new(OnceLock::new());
        let failed = failure.clone();
        let thread = std::thread::Builder::new()
            .name("freeplay-record".into())
            .spawn(move || {
                let bag = settings.bag_directory.then(|| part.path.parent().map(Path::to_path_buf)).flatten();
                let mut progress = Progress { path: Some(part.path.clone()), sealed_len: 0, report: RecordReport { files: vec![part.path.clone()], bag, ..Default::default() } };
                let result = writer_loop(rx, part, settings, info, topics, &mut progress);
                let error = result.err();
                if let Some(e) = &error {
                    // Said first, so /diagnostics shows it while the seal runs.
                    let reason = stop_reason(e);
                    let _ = failed.set(reason.clone());
                    let _ = std::fs::remove_file(&reserve);
                    // No part open (the next one of a rotation could not be
                    // made): every file written is complete, nothing to seal.
                    if let Some(path) = progress.path.clone() {
                        match seal(&path, &progress, &reason) {
                            Ok(()) => progress.report.bytes += std::fs::metadata(&path).map_or(0, |m| m.len()),
                            Err(seal_error) => eprintln!("freeplay: error: the recording stopped ({reason}); sealing {} failed too: {seal_error}", path.display()),
                        }
                    }
                    progress.report.stopped = Some(reason);
                }
                let _ = std::fs::remove_file(&reserve);
                (progress.report, error)
            })
            .map_err(|source| RecordError::Io { path: first_path.clone(), source })?;
        Ok(Self { tx: Some(tx), drops, failure, thread: Some(thread), first_path })
    }

    /// Why the recorder stopped, from the moment it did (None while it
    /// records). Messages handed over after that are counted as drops.
    pub fn failure(&self) -> Option<&str> {
        self.failure.get().map(String::as_str)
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
    pub fn finish(self) -> Result<RecordReport, RecordError> {
        match self.finish_with_error()? {
            (report, None) => Ok(report),
            (_, Some(e)) => Err(e),
        }
    }

    /// Like [`Recorder::finish`], but a recorder that stopped during the run
    /// still reports what it wrote (with [`RecordReport::stopped`] set): the
    /// node's summary wants both.
    pub fn finish_with_error(mut self) -> Result<(RecordReport, Option<RecordError>), RecordError> {
        self.tx = None;
        let thread = self.thread.take().expect("finish is called once");
        let (mut report, error) = thread.join().map_err(|_| RecordError::Panicked)?;
        report.drops += self.drops();
        Ok((report, error))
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
                Ok((_, Some(e))) => eprintln!("freeplay: error: finishing the recording: {e}"),
                Err(_) => eprintln!("freeplay: error: the recorder thread panicked"),
                Ok((_, None)) => {}
            }
        }
    }
}

/// How far the part being written is known good: the file's length at its
/// last flush (which ends the open chunk, so the file then ends with whole
/// records), for [`seal`].
struct Progress {
    /// The part being written (None between the parts of a rotation).
    path: Option<PathBuf>,
    sealed_len: u64,
    /// What has been written so far (returned whether or not the run ends well).
    report: RecordReport,
}

/// Ends `path`, the part whose writer failed: cuts it back to `sealed_len`, then
/// appends a [`STOPPED_NAME`] metadata record, a data end (with the
/// data-section CRC) and a footer without a summary, and the magic. The
/// result is a complete MCAP file that every reader opens; its last
/// complete chunk's messages are all it holds after the cut.
fn seal(path: &Path, progress: &Progress, reason: &str) -> std::io::Result<()> {
    let mut file = std::fs::OpenOptions::new().read(true).write(true).open(path)?;
    file.set_len(progress.sealed_len)?;
    let mut tail = Vec::with_capacity(512);
    let string = |out: &mut Vec<u8>, s: &str| {
        out.extend_from_slice(&(s.len() as u32).to_le_bytes());
        out.extend_from_slice(s.as_bytes());
    };
    let entries = [
        ("reason", reason.to_string()),
        ("unix_ns", SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).map_or(0, |d| d.as_nanos()).to_string()),
        ("messages_handed_over", progress.report.messages.to_string()),
    ];
    let mut map = Vec::new();
    for (k, v) in &entries {
        string(&mut map, k);
        string(&mut map, v);
    }
    let mut body = Vec::new();
    string(&mut body, STOPPED_NAME);
    body.extend_from_slice(&(map.len() as u32).to_le_bytes());
    body.extend_from_slice(&map);
    tail.push(0x0C); // Metadata
    tail.extend_from_slice(&(body.len() as u64).to_le_bytes());
    tail.extend_from_slice(&body);
    // The data-section CRC: every byte before the data end record.
    let mut crc = crc32fast::Hasher::new();
    file.seek(SeekFrom::Start(0))?;
    let mut kept = (&mut file).take(progress.sealed_len);
    let mut buffer = vec![0u8; 1 << 16];
    loop {
        let n = kept.read(&mut buffer)?;
        if n == 0 {
            break;
        }
        crc.update(&buffer[..n]);
    }
    crc.update(&tail);
    tail.push(0x0F); // Data End
    tail.extend_from_slice(&4u64.to_le_bytes());
    tail.extend_from_slice(&crc.finalize().to_le_bytes());
    let footer_at = tail.len();
    tail.push(0x02); // Footer: no summary
    tail.extend_from_slice(&20u64.to_le_bytes());
    tail.extend_from_slice(&0u64.to_le_bytes());
    tail.extend_from_slice(&0u64.to_le_bytes());
    let summary_crc = crc32fast::hash(&tail[footer_at..]);
    tail.extend_from_slice(&summary_crc.to_le_bytes());
    tail.extend_from_slice(mcap::MAGIC);
    file.seek(SeekFrom::Start(progress.sealed_len))?;
    file.write_all(&tail)?;
    file.sync_all()
}

fn writer_loop(
    rx: Receiver<Entry>,
    first: Part,
    settings: RecordSettings,
    info: RunInfo,
    topics: TopicTable,
    progress: &mut Progress,
) -> Result<(), RecordError> {
    let Progress { path: sealed_path, sealed_len, report } = progress;
    *sealed_len = std::fs::metadata(&first.path).map(|m| m.len()).map_err(|source| RecordError::Io { path: first.path.clone(), source })?;
    let mut part = first;
    let mut part_index = 0u32;
    // The parts finished, for a bag directory's metadata.yaml.
    let mut finished: Vec<FileStats> = Vec::new();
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
            part.stats.count(topics.index(entry.payload.role()), entry.log_time_ns);
            report.messages += 1;
            written_since_flush = true;
        }
        if written_since_flush && last_flush.elapsed() >= flush_every {
            part.writer.flush().map_err(|e| mc(&part.path, e))?;
            last_flush = Instant::now();
            written_since_flush = false;
            let size = std::fs::metadata(&part.path).map(|m| m.len()).map_err(|source| RecordError::Io { path: part.path.clone(), source })?;
            *sealed_len = size;
            if size >= max_bytes || part.opened.elapsed() >= max_age {
                // The old part is finished and its writer freed before the
                // next one opens: two writers alive at once (a 4 MiB chunk
                // buffer and zstd's context each) left the heap a step
                // higher at every rotation (`bench --soak`).
                part_index += 1;
                let previous = part.path.clone();
                let (bytes, stats) = finish_part(part, topics.specs())?;
                report.bytes += bytes;
                // Complete: nothing to seal if the next part cannot be opened.
                *sealed_path = None;
                finished.push(stats);
                if let Some(bag) = &report.bag {
                    write_bag_metadata(bag, topics.specs(), &finished)?;
                }
                release_freed_memory();
                part = open_part(&settings.dir, &info, topics.specs(), part_index, &settings, Some(&previous))?;
                report.files.push(part.path.clone());
                *sealed_path = Some(part.path.clone());
                *sealed_len = std::fs::metadata(&part.path).map(|m| m.len()).map_err(|source| RecordError::Io { path: part.path.clone(), source })?;
            }
        }
    }
    let (bytes, stats) = finish_part(part, topics.specs())?;
    report.bytes += bytes;
    finished.push(stats);
    if let Some(bag) = &report.bag {
        write_bag_metadata(bag, topics.specs(), &finished)?;
    }
    Ok(())
}

