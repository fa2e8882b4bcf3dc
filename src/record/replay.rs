//! Reading recordings back: the summary, and `--check`, which rebuilds the
//! fleet from the recorded configuration, feeds the recorded input events at
//! their recorded steps through the same [`Fleet::step`] and
//! [`OutputStage`] the node runs, and compares every recorded output,
//! payload bytes and `publish_time`, to the bit.
//!
//! Files are read with the linear MCAP reader (no index needed), so a file
//! cut short by a crash is checked up to its last complete chunk, and says so.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};

use serde::Serialize;
use thiserror::Error;

use super::{decode, encode, FORMAT, INPUT_EVENTS_TOPIC, METADATA_NAME};
use crate::msgs::{AeroelasticState, Bool, FlutterStatus, InputEvent, Time};
use crate::node::Config;
use crate::output::{stamp, OutputStage};
use crate::surface::Fleet;

/// Why a file cannot be replayed (exit code 2 at the command line).
#[derive(Debug, Error)]
pub enum ReplayError {
    #[error("{path}: cannot read: {reason}")]
    Unreadable { path: PathBuf, reason: String },
    #[error("{path}: not a freeplay recording: {reason}")]
    Foreign { path: PathBuf, reason: String },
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

fn unreadable(path: &Path, reason: impl ToString) -> ReplayError {
    ReplayError::Unreadable { path: path.to_path_buf(), reason: reason.to_string() }
}
fn foreign(path: &Path, reason: impl ToString) -> ReplayError {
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
        for (i, p) in parts.iter().enumerate() {
            if from_start && p.part != i as u32 {
                return Err(ReplayError::Parts(format!(
                    "{}: is part {} of its run; give every part from 0 on (the parts of one run share the run name and follow `previous_part` in their metadata)",
                    p.path.display(),
                    p.part
                )));
            }
            if p.metadata.get("start_unix_ns") != Some(&start) {
                return Err(ReplayError::Parts(format!("{}: belongs to another run than {}", p.path.display(), first.path.display())));
            }
        }
        let config_toml = first.metadata.get("config").cloned().ok_or_else(|| foreign(&first.path, "metadata has no configuration"))?;
        let config = Config::from_toml(&config_toml).map_err(|e| foreign(&first.path, format!("recorded configuration: {e}")))?;
        let start_unix_ns = start.parse().map_err(|_| foreign(&first.path, "metadata has no start time"))?;
        let metadata = first.metadata.clone();
        Ok(Self { parts, config, config_toml, start_unix_ns, metadata })
    }

    /// Calls `f` with every message of every part, in file order, with its
    /// topic. Returns why reading stopped early (a truncated file), if it did.
    pub fn for_each_message(&self, mut f: impl FnMut(&str, &mcap::records::MessageHeader, &[u8]) -> bool) -> Result<Option<String>, ReplayError> {
        for part in &self.parts {
            let mut topics: HashMap<u16, String> = HashMap::new();
            let reader = mcap::read::ChunkFlattener::new_with_options(&part.bytes, mcap::read::Options::IgnoreEndMagic.into())
                .map_err(|e| unreadable(&part.path, e))?;
            for record in reader {
                match record {
                    Ok(mcap::records::Record::Channel(c)) => {
                        topics.insert(c.id, c.topic);
                    }
                    Ok(mcap::records::Record::Message { header, data }) => {
                        let Some(topic) = topics.get(&header.channel_id) else {
                            return Err(unreadable(&part.path, format!("message on unknown channel {}", header.channel_id)));
                        };
                        if !f(topic, &header, &data) {
                            return Ok(None);
                        }
                    }
                    Ok(_) => {}
                    Err(e) => {
                        if part.complete {
                            return Err(unreadable(&part.path, e));
                        }
                        return Ok(Some(format!("{} ends without its footer (the node was killed?): read up to the last complete chunk ({e})", part.path.display())));
                    }
                }
            }
            if !part.complete {
                return Ok(Some(format!("{} ends without its footer (the node was killed?)", part.path.display())));
            }
        }
        Ok(None)
    }
}

/// A channel of a recording, for the summary.
#[derive(Debug, Clone, Serialize)]
pub struct ChannelSummary {
    pub topic: String,
    pub messages: u64,
    pub first_log_time_ns: u64,
    pub last_log_time_ns: u64,
}

/// `replay --summary`.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingSummary {
    pub files: Vec<PathBuf>,
    pub surfaces: Vec<String>,
    pub channels: Vec<ChannelSummary>,
    pub messages: u64,
    pub duration_s: f64,
    pub steps: u64,
    pub step_rate_hz: f64,
    pub start_unix_ns: i64,
    pub software_version: String,
    pub truncated: Option<String>,
    pub metadata: BTreeMap<String, String>,
}

pub fn summarize(recording: &Recording) -> Result<RecordingSummary, ReplayError> {
    let mut channels: BTreeMap<String, ChannelSummary> = BTreeMap::new();
    let mut messages = 0;
    let (mut first, mut last) = (u64::MAX, 0);
    let mut last_state_stamp = 0u64;
    let truncated = recording.for_each_message(|topic, header, _| {
        messages += 1;
        first = first.min(header.log_time);
        last = last.max(header.log_time);
        if topic.ends_with("/state") {
            last_state_stamp = last_state_stamp.max(header.publish_time);
        }
        let c = channels.entry(topic.to_string()).or_insert(ChannelSummary {
            topic: topic.to_string(),
            messages: 0,
            first_log_time_ns: header.log_time,
            last_log_time_ns: header.log_time,
        });
        c.messages += 1;
        c.first_log_time_ns = c.first_log_time_ns.min(header.log_time);
        c.last_log_time_ns = c.last_log_time_ns.max(header.log_time);
        true
    })?;
    let rate = recording.config.fleet.step_rate_hz;
    let steps = if last_state_stamp > 0 { step_of(last_state_stamp, recording.start_unix_ns, rate) + 1 } else { 0 };
    Ok(RecordingSummary {
        files: recording.parts.iter().map(|p| p.path.clone()).collect(),
        surfaces: recording.config.fleet.surfaces.iter().map(|s| s.name.clone()).collect(),
        channels: channels.into_values().collect(),
        messages,
        duration_s: if messages > 0 { (last - first) as f64 * 1e-9 } else { 0.0 },
        steps,
        step_rate_hz: rate,
        start_unix_ns: recording.start_unix_ns,
        software_version: recording.metadata.get("software_version").cloned().unwrap_or_default(),
        truncated,
        metadata: recording.metadata.clone(),
    })
}

/// The step whose stamp is `publish_time_ns`.
fn step_of(publish_time_ns: u64, start_unix_ns: i64, rate_hz: f64) -> u64 {
    (((publish_time_ns as i64 - start_unix_ns) as f64 * 1e-9 * rate_hz).round()).max(0.0) as u64
}

/// The first difference `replay --check` found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Mismatch {
    pub topic: String,
    pub step: u64,
    /// The first differing field (`publish_time`, `pitch_rad`, …), or what is missing.
    pub field: String,
    pub recorded: String,
    pub replayed: String,
}

impl std::fmt::Display for Mismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} at step {}: {} recorded {} , replayed {}", self.topic, self.step, self.field, self.recorded, self.replayed)
    }
}

/// What `replay --check` found.
#[derive(Debug, Clone, Serialize)]
pub struct CheckReport {
    pub identical: bool,
    pub messages_compared: u64,
    pub surfaces: Vec<String>,
    /// Steps re-simulated (per surface).
    pub steps: u64,
    pub input_events: u64,
    /// Messages not compared: inputs as received (they are what the input
    /// events were made of) and diagnostics (wall-clock timing).
    pub messages_not_compared: u64,
    pub first_mismatch: Option<Mismatch>,
    pub truncated: Option<String>,
    pub recorded_software_version: String,
}

/// A field value, compared bit for bit.
#[derive(Debug, Clone, PartialEq)]
enum Value {
    F(u64),
    U(u64),
    I(i64),
    B(bool),
    S(String),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::F(bits) => write!(f, "{:?} (0x{bits:016x})", f64::from_bits(*bits)),
            Value::U(v) => write!(f, "{v}"),
            Value::I(v) => write!(f, "{v}"),
            Value::B(v) => write!(f, "{v}"),
            Value::S(v) => write!(f, "{v:?}"),
        }
    }
}

fn time_fields(t: &Time, out: &mut Vec<(&'static str, Value)>) {
    out.push(("header.stamp.sec", Value::I(t.sec as i64)));
    out.push(("header.stamp.nanosec", Value::U(t.nanosec as u64)));
}

/// Flattened fields, in wire order, for naming the first difference.
trait Fields {
    fn fields(&self) -> Vec<(&'static str, Value)>;
}

impl Fields for AeroelasticState {
    fn fields(&self) -> Vec<(&'static str, Value)> {
        let mut v = Vec::new();
        time_fields(&self.header.stamp, &mut v);
        v.push(("header.frame_id", Value::S(self.header.frame_id.clone())));
        v.push(("step", Value::U(self.step)));
        for (name, x) in [
            ("sim_time_s", self.sim_time_s),
            ("true_airspeed_m_s", self.true_airspeed_m_s),
            ("air_density_kg_m3", self.air_density_kg_m3),
            ("reduced_velocity", self.reduced_velocity),
            ("commanded_deflection_rad", self.commanded_deflection_rad),
            ("pitch_rad", self.pitch_rad),
            ("pitch_rate_rad_s", self.pitch_rate_rad_s),
            ("plunge_m", self.plunge_m),
            ("plunge_rate_m_s", self.plunge_rate_m_s),
            ("induced_flow_m_s", self.induced_flow_m_s),
        ] {
            v.push((name, Value::F(x.to_bits())));
        }
        v
    }
}

impl Fields for FlutterStatus {
    fn fields(&self) -> Vec<(&'static str, Value)> {
        let mut v = Vec::new();
        time_fields(&self.header.stamp, &mut v);
        v.push(("header.frame_id", Value::S(self.header.frame_id.clone())));
        v.push(("step", Value::U(self.step)));
        v.push(("state", Value::U(self.state as u64)));
        v.push(("flag", Value::B(self.flag)));
        v.push(("amplitude_rad", Value::F(self.amplitude_rad.to_bits())));
        v.push(("frequency_hz", Value::F(self.frequency_hz.to_bits())));
        v.push(("period", Value::U(self.period as u64)));
        for (name, x) in [
            ("growth_rate_per_s", self.growth_rate_per_s),
            ("damping_ratio", self.damping_ratio),
            ("linear_flutter_airspeed_m_s", self.linear_flutter_airspeed_m_s),
            ("flutter_margin", self.flutter_margin),
        ] {
            v.push((name, Value::F(x.to_bits())));
        }
        v
    }
}

impl Fields for Bool {
    fn fields(&self) -> Vec<(&'static str, Value)> {
        vec![("data", Value::B(self.data))]
    }
}

/// Names the first field where `recorded` (CDR) differs from `replayed`.
fn first_difference<T: Fields + serde::de::DeserializeOwned>(recorded: &[u8], replayed: &T) -> (String, String, String) {
    match decode::<T>(recorded) {
        None => ("payload".into(), format!("{} undecodable bytes", recorded.len()), "a valid message".into()),
        Some(r) => {
            for ((name, a), (_, b)) in r.fields().into_iter().zip(replayed.fields()) {
                if a != b {
                    return (name.to_string(), a.to_string(), b.to_string());
                }
            }
            ("payload".into(), "bytes differ".into(), "(no field differs: padding or trailing bytes)".into())
        }
    }
}

/// An output the replay expects, waiting for its recorded twin.
#[derive(Debug)]
enum Expected {
    State(AeroelasticState),
    Status(FlutterStatus),
    Flag(Bool),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Kind {
    State = 0,
    Status = 1,
    Flag = 2,
}

/// Where a topic's messages go.
#[derive(Debug, Clone, Copy)]
enum Role {
    Output(usize, Kind),
    Inputs,
    NotCompared,
}

/// `replay --check`. Stops at the first mismatch.
pub fn check(recording: &Recording) -> Result<CheckReport, ReplayError> {
    let config = &recording.config;
    let fleet_spec = config.fleet.clone();
    let names: Vec<String> = fleet_spec.surfaces.iter().map(|s| s.name.clone()).collect();
    let first_path = recording.parts[0].path.clone();
    let mut fleet = Fleet::new(fleet_spec).map_err(|e| foreign(&first_path, format!("the recorded configuration does not build a fleet: {e}")))?;
    let rate = config.fleet.step_rate_hz;
    let step_s = 1.0 / rate;
    let status_every = ((1.0 / config.node.status_rate_hz) / step_s).max(1.0).round() as u64;
    let mut stage = OutputStage::new(names.clone(), recording.start_unix_ns, config.node.state_decimation as u64, status_every);

    let mut roles: HashMap<String, Role> = HashMap::new();
    roles.insert(INPUT_EVENTS_TOPIC.into(), Role::Inputs);
    for (i, n) in names.iter().enumerate() {
        roles.insert(format!("/{n}/state"), Role::Output(i, Kind::State));
        roles.insert(format!("/{n}/flutter_status"), Role::Output(i, Kind::Status));
        roles.insert(format!("/{n}/lco_flag"), Role::Output(i, Kind::Flag));
    }
    let role = |topic: &str| roles.get(topic).copied().unwrap_or(Role::NotCompared);
    // Most messages are on a handful of channels: remember the last lookups.
    let mut recent: Vec<(String, Role)> = Vec::with_capacity(8);
    let mut cached_role = move |topic: &str| -> Role {
        if let Some((_, r)) = recent.iter().find(|(t, _)| t == topic) {
            return *r;
        }
        let r = role(topic);
        if recent.len() < 16 {
            recent.push((topic.to_string(), r));
        }
        r
    };

    // One pass. The node records an input event before any output of the
    // step it took effect at (one FIFO from the real-time thread), so events
    // are queued as they are read and applied when their step is simulated.
    let resolve = |e: &InputEvent| -> Result<Option<usize>, String> {
        match e.kind {
            InputEvent::AIR_DATA => Ok(None),
            InputEvent::COMMAND => names.iter().position(|n| *n == e.header.frame_id).map(Some).ok_or_else(|| format!("input event for unknown surface {:?}", e.header.frame_id)),
            k => Err(format!("input event of unknown kind {k}")),
        }
    };
    let mut pending: VecDeque<(InputEvent, Option<usize>)> = VecDeque::new();
    let mut input_events = 0u64;
    let mut bad_input: Option<String> = None;
    // Pass 2: re-simulate just ahead of the recorded outputs and compare.
    // One queue per (surface, kind), indexed 3·surface + kind.
    type Queues = Vec<VecDeque<(u64, Time, Expected)>>;
    let slot = |i: usize, kind: Kind| 3 * i + kind as usize;
    let mut expected: Queues = (0..3 * names.len()).map(|_| VecDeque::new()).collect();
    let mut next_step = 0u64;
    let mut compared = 0u64;
    let mut not_compared = 0u64;
    let mut mismatch: Option<Mismatch> = None;
    let mut buffer = Vec::with_capacity(512);
    let mut encode_error = None;
    let start_ns = recording.start_unix_ns;
    let simulate_through = |step: u64, next_step: &mut u64, pending: &mut VecDeque<(InputEvent, Option<usize>)>, expected: &mut Queues, fleet: &mut Fleet, stage: &mut OutputStage| {
        while *next_step <= step {
            let k = *next_step;
            while pending.front().is_some_and(|(e, _)| e.step <= k) {
                let (e, surface) = pending.pop_front().expect("checked");
                match surface {
                    None => fleet.apply_air_data(e.true_airspeed_m_s, e.air_density_kg_m3),
                    Some(i) => fleet.apply_command(i, e.deflection_rad),
                }
            }
            fleet.step(k, |sample| {
                let out = stage.on_sample(sample);
                let t = stamp(start_ns, sample.sim_time_s);
                let i = sample.surface;
                if let Some(m) = out.state {
                    expected[slot(i, Kind::State)].push_back((k, t, Expected::State(m)));
                }
                if let Some(m) = out.status {
                    expected[slot(i, Kind::Status)].push_back((k, t, Expected::Status(m)));
                }
                if let Some(m) = out.flag {
                    expected[slot(i, Kind::Flag)].push_back((k, t, Expected::Flag(m)));
                }
            });
            *next_step += 1;
        }
    };
    let truncated = recording.for_each_message(|topic, header, data| {
        let (i, kind) = match cached_role(topic) {
            Role::Output(i, kind) => (i, kind),
            Role::Inputs => {
                let Some(e) = decode::<InputEvent>(data) else {
                    bad_input = Some(format!("an input event of {} bytes does not decode", data.len()));
                    return false;
                };
                if e.step < next_step {
                    bad_input = Some(format!("the input event for step {} comes after outputs of step {}: the file was reordered", e.step, next_step - 1));
                    return false;
                }
                match resolve(&e) {
                    Ok(surface) => pending.push_back((e, surface)),
                    Err(reason) => {
                        bad_input = Some(reason);
                        return false;
                    }
                }
                input_events += 1;
                return true;
            }
            Role::NotCompared => {
                not_compared += 1;
                return true;
            }
        };
        let step = step_of(header.publish_time, start_ns, rate);
        simulate_through(step, &mut next_step, &mut pending, &mut expected, &mut fleet, &mut stage);
        let queue = &mut expected[slot(i, kind)];
        while let Some((s, _, _)) = queue.front() {
            if *s >= step {
                break;
            }
            mismatch = Some(Mismatch {
                topic: topic.to_string(),
                step: *s,
                field: "message".into(),
                recorded: "none (a gap: did the node drop samples? see queue_drops in /diagnostics)".into(),
                replayed: "a message".into(),
            });
            return false;
        }
        let Some((s, t, message)) = queue.pop_front().filter(|(s, _, _)| *s == step) else {
            mismatch = Some(Mismatch { topic: topic.to_string(), step, field: "message".into(), recorded: "a message".into(), replayed: "none at this step".into() });
            return false;
        };
        compared += 1;
        let expected_publish = t.to_nanos() as u64;
        if header.publish_time != expected_publish {
            mismatch = Some(Mismatch {
                topic: topic.to_string(),
                step: s,
                field: "publish_time".into(),
                recorded: header.publish_time.to_string(),
                replayed: expected_publish.to_string(),
            });
            return false;
        }
        let encoded = match &message {
            Expected::State(m) => encode(m, &mut buffer),
            Expected::Status(m) => encode(m, &mut buffer),
            Expected::Flag(m) => encode(m, &mut buffer),
        };
        if let Err(e) = encoded {
            encode_error = Some(e.to_string());
            return false;
        }
        if buffer.as_slice() != data {
            let (field, recorded, replayed) = match &message {
                Expected::State(m) => first_difference(data, m),
                Expected::Status(m) => first_difference(data, m),
                Expected::Flag(m) => first_difference(data, m),
            };
            mismatch = Some(Mismatch { topic: topic.to_string(), step: s, field, recorded, replayed });
            return false;
        }
        true
    })?;
    if let Some(e) = encode_error {
        return Err(unreadable(&first_path, e));
    }
    if let Some(reason) = bad_input {
        return Err(foreign(&first_path, reason));
    }
    // A complete recording holds every output up to its last step.
    if mismatch.is_none() && truncated.is_none() {
        let last = next_step.saturating_sub(1);
        let mut leftovers: Vec<(u64, usize, Kind)> =
            expected
                .iter()
                .enumerate()
                .filter_map(|(j, q)| q.front().filter(|(s, _, _)| *s <= last).map(|(s, _, _)| (*s, j / 3, [Kind::State, Kind::Status, Kind::Flag][j % 3])))
                .collect();
        leftovers.sort_by_key(|&(s, i, _)| (s, i));
        if let Some(&(s, i, kind)) = leftovers.first() {
            let suffix = match kind {
                Kind::State => "state",
                Kind::Status => "flutter_status",
                Kind::Flag => "lco_flag",
            };
            mismatch = Some(Mismatch {
                topic: format!("/{}/{suffix}", names[i]),
                step: s,
                field: "message".into(),
                recorded: "none (the recording ends early)".into(),
                replayed: "a message".into(),
            });
        }
    }
    Ok(CheckReport {
        identical: mismatch.is_none(),
        messages_compared: compared,
        surfaces: names,
        steps: next_step,
        input_events,
        messages_not_compared: not_compared,
        first_mismatch: mismatch,
        truncated,
        recorded_software_version: recording.metadata.get("software_version").cloned().unwrap_or_default(),
    })
}
