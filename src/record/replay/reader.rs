//! Reading a recording: its files (memory-mapped), the freeplay metadata
//! record that makes them one, and their messages in file order.
//!
//! Files are read with the linear MCAP reader (no index needed), so a file
//! cut short by a crash is read up to its last complete chunk, and says so.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::rc::Rc;

use thiserror::Error;

use crate::config::Config;
use crate::record::format::{FORMAT, METADATA_NAME, STOPPED_NAME};
use crate::record::replay::integrity::{self, Corruption, Sans};

/// Why a file cannot be replayed (exit code 2 at the command line).
#[derive(Debug, Error)]
pub enum ReplayError {
    #[error("{path}: cannot read: {reason}")]
    Unreadable { path: PathBuf, reason: String },
    #[error("{path}: not a freeplay recording: {reason}")]
    Foreign { path: PathBuf, reason: String },
    /// A CRC or the framing says the bytes are not those written.
    #[error("{path}: corrupt: {corruption}")]
    Corrupt { path: PathBuf, corruption: Corruption },
    #[error("{0}")]
    Parts(String),
}

/// One file of a recording, read into memory.
#[derive(Debug)]
pub struct PartFile {
    pub path: PathBuf,
    /// The file, memory-mapped: an hour of recording is ~270 MB, and reading
    /// it into the heap costs a copy and a page-zeroing pass for nothing.
    pub bytes: memmap2::Mmap,
    pub metadata: BTreeMap<String, String>,
    pub part: u32,
    /// Whether the file ends with its footer and magic (false after a crash).
    pub complete: bool,
}

/// A recording: its parts in order, and what the first says about the run.
#[derive(Debug)]
pub struct Recording {
    pub parts: Vec<PartFile>,
    pub config: Config,
    pub config_toml: String,
    pub start_unix_ns: i64,
    pub metadata: BTreeMap<String, String>,
}

/// What tells one run's parts from another's: the host's start time (a
/// simulated run's `start_unix_ns` is 0, whichever run it is), or, in
/// recordings made before simulated time, the start time.
pub fn run_id(metadata: &BTreeMap<String, String>) -> String {
    metadata.get("host_start_unix_ns").or_else(|| metadata.get("start_unix_ns")).cloned().unwrap_or_default()
}

impl Recording {
    /// Whether the run's time is simulated time (`run --real-time-factor`,
    /// `--sim-time`): its stamps and `publish_time`s then count from 0 at the
    /// first step and `log_time` is the host's, at whatever pace it ran.
    pub fn simulated_time(&self) -> bool {
        self.metadata.get("time").map(String::as_str) == Some("simulated")
    }
}

pub(crate) fn unreadable(path: &Path, reason: impl ToString) -> ReplayError {
    ReplayError::Unreadable { path: path.to_path_buf(), reason: reason.to_string() }
}
pub(crate) fn foreign(path: &Path, reason: impl ToString) -> ReplayError {
    ReplayError::Foreign { path: path.to_path_buf(), reason: reason.to_string() }
}

/// Reads one file: MCAP magic, profile, and the freeplay metadata record.
pub fn read_part(path: &Path) -> Result<PartFile, ReplayError> {
    let file = std::fs::File::open(path).map_err(|e| unreadable(path, e))?;
    // SAFETY: the map is read-only; a recording being appended to while it is
    // read only shows more bytes past the end we saw (the linear reader
    // stops at the last complete record). Truncating it under us would be a
    // SIGBUS, as with any reader of a file someone else destroys.
    let bytes = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| unreadable(path, e))?;
    if bytes.len() < 8 || &bytes[..8] != mcap::MAGIC {
        return Err(foreign(path, "no MCAP magic at the start"));
    }
    let complete = bytes.len() >= 16 && &bytes[bytes.len() - 8..] == mcap::MAGIC;
    // Every CRC of a complete file before anything is read from it: the
    // metadata (the recorded configuration) included.
    if complete {
        integrity::verify_complete(&bytes).map_err(|corruption| ReplayError::Corrupt { path: path.to_path_buf(), corruption })?;
    }
    let mut metadata = None;
    let mut profile = None;
    for record in mcap::read::LinearReader::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into()).map_err(|e| unreadable(path, e))? {
        match record {
            Ok(mcap::records::Record::Header(h)) => profile = Some(h.profile),
            Ok(mcap::records::Record::Metadata(m)) if m.name == METADATA_NAME => {
                metadata = Some(m.metadata);
                break;
            }
            Ok(_) => {}
            Err(e) => return Err(unreadable(path, format!("{e} (before the freeplay metadata record)"))),
        }
    }
    if profile.as_deref() != Some("ros2") {
        return Err(foreign(path, format!("profile {:?}, expected \"ros2\"", profile.unwrap_or_default())));
    }
    let metadata = metadata.ok_or_else(|| foreign(path, format!("no `{METADATA_NAME}` metadata record")))?;
    if metadata.get("format").map(String::as_str) != Some(FORMAT) {
        return Err(foreign(path, format!("format {:?}, this freeplay reads {FORMAT:?}", metadata.get("format"))));
    }
    let part = metadata.get("part").and_then(|p| p.parse().ok()).ok_or_else(|| foreign(path, "metadata has no part number"))?;
    Ok(PartFile { path: path.to_path_buf(), bytes, metadata, part, complete })
}

impl Recording {
    /// Opens a recording from its files (one, or every part of a rotated run
    /// in any order). Replay needs the parts from 0 on; a summary does not
    /// (`from_start = false`).
    pub fn open(paths: &[PathBuf]) -> Result<Self, ReplayError> {
        Self::open_parts(paths, true)
    }

    pub fn open_parts(paths: &[PathBuf], from_start: bool) -> Result<Self, ReplayError> {
        let mut parts: Vec<PartFile> = paths.iter().map(|p| read_part(p)).collect::<Result<_, _>>()?;
        parts.sort_by_key(|p| p.part);
        let first = parts.first().ok_or_else(|| ReplayError::Parts("no file given".into()))?;
        let start = first.metadata.get("start_unix_ns").cloned().unwrap_or_default();
        let run = run_id(&first.metadata);
        for (i, p) in parts.iter().enumerate() {
            if from_start && p.part != i as u32 {
                return Err(ReplayError::Parts(format!(
                    "{}: is part {} of its run; give every part from 0 on (the parts of one run share the run name and follow `previous_part` in their metadata)",
                    p.path.display(),
                    p.part
                )));
            }
            if p.metadata.get("start_unix_ns") != Some(&start) || run_id(&p.metadata) != run {
                return Err(ReplayError::Parts(format!("{}: belongs to another run than {}", p.path.display(), first.path.display())));
            }
        }
        let config_toml = first.metadata.get("config").cloned().ok_or_else(|| foreign(&first.path, "metadata has no configuration"))?;
        let config = Config::from_toml(&config_toml).map_err(|e| foreign(&first.path, format!("recorded configuration: {e}")))?;
        let start_unix_ns = start.parse().map_err(|_| foreign(&first.path, "metadata has no start time"))?;
        let metadata = first.metadata.clone();
        Ok(Self { parts, config, config_toml, start_unix_ns, metadata })
    }

    /// Every message of every part, in file order (sans-I/O consumers such
    /// as [`crate::record::replay::check::check_messages`] take this).
    pub fn messages(&self) -> Messages<'_> {
        Messages { parts: &self.parts, index: 0, current: None, topics: HashMap::new(), done: false }
    }

    /// Calls `f` with every message of every part, in file order, until it
    /// returns false. Returns why reading stopped early (a truncated file),
    /// if it did.
    pub fn for_each_message(&self, mut f: impl FnMut(&RecordedMessage<'_>) -> bool) -> Result<Option<String>, ReplayError> {
        for item in self.messages() {
            match item? {
                Read::Message(m) => {
                    if !f(&m) {
                        return Ok(None);
                    }
                }
                Read::Truncated(reason) => return Ok(Some(reason)),
            }
        }
        Ok(None)
    }
}


/// One recorded message.
#[derive(Debug, Clone)]
pub struct RecordedMessage<'a> {
    pub topic: Rc<str>,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    pub data: Cow<'a, [u8]>,
}

/// What reading yields: a message, or, last, why a file ends early.
#[derive(Debug, Clone)]
pub enum Read<'a> {
    Message(RecordedMessage<'a>),
    /// The last part read ends early: without its footer (a crash), or
    /// sealed by a recorder that stopped (a full disk: its reason is given).
    /// Everything up to its last complete chunk was read.
    Truncated(String),
}

/// The messages of a recording's parts, in file order.
pub struct Messages<'a> {
    parts: &'a [PartFile],
    index: usize,
    current: Option<Sans<'a>>,
    topics: HashMap<u16, Rc<str>>,
    done: bool,
}

impl<'a> Iterator for Messages<'a> {
    type Item = Result<Read<'a>, ReplayError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            let Some(part) = self.parts.get(self.index) else {
                self.done = true;
                break;
            };
            if self.current.is_none() {
                self.current = Some(Sans::new(&part.bytes));
                self.topics.clear();
            }
            let reader = self.current.as_mut().expect("opened above");
            match reader.next() {
                Some(Ok(mcap::records::Record::Channel(c))) => {
                    self.topics.insert(c.id, Rc::from(c.topic.as_str()));
                }
                Some(Ok(mcap::records::Record::Message { header, data })) => {
                    let Some(topic) = self.topics.get(&header.channel_id) else {
                        self.done = true;
                        return Some(Err(unreadable(&part.path, format!("message on unknown channel {}", header.channel_id))));
                    };
                    return Some(Ok(Read::Message(RecordedMessage { topic: topic.clone(), log_time_ns: header.log_time, publish_time_ns: header.publish_time, data })));
                }
                Some(Ok(mcap::records::Record::Metadata(m))) if m.name == STOPPED_NAME => {
                    // A part the recorder sealed after a write failed.
                    self.done = true;
                    let reason = m.metadata.get("reason").map_or("no reason recorded", String::as_str);
                    return Some(Ok(Read::Truncated(format!(
                        "{} ends where the recorder stopped ({reason}): the node stepped on, unrecorded; read up to the last complete chunk",
                        part.path.display()
                    ))));
                }
                Some(Ok(_)) => {}
                Some(Err(e)) => {
                    self.done = true;
                    // A file without its footer that simply stops is cut
                    // short (a crash); anything else is damage.
                    if !part.complete && (matches!(e, mcap::McapError::UnexpectedEof) || reader.stopped_in_cut_record()) {
                        return Some(Ok(Read::Truncated(format!(
                            "{} ends without its footer (the node was killed, or stopped by a second signal): read up to the last complete chunk",
                            part.path.display()
                        ))));
                    }
                    let corruption = reader.corruption(e);
                    return Some(Err(ReplayError::Corrupt { path: part.path.clone(), corruption }));
                }
                None => {
                    if !part.complete {
                        self.done = true;
                        return Some(Ok(Read::Truncated(format!("{} ends without its footer (the node was killed, or stopped by a second signal)", part.path.display()))));
                    }
                    self.current = None;
                    self.index += 1;
                }
            }
        }
        None
    }
}

/// The step whose stamp is `publish_time_ns`.
pub fn step_of(publish_time_ns: u64, start_unix_ns: i64, rate_hz: f64) -> u64 {
    (((publish_time_ns as i64 - start_unix_ns) as f64 * 1e-9 * rate_hz).round()).max(0.0) as u64
}
