//! `freeplay replay --publish`: plays a recording's topics back over DDS (or
//! Zenoh, in rmw_zenoh's conventions, with `RMW_IMPLEMENTATION=rmw_zenoh_cpp`)
//! with their original spacing (or faster/slower with `rate`), like `ros2 bag
//! play`, for monitoring tools. Inputs (air data, commands) are left out
//! unless asked for, so that a playback next to a live node cannot fly it.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ros2_client::Publisher;
use thiserror::Error;

use crate::config::{NodeSettings, Rmw};
use crate::msgs::{AeroelasticState, Airspeed, Bool, DiagnosticArray, FlutterStatus, InputEvent, SurfaceCommand};
use crate::node::dds::{self, DdsError};
use crate::node::rmw_zenoh::{ZenohError, ZenohNode, ZenohPublisher};
use crate::record::format::decode;
use crate::record::replay::{Recording, ReplayError};
use crate::topics::Role;

/// Why a playback stopped.
#[derive(Debug, Error)]
pub enum PlaybackError {
    #[error("rate {0}: must be positive")]
    Rate(f64),
    #[error("DDS")]
    Dds(#[from] DdsError),
    #[error("Zenoh")]
    Zenoh(#[from] ZenohError),
    #[error("reading the recording")]
    Read(#[from] ReplayError),
    #[error("publishing on {topic}: {reason}")]
    Publish { topic: String, reason: String },
}

enum AnyPublisher {
    Airspeed(Publisher<Airspeed>),
    Gust(Publisher<crate::msgs::Gust>),
    Command(Publisher<SurfaceCommand>),
    Input(Publisher<InputEvent>),
    State(Publisher<AeroelasticState>),
    Status(Publisher<FlutterStatus>),
    Flag(Publisher<Bool>),
    Diagnostics(Publisher<DiagnosticArray>),
}

/// One topic's way out: a typed DDS publisher (ros2-client serialises), or
/// a Zenoh one (the recorded CDR goes out as it is). One per topic, made
/// once: the difference in their sizes costs nothing.
#[allow(clippy::large_enum_variant)]
enum Out {
    Dds(AnyPublisher),
    Zenoh(ZenohPublisher),
}

impl Out {
    fn publish(&mut self, data: &[u8]) -> Result<(), String> {
        match self {
            Out::Dds(p) => p.publish(data),
            Out::Zenoh(p) => p.publish_cdr(data),
        }
    }
}

impl AnyPublisher {
    fn publish(&self, data: &[u8]) -> Result<(), String> {
        let bad = || "a message does not decode".to_string();
        let e = |e: &dyn std::fmt::Display| e.to_string();
        match self {
            AnyPublisher::Airspeed(p) => p.publish(decode(data).ok_or_else(bad)?).map_err(|x| e(&x)),
            AnyPublisher::Gust(p) => p.publish(decode(data).ok_or_else(bad)?).map_err(|x| e(&x)),
            AnyPublisher::Command(p) => p.publish(decode(data).ok_or_else(bad)?).map_err(|x| e(&x)),
            AnyPublisher::Input(p) => p.publish(decode(data).ok_or_else(bad)?).map_err(|x| e(&x)),
            AnyPublisher::State(p) => p.publish(decode(data).ok_or_else(bad)?).map_err(|x| e(&x)),
            AnyPublisher::Status(p) => p.publish(decode(data).ok_or_else(bad)?).map_err(|x| e(&x)),
            AnyPublisher::Flag(p) => p.publish(decode(data).ok_or_else(bad)?).map_err(|x| e(&x)),
            AnyPublisher::Diagnostics(p) => p.publish(decode(data).ok_or_else(bad)?).map_err(|x| e(&x)),
        }
    }
}

/// What a playback did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct PlaybackReport {
    pub published: u64,
    pub skipped_inputs: u64,
    pub wall_s: f64,
}

/// Plays `recording` back until its end or `stop`.
pub fn play(recording: &Recording, settings: &NodeSettings, rate: f64, with_inputs: bool, stop: Arc<AtomicBool>) -> Result<PlaybackReport, PlaybackError> {
    if !(rate.is_finite() && rate > 0.0) {
        return Err(PlaybackError::Rate(rate));
    }
    let names = recording.config.fleet.surface_names();
    let mut publishers: HashMap<String, Out> = HashMap::new();
    let table = recording.config.node.topics(&names);
    // The middleware's session and node outlive the publishers made of them.
    let mut _dds = None;
    let mut _zenoh = None;
    if settings.rmw() == Rmw::Zenoh {
        let mut node = ZenohNode::open(&NodeSettings { name: "freeplay_replay".into(), ..settings.clone() }, dds::domain_id(settings))?;
        for spec in table.specs().iter().filter(|s| with_inputs || !s.role.is_input()) {
            publishers.insert(spec.topic.clone(), Out::Zenoh(node.publisher(&spec.topic, spec.type_name, spec.qos)?));
        }
        _zenoh = Some(node);
    } else {
        let ctx = dds::context(settings)?;
        let mut node = dds::node(&ctx, "freeplay_replay", false)?;
        for spec in table.specs().iter().filter(|s| with_inputs || !s.role.is_input()) {
            let p = match spec.role {
                Role::AirData => AnyPublisher::Airspeed(dds::publisher(&ctx, &mut node, spec)?),
                Role::Gust => AnyPublisher::Gust(dds::publisher(&ctx, &mut node, spec)?),
                Role::Command(_) => AnyPublisher::Command(dds::publisher(&ctx, &mut node, spec)?),
                Role::InputEvents => AnyPublisher::Input(dds::publisher(&ctx, &mut node, spec)?),
                Role::State(_) => AnyPublisher::State(dds::publisher(&ctx, &mut node, spec)?),
                Role::Status(_) => AnyPublisher::Status(dds::publisher(&ctx, &mut node, spec)?),
                Role::Flag(_) => AnyPublisher::Flag(dds::publisher(&ctx, &mut node, spec)?),
                Role::Diagnostics => AnyPublisher::Diagnostics(dds::publisher(&ctx, &mut node, spec)?),
            };
            publishers.insert(spec.topic.clone(), Out::Dds(p));
        }
        _dds = Some((ctx, node));
    }
    // Give discovery a moment, as `ros2 bag play` does with its delay.
    std::thread::sleep(Duration::from_millis(500));
    let mut report = PlaybackReport::default();
    let start = Instant::now();
    // The spacing kept is the run's: log_time for a run on the host's time;
    // for a simulated run (recorded at any pace), the node's own stamps
    // (publish_time of its outputs). Inputs, stamped by their senders'
    // clocks, go out when they were logged among those outputs.
    let simulated = recording.simulated_time();
    let mut pace_ns: u64 = 0;
    let mut first_log: Option<u64> = None;
    let mut failure = None;
    recording.for_each_message(|m| {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        let Some(p) = publishers.get_mut(&*m.topic) else {
            report.skipped_inputs += 1;
            return true;
        };
        let node_output = !matches!(table.role_of(&m.topic), Some(Role::AirData | Role::Gust | Role::Command(_)));
        let key = match (simulated, node_output) {
            (false, _) => m.log_time_ns,
            (true, true) => m.publish_time_ns.max(pace_ns),
            (true, false) => pace_ns,
        };
        pace_ns = pace_ns.max(key);
        let t0 = *first_log.get_or_insert(key);
        let due = start + Duration::from_secs_f64(key.saturating_sub(t0) as f64 * 1e-9 / rate);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        match p.publish(&m.data) {
            Ok(()) => report.published += 1,
            Err(reason) => {
                failure = Some(PlaybackError::Publish { topic: m.topic.to_string(), reason });
                return false;
            }
        }
        true
    })?;
    if let Some(f) = failure {
        return Err(f);
    }
    report.wall_s = start.elapsed().as_secs_f64();
    Ok(report)
}
