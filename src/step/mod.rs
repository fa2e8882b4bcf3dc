//! The step driver: the one way a [`Fleet`] is driven, by the live node,
//! by synthesis and by `replay --check`, so that "replay runs the node's
//! code" holds by construction.
//!
//! Two halves, because the node runs them on two threads:
//! - [`StepDriver`] owns the fleet: inputs take effect at step boundaries
//!   ([`StepDriver::apply`]), then [`StepDriver::step`] advances step k.
//!   Each yields plain-data [`StepEvent`]s: no allocation, no clock, so the
//!   real-time thread runs it.
//! - [`OutputRouter`] turns those events into the messages that are due
//!   ([`OutputStage`]) and routes each to a [`Sink`]: DDS, the recorder and
//!   the console in the node; the recorder in synthesis; a comparator in
//!   replay.
//!
//! [`Pipeline`] joins the two on one thread (synthesis, replay, tests). The
//! node hands the events from one half to the other through its bounded
//! queue. Nothing here knows DDS, files or the wall clock: the run's start
//! time is a number given once, and the step index is the only time.
//!
//! The layer between the core and the adapters: it imports the core and the
//! plain message structs of [`crate::msgs`], and nothing that does I/O.

pub mod output;
pub mod settings;

use crate::msgs::{AeroelasticState, Bool, FlutterStatus, Header, InputEvent, Time};
use crate::surface::{Fleet, Sample};
pub use output::{stamp, status_every, OutputStage, Outputs};
pub use settings::{Change, Setting, Tunables, Value};

/// An input as it takes effect (already validated by the adapter).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Input {
    AirData { airspeed_m_s: f64, density_kg_m3: f64 },
    /// A measured vertical gust for every surface (m/s, positive down).
    Gust { gust_velocity_m_s: f64 },
    Command { surface: usize, deflection_rad: f64 },
    /// Back to the initial condition (`/<surface>/reset`).
    Reset { surface: usize },
    /// A run-time setting (a parameter), validated by [`Tunables`].
    Set(Setting),
}

/// What driving the fleet yields. Plain data: the node's real-time thread
/// sends these through its bounded queue.
#[derive(Debug, Clone, Copy)]
pub enum StepEvent {
    /// `input` took effect at the start of `step`.
    Applied { step: u64, input: Input },
    Sample(Sample),
}

/// Owns the fleet and its step counter. Allocation-free.
#[derive(Debug, Clone)]
pub struct StepDriver {
    fleet: Fleet,
    next_step: u64,
}

impl StepDriver {
    pub fn new(fleet: Fleet) -> Self {
        Self { fleet, next_step: 0 }
    }

    pub fn fleet(&self) -> &Fleet {
        &self.fleet
    }

    /// The step the next [`Self::step`] advances; inputs applied now take
    /// effect at its start.
    pub fn next_step(&self) -> u64 {
        self.next_step
    }

    /// Applies `input` at the boundary before the next step.
    #[inline]
    pub fn apply(&mut self, input: Input, mut emit: impl FnMut(StepEvent)) {
        match input {
            Input::AirData { airspeed_m_s, density_kg_m3 } => self.fleet.apply_air_data(airspeed_m_s, density_kg_m3),
            Input::Gust { gust_velocity_m_s } => self.fleet.apply_gust(gust_velocity_m_s),
            Input::Command { surface, deflection_rad } => self.fleet.apply_command(surface, deflection_rad),
            Input::Reset { surface } => self.fleet.reset(surface),
            Input::Set(setting) => self.fleet.apply_change(&setting.change),
        }
        emit(StepEvent::Applied { step: self.next_step, input });
    }

    /// Advances every surface over the next step, a sample each.
    #[inline]
    pub fn step(&mut self, mut emit: impl FnMut(StepEvent)) {
        let k = self.next_step;
        self.fleet.step(k, |sample| emit(StepEvent::Sample(*sample)));
        self.next_step = k + 1;
    }
}

/// A message due out of the run, with the stamp it carries (the MCAP
/// `publish_time`; the LCO flag has no header and takes its status' stamp).
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// An input as it took effect (recorded, so replay can feed it back).
    InputEvent(InputEvent),
    State(usize, AeroelasticState),
    Status(usize, FlutterStatus),
    Flag(usize, Bool, Time),
}

impl Output {
    pub fn stamp(&self) -> Time {
        match self {
            Output::InputEvent(m) => m.header.stamp,
            Output::State(_, m) => m.header.stamp,
            Output::Status(_, m) => m.header.stamp,
            Output::Flag(_, _, t) => *t,
        }
    }
}

/// Where a run's outputs go.
pub trait Sink {
    /// A message that is due, in the order the node sends them: per sample
    /// state, then flutter status, then LCO flag.
    fn emit(&mut self, output: Output);

    /// After a sample's messages: the sample itself, and the status line
    /// when the detector's state or period changed (the node prints it).
    fn sample(&mut self, _sample: &Sample, _changed: Option<String>) {}
}

/// Turns [`StepEvent`]s into the messages that are due and routes them.
#[derive(Debug, Clone)]
pub struct OutputRouter {
    stage: OutputStage,
    start_unix_ns: i64,
    step_s: f64,
    /// Whether the sink wants the status line of a change (the node does).
    status_lines: bool,
}

impl OutputRouter {
    /// `start_unix_ns`: the run's start, the zero of every stamp.
    /// `status_every`: [`crate::config::NodeSettings::status_every`].
    pub fn new(names: Vec<String>, start_unix_ns: i64, step_s: f64, state_decimation: u64, status_every: u64) -> Self {
        Self { stage: OutputStage::new(names, start_unix_ns, state_decimation, status_every), start_unix_ns, step_s, status_lines: false }
    }

    /// Also hand the sink the status line of each change.
    pub fn with_status_lines(mut self) -> Self {
        self.status_lines = true;
        self
    }

    pub fn names(&self) -> &[String] {
        self.stage.names()
    }

    pub fn route(&mut self, event: &StepEvent, sink: &mut impl Sink) {
        match *event {
            StepEvent::Applied { step, input } => {
                let stamp = stamp(self.start_unix_ns, step as f64 * self.step_s);
                let surface = |i: usize| self.stage.names()[i].clone();
                let blank = InputEvent { header: Header { stamp, frame_id: String::new() }, step, ..InputEvent::default() };
                let event = match input {
                    Input::AirData { airspeed_m_s, density_kg_m3 } => InputEvent { kind: InputEvent::AIR_DATA, true_airspeed_m_s: airspeed_m_s, air_density_kg_m3: density_kg_m3, ..blank },
                    Input::Gust { gust_velocity_m_s } => InputEvent { kind: InputEvent::GUST, value: gust_velocity_m_s, ..blank },
                    Input::Command { surface: i, deflection_rad } => InputEvent { header: Header { stamp, frame_id: surface(i) }, kind: InputEvent::COMMAND, deflection_rad, ..blank },
                    Input::Reset { surface: i } => InputEvent { header: Header { stamp, frame_id: surface(i) }, kind: InputEvent::RESET, ..blank },
                    Input::Set(s) => {
                        InputEvent { header: Header { stamp, frame_id: s.surface.map(surface).unwrap_or_default() }, kind: InputEvent::SETTING, parameter: s.name.to_string(), value: s.value, ..blank }
                    }
                };
                if let Input::Set(s) = input {
                    match s.change {
                        Change::StateDecimation(n) => self.stage.set_state_decimation(n),
                        Change::StatusRate(hz) => self.stage.set_status_every(status_every(hz, self.step_s)),
                        _ => {}
                    }
                }
                sink.emit(Output::InputEvent(event));
            }
            StepEvent::Sample(ref sample) => {
                let i = sample.surface;
                let out = self.stage.on_sample(sample);
                let line = (out.changed && self.status_lines).then(|| self.stage.status_line(sample));
                if let Some(m) = out.state {
                    sink.emit(Output::State(i, m));
                }
                if let Some(m) = out.status {
                    let t = m.header.stamp;
                    sink.emit(Output::Status(i, m));
                    if let Some(flag) = out.flag {
                        sink.emit(Output::Flag(i, flag, t));
                    }
                }
                sink.sample(sample, line);
            }
        }
    }
}

/// Both halves on one thread: what synthesis and replay run.
#[derive(Debug, Clone)]
pub struct Pipeline {
    pub driver: StepDriver,
    pub router: OutputRouter,
}

impl Pipeline {
    pub fn new(driver: StepDriver, router: OutputRouter) -> Self {
        Self { driver, router }
    }

    pub fn next_step(&self) -> u64 {
        self.driver.next_step()
    }

    pub fn apply(&mut self, input: Input, sink: &mut impl Sink) {
        let router = &mut self.router;
        self.driver.apply(input, |e| router.route(&e, sink));
    }

    pub fn step(&mut self, sink: &mut impl Sink) {
        let router = &mut self.router;
        self.driver.step(|e| router.route(&e, sink));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surface::{FleetSpec, SurfaceSpec};

    #[derive(Default)]
    struct Collect {
        outputs: Vec<Output>,
        samples: Vec<Sample>,
        lines: Vec<String>,
    }

    impl Sink for Collect {
        fn emit(&mut self, output: Output) {
            self.outputs.push(output);
        }
        fn sample(&mut self, sample: &Sample, changed: Option<String>) {
            self.samples.push(*sample);
            self.lines.extend(changed);
        }
    }

    fn two_surfaces() -> Fleet {
        let mut spec = FleetSpec::default();
        spec.surfaces.push(SurfaceSpec { name: "rudder".into(), ..SurfaceSpec::default() });
        Fleet::new(spec).unwrap()
    }

    fn pipeline(decimation: u64, status_every: u64) -> Pipeline {
        let fleet = two_surfaces();
        let names = fleet.names();
        Pipeline::new(StepDriver::new(fleet), OutputRouter::new(names, 1_000_000_000, 1e-3, decimation, status_every).with_status_lines())
    }

    #[test]
    fn an_input_takes_effect_at_the_next_step_and_is_stamped_there() {
        let mut p = pipeline(1, 100);
        let mut sink = Collect::default();
        for _ in 0..5 {
            p.step(&mut sink);
        }
        p.apply(Input::Command { surface: 1, deflection_rad: 0.01 }, &mut sink);
        p.step(&mut sink);
        let Some(Output::InputEvent(e)) = sink.outputs.iter().find(|o| matches!(o, Output::InputEvent(_))) else { panic!("no input event") };
        assert_eq!((e.step, e.kind, e.header.frame_id.as_str(), e.deflection_rad), (5, InputEvent::COMMAND, "rudder", 0.01));
        assert_eq!(e.header.stamp.to_nanos(), 1_000_000_000 + 5_000_000);
        let at5: Vec<&Sample> = sink.samples.iter().filter(|s| s.step == 5).collect();
        assert_eq!(at5.len(), 2);
        assert_eq!(at5[0].command_rad, 0.0, "the other surface keeps its command");
        assert_eq!(at5[1].command_rad, 0.01);
        assert!(sink.samples.iter().filter(|s| s.step < 5).all(|s| s.command_rad == 0.0));
    }

    #[test]
    fn messages_follow_the_decimation_and_the_status_rate() {
        let mut p = pipeline(4, 10);
        let mut sink = Collect::default();
        for _ in 0..40 {
            p.step(&mut sink);
        }
        let states: Vec<u64> = sink.outputs.iter().filter_map(|o| if let Output::State(0, m) = o { Some(m.step) } else { None }).collect();
        assert_eq!(states, (0..40).step_by(4).collect::<Vec<_>>());
        let statuses: Vec<u64> = sink.outputs.iter().filter_map(|o| if let Output::Status(0, m) = o { Some(m.step) } else { None }).collect();
        // The first sample (a change from nothing), then every 10 steps.
        assert_eq!(statuses, vec![0, 10, 20, 30]);
        // A flag goes with the first status and every periodic one, with its stamp.
        let flags: Vec<Time> = sink.outputs.iter().filter_map(|o| if let Output::Flag(0, _, t) = o { Some(*t) } else { None }).collect();
        assert_eq!(flags.len(), 4);
        assert_eq!(flags[1].to_nanos(), 1_000_000_000 + 10_000_000);
        // Per sample: state before status before flag.
        let order: Vec<u8> = sink.outputs.iter().filter_map(|o| match o { Output::State(0, m) if m.step == 0 => Some(0), Output::Status(0, m) if m.step == 0 => Some(1), Output::Flag(0, ..) => Some(2), _ => None }).take(3).collect();
        assert_eq!(order, vec![0, 1, 2]);
        // The first sample of each surface is a change, so it has a line.
        assert_eq!(sink.lines.len(), 2);
        assert!(sink.lines[1].contains("rudder"));
    }

    #[test]
    fn split_halves_give_what_the_pipeline_gives() {
        // The node's way (driver on one side, router on the other, events in
        // between) and the pipeline's must produce the same messages.
        let mut joined = pipeline(1, 7);
        let mut a = Collect::default();
        let fleet = two_surfaces();
        let names = fleet.names();
        let mut driver = StepDriver::new(fleet);
        let mut router = OutputRouter::new(names, 1_000_000_000, 1e-3, 1, 7).with_status_lines();
        let mut events = Vec::new();
        for k in 0..300 {
            if k == 50 {
                joined.apply(Input::AirData { airspeed_m_s: 45.0, density_kg_m3: 1.225 }, &mut a);
                driver.apply(Input::AirData { airspeed_m_s: 45.0, density_kg_m3: 1.225 }, |e| events.push(e));
            }
            joined.step(&mut a);
            driver.step(|e| events.push(e));
        }
        let mut b = Collect::default();
        for e in &events {
            router.route(e, &mut b);
        }
        // Bit for bit (Debug prints every digit; `==` would fail on the NaN
        // a frequency reads before any cycle).
        let text = |c: &Collect| (format!("{:?}", c.outputs), format!("{:?}", c.samples));
        assert!(text(&a) == text(&b), "the split halves differ from the pipeline");
        assert_eq!(a.outputs.len(), b.outputs.len());
        assert!(a.samples.iter().any(|s| (s.airspeed_m_s - 45.0).abs() < 1e-9), "the air data took effect");
    }
}
