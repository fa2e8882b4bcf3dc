//! Synthesis: the recording the node would make, written without DDS and as
//! fast as the machine goes (benchmarks want an hour of recording in
//! seconds). It drives the fleet through the same [`Pipeline`] as replay and
//! the node's two halves; log times are the step times.

use crate::config::Config;
use crate::msgs::{Airspeed, Gust, Header, SurfaceCommand, Time};
use crate::record::format::RecordError;
use crate::record::writer::{Entry, Payload, RecordReport, Recorder, RunInfo};
use crate::step::{stamp, Input, Output, OutputRouter, Pipeline, Sink, StepDriver};

/// Every output into the recorder, waiting while its queue is full.
struct RecordSink<'a> {
    recorder: &'a Recorder,
}

fn ns(t: Time) -> u64 {
    t.to_nanos().max(0) as u64
}

impl Sink for RecordSink<'_> {
    fn emit(&mut self, output: Output) {
        let t = ns(output.stamp());
        self.recorder.record_blocking(Entry { log_time_ns: t, publish_time_ns: t, payload: Payload::Output(output) });
    }
}

/// One input message for [`synthesize_inputs`]: received at the start of
/// `step` (its stamp is that step's time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InputMessage {
    /// Air data; a density of 0 means the configured one.
    Airspeed { airspeed_m_s: f64, density_kg_m3: f64 },
    /// A deflection command for surface `surface` (fleet order).
    Command { surface: usize, deflection_rad: f64 },
    /// A measured vertical gust, m/s, positive down (every surface).
    Gust { gust_velocity_m_s: f64 },
}

/// What a synthesis refused: inputs the live node would refuse, counted.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Refusals {
    pub airspeed: u64,
    pub command: u64,
    pub gust: u64,
    /// The first few reasons, for the user.
    pub reasons: Vec<String>,
}

/// Writes the recording of `steps` steps of `config`, with air data
/// `airspeed_at(k)` received and applied at the steps where it returns a
/// value. Diagnostics are not synthesised.
pub fn synthesize(config: &Config, steps: u64, mut airspeed_at: impl FnMut(u64) -> Option<f64>, start_unix_ns: i64) -> Result<RecordReport, RecordError> {
    let (report, _) = synthesize_inputs(
        config,
        steps,
        |k, out| {
            if let Some(u) = airspeed_at(k) {
                out.push(InputMessage::Airspeed { airspeed_m_s: u, density_kg_m3: 0.0 });
            }
        },
        start_unix_ns,
    )?;
    Ok(report)
}

/// Writes the recording of `steps` steps of `config`; `inputs_at(k, out)`
/// pushes the messages received before step k. Each is recorded as received
/// (as the node records its subscriptions), checked as the live node checks
/// it, and applied only if accepted: refusals are counted and returned.
/// `resim` flies a foreign log through this.
pub fn synthesize_inputs(
    config: &Config,
    steps: u64,
    mut inputs_at: impl FnMut(u64, &mut Vec<InputMessage>),
    start_unix_ns: i64,
) -> Result<(RecordReport, Refusals), RecordError> {
    let fleet = config.validate()?;
    let names = fleet.names();
    let validator = fleet.validator();
    let step_s = config.step_s();
    let info = RunInfo {
        run_name: format!("synthetic-{}", names[0]),
        surfaces: names.clone(),
        airspeed_topic: config.node.airspeed_topic.clone(),
        gust_topic: config.node.gust_topic.clone(),
        start_unix_ns,
        metadata: config.run_metadata(&fleet)?,
    };
    let recorder = Recorder::start(config.record.clone(), info)?;
    let router = OutputRouter::new(names.clone(), start_unix_ns, step_s, config.node.state_decimation as u64, config.node.status_every(step_s));
    let mut pipeline = Pipeline::new(StepDriver::new(fleet), router);
    let mut sink = RecordSink { recorder: &recorder };
    let mut refusals = Refusals::default();
    let refuse = |what: String, refusals: &mut Refusals| {
        if refusals.reasons.len() < 8 {
            refusals.reasons.push(what);
        }
    };
    let mut pending = Vec::new();
    for k in 0..steps {
        pending.clear();
        inputs_at(k, &mut pending);
        let t = stamp(start_unix_ns, k as f64 * step_s);
        let header = Header { stamp: t, frame_id: String::new() };
        for message in &pending {
            match *message {
                InputMessage::Airspeed { airspeed_m_s, density_kg_m3 } => {
                    let received = Airspeed { header: header.clone(), true_airspeed_m_s: airspeed_m_s, air_density_kg_m3: density_kg_m3 };
                    recorder.record_blocking(Entry { log_time_ns: ns(t), publish_time_ns: ns(t), payload: Payload::Airspeed(received) });
                    match validator.validate_air_data(airspeed_m_s, density_kg_m3) {
                        Ok((u, rho)) => pipeline.apply(Input::AirData { airspeed_m_s: u, density_kg_m3: rho }, &mut sink),
                        Err(e) => {
                            refusals.airspeed += 1;
                            refuse(format!("step {k}: air data refused: {e}"), &mut refusals);
                        }
                    }
                }
                InputMessage::Gust { gust_velocity_m_s } => {
                    let received = Gust { header: header.clone(), vertical_velocity_m_s: gust_velocity_m_s };
                    recorder.record_blocking(Entry { log_time_ns: ns(t), publish_time_ns: ns(t), payload: Payload::Gust(received) });
                    match validator.validate_gust(gust_velocity_m_s) {
                        Ok(w) => pipeline.apply(Input::Gust { gust_velocity_m_s: w }, &mut sink),
                        Err(e) => {
                            refusals.gust += 1;
                            refuse(format!("step {k}: gust refused: {e}"), &mut refusals);
                        }
                    }
                }
                InputMessage::Command { surface, deflection_rad } => {
                    if surface >= names.len() {
                        refusals.command += 1;
                        refuse(format!("step {k}: command for surface {surface}, the fleet has {}", names.len()), &mut refusals);
                        continue;
                    }
                    let received = SurfaceCommand { header: header.clone(), deflection_rad };
                    recorder.record_blocking(Entry { log_time_ns: ns(t), publish_time_ns: ns(t), payload: Payload::Command(surface, received) });
                    match validator.validate_command(deflection_rad) {
                        Ok(d) => pipeline.apply(Input::Command { surface, deflection_rad: d }, &mut sink),
                        Err(e) => {
                            refusals.command += 1;
                            refuse(format!("step {k}: command for {} refused: {e}", names[surface]), &mut refusals);
                        }
                    }
                }
            }
        }
        pipeline.step(&mut sink);
    }
    Ok((recorder.finish()?, refusals))
}
