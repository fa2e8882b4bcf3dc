//! `freeplay replay --publish`: plays a recording's topics back over DDS with
//! their original spacing (or faster/slower with `rate`), like `ros2 bag
//! play`, for monitoring tools. Inputs (air data, commands) are left out
//! unless asked for, so that a playback next to a live node cannot fly it.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ros2_client::{NodeName, NodeOptions, Publisher};

use super::{best_effort_qos, context, latched_qos, reliable_qos, topic, NodeError, NodeSettings};
use crate::msgs::{AeroelasticState, Airspeed, Bool, DiagnosticArray, FlutterStatus, InputEvent, SurfaceCommand};
use crate::record::replay::Recording;
use crate::record::{decode, topics, Qos, INPUT_EVENTS_TOPIC};

enum AnyPublisher {
    Airspeed(Publisher<Airspeed>),
    Command(Publisher<SurfaceCommand>),
    Input(Publisher<InputEvent>),
    State(Publisher<AeroelasticState>),
    Status(Publisher<FlutterStatus>),
    Flag(Publisher<Bool>),
    Diagnostics(Publisher<DiagnosticArray>),
}

impl AnyPublisher {
    fn publish(&self, data: &[u8]) -> Result<(), String> {
        let bad = || "a message does not decode".to_string();
        let e = |e: &dyn std::fmt::Debug| format!("{e:?}");
        match self {
            AnyPublisher::Airspeed(p) => p.publish(decode(data).ok_or_else(bad)?).map_err(|x| e(&x)),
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
pub fn play(recording: &Recording, settings: &NodeSettings, rate: f64, with_inputs: bool, stop: Arc<AtomicBool>) -> Result<PlaybackReport, NodeError> {
    if !(rate.is_finite() && rate > 0.0) {
        return Err(NodeError::Config(format!("rate {rate}: must be positive")));
    }
    let names: Vec<String> = recording.config.fleet.surfaces.iter().map(|s| s.name.clone()).collect();
    let ctx = context(settings)?;
    let mut node = ctx
        .new_node(NodeName::new("/", "freeplay_replay").map_err(|e| NodeError::Config(format!("{e:?}")))?, NodeOptions::new())
        .map_err(|e| NodeError::Dds(format!("creating the node: {e:?}")))?;
    let mut publishers: HashMap<String, AnyPublisher> = HashMap::new();
    for spec in topics(&names, &recording.config.node.airspeed_topic) {
        let is_input = spec.topic == recording.config.node.airspeed_topic || spec.topic.ends_with("/command") || spec.topic == INPUT_EVENTS_TOPIC;
        if is_input && !with_inputs {
            continue;
        }
        let qos = match spec.qos {
            Qos::BestEffort => best_effort_qos(),
            Qos::Latched => latched_qos(),
            Qos::Reliable => reliable_qos(),
        };
        let (package, ty) = spec.type_name.split_once("/msg/").unwrap_or(("", spec.type_name));
        let t = topic(&mut node, &spec.topic, package, ty, &qos)?;
        let dds = |e| NodeError::Dds(format!("{}: {e:?}", spec.topic));
        let p = match ty {
            "Airspeed" => AnyPublisher::Airspeed(node.create_publisher(&t, None).map_err(dds)?),
            "SurfaceCommand" => AnyPublisher::Command(node.create_publisher(&t, None).map_err(dds)?),
            "InputEvent" => AnyPublisher::Input(node.create_publisher(&t, None).map_err(dds)?),
            "AeroelasticState" => AnyPublisher::State(node.create_publisher(&t, None).map_err(dds)?),
            "FlutterStatus" => AnyPublisher::Status(node.create_publisher(&t, None).map_err(dds)?),
            "Bool" => AnyPublisher::Flag(node.create_publisher(&t, None).map_err(dds)?),
            _ => AnyPublisher::Diagnostics(node.create_publisher(&t, None).map_err(dds)?),
        };
        publishers.insert(spec.topic.clone(), p);
    }
    // Give discovery a moment, as `ros2 bag play` does with its delay.
    std::thread::sleep(Duration::from_millis(500));
    let mut report = PlaybackReport::default();
    let start = Instant::now();
    let mut first_log: Option<u64> = None;
    let mut failure = None;
    recording
        .for_each_message(|topic, header, data| {
            if stop.load(Ordering::Relaxed) {
                return false;
            }
            let Some(p) = publishers.get(topic) else {
                report.skipped_inputs += 1;
                return true;
            };
            let t0 = *first_log.get_or_insert(header.log_time);
            let due = start + Duration::from_secs_f64(header.log_time.saturating_sub(t0) as f64 * 1e-9 / rate);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            match p.publish(data) {
                Ok(()) => report.published += 1,
                Err(e) => {
                    failure = Some(format!("{topic}: {e}"));
                    return false;
                }
            }
            true
        })
        .map_err(|e| NodeError::Config(e.to_string()))?;
    if let Some(f) = failure {
        return Err(NodeError::Dds(f));
    }
    report.wall_s = start.elapsed().as_secs_f64();
    Ok(report)
}
