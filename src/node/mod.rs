//! The live ROS 2 node (ros2-client over RustDDS): subscribes to air data
//! and surface commands, steps the fleet in real time, publishes state,
//! flutter status, the LCO flag and `/diagnostics`, and records everything.
//!
//! Files, one responsibility each:
//! - [`rt`]: the real-time thread (the [`StepDriver`] half of the step
//!   driver, deadlines, input slots, timing statistics);
//! - [`io`]: the I/O thread (the [`OutputRouter`] half, recording,
//!   diagnostics), generic over transport and clock; [`inputs`]: its inputs;
//! - [`transport`]: what the I/O thread speaks through; [`sink`]: where
//!   the router's outputs go; [`clock`]: host and simulated time;
//! - [`control`]: parameters and resets, apart from DDS; [`services`]: their
//!   DDS servers and `/parameter_events`;
//! - [`security`]: SROS2 on the ROS 2 environment variables;
//! - [`rmw_zenoh`]: Zenoh in rmw_zenoh's conventions (session, keys,
//!   attachments, tokens, publishers); [`zenoh_transport`]: the node over it
//!   (`RMW_IMPLEMENTATION=rmw_zenoh_cpp` or `[node] rmw = "zenoh"`);
//!   [`zenoh_services`]: the parameter services and resets as queryables;
//! - [`dds`]: the participant, QoS and endpoints; [`os`]: scheduling and
//!   affinity; [`diagnostics`]: the `/diagnostics` message; [`viewing`]: the view;
//! - this file: wiring them into [`run`].
//!
//! The real-time thread hands events to the I/O thread through one bounded
//! queue; what it cannot hand over is counted (`queue_drops`), never waited for.

pub mod clock;
pub mod control;
pub mod dds;
pub mod diagnostics;
pub mod inputs;
pub mod io;
pub mod os;
pub mod rmw_zenoh;
pub mod rt;
pub mod security;
pub mod services;
pub mod zenoh_services;
pub mod zenoh_transport;
pub mod sink;
pub mod transport;
pub mod viewing;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::sync_channel;
use std::sync::Arc;

use ros2_client::{Publisher, Subscription};
use serde::Serialize;
use thiserror::Error;

use crate::config::{Config, ConfigError, WaitMode};
use crate::msgs::{AeroelasticState, Airspeed, Bool, Clock, DiagnosticArray, FlutterStatus, Gust, SurfaceCommand};
use crate::record::{RecordReport, Recorder, RunInfo};
use crate::step::{Output, OutputRouter, StepDriver};
use crate::topics::{Qos, Role, TopicTable, CLOCK_TOPIC};
pub use dds::{context, DdsError};
use io::{unix_now_ns, IoLoop, SimTime, SystemClock, Transport};
pub use os::{cpu_count, default_rt_cpu, pin_current_thread, process_cpu_s};
use rt::{rt_loop, RtSetup, Shared};

/// Errors of the node adapter.
#[derive(Debug, Error)]
pub enum NodeError {
    // The inner error is the `source`: printed after these by `{:#}`.
    #[error("configuration")]
    Config(#[from] ConfigError),
    #[error("DDS")]
    Dds(#[from] DdsError),
    #[error("Zenoh")]
    Zenoh(#[from] rmw_zenoh::ZenohError),
    #[error("recording")]
    Record(#[from] crate::record::RecordError),
    #[error("local samples")]
    Local(#[from] crate::local::LocalError),
    #[error("spawning the real-time thread")]
    Spawn(#[source] std::io::Error),
    #[error("the real-time thread {0}")]
    RealTime(&'static str),
}

/// What a run did, for the caller's summary.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    pub steps: u64,
    pub overruns: u64,
    /// Step period over the whole run, µs.
    pub period_p50_us: u64,
    pub period_p99_us: u64,
    pub period_max_us: u64,
    pub worst_lateness_us: u64,
    /// Work per step over the whole run (wake-up to end of step), µs.
    pub busy_p50_us: u64,
    pub busy_p99_us: u64,
    pub busy_max_us: u64,
    pub queue_drops: u64,
    pub inputs_accepted: u64,
    pub inputs_rejected: u64,
    pub final_states: Vec<(String, &'static str)>,
    /// CPU time of the whole process (user + system), seconds.
    pub cpu_s: f64,
    /// What was recorded (None with recording off).
    pub recording: Option<RecordReport>,
}

/// Per surface: the publishers of its outputs.
struct SurfacePublishers {
    state: Publisher<AeroelasticState>,
    status: Publisher<FlutterStatus>,
    flag: Publisher<Bool>,
}

/// The longest a service request waits for the servers to be polled when
/// its readiness went unseen (the I/O thread busy routing, not waiting).
const SERVE_EVERY: std::time::Duration = std::time::Duration::from_millis(50);
/// The node's [`Transport`]: its DDS endpoints.
struct DdsTransport {
    air: Subscription<Airspeed>,
    gust: Subscription<Gust>,
    commands: Vec<Subscription<SurfaceCommand>>,
    outputs: Vec<SurfacePublishers>,
    diagnostics: Publisher<DiagnosticArray>,
    /// `/clock`, with simulated time on.
    clock: Option<Publisher<Clock>>,
    /// The input subscriptions, registered for readiness: the I/O thread
    /// wakes when a sample arrives instead of polling.
    poll: Option<(rustdds::mio1::Poll, rustdds::mio1::Events)>,
    /// Registered in that poll: ends a wait to the µs (epoll's timeout is in ms).
    timer: Option<os::WakeTimer>,
    /// A service request has been signalled since the last serve (or the
    /// poll cannot tell): the servers are polled only then, or every
    /// [`SERVE_EVERY`], not on every pass (a fleet has a reset server per
    /// surface, and polling a thousand of them each pass starved routing).
    service_ready: bool,
    last_serve: std::time::Instant,
    /// Parameter services and resets.
    services: services::Services,
}

impl DdsTransport {
    fn new(ctx: &ros2_client::Context, node: &mut ros2_client::Node, node_name: &str, names: &[String], table: &TopicTable, sim_time: bool) -> Result<Self, DdsError> {
        let surfaces = table.surfaces();
        Ok(Self {
            air: dds::subscription(node, table.spec(Role::AirData))?,
            gust: dds::subscription(node, table.spec(Role::Gust))?,
            commands: (0..surfaces).map(|i| dds::subscription(node, table.spec(Role::Command(i)))).collect::<Result<_, _>>()?,
            outputs: (0..surfaces)
                .map(|i| {
                    Ok(SurfacePublishers {
                        state: dds::publisher(ctx, node, table.spec(Role::State(i)))?,
                        status: dds::publisher(ctx, node, table.spec(Role::Status(i)))?,
                        flag: dds::publisher(ctx, node, table.spec(Role::Flag(i)))?,
                    })
                })
                .collect::<Result<_, DdsError>>()?,
            diagnostics: dds::publisher(ctx, node, table.spec(Role::Diagnostics))?,
            clock: if sim_time { Some(dds::publisher_named(ctx, node, CLOCK_TOPIC, "rosgraph_msgs", "Clock", Qos::Clock)?) } else { None },
            poll: None,
            timer: None,
            service_ready: true,
            last_serve: std::time::Instant::now(),
            services: services::Services::new(ctx, node, node_name, names)?,
        }
        .with_readiness())
    }

    /// Registers the input subscriptions with a poll of their own. Without
    /// one (the OS refused an epoll instance) the loop polls on a timer.
    fn with_readiness(mut self) -> Self {
        use rustdds::mio1::{Events, Interest, Poll, Token};
        let registered = Poll::new().and_then(|poll| {
            poll.registry().register(&mut self.air, Token(0), Interest::READABLE)?;
            // The gust after the commands, then the services.
            poll.registry().register(&mut self.gust, Token(self.commands.len() + 1), Interest::READABLE)?;
            for (i, c) in self.commands.iter_mut().enumerate() {
                poll.registry().register(c, Token(i + 1), Interest::READABLE)?;
            }
            self.services.register(poll.registry(), self.commands.len() + 2)?;
            Ok(poll)
        });
        match registered {
            Ok(poll) => {
                let timer = os::WakeTimer::new().map_err(std::io::Error::other).and_then(|timer| {
                    let fd = timer.raw_fd();
                    poll.registry().register(&mut rustdds::mio1::unix::SourceFd(&fd), Token(usize::MAX), Interest::READABLE)?;
                    Ok(timer)
                });
                match timer {
                    Ok(timer) => self.timer = Some(timer),
                    Err(e) => eprintln!("freeplay: note: the I/O thread's waits end to the millisecond, not the microsecond ({e})"),
                }
                self.poll = Some((poll, Events::with_capacity(64)));
            }
            Err(e) => {
                eprintln!("freeplay: note: inputs are polled every 200 µs, not waited for ({e})")
            }
        }
        self
    }
}

/// What ros2-client's `take` says: a message, nothing, or an error. RustDDS
/// decodes when the sample is taken and advances past one that does not
/// decode, returning the error (`ReadError::Deserialization`): that is a
/// malformed sample, counted by the I/O loop. Other read errors are
/// reported the same way, so nothing vanishes silently.
fn taken<M>(result: ros2_client::ReadResult<Option<(M, ros2_client::MessageInfo)>>) -> Option<Result<M, String>> {
    result.map(|m| m.map(|(m, _)| m)).map_err(|e| e.to_string()).transpose()
}

impl Transport for DdsTransport {
    fn take_air(&mut self) -> Option<Result<Airspeed, String>> {
        taken(self.air.take())
    }
    fn take_command(&mut self, surface: usize) -> Option<Result<SurfaceCommand, String>> {
        taken(self.commands[surface].take())
    }
    fn take_gust(&mut self) -> Option<Result<Gust, String>> {
        taken(self.gust.take())
    }
    fn publish(&mut self, output: Output) -> Result<(), String> {
        let e = |e: &dyn std::fmt::Display| e.to_string();
        match output {
            Output::InputEvent(_) => Ok(()),
            Output::State(i, m) => self.outputs[i].state.publish(m).map_err(|x| e(&x)),
            Output::Status(i, m) => self.outputs[i].status.publish(m).map_err(|x| e(&x)),
            Output::Flag(i, m, _) => self.outputs[i].flag.publish(m).map_err(|x| e(&x)),
        }
    }
    fn publish_diagnostics(&mut self, array: DiagnosticArray) -> Result<(), String> {
        self.diagnostics.publish(array).map_err(|e| e.to_string())
    }
    fn publish_clock(&mut self, time: crate::msgs::Time) -> Result<(), String> {
        match &self.clock {
            Some(clock) => clock.publish(Clock { clock: time }).map_err(|e| e.to_string()),
            None => Ok(()),
        }
    }
    fn wait_for_input(&mut self, timeout: std::time::Duration) {
        match &mut self.poll {
            // Readiness only wakes the loop; `take` drains every sample
            // (and RustDDS's notifications) on the next pass. An error
            // (EINTR) is a wake-up like any other.
            Some((poll, events)) => match &self.timer {
                Some(timer) => {
                    timer.arm(timeout);
                    // The timer ends the wait; epoll's own timeout, a
                    // millisecond later, only bounds it should the timer fail.
                    let _ = poll.poll(events, Some(timeout + std::time::Duration::from_millis(1)));
                    let first = self.commands.len() + 2;
                    self.service_ready |= events.iter().any(|e| (first..usize::MAX).contains(&e.token().0));
                }
                None => {
                    let _ = poll.poll(events, Some(timeout));
                    self.service_ready = true;
                }
            },
            None => std::thread::sleep(timeout),
        }
    }
    fn wakes_on_input(&self) -> bool {
        self.poll.is_some()
    }
    fn serve(&mut self, handle: &mut dyn FnMut(control::Request) -> control::Reply) {
        if self.service_ready || self.last_serve.elapsed() >= SERVE_EVERY {
            self.services.serve(handle);
            (self.service_ready, self.last_serve) = (self.poll.is_none(), std::time::Instant::now());
        }
    }
    fn publish_parameter_event(&mut self, changed: &[(String, crate::step::Value)], stamp: crate::msgs::Time) -> Result<(), String> {
        self.services.publish_event(changed, stamp)
    }
}

/// Runs the node until `stop` is set or `duration_s` of simulated time has
/// passed. Blocks the calling thread (it is the I/O thread). With `record`
/// set, everything is recorded to MCAP (see [`crate::record`]).
pub fn run(config: Config, duration_s: Option<f64>, stop: Arc<AtomicBool>, record: bool) -> Result<RunSummary, NodeError> {
    let fleet = config.validate()?;
    let settings = config.node.clone();
    os::raise_open_file_limit();
    let mut validator = fleet.validator();
    let names = fleet.names();
    let step_s = config.step_s();
    let table = settings.topics(&names);

    let sim_time = settings.sim_time();
    os::apply_io_slice(settings.io_slice_us);
    // The DDS participant and node outlive the transport made of them.
    let mut _dds_node = None;
    let transport: Box<dyn Transport> = match settings.rmw() {
        crate::config::Rmw::Zenoh => {
            eprintln!("freeplay: middleware Zenoh (rmw_zenoh conventions), connecting to {}", settings.zenoh_connect.join(", "));
            Box::new(zenoh_transport::ZenohTransport::new(&settings, dds::domain_id(&settings), &names, &table, sim_time)?)
        }
        crate::config::Rmw::Dds => {
            let ctx = context(&settings)?;
            let mut node = dds::node(&ctx, &settings.name, true)?;
            let transport = DdsTransport::new(&ctx, &mut node, &settings.name, &names, &table, sim_time)?;
            _dds_node = Some((ctx, node));
            Box::new(transport)
        }
    };

    let shared = Arc::new(Shared::new(names.len()));
    let (tx, rx) = sync_channel(settings.queue_capacity);
    let (changes_tx, changes_rx) = sync_channel(control::CHANGE_QUEUE);
    let mut control = control::Control::new(config.tunables(&fleet, sim_time), changes_tx, shared.clone());
    let metadata = if record { Some(config.run_metadata(&fleet)?) } else { None };
    let ((ready_tx, ready_rx), (start_tx, start_rx)) = (std::sync::mpsc::channel(), std::sync::mpsc::channel());
    let cpus = os::cpu_count();
    let rt_cpu = match (settings.rt_cpu, settings.wait) {
        (Some(cpu), _) if cpu >= cpus => {
            return Err(ConfigError::Invalid(format!("rt_cpu = {cpu}, but this machine has CPUs 0 to {}", cpus - 1)).into());
        }
        (Some(cpu), _) => Some(cpu),
        (None, WaitMode::Spin) if cpus >= 2 => Some(default_rt_cpu()),
        (None, _) => None,
    };
    let setup = RtSetup {
        shared: shared.clone(),
        queue: tx,
        changes: changes_rx,
        step_s,
        max_steps: duration_s.map(|d| (d / step_s).round() as u64),
        stop: stop.clone(),
        local_surfaces: settings.local_samples.then(|| (dds::domain_id(&settings), names.clone())),
        wait: settings.wait,
        pace: settings.real_time_factor,
        start_on_input: settings.start_on_input,
        rt_cpu,
        ready: ready_tx,
        start: start_rx,
    };
    let driver = StepDriver::new(fleet);
    let rt = std::thread::Builder::new().name("freeplay-rt".into()).spawn(move || rt_loop(driver, setup)).map_err(NodeError::Spawn)?;
    match ready_rx.recv() {
        Ok(Ok(rt_tid)) => {
            if let Some(cpu) = rt_cpu {
                if let Err(reason) = os::keep_off_cpu(cpu, rt_tid) {
                    eprintln!("freeplay: note: could not keep the other threads off CPU {cpu} ({reason})");
                }
            }
        }
        Ok(Err(e)) => {
            let _ = rt.join();
            return Err(e.into());
        }
        Err(_) => return Err(NodeError::RealTime("ended before starting")),
    }
    // The zero of every stamp, step 0's deadline once the loop is set up: the host's time,
    // or with simulated time 0, as a simulator's clock starts (the host's goes in the metadata).
    let (start_instant, host_start_ns) = (std::time::Instant::now(), unix_now_ns());
    let _ = start_tx.send(start_instant);
    let start_ns = if sim_time { 0 } else { host_start_ns };
    let metadata = metadata.map(|mut m| {
        m.insert("time".into(), if sim_time { "simulated" } else { "host" }.into());
        m.insert("host_start_unix_ns".into(), host_start_ns.to_string());
        m
    });
    let recorder = match metadata {
        Some(metadata) => {
            let run_name = if names.len() == 1 { names[0].clone() } else { settings.name.clone() };
            let info = RunInfo { run_name, surfaces: names.clone(), airspeed_topic: settings.airspeed_topic.clone(), gust_topic: settings.gust_topic.clone(), start_unix_ns: start_ns, metadata };
            let r = Recorder::start(config.record.clone(), info)?;
            eprintln!("freeplay: recording to {}", r.path().display());
            Some(r)
        }
        None => None,
    };
    let view = viewing::start(&config, &names, &table, &mut control, &mut validator, sim_time);
    let router = OutputRouter::new(names, start_ns, step_s, settings.state_decimation as u64, settings.status_every(step_s));
    let io = IoLoop::new(SystemClock::default(), transport, shared.clone(), rx, router, recorder, validator, settings.name.clone(), settings.diagnostics_rate_hz);
    let io = io.with_control(control).with_view(view);
    let io = if sim_time { io.with_sim_time(SimTime { start_unix_ns: start_ns, clock_every: settings.clock_every(step_s) }) } else { io };
    // The I/O thread (this one) wakes at each step's end: no timer slack.
    let _ = os::minimal_timer_slack();
    let (recorder, report) = io.run();
    rt.join().map_err(|_| NodeError::RealTime("panicked"))?;
    // Finish the file (summary, index). A recorder stopped by a full disk is in the
    // report (`stopped`), not an error here: the command exits non-zero.
    let recording = recorder.map(|r| r.finish_with_error().map(|(report, _)| report)).transpose()?;
    let load = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
    Ok(RunSummary {
        steps: load(&shared.steps),
        overruns: load(&shared.overruns),
        period_p50_us: load(&shared.run_p50_us),
        period_p99_us: load(&shared.run_p99_us),
        period_max_us: load(&shared.run_max_us),
        worst_lateness_us: load(&shared.worst_lateness_us),
        busy_p50_us: load(&shared.run_busy_p50_us),
        busy_p99_us: load(&shared.run_busy_p99_us),
        busy_max_us: load(&shared.run_busy_max_us),
        queue_drops: load(&shared.queue_drops),
        inputs_accepted: report.inputs.accepted,
        inputs_rejected: report.inputs.rejected_total(),
        final_states: report.final_states,
        cpu_s: process_cpu_s(),
        recording,
    })
}
