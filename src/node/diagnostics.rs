//! `/diagnostics`: one `DiagnosticStatus` per surface with the node's
//! counters (steps, timing, inputs accepted and refused by cause, drops) and
//! the surface's detector state; and the input counters themselves.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use crate::msgs::{DiagnosticArray, DiagnosticStatus, Header, KeyValue, Time};
use crate::node::rt::Shared;
use crate::surface::{InputError, Sample};

/// Inputs accepted and refused (by cause), and the rate limit of the log.
#[derive(Debug, Clone, Copy, Default)]
pub struct InputCounters {
    pub accepted: u64,
    pub rejected: [u64; InputError::CAUSES.len()],
    /// Samples that arrived but did not decode (wrong layout, too short or
    /// too long for the type).
    pub malformed: u64,
    /// Samples the transport received but had no room to hold for the I/O
    /// thread (the Zenoh inbox; DDS keeps its own history): lost unseen.
    pub dropped: u64,
    /// Warnings printed (at most one a second per cause).
    pub warnings_logged: u64,
    last_warning: [Option<Duration>; InputError::CAUSES.len()],
    last_malformed_warning: Option<Duration>,
}

impl InputCounters {
    /// Counts a refusal at monotonic time `now`; true if it is to be logged.
    pub fn refuse(&mut self, error: InputError, now: Duration) -> bool {
        let cause = error.cause();
        self.rejected[cause] += 1;
        let due = self.last_warning[cause].map_or(true, |t| now.saturating_sub(t) >= Duration::from_secs(1));
        if due {
            self.last_warning[cause] = Some(now);
            self.warnings_logged += 1;
        }
        due
    }

    /// Counts a malformed sample at monotonic time `now`; true if it is to
    /// be logged (at most once a second).
    pub fn malformed(&mut self, now: Duration) -> bool {
        self.malformed += 1;
        let due = self.last_malformed_warning.map_or(true, |t| now.saturating_sub(t) >= Duration::from_secs(1));
        if due {
            self.last_malformed_warning = Some(now);
            self.warnings_logged += 1;
        }
        due
    }

    pub fn rejected_total(&self) -> u64 {
        self.rejected.iter().sum()
    }
}

/// The recorder as /diagnostics reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecorderHealth<'a> {
    /// Recording off (`--no-record`).
    Off,
    Recording,
    /// Stopped, with the reason (a full disk, an I/O error): level ERROR.
    Stopped(&'a str),
}

impl RecorderHealth<'_> {
    fn value(&self) -> String {
        match self {
            RecorderHealth::Off => "off".into(),
            RecorderHealth::Recording => "recording".into(),
            RecorderHealth::Stopped(why) => format!("stopped: {why}"),
        }
    }
}

/// DiagnosticStatus levels.
const OK: u8 = 0;
const WARN: u8 = 1;
const ERROR: u8 = 2;

/// The diagnostics of every surface, stamped `stamp`.
#[allow(clippy::too_many_arguments)]
pub fn diagnostic_array(
    node_name: &str,
    names: &[String],
    shared: &Shared,
    inputs: &InputCounters,
    recorder: RecorderHealth<'_>,
    record_drops: u64,
    latest: &[Option<Sample>],
    last_states: &[&'static str],
    view: Option<crate::view::ViewCounters>,
    stamp: Time,
) -> DiagnosticArray {
    let load = |a: &AtomicU64| a.load(Ordering::Relaxed).to_string();
    let rejected_total = inputs.rejected_total();
    let kv = |key: &str, value: String| KeyValue { key: key.into(), value };
    let status = names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let mut values = vec![
                kv("steps", load(&shared.steps)),
                kv("overruns", load(&shared.overruns)),
                kv("worst_lateness_us", load(&shared.worst_lateness_us)),
                kv("period_p50_us", load(&shared.period_p50_us)),
                kv("period_p99_us", load(&shared.period_p99_us)),
                kv("period_max_us", load(&shared.period_max_us)),
                kv("busy_p99_us", load(&shared.busy_p99_us)),
                kv("busy_max_us", load(&shared.busy_max_us)),
                kv("inputs_accepted", inputs.accepted.to_string()),
                kv("inputs_rejected", rejected_total.to_string()),
                kv("inputs_malformed", inputs.malformed.to_string()),
                kv("inputs_dropped", inputs.dropped.to_string()),
                kv("queue_drops", load(&shared.queue_drops)),
                kv("recorder", recorder.value()),
                kv("record_drops", record_drops.to_string()),
                kv("local_drops", load(&shared.local_drops)),
            ];
            let local_off = shared.local_unpublished.get().and_then(|v| v.get(i).cloned().flatten());
            // What the live view's clients lost (the node never waits for them).
            if let Some(v) = view {
                values.push(kv("view_clients", v.clients.to_string()));
                values.push(kv("view_offer_drops", v.offer_drops.to_string()));
                values.push(kv("view_states_skipped", v.states_skipped.to_string()));
                values.push(kv("view_events_dropped", v.events_dropped.to_string()));
                values.push(kv("view_inputs_dropped", v.inputs_dropped.to_string()));
            }
            values.push(kv("local_samples", local_off.as_ref().map_or_else(|| "on".to_string(), |why| format!("off: {why}"))));
            values.push(kv("local_unpublished", shared.local_unpublished.get().map_or(0, |v| v.iter().filter(|w| w.is_some()).count()).to_string()));
            for (cause, n) in InputError::CAUSES.iter().zip(inputs.rejected) {
                values.push(KeyValue { key: format!("rejected_{cause}"), value: n.to_string() });
            }
            if let Some(s) = &latest[i] {
                values.push(kv("state", s.status.state.name().into()));
                values.push(kv("resets", s.resets.to_string()));
            }
            let warn = rejected_total > 0 || inputs.malformed > 0 || inputs.dropped > 0 || shared.queue_drops.load(Ordering::Relaxed) > 0 || local_off.is_some();
            let (level, message) = match recorder {
                // The run goes on unrecorded: the operator has to know now.
                RecorderHealth::Stopped(why) => (ERROR, format!("{}; recorder stopped: {why}", last_states[i])),
                _ => (if warn { WARN } else { OK }, last_states[i].to_string()),
            };
            DiagnosticStatus { level, name: format!("{node_name}: {name}"), message, hardware_id: name.clone(), values }
        })
        .collect();
    DiagnosticArray { header: Header { stamp, frame_id: String::new() }, status }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_surface_without_local_samples_is_a_warning_with_the_reason() {
        let names = vec!["left".to_string(), "right".to_string()];
        let shared = Shared::new(2);
        shared.local_unpublished.set(vec![None, Some("another node has it".into())]).unwrap();
        let array = diagnostic_array("n", &names, &shared, &InputCounters::default(), RecorderHealth::Recording, 0, &[None, None], &["STABLE", "STABLE"], None, Time::default());
        let value = |s: &DiagnosticStatus, key: &str| s.values.iter().find(|v| v.key == key).map(|v| v.value.clone()).unwrap();
        assert_eq!(value(&array.status[0], "local_samples"), "on");
        assert_eq!(array.status[0].level, 0);
        assert_eq!(value(&array.status[1], "local_samples"), "off: another node has it");
        assert_eq!(value(&array.status[1], "local_unpublished"), "1");
        assert_eq!(array.status[1].level, 1, "WARN");
    }

    #[test]
    fn a_stopped_recorder_is_an_error_on_every_surface_with_its_reason() {
        let names = vec!["left".to_string(), "right".to_string()];
        let shared = Shared::new(2);
        // A warning elsewhere (a refused input) does not lower the level.
        let mut inputs = InputCounters::default();
        inputs.refuse(InputError::AirspeedNotFinite(f64::NAN), Duration::ZERO);
        let why = "the disk is full: x.mcap: No space left on device (os error 28)";
        let array = diagnostic_array("n", &names, &shared, &inputs, RecorderHealth::Stopped(why), 7, &[None, None], &["STABLE", "LCO"], None, Time::default());
        let value = |s: &DiagnosticStatus, key: &str| s.values.iter().find(|v| v.key == key).map(|v| v.value.clone()).unwrap();
        for (status, state) in array.status.iter().zip(["STABLE", "LCO"]) {
            assert_eq!(status.level, ERROR);
            assert_eq!(value(status, "recorder"), format!("stopped: {why}"));
            assert_eq!(value(status, "record_drops"), "7");
            assert!(status.message.starts_with(state) && status.message.contains(why), "{}", status.message);
        }
        let healthy = diagnostic_array("n", &names, &shared, &InputCounters::default(), RecorderHealth::Off, 0, &[None, None], &["STABLE", "STABLE"], None, Time::default());
        assert_eq!(value(&healthy.status[0], "recorder"), "off");
        assert_eq!(healthy.status[0].level, OK);
    }
}
