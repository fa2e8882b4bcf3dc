//! The router's [`Sink`] in the node: every output to the transport and
//! the recorder, state changes to the console, `/clock` in simulated time.

use crate::msgs::Time;
use crate::node::clock::{Clock, SimTime};
use crate::node::transport::Transport;
use crate::record::{Entry, Payload, Recorder};
use crate::step::{Output, Sink};
use crate::surface::Sample;

/// The router's sink in the node: transport, recorder, console.
pub struct NodeSink<'a, C: Clock, T: Transport> {
    pub clock: &'a C,
    pub transport: &'a mut T,
    pub recorder: Option<&'a Recorder>,
    pub view: Option<&'a mut crate::view::View>,
    pub last_states: &'a mut [&'static str],
    pub latest: &'a mut [Option<Sample>],
    pub print_changes: bool,
    pub sim_time: Option<SimTime>,
}

pub fn ns(t: Time) -> u64 {
    t.to_nanos().max(0) as u64
}

impl<C: Clock, T: Transport> Sink for NodeSink<'_, C, T> {
    fn emit(&mut self, output: Output) {
        if let Some(r) = self.recorder {
            r.record(Entry { log_time_ns: self.clock.unix_ns() as u64, publish_time_ns: ns(output.stamp()), payload: Payload::Output(output.clone()) });
        }
        if let (Some(view), false) = (self.view.as_deref_mut(), matches!(output, Output::InputEvent(_))) {
            view.offer_output(&output);
        }
        let what = match &output {
            Output::InputEvent(_) => return,
            Output::State(..) => "state",
            Output::Status(i, m) => {
                self.last_states[*i] = crate::detect::FlutterState::from_u8(m.state).map_or("?", |s| s.name());
                "flutter status"
            }
            Output::Flag(..) => "the LCO flag",
        };
        if let Err(e) = self.transport.publish(output) {
            eprintln!("freeplay: warning: publishing {what}: {e}");
        }
    }

    fn sample(&mut self, sample: &Sample, changed: Option<String>) {
        if let (Some(line), true) = (changed, self.print_changes) {
            println!("{line}");
        }
        self.latest[sample.surface] = Some(*sample);
        if let Some(sim) = self.sim_time {
            if sample.surface == 0 && sample.step % sim.clock_every == 0 {
                if let Err(e) = self.transport.publish_clock(crate::step::stamp(sim.start_unix_ns, sample.sim_time_s)) {
                    eprintln!("freeplay: warning: publishing /clock: {e}");
                }
            }
        }
    }
}
