//! `replay --summary`: channels, counts, duration and the run's metadata.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Serialize;

use crate::record::replay::reader::{step_of, Recording, ReplayError};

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
    /// The run's length in its own time: simulated time for a simulated
    /// run (from the states' stamps), the host's otherwise.
    pub duration_s: f64,
    /// `simulated` or `host`.
    pub time: &'static str,
    /// The host time the recording took (its `log_time` span).
    pub log_duration_s: f64,
    pub steps: u64,
    pub step_rate_hz: f64,
    pub start_unix_ns: i64,
    /// Shared by the parts of one run, and by no other run's
    /// ([`crate::record::replay::reader::run_id`]).
    pub run_id: String,
    pub software_version: String,
    pub truncated: Option<String>,
    pub metadata: BTreeMap<String, String>,
}

/// What a recording holds, per channel, and what run it is.
pub fn summarize(recording: &Recording) -> Result<RecordingSummary, ReplayError> {
    let mut channels: BTreeMap<String, ChannelSummary> = BTreeMap::new();
    let mut messages = 0;
    let (mut first, mut last) = (u64::MAX, 0);
    let (mut first_state_stamp, mut last_state_stamp) = (u64::MAX, 0u64);
    let truncated = recording.for_each_message(|m| {
        let log_time = m.log_time_ns;
        messages += 1;
        first = first.min(log_time);
        last = last.max(log_time);
        if m.topic.ends_with("/state") {
            last_state_stamp = last_state_stamp.max(m.publish_time_ns);
            first_state_stamp = first_state_stamp.min(m.publish_time_ns);
        }
        let c = channels.entry(m.topic.to_string()).or_insert(ChannelSummary {
            topic: m.topic.to_string(),
            messages: 0,
            first_log_time_ns: log_time,
            last_log_time_ns: log_time,
        });
        c.messages += 1;
        c.first_log_time_ns = c.first_log_time_ns.min(log_time);
        c.last_log_time_ns = c.last_log_time_ns.max(log_time);
        true
    })?;
    let log_duration_s = if messages > 0 { (last - first) as f64 * 1e-9 } else { 0.0 };
    let rate = recording.config.fleet.step_rate_hz;
    let steps = if last_state_stamp > 0 { step_of(last_state_stamp, recording.start_unix_ns, rate) + 1 } else { 0 };
    Ok(RecordingSummary {
        files: recording.parts.iter().map(|p| p.path.clone()).collect(),
        surfaces: recording.config.fleet.surfaces.iter().map(|s| s.name.clone()).collect(),
        channels: channels.into_values().collect(),
        messages,
        duration_s: if recording.simulated_time() && last_state_stamp >= first_state_stamp {
            (last_state_stamp - first_state_stamp) as f64 * 1e-9
        } else {
            log_duration_s
        },
        time: if recording.simulated_time() { "simulated" } else { "host" },
        log_duration_s,
        steps,
        step_rate_hz: rate,
        start_unix_ns: recording.start_unix_ns,
        run_id: crate::record::replay::reader::run_id(&recording.metadata),
        software_version: recording.metadata.get("software_version").cloned().unwrap_or_default(),
        truncated,
        metadata: recording.metadata.clone(),
    })
}

