//! Synthesis: the recording the node would make, written without DDS and as
//! fast as the machine goes (benchmarks want an hour of recording in
//! seconds). It drives the fleet through the same [`Pipeline`] as replay and
//! the node's two halves; log times are the step times.

use crate::config::Config;
use crate::msgs::{Airspeed, Header, Time};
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

/// Writes the recording of `steps` steps of `config`, with air data
/// `airspeed_at(k)` received and applied at the steps where it returns a
/// value. Diagnostics are not synthesised.
pub fn synthesize(config: &Config, steps: u64, mut airspeed_at: impl FnMut(u64) -> Option<f64>, start_unix_ns: i64) -> Result<RecordReport, RecordError> {
    let fleet = config.validate()?;
    let names = fleet.names();
    let step_s = config.step_s();
    let info = RunInfo {
        run_name: format!("synthetic-{}", names[0]),
        surfaces: names.clone(),
        airspeed_topic: config.node.airspeed_topic.clone(),
        start_unix_ns,
        metadata: config.run_metadata(&fleet)?,
    };
    let recorder = Recorder::start(config.record.clone(), info)?;
    let router = OutputRouter::new(names, start_unix_ns, step_s, config.node.state_decimation as u64, config.node.status_every(step_s));
    let mut pipeline = Pipeline::new(StepDriver::new(fleet), router);
    let mut sink = RecordSink { recorder: &recorder };
    let density = config.fleet.scaling.reference_density_kg_m3;
    for k in 0..steps {
        if let Some(u) = airspeed_at(k) {
            let t = stamp(start_unix_ns, k as f64 * step_s);
            let received = Airspeed { header: Header { stamp: t, frame_id: String::new() }, true_airspeed_m_s: u, air_density_kg_m3: 0.0 };
            recorder.record_blocking(Entry { log_time_ns: ns(t), publish_time_ns: ns(t), payload: Payload::Airspeed(received) });
            pipeline.apply(Input::AirData { airspeed_m_s: u, density_kg_m3: density }, &mut sink);
        }
        pipeline.step(&mut sink);
    }
    recorder.finish()
}
