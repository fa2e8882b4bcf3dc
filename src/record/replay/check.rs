//! `replay --check`: re-simulate a recording and compare every recorded
//! output, payload bytes and `publish_time`, to the bit. Sans-I/O: the
//! [`Checker`] takes messages one at a time, so it is tested without files.

use std::collections::VecDeque;
use std::rc::Rc;

use serde::Serialize;
use thiserror::Error;

use crate::config::Config;
use crate::msgs::{InputEvent, Time};
use crate::record::format::{decode_input_event, encode};
use crate::record::replay::fields::{decode_state, first_difference, first_difference_ignoring};
use crate::record::format::decode;
use crate::record::replay::reader::{foreign, step_of, Read, Recording, ReplayError};
use crate::step::{Input, Output, OutputRouter, Pipeline, Sink, StepDriver, Tunables};
use crate::surface::Fleet;
use crate::topics::{Role, TopicTable};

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
    /// Fields left out of the comparison (`--ignore-field`), if any.
    pub ignored_fields: Vec<String>,
}


/// The `--ignore-field` that leaves out the detector's outputs: the
/// flutter status and flag topics (the states are still compared).
pub const DETECTOR: &str = "detector";

/// Where a recorded message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    State = 0,
    Status = 1,
    Flag = 2,
}

const KINDS: [Kind; 3] = [Kind::State, Kind::Status, Kind::Flag];

#[derive(Debug, Clone, Copy)]
enum Route {
    Output(usize, Kind),
    Inputs,
    NotCompared,
}

fn route(table: &TopicTable, topic: &str) -> Route {
    match table.role_of(topic) {
        Some(Role::InputEvents) => Route::Inputs,
        Some(Role::State(i)) => Route::Output(i, Kind::State),
        Some(Role::Status(i)) => Route::Output(i, Kind::Status),
        Some(Role::Flag(i)) => Route::Output(i, Kind::Flag),
        _ => Route::NotCompared,
    }
}

/// Outputs the replay made, waiting for their recorded twins: one queue per
/// (surface, kind), indexed 3·surface + kind, of (step, stamp, message).
struct Expected {
    queues: Vec<VecDeque<(u64, Time, Output)>>,
}

impl Expected {
    fn slot(i: usize, kind: Kind) -> usize {
        3 * i + kind as usize
    }
}

impl Sink for Expected {
    fn emit(&mut self, output: Output) {
        let t = output.stamp();
        let (i, kind, step) = match &output {
            // Inputs are what the replay was fed, not what it is checked on.
            Output::InputEvent(_) => return,
            Output::State(i, m) => (*i, Kind::State, m.step),
            Output::Status(i, m) => (*i, Kind::Status, m.step),
            Output::Flag(i, ..) => (*i, Kind::Flag, 0),
        };
        // A flag has no step field: it goes out with the status of its step.
        let step = if kind == Kind::Flag { self.queues[Self::slot(i, Kind::Status)].back().map_or(step, |(s, _, _)| *s) } else { step };
        self.queues[Self::slot(i, kind)].push_back((step, t, output));
    }
}

/// The recording is not a run this freeplay can re-simulate (exit 2): an
/// input event that does not decode, names an unknown surface, or comes out
/// of order.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{0}")]
pub struct InvalidRecording(pub String);

/// `replay --check` without files: feed it the recorded messages in file
/// order ([`Checker::message`]), then [`Checker::finish`]. It rebuilds the
/// fleet from the recorded configuration and drives it through the same
/// [`Pipeline`] the node's halves make, just ahead of the recorded outputs,
/// applying each recorded input event at its step.
pub struct Checker {
    table: TopicTable,
    names: Vec<String>,
    pipeline: Pipeline,
    expected: Expected,
    /// Input events read, not yet applied (the node records an event before
    /// any output of the step it took effect at: one FIFO from the real-time
    /// thread).
    pending: VecDeque<(u64, Input)>,
    /// The run-time settings, changed by the recorded SETTING events
    /// through the node's own validation.
    tunables: Tunables,
    rate_hz: f64,
    start_unix_ns: i64,
    input_events: u64,
    compared: u64,
    not_compared: u64,
    mismatch: Option<Mismatch>,
    buffer: Vec<u8>,
    /// Most messages are on a handful of channels: the last lookups.
    recent: Vec<(Rc<str>, Route)>,
    /// Fields not compared (a figure deliberately changed since the recording).
    ignored: Vec<String>,
}

impl Checker {
    /// A checker for the run of `config` that started at `start_unix_ns`.
    pub fn new(config: &Config, start_unix_ns: i64) -> Result<Self, InvalidRecording> {
        let fleet = Fleet::new(config.fleet.clone()).map_err(|e| InvalidRecording(format!("the recorded configuration does not build a fleet: {e}")))?;
        let names = fleet.names();
        let step_s = config.step_s();
        let router = OutputRouter::new(names.clone(), start_unix_ns, step_s, config.node.state_decimation as u64, config.node.status_every(step_s));
        Ok(Self {
            table: config.node.topics(&names),
            expected: Expected { queues: (0..3 * names.len()).map(|_| VecDeque::new()).collect() },
            names,
            tunables: config.tunables(&fleet, false),
            pipeline: Pipeline::new(StepDriver::new(fleet), router),
            pending: VecDeque::new(),
            rate_hz: config.fleet.step_rate_hz,
            start_unix_ns,
            input_events: 0,
            compared: 0,
            not_compared: 0,
            mismatch: None,
            buffer: Vec::with_capacity(512),
            recent: Vec::with_capacity(16),
            ignored: Vec::new(),
        })
    }

    /// Leaves the fields named in `fields` out of the comparison (say, a
    /// figure a later version corrects on purpose). The report lists them.
    pub fn ignoring(mut self, fields: Vec<String>) -> Self {
        self.ignored = fields;
        self
    }

    /// Whether a recorded payload that is not byte for byte the replayed
    /// one still agrees: a state of the layout before the gust (its CDR
    /// ends where the gust field begins, and the replayed gust is zero), or
    /// a difference only in ignored fields.
    fn agrees_otherwise(&self, message: &Output, data: &[u8]) -> bool {
        match message {
            Output::State(_, m) => {
                let legacy = data.len() + 8 == self.buffer.len() && self.buffer.starts_with(data) && m.gust_velocity_m_s.to_bits() == 0;
                legacy || (!self.ignored.is_empty() && decode_state(data).is_some_and(|r| first_difference_ignoring(&r, m, &self.ignored).is_none()))
            }
            Output::Status(_, m) => !self.ignored.is_empty() && decode::<crate::msgs::FlutterStatus>(data).is_some_and(|r| first_difference_ignoring(&r, m, &self.ignored).is_none()),
            _ => false,
        }
    }

    fn route(&mut self, topic: &Rc<str>) -> Route {
        if let Some((_, r)) = self.recent.iter().find(|(t, _)| Rc::ptr_eq(t, topic) || **t == **topic) {
            return *r;
        }
        let mut r = route(&self.table, topic);
        // `--ignore-field detector`: the detector's outputs are left out
        // whole (they are published on change, so a deliberately changed
        // detector moves their steps, not only their fields).
        if matches!(r, Route::Output(_, Kind::Status | Kind::Flag)) && self.ignored.iter().any(|f| f == DETECTOR) {
            r = Route::NotCompared;
        }
        if self.recent.len() < 16 {
            self.recent.push((topic.clone(), r));
        }
        r
    }

    /// Re-simulates through step `step`.
    fn simulate_through(&mut self, step: u64) {
        while self.pipeline.next_step() <= step {
            let k = self.pipeline.next_step();
            while self.pending.front().is_some_and(|(s, _)| *s <= k) {
                let (_, input) = self.pending.pop_front().expect("checked");
                self.pipeline.apply(input, &mut self.expected);
            }
            self.pipeline.step(&mut self.expected);
        }
    }

    fn input_event(&mut self, data: &[u8]) -> Result<(), InvalidRecording> {
        let e = decode_input_event(data).ok_or_else(|| InvalidRecording(format!("an input event of {} bytes does not decode", data.len())))?;
        let next = self.pipeline.next_step();
        if e.step < next {
            return Err(InvalidRecording(format!("the input event for step {} comes after outputs of step {}: the file was reordered", e.step, next - 1)));
        }
        let surface = || self.names.iter().position(|n| *n == e.header.frame_id).ok_or_else(|| InvalidRecording(format!("input event for unknown surface {:?}", e.header.frame_id)));
        let input = match e.kind {
            InputEvent::AIR_DATA => Input::AirData { airspeed_m_s: e.true_airspeed_m_s, density_kg_m3: e.air_density_kg_m3 },
            InputEvent::GUST => Input::Gust { gust_velocity_m_s: e.value },
            InputEvent::COMMAND => Input::Command { surface: surface()?, deflection_rad: e.deflection_rad },
            InputEvent::RESET => Input::Reset { surface: surface()? },
            InputEvent::SETTING => Input::Set(
                self.tunables
                    .set_recorded(&e.header.frame_id, &e.parameter, e.value)
                    .map_err(|why| InvalidRecording(format!("the setting recorded for step {} is one this freeplay refuses: {why}", e.step)))?,
            ),
            k => return Err(InvalidRecording(format!("input event of unknown kind {k}"))),
        };
        self.pending.push_back((e.step, input));
        self.input_events += 1;
        Ok(())
    }

    /// Takes the next recorded message. `Ok(false)`: a mismatch was found
    /// (see [`Checker::finish`]); stop feeding.
    pub fn message(&mut self, topic: &Rc<str>, publish_time_ns: u64, data: &[u8]) -> Result<bool, InvalidRecording> {
        let (i, kind) = match self.route(topic) {
            Route::Output(i, kind) => (i, kind),
            Route::Inputs => return self.input_event(data).map(|_| true),
            Route::NotCompared => {
                self.not_compared += 1;
                return Ok(true);
            }
        };
        let step = step_of(publish_time_ns, self.start_unix_ns, self.rate_hz);
        self.simulate_through(step);
        let queue = &mut self.expected.queues[Expected::slot(i, kind)];
        if let Some((s, _, _)) = queue.front().filter(|(s, _, _)| *s < step) {
            self.mismatch = Some(Mismatch {
                topic: topic.to_string(),
                step: *s,
                field: "message".into(),
                recorded: "none (a gap: did the node drop samples? see queue_drops in /diagnostics)".into(),
                replayed: "a message".into(),
            });
            return Ok(false);
        }
        let Some((s, t, message)) = queue.pop_front().filter(|(s, _, _)| *s == step) else {
            self.mismatch = Some(Mismatch { topic: topic.to_string(), step, field: "message".into(), recorded: "a message".into(), replayed: "none at this step".into() });
            return Ok(false);
        };
        self.compared += 1;
        let expected_publish = t.to_nanos() as u64;
        if publish_time_ns != expected_publish {
            self.mismatch = Some(Mismatch { topic: topic.to_string(), step: s, field: "publish_time".into(), recorded: publish_time_ns.to_string(), replayed: expected_publish.to_string() });
            return Ok(false);
        }
        let encoded = match &message {
            Output::State(_, m) => encode(m, &mut self.buffer),
            Output::Status(_, m) => encode(m, &mut self.buffer),
            Output::Flag(_, m, _) => encode(m, &mut self.buffer),
            Output::InputEvent(m) => encode(m, &mut self.buffer),
        };
        encoded.map_err(|e| InvalidRecording(format!("encoding the replayed {topic}: {e}")))?;
        if self.buffer.as_slice() != data && !self.agrees_otherwise(&message, data) {
            let (field, recorded, replayed) = match &message {
                Output::State(_, m) => match decode_state(data) {
                    Some(r) => first_difference_ignoring(&r, m, &self.ignored).unwrap_or_else(|| first_difference(data, m)),
                    None => first_difference(data, m),
                },
                Output::Status(_, m) => first_difference(data, m),
                Output::Flag(_, m, _) => first_difference(data, m),
                Output::InputEvent(_) => ("payload".into(), "an input event".into(), "an output".into()),
            };
            self.mismatch = Some(Mismatch { topic: topic.to_string(), step: s, field, recorded, replayed });
            return Ok(false);
        }
        Ok(true)
    }

    /// The report. `truncated`: why the recording ended early, if it did (a
    /// complete recording must hold every output up to its last step).
    pub fn finish(mut self, truncated: Option<String>, recorded_software_version: String) -> CheckReport {
        if self.mismatch.is_none() && truncated.is_none() {
            let last = self.pipeline.next_step().saturating_sub(1);
            let mut leftovers: Vec<(u64, usize, Kind)> = self
                .expected
                .queues
                .iter()
                .enumerate()
                .filter_map(|(j, q)| q.front().filter(|(s, _, _)| *s <= last).map(|(s, _, _)| (*s, j / 3, KINDS[j % 3])))
                .filter(|&(_, _, kind)| kind == Kind::State || !self.ignored.iter().any(|f| f == DETECTOR))
                .collect();
            leftovers.sort_by_key(|&(s, i, _)| (s, i));
            if let Some(&(s, i, kind)) = leftovers.first() {
                let role = match kind {
                    Kind::State => Role::State(i),
                    Kind::Status => Role::Status(i),
                    Kind::Flag => Role::Flag(i),
                };
                self.mismatch = Some(Mismatch {
                    topic: self.table.spec(role).topic.clone(),
                    step: s,
                    field: "message".into(),
                    recorded: "none (the recording ends early)".into(),
                    replayed: "a message".into(),
                });
            }
        }
        CheckReport {
            identical: self.mismatch.is_none(),
            messages_compared: self.compared,
            surfaces: self.names,
            steps: self.pipeline.next_step(),
            input_events: self.input_events,
            messages_not_compared: self.not_compared,
            first_mismatch: self.mismatch,
            truncated,
            recorded_software_version,
            ignored_fields: self.ignored,
        }
    }
}

/// Checks a stream of recorded messages (sans-I/O: any iterator of
/// [`Read`]s, from files or made in a test). Stops at the first mismatch.
pub fn check_messages<'a>(config: &Config, start_unix_ns: i64, recorded_software_version: String, messages: impl IntoIterator<Item = Result<Read<'a>, ReplayError>>) -> Result<Result<CheckReport, InvalidRecording>, ReplayError> {
    check_messages_ignoring(config, start_unix_ns, recorded_software_version, messages, Vec::new())
}

/// [`check_messages`], leaving the fields named in `ignored` out.
pub fn check_messages_ignoring<'a>(
    config: &Config,
    start_unix_ns: i64,
    recorded_software_version: String,
    messages: impl IntoIterator<Item = Result<Read<'a>, ReplayError>>,
    ignored: Vec<String>,
) -> Result<Result<CheckReport, InvalidRecording>, ReplayError> {
    let mut checker = match Checker::new(config, start_unix_ns) {
        Ok(c) => c.ignoring(ignored),
        Err(e) => return Ok(Err(e)),
    };
    let mut truncated = None;
    for item in messages {
        match item? {
            Read::Message(m) => match checker.message(&m.topic, m.publish_time_ns, &m.data) {
                Ok(true) => {}
                Ok(false) => break,
                Err(e) => return Ok(Err(e)),
            },
            Read::Truncated(reason) => {
                truncated = Some(reason);
                break;
            }
        }
    }
    Ok(Ok(checker.finish(truncated, recorded_software_version)))
}

/// `replay --check` of a recording. Stops at the first mismatch.
pub fn check(recording: &Recording) -> Result<CheckReport, ReplayError> {
    check_ignoring(recording, Vec::new())
}

/// [`check`], leaving the fields named in `ignored` out (`--ignore-field`).
pub fn check_ignoring(recording: &Recording, ignored: Vec<String>) -> Result<CheckReport, ReplayError> {
    let version = recording.metadata.get("software_version").cloned().unwrap_or_default();
    check_messages_ignoring(&recording.config, recording.start_unix_ns, version, recording.messages(), ignored)?.map_err(|e| foreign(&recording.parts[0].path, e.0))
}
