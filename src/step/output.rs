//! What the node makes of each sample: the messages it publishes and the line
//! it prints. One code path for the live node, synthesis and `replay --check`,
//! so a replay compares against exactly what the node would have sent.
//!
//! Pure: messages are plain structs; no middleware, no clock (the stamp is
//! the run's start time, fixed once, plus `sim_time_s`).

use crate::detect::FlutterState;
use crate::msgs::{AeroelasticState, Bool, FlutterStatus, Header, Time};
use crate::surface::Sample;

/// The stamp of a step: start of the run (ns since the Unix epoch) plus the
/// simulated time, rounded to the nanosecond.
pub fn stamp(start_unix_ns: i64, sim_time_s: f64) -> Time {
    Time::from_nanos(start_unix_ns + (sim_time_s * 1e9).round() as i64)
}

/// Steps between periodic status messages at `status_rate_hz` (whole
/// steps, never 0).
pub fn status_every(status_rate_hz: f64, step_s: f64) -> u64 {
    ((1.0 / status_rate_hz) / step_s).max(1.0).round() as u64
}

fn finite_or(value: f64, fallback: f64) -> f64 {
    if value.is_finite() {
        value
    } else {
        fallback
    }
}

/// The messages of one sample (each `None` when not due at this step).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outputs {
    pub state: Option<AeroelasticState>,
    pub status: Option<FlutterStatus>,
    pub flag: Option<Bool>,
    /// The detector's state or period changed at this sample (the node prints a line).
    pub changed: bool,
}

/// Decides, sample by sample, which messages are due, and builds them.
///
/// State: every `state_decimation`-th step. Flutter status: on any change of
/// (state, flag, period) and every `status_every` steps. LCO flag: when it
/// changes and every `status_every` steps.
#[derive(Debug, Clone)]
pub struct OutputStage {
    names: Vec<String>,
    start_unix_ns: i64,
    state_decimation: u64,
    status_every: u64,
    last_status: Vec<Option<(FlutterState, bool, u32)>>,
}

impl OutputStage {
    pub fn new(names: Vec<String>, start_unix_ns: i64, state_decimation: u64, status_every: u64) -> Self {
        let n = names.len();
        Self { names, start_unix_ns, state_decimation: state_decimation.max(1), status_every: status_every.max(1), last_status: vec![None; n] }
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// A run-time change of the state decimation (from the next sample).
    pub fn set_state_decimation(&mut self, n: u64) {
        self.state_decimation = n.max(1);
    }

    /// A run-time change of the status rate (from the next sample).
    pub fn set_status_every(&mut self, steps: u64) {
        self.status_every = steps.max(1);
    }

    /// The messages due for `sample`. NaN and ±Inf never leave in a state
    /// (the divergence policy keeps them out; this is the last guard).
    pub fn on_sample(&mut self, sample: &Sample) -> Outputs {
        let i = sample.surface;
        let header = Header { stamp: stamp(self.start_unix_ns, sample.sim_time_s), frame_id: self.names[i].clone() };
        let mut out = Outputs::default();
        if sample.step % self.state_decimation == 0 {
            out.state = Some(AeroelasticState {
                header: header.clone(),
                step: sample.step,
                sim_time_s: sample.sim_time_s,
                true_airspeed_m_s: sample.airspeed_m_s,
                air_density_kg_m3: sample.density_kg_m3,
                reduced_velocity: sample.reduced_velocity,
                commanded_deflection_rad: sample.command_rad,
                pitch_rad: finite_or(sample.pitch_rad, 0.0),
                pitch_rate_rad_s: finite_or(sample.pitch_rate_rad_s, 0.0),
                plunge_m: finite_or(sample.plunge_m, 0.0),
                plunge_rate_m_s: finite_or(sample.plunge_rate_m_s, 0.0),
                induced_flow_m_s: finite_or(sample.induced_flow_m_s, 0.0),
                gust_velocity_m_s: finite_or(sample.gust_velocity_m_s, 0.0),
            });
        }
        let s = sample.status;
        let key = (s.state, s.flag, s.period);
        let previous = self.last_status[i];
        out.changed = previous.map(|k| (k.0, k.2)) != Some((s.state, s.period));
        let periodic = sample.step % self.status_every == 0;
        if previous != Some(key) || periodic {
            let flag_changed = previous.map(|k| k.1) != Some(s.flag);
            self.last_status[i] = Some(key);
            out.status = Some(FlutterStatus {
                header,
                step: sample.step,
                state: s.state as u8,
                flag: s.flag,
                amplitude_rad: finite_or(s.amplitude_rad, 0.0),
                frequency_hz: s.frequency,
                period: s.period,
                growth_rate_per_s: s.growth_rate,
                damping_ratio: s.damping_ratio,
                linear_flutter_airspeed_m_s: finite_or(sample.linear_flutter_airspeed_m_s, 0.0),
                flutter_margin: finite_or(sample.flutter_margin, 0.0),
                measured_flutter_airspeed_m_s: sample.measured_flutter_airspeed_m_s,
                measured_flutter_margin: sample.measured_flutter_margin,
            });
            if flag_changed || periodic {
                out.flag = Some(Bool { data: s.flag });
            }
        }
        out
    }

    /// The human line for a state change.
    pub fn status_line(&self, sample: &Sample) -> String {
        let s = sample.status;
        format!(
            "t = {:8.3} s  {:<12} {:<9}{} flag {:<5}  airspeed {:6.2} m/s  amplitude {:7.3}°  frequency {:6.2} Hz  margin {:+.3}",
            sample.sim_time_s,
            self.names[sample.surface],
            s.state.name(),
            if s.period > 0 { format!(" p{}", s.period) } else { "   ".into() },
            if s.flag { "UP" } else { "down" },
            sample.airspeed_m_s,
            s.amplitude_rad.to_degrees(),
            finite_or(s.frequency, 0.0),
            sample.flutter_margin
        )
    }
}
