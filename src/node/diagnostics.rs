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
    /// Warnings printed (at most one a second per cause).
    pub warnings_logged: u64,
    last_warning: [Option<Duration>; InputError::CAUSES.len()],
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

    pub fn rejected_total(&self) -> u64 {
        self.rejected.iter().sum()
    }
}

/// The diagnostics of every surface, stamped `stamp`.
#[allow(clippy::too_many_arguments)]
pub fn diagnostic_array(
    node_name: &str,
    names: &[String],
    shared: &Shared,
    inputs: &InputCounters,
    record_drops: u64,
    latest: &[Option<Sample>],
    last_states: &[&'static str],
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
                kv("queue_drops", load(&shared.queue_drops)),
                kv("record_drops", record_drops.to_string()),
                kv("local_drops", load(&shared.local_drops)),
            ];
            for (cause, n) in InputError::CAUSES.iter().zip(inputs.rejected) {
                values.push(KeyValue { key: format!("rejected_{cause}"), value: n.to_string() });
            }
            if let Some(s) = &latest[i] {
                values.push(kv("state", s.status.state.name().into()));
                values.push(kv("resets", s.resets.to_string()));
            }
            let level = if rejected_total > 0 || shared.queue_drops.load(Ordering::Relaxed) > 0 { 1 } else { 0 };
            DiagnosticStatus { level, name: format!("{node_name}: {name}"), message: last_states[i].to_string(), hardware_id: name.clone(), values }
        })
        .collect();
    DiagnosticArray { header: Header { stamp, frame_id: String::new() }, status }
}
