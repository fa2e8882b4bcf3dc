//! The node's I/O thread: takes inputs from the transport, validates them
//! (bad input is refused, counted, logged at most once a second per cause,
//! and never reaches the core), hands the good ones to the real-time thread
//! through its slots, routes the real-time thread's [`StepEvent`]s through
//! the [`OutputRouter`] to the transport and the recorder, and publishes
//! `/diagnostics`.
//!
//! Generic over its [`Transport`] (DDS in the node) and its [`Clock`], so
//! that it runs in tests with neither DDS nor real time.

use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, TryRecvError};
use std::sync::Arc;
use std::time::Duration;

use crate::msgs::Time;
use crate::node::diagnostics::{diagnostic_array, InputCounters, RecorderHealth};
use crate::node::rt::Shared;
use crate::record::{Payload, Recorder};
use crate::step::{OutputRouter, StepEvent};
use crate::surface::{Sample, Validator};
use crate::view::{Answer, Asked, Replier, View};

pub use crate::node::clock::{unix_now_ns, Clock, SimTime, SystemClock};
use crate::node::control::Control;
use crate::node::sink::{ns, NodeSink};
pub use crate::node::transport::Transport;

/// What the I/O loop reports at its end.
#[derive(Debug, Clone)]
pub struct IoReport {
    pub inputs: InputCounters,
    pub final_states: Vec<(String, &'static str)>,
}

/// The I/O thread's state.
pub struct IoLoop<C: Clock, T: Transport> {
    pub(super) clock: C,
    pub(super) transport: T,
    pub(super) shared: Arc<Shared>,
    pub(super) events: Receiver<StepEvent>,
    pub(super) router: OutputRouter,
    pub(super) recorder: Option<Recorder>,
    pub(super) validator: Validator,
    pub(super) node_name: String,
    pub(super) inputs: InputCounters,
    pub(super) last_states: Vec<&'static str>,
    pub(super) latest: Vec<Option<Sample>>,
    pub(super) next_diagnostics: Duration,
    pub(super) diagnostics_period: Duration,
    /// Print a line on each detector state change (the node's console).
    pub(super) print_changes: bool,
    /// The recorder's stop has been logged (once).
    pub(super) recorder_stop_logged: bool,
    /// With simulated time: `/clock`, and diagnostics stamped in it.
    pub(super) sim_time: Option<SimTime>,
    /// Parameters and services (None: the loop serves none).
    pub(super) control: Option<Control>,
    /// The live view (None: off).
    pub(super) view: Option<View>,
    /// Its clients' questions, taken with the inputs, answered with the
    /// services.
    pub(super) view_asks: Vec<(Asked, Replier)>,
}

/// The step the idle loop waits for: the number of steps ended when the
/// wait began, and when its events are due (monotonic ns).
#[derive(Debug, Clone, Copy)]
struct PendingStep {
    steps: u64,
    due_ns: u64,
}

/// Most events taken in one pass before inputs and diagnostics get a turn.
const EVENTS_PER_PASS: usize = 4096;

impl<C: Clock, T: Transport> IoLoop<C, T> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        clock: C,
        transport: T,
        shared: Arc<Shared>,
        events: Receiver<StepEvent>,
        router: OutputRouter,
        recorder: Option<Recorder>,
        validator: Validator,
        node_name: String,
        diagnostics_rate_hz: f64,
    ) -> Self {
        let n = router.names().len();
        let next_diagnostics = clock.monotonic();
        Self {
            clock,
            transport,
            shared,
            events,
            router: router.with_status_lines(),
            recorder,
            validator,
            node_name,
            inputs: InputCounters::default(),
            last_states: vec!["STABLE"; n],
            latest: vec![None; n],
            next_diagnostics,
            diagnostics_period: Duration::from_secs_f64(1.0 / diagnostics_rate_hz),
            print_changes: true,
            recorder_stop_logged: false,
            sim_time: None,
            control: None,
            view: None,
            view_asks: Vec::new(),
        }
    }

    /// Serve the live view's clients too, if it runs (see [`crate::view`]).
    pub fn with_view(mut self, view: Option<View>) -> Self {
        self.view = view;
        self
    }

    pub fn view(&self) -> Option<&View> {
        self.view.as_ref()
    }

    /// Serve parameters and resets with `control`.
    pub fn with_control(mut self, control: Control) -> Self {
        self.control = Some(control);
        self
    }

    pub fn control(&self) -> Option<&Control> {
        self.control.as_ref()
    }

    /// Service requests; then the accepted changes on `/parameter_events`.
    fn serve(&mut self) {
        let Some(control) = &mut self.control else {
            for (_, replier) in self.view_asks.drain(..) {
                replier.answer(Answer::Reset(Err("this node serves no parameters or resets".into())));
            }
            return;
        };
        let validator = &mut self.validator;
        self.transport.serve(&mut |request| control.handle(request, validator));
        for (asked, replier) in self.view_asks.drain(..) {
            replier.answer(control.answer_view(validator, asked));
        }
        if control.changed.is_empty() {
            return;
        }
        let changed = std::mem::take(&mut control.changed);
        let stamp = self.diagnostics_stamp();
        if let Err(e) = self.transport.publish_parameter_event(&changed, stamp) {
            eprintln!("freeplay: warning: publishing /parameter_events: {e}");
        }
        if let Some(view) = &self.view {
            view.parameters_changed(&changed);
        }
    }

    /// The run's time is simulated time: publish it on `/clock` and stamp
    /// diagnostics with it (the host's time stays the recording's log time).
    pub fn with_sim_time(mut self, sim_time: SimTime) -> Self {
        self.sim_time = Some(sim_time);
        self
    }

    /// No status lines on stdout (tests, benchmarks).
    pub fn quiet(mut self) -> Self {
        self.print_changes = false;
        self
    }

    pub fn inputs(&self) -> &InputCounters {
        &self.inputs
    }

    pub fn transport(&self) -> &T {
        &self.transport
    }

    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }

    /// Routes up to [`EVENTS_PER_PASS`] events; returns how many.
    fn route_events(&mut self) -> usize {
        let mut sink = NodeSink {
            clock: &self.clock,
            transport: &mut self.transport,
            recorder: self.recorder.as_ref(),
            view: self.view.as_mut(),
            last_states: &mut self.last_states,
            latest: &mut self.latest,
            print_changes: self.print_changes,
            sim_time: self.sim_time,
        };
        let mut received = 0;
        // Polled, never blocked on: a blocked receiver turns every try_send
        // of the real-time thread into a futex wake-up (a system call on the
        // real-time path). The loop waits when idle: see `idle_wait`.
        while received < EVENTS_PER_PASS {
            match self.events.try_recv() {
                Ok(event) => {
                    if matches!(event, StepEvent::Sample(_)) {
                        received += 1;
                    }
                    self.router.route(&event, &mut sink);
                }
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => break,
            }
        }
        received
    }

    /// Logs a stopped recorder once, when first seen, and makes the next
    /// /diagnostics due at once: the ERROR goes out from the moment it stops.
    fn note_recorder_stop(&mut self) {
        if self.recorder_stop_logged {
            return;
        }
        if let Some(why) = self.recorder.as_ref().and_then(Recorder::failure) {
            self.recorder_stop_logged = true;
            self.next_diagnostics = self.clock.monotonic();
            let path = self.recorder.as_ref().map(|r| r.path().display().to_string()).unwrap_or_default();
            eprintln!("freeplay: error: the recorder stopped: {why}. The node steps on, unrecorded; the recording ({path} and what follows) holds everything up to the last flush");
        }
    }

    /// The host's time, or with simulated time the latest step's.
    fn diagnostics_stamp(&self) -> Time {
        match (self.sim_time, self.latest.first().copied().flatten()) {
            (Some(sim), Some(sample)) => crate::step::stamp(sim.start_unix_ns, sample.sim_time_s),
            (Some(sim), None) => Time::from_nanos(sim.start_unix_ns),
            (None, _) => Time::from_nanos(self.clock.unix_ns()),
        }
    }

    /// Publishes `/diagnostics` when due.
    fn diagnostics(&mut self) {
        self.note_recorder_stop();
        let dropped = self.transport.input_drops();
        if dropped > self.inputs.dropped {
            if self.inputs.dropped == 0 {
                eprintln!("freeplay: warning: inputs dropped before the I/O thread could take them ({dropped} so far; /diagnostics inputs_dropped)");
            }
            self.inputs.dropped = dropped;
        }
        let now = self.clock.monotonic();
        if now < self.next_diagnostics {
            return;
        }
        self.next_diagnostics += self.diagnostics_period;
        let record_drops = self.recorder.as_ref().map_or(0, |r| r.drops());
        let recorder = match &self.recorder {
            None => RecorderHealth::Off,
            Some(r) => r.failure().map_or(RecorderHealth::Recording, RecorderHealth::Stopped),
        };
        let array = diagnostic_array(
            &self.node_name,
            self.router.names(),
            &self.shared,
            &self.inputs,
            recorder,
            record_drops,
            &self.latest,
            &self.last_states,
            self.view.as_ref().map(|v| v.stats().counters()),
            self.diagnostics_stamp(),
        );
        if self.recorder.is_some() {
            self.record(Payload::Diagnostics(array.clone()), array.header.stamp);
        }
        if let Some(view) = &mut self.view {
            view.offer_payload(&Payload::Diagnostics(array.clone()), ns(array.header.stamp));
        }
        if let Err(e) = self.transport.publish_diagnostics(array) {
            eprintln!("freeplay: warning: publishing diagnostics: {e}");
        }
    }

    /// One pass: inputs, outputs, diagnostics. Returns the samples routed.
    pub fn poll(&mut self) -> usize {
        self.take_inputs();
        self.serve();
        let received = self.route_events();
        self.diagnostics();
        received
    }

    /// How long the loop may wait, idle, for an input: until the real-time
    /// thread's next deadline plus its work per step (p99), when that
    /// step's events are usually in the queue, at most 2 ms; and that
    /// deadline's step (see [`Self::await_step`]). An input ends the wait at
    /// once (see [`Transport::wait_for_input`]). A transport that cannot
    /// wake on input, a deadline already passed or a step that just ended:
    /// a short poll and no step to wait for.
    fn idle_wait(&self) -> (Duration, Option<PendingStep>) {
        let steps = self.shared.steps.load(Ordering::Acquire);
        let next = self.shared.next_deadline_ns.load(Ordering::Relaxed);
        if !self.transport.wakes_on_input() {
            return (Duration::from_micros(200), None);
        }
        // Before the first step, at `max`, or in a simulation: an input
        // still ends the wait at once, and events are taken a millisecond
        // at a time (waking for every step of a 10x run would take the CPU
        // the middleware's own threads need).
        if next == 0 || self.shared.simulation.load(Ordering::Relaxed) {
            return (Duration::from_millis(1), None);
        }
        if self.shared.steps.load(Ordering::Acquire) != steps {
            return (Duration::ZERO, None); // a step just ended: route it
        }
        let due_ns = next + self.shared.busy_p99_us.load(Ordering::Relaxed).min(2_000) * 1_000;
        let now = crate::local::monotonic_ns();
        match due_ns.checked_sub(now) {
            Some(ns) if ns > 0 => (Duration::from_nanos(ns.min(2_000_000)), Some(PendingStep { steps, due_ns })),
            _ => (Duration::from_micros(100), None),
        }
    }

    /// Woken at a step's due time (not by an input): yields until that
    /// step has ended, so its events go out within microseconds of it
    /// rather than at the next wait's end. Bounded: a step late by more
    /// than 200 µs is picked up by the next pass. Only the I/O thread
    /// spins; the real-time thread is told nothing.
    fn await_step(&self, pending: PendingStep) {
        let now = crate::local::monotonic_ns();
        if now < pending.due_ns {
            return; // an input woke the loop: take it first
        }
        let give_up = now + 200_000;
        while self.shared.steps.load(Ordering::Acquire) == pending.steps && crate::local::monotonic_ns() < give_up {
            std::thread::yield_now();
        }
    }

    /// Polls until the real-time thread is done and its queue is empty.
    /// Returns the recorder (to be finished by the caller) and the report.
    pub fn run(mut self) -> (Option<Recorder>, IoReport) {
        loop {
            let received = self.poll();
            if self.shared.done.load(Ordering::Acquire) && received == 0 {
                break;
            }
            if received == 0 {
                let (wait, pending) = self.idle_wait();
                self.transport.wait_for_input(wait);
                if let Some(pending) = pending {
                    self.await_step(pending);
                }
            }
        }
        let names = self.router.names().to_vec();
        let report = IoReport { inputs: self.inputs, final_states: names.into_iter().zip(self.last_states).collect() };
        (self.recorder, report)
    }
}

