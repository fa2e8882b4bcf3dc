//! The live ROS 2 node (ros2-client over RustDDS): subscribes to air data
//! and surface commands, steps the [`Fleet`] in real time, publishes state,
//! flutter status, the LCO flag and `/diagnostics`.
//!
//! Threads:
//! - **real time** (`rt_loop`): owns the fleet, waits for absolute
//!   monotonic deadlines ([`WaitMode`]: by default a SCHED_FIFO sleep with no
//!   timer slack and the last 150 µs spun; or a busy-wait on a pinned CPU),
//!   picks up the latest inputs from atomic slots (no lock), steps, and hands
//!   samples to a bounded queue (`try_send`; a full queue counts a drop, never
//!   waits). Its timing statistics (step period, work per step) live in
//!   histograms preallocated before the loop and are exported through atomics.
//! - **I/O** (the caller's thread): takes DDS messages, validates them (bad
//!   input is refused, counted, logged at most once a second per cause, and
//!   never reaches the core), converts samples to messages and publishes.
//!
//! DDS stays on loopback unless configured otherwise: `discovery_range =
//! "localhost"` by default, and `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` or
//! `ROS_LOCALHOST_ONLY=1` force it. `ROS_DOMAIN_ID` picks the domain.

pub mod playback;

use std::net::Ipv4Addr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TryRecvError, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use ros2_client::{
    qos::{Durability, History, WhenFull},
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile, Subscription,
};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::msgs::{self, AeroelasticState, Airspeed, DiagnosticArray, DiagnosticStatus, FlutterStatus, Header, InputEvent, KeyValue, SurfaceCommand};
use crate::output::{stamp, OutputStage};
use crate::record::{Entry, Payload, RecordReport, RecordSettings, Recorder, RunInfo};
use crate::surface::{Fleet, FleetSpec, InputError, Sample, Validator};

/// Errors of the node adapter.
#[derive(Debug, Error)]
pub enum NodeError {
    #[error("configuration: {0}")]
    Config(String),
    #[error("model")]
    Model(#[from] crate::error::Error),
    #[error("DDS: {0}")]
    Dds(String),
    // The inner error is the `source`: printed after these by `{:#}`.
    #[error("recording")]
    Record(#[from] crate::record::RecordError),
    #[error("local samples")]
    Local(#[from] crate::local::LocalError),
}

/// Node settings (the `[node]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NodeSettings {
    pub name: String,
    /// ROS domain; `None` = `ROS_DOMAIN_ID` or 0.
    pub domain_id: Option<u16>,
    /// "localhost" (default) or "subnet".
    pub discovery_range: String,
    pub airspeed_topic: String,
    /// Publish state every n-th step.
    pub state_decimation: u32,
    /// Flutter status and LCO flag: on change and at this rate.
    pub status_rate_hz: f64,
    pub diagnostics_rate_hz: f64,
    /// Capacity of the queue out of the real-time thread, samples.
    pub queue_capacity: usize,
    /// Publish every sample on the local iceoryx2 path (`freeplay/<surface>/sample`)
    /// for `freeplay monitor`.
    pub local_samples: bool,
    /// How the real-time thread waits for its next deadline: "sleep"
    /// (default) or "spin". See [`WaitMode`].
    pub wait: WaitMode,
    /// CPU the real-time thread runs on (and every other thread of the node
    /// keeps off). `None`: no pinning with "sleep", the last CPU with "spin".
    pub rt_cpu: Option<usize>,
}

/// How the real-time thread waits for its deadlines.
///
/// - `Sleep`: SCHED_FIFO when permitted, no timer slack, sleep to 150 µs
///   before the deadline and spin the rest. Costs almost no CPU. On a
///   virtual machine whose idle vCPU halts into the hypervisor the wake-up
///   can be late by milliseconds (measured here: 3–19 wake-ups later than
///   1 ms per 5 s; see BENCHMARKS.md).
/// - `Spin`: never sleep; poll the clock to the deadline on a pinned CPU
///   that the node's other threads keep off. Costs one whole CPU. It stays
///   SCHED_OTHER on purpose: a SCHED_FIFO thread that never sleeps is
///   stopped by the kernel's RT bandwidth limit (`sched_rt_runtime_us`,
///   950 ms in every second by default), which measured as a 50 ms stall
///   each second. For deployments that can dedicate a core.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum WaitMode {
    #[default]
    Sleep,
    Spin,
}

impl Default for NodeSettings {
    fn default() -> Self {
        Self {
            name: "freeplay".into(),
            domain_id: None,
            discovery_range: "localhost".into(),
            airspeed_topic: "/air_data/airspeed".into(),
            state_decimation: 1,
            status_rate_hz: 10.0,
            diagnostics_rate_hz: 1.0,
            queue_capacity: 1 << 16,
            local_samples: true,
            wait: WaitMode::Sleep,
            rt_cpu: None,
        }
    }
}

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub node: NodeSettings,
    pub fleet: FleetSpec,
    pub record: RecordSettings,
}

impl Config {
    /// Parses TOML; unknown keys are errors.
    pub fn from_toml(text: &str) -> Result<Self, NodeError> {
        toml::from_str(text).map_err(|e| NodeError::Config(e.to_string()))
    }
}

/// Whether DDS must stay on loopback.
pub fn localhost_only(settings: &NodeSettings) -> Result<bool, NodeError> {
    let env_range = std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE").unwrap_or_default();
    let env_legacy = std::env::var("ROS_LOCALHOST_ONLY").unwrap_or_default();
    if env_range.eq_ignore_ascii_case("LOCALHOST") || env_legacy == "1" {
        return Ok(true);
    }
    match settings.discovery_range.as_str() {
        "localhost" => Ok(true),
        "subnet" => Ok(false),
        other => Err(NodeError::Config(format!("discovery_range `{other}`: use \"localhost\" or \"subnet\""))),
    }
}

/// A DDS context confined as configured.
pub fn context(settings: &NodeSettings) -> Result<Context, NodeError> {
    let domain = match settings.domain_id {
        Some(d) => d,
        None => std::env::var("ROS_DOMAIN_ID").ok().and_then(|v| v.parse().ok()).unwrap_or(0),
    };
    let mut builder = rustdds::DomainParticipantBuilder::new(domain);
    if localhost_only(settings)? {
        builder = builder.with_only_networks([Ipv4Addr::LOCALHOST]);
    }
    let participant = builder.build().map_err(|e| NodeError::Dds(format!("creating the participant: {e}")))?;
    Context::from_domain_participant(participant).map_err(|e| NodeError::Dds(format!("creating the context: {e:?}")))
}

/// QoS of the topics (DESIGN.md).
pub fn best_effort_qos() -> QosProfile {
    QosProfile::subscription_default().reliability_best_effort().durability(Durability::Volatile).history(History::KeepLast { depth: 10 })
}
pub fn latched_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Fail)
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
}
pub fn reliable_qos() -> QosProfile {
    QosProfile::publisher_default().reliability_reliable(WhenFull::Fail).durability(Durability::Volatile).history(History::KeepLast { depth: 10 })
}

fn topic(node: &mut Node, name: &str, package: &str, type_name: &str, qos: &QosProfile) -> Result<rustdds::Topic, NodeError> {
    let (ns, base) = match name.rsplit_once('/') {
        Some(("", base)) => ("/".to_string(), base.to_string()),
        Some((ns, base)) => (ns.to_string(), base.to_string()),
        None => ("/".to_string(), name.to_string()),
    };
    let name = Name::new(&ns, &base).map_err(|e| NodeError::Config(format!("topic {name}: {e:?}")))?;
    node.create_topic(&name, MessageTypeName::new(package, type_name), qos).map_err(|e| NodeError::Dds(format!("topic {base}: {e:?}")))
}

/// The slot an input travels in to the real-time thread: the value's bits
/// and a sequence number, all atomics (no lock on the real-time path).
#[derive(Debug, Default)]
struct Slot {
    sequence: AtomicU64,
    a: AtomicU64,
    b: AtomicU64,
}

impl Slot {
    fn put(&self, a: f64, b: f64) {
        self.a.store(a.to_bits(), Ordering::Relaxed);
        self.b.store(b.to_bits(), Ordering::Relaxed);
        self.sequence.fetch_add(1, Ordering::Release);
    }
    fn get(&self) -> (u64, f64, f64) {
        let s = self.sequence.load(Ordering::Acquire);
        (s, f64::from_bits(self.a.load(Ordering::Relaxed)), f64::from_bits(self.b.load(Ordering::Relaxed)))
    }
}

/// Shared between the threads.
#[derive(Debug, Default)]
struct Shared {
    air: Slot,
    commands: Vec<Slot>,
    steps: AtomicU64,
    overruns: AtomicU64,
    worst_lateness_us: AtomicU64,
    period_p50_us: AtomicU64,
    period_p99_us: AtomicU64,
    period_max_us: AtomicU64,
    queue_drops: AtomicU64,
    local_drops: AtomicU64,
    // Whole-run period percentiles, written once when the loop ends.
    run_p50_us: AtomicU64,
    run_p99_us: AtomicU64,
    run_max_us: AtomicU64,
    // Work per step (wake-up to the end of the step), µs: the load itself,
    // apart from how late the machine woke the thread.
    busy_p99_us: AtomicU64,
    busy_max_us: AtomicU64,
    run_busy_p50_us: AtomicU64,
    run_busy_p99_us: AtomicU64,
    run_busy_max_us: AtomicU64,
    done: AtomicBool,
}

/// (p50, p99, max) of a µs histogram holding `count` periods.
fn percentiles(histogram: &[u32], count: u64) -> (u64, u64, u64) {
    let (mut seen, mut p50, mut p99, mut max) = (0u64, None, None, 0);
    for (us, &n) in histogram.iter().enumerate() {
        if n == 0 {
            continue;
        }
        seen += n as u64;
        if p50.is_none() && seen * 2 >= count {
            p50 = Some(us as u64);
        }
        if p99.is_none() && seen * 100 >= count * 99 {
            p99 = Some(us as u64);
        }
        max = us as u64;
    }
    (p50.unwrap_or(0), p99.unwrap_or(0), max)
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

/// CPU time used by this process so far (user + system), seconds.
pub fn process_cpu_s() -> f64 {
    // SAFETY: getrusage fills the struct we own.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) } != 0 {
        return f64::NAN;
    }
    let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
    t(usage.ru_utime) + t(usage.ru_stime)
}

/// What the real-time thread hands out: samples, and inputs as they took
/// effect (with their step, for the recording). Plain data: no allocation.
#[derive(Debug, Clone, Copy)]
enum RtEvent {
    Sample(Sample),
    AirApplied { step: u64, airspeed_m_s: f64, density_kg_m3: f64 },
    CommandApplied { step: u64, surface: usize, deflection_rad: f64 },
}

const HISTOGRAM_US: usize = 20_000;

/// Asks for real-time scheduling (SCHED_FIFO) for the calling thread. Not
/// having it (no CAP_SYS_NICE) is reported, not fatal: the loop still keeps
/// time, only with more jitter when the machine is busy.
fn request_realtime_priority(priority: i32) -> Result<(), String> {
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param { sched_priority: priority };
        // SAFETY: plain syscall on the current thread with a valid parameter.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error().to_string())
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = priority;
        Err("not supported on this platform".into())
    }
}

/// Raises the soft open-file limit to the hard one: every surface holds
/// about ten descriptors (RustDDS sockets for its endpoints, iceoryx2
/// services), and the common soft limit of 1024 would cap a node near 100
/// surfaces.
fn raise_open_file_limit() {
    #[cfg(unix)]
    // SAFETY: getrlimit/setrlimit with a valid, initialised struct.
    unsafe {
        let mut limit = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) == 0 && limit.rlim_cur < limit.rlim_max {
            limit.rlim_cur = limit.rlim_max;
            let _ = libc::setrlimit(libc::RLIMIT_NOFILE, &limit);
        }
    }
}

/// Number of CPUs this process may run on.
fn cpu_count() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The CPU a spinning step loop takes when `rt_cpu` is not set: the last.
pub fn default_rt_cpu() -> usize {
    cpu_count() - 1
}

/// Pins the calling thread to `cpu` (what the step loop does with
/// `rt_cpu`; `freeplay bench --stall-probe` uses it to measure that CPU).
pub fn pin_current_thread(cpu: usize) -> Result<(), String> {
    #[cfg(target_os = "linux")]
    {
        set_affinity(0, std::iter::once(cpu))
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = cpu;
        Err("not supported on this platform".into())
    }
}

/// Pins thread `tid` (0 = the caller) to the CPUs of `cpus`.
#[cfg(target_os = "linux")]
fn set_affinity(tid: libc::pid_t, cpus: impl Iterator<Item = usize>) -> Result<(), String> {
    // SAFETY: cpu_set_t is plain data; CPU_SET stays within it for cpu < CPU_SETSIZE.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for cpu in cpus.filter(|c| *c < libc::CPU_SETSIZE as usize) {
            libc::CPU_SET(cpu, &mut set);
        }
        if libc::sched_setaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error().to_string())
        }
    }
}

/// Keeps every thread of this process but `rt_tid` off `rt_cpu` (threads
/// made later inherit the mask of the thread that makes them).
#[cfg(target_os = "linux")]
fn keep_off_cpu(rt_cpu: usize, rt_tid: libc::pid_t) -> Result<(), String> {
    let n = cpu_count();
    if n < 2 {
        return Err("only one CPU".into());
    }
    let others = || (0..n).filter(move |c| *c != rt_cpu);
    let tasks = std::fs::read_dir("/proc/self/task").map_err(|e| e.to_string())?;
    for task in tasks.flatten() {
        if let Some(tid) = task.file_name().to_str().and_then(|t| t.parse::<libc::pid_t>().ok()) {
            if tid != rt_tid {
                // A thread that ended meanwhile is not an error.
                let _ = set_affinity(tid, others());
            }
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn rt_loop(
    mut fleet: Fleet,
    shared: Arc<Shared>,
    queue: SyncSender<RtEvent>,
    step_s: f64,
    max_steps: Option<u64>,
    stop: Arc<AtomicBool>,
    local_surfaces: Option<Vec<String>>,
    wait: WaitMode,
    rt_cpu: Option<usize>,
    ready: std::sync::mpsc::Sender<Result<i32, crate::local::LocalError>>,
) {
    #[cfg(target_os = "linux")]
    // SAFETY: gettid has no preconditions.
    let tid = unsafe { libc::gettid() };
    #[cfg(not(target_os = "linux"))]
    let tid = 0;
    if let Some(cpu) = rt_cpu {
        if let Err(reason) = pin_current_thread(cpu) {
            eprintln!("freeplay: note: could not pin the step loop to CPU {cpu} ({reason})");
        }
    }
    // The iceoryx2 publishers are made here: their ports stay on the thread
    // that created them. The outcome goes back before the first step.
    let mut local = match local_surfaces.map(|names| crate::local::LocalPublisher::new(&names)).transpose() {
        Ok(local) => {
            let _ = ready.send(Ok(tid));
            local
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            shared.done.store(true, Ordering::Release);
            return;
        }
    };
    if wait == WaitMode::Sleep {
        if let Err(reason) = request_realtime_priority(50) {
            eprintln!("freeplay: note: no real-time priority for the step loop ({reason}); timing will jitter under load");
        }
    }
    // Wake-up precision: no timer slack (the default 50 µs is added to every
    // sleep), and the last SPIN of each wait spent polling the clock.
    #[cfg(target_os = "linux")]
    // SAFETY: prctl on the current thread with a plain integer argument.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
    const SPIN: Duration = Duration::from_micros(150);
    let mut histogram = vec![0u32; HISTOGRAM_US + 1]; // allocated before the loop
    let mut whole_run = vec![0u32; HISTOGRAM_US + 1];
    let mut busy = vec![0u32; HISTOGRAM_US + 1];
    let mut whole_busy = vec![0u32; HISTOGRAM_US + 1];
    let mut whole_count = 0u64;
    let mut seen_air = 0u64;
    let mut seen_commands = vec![0u64; shared.commands.len()];
    let start = Instant::now();
    let mut previous = start;
    let mut window_count = 0u64;
    let mut k: u64 = 0;
    while !stop.load(Ordering::Relaxed) && max_steps.map_or(true, |m| k < m) {
        let deadline = start + Duration::from_secs_f64(k as f64 * step_s);
        let now = Instant::now();
        if wait == WaitMode::Sleep && deadline > now + SPIN {
            std::thread::sleep(deadline - now - SPIN);
        }
        while Instant::now() < deadline {
            std::hint::spin_loop();
        }
        let woke = Instant::now();
        let lateness_us = woke.saturating_duration_since(deadline).as_micros() as u64;
        shared.worst_lateness_us.fetch_max(lateness_us, Ordering::Relaxed);
        if k > 0 {
            let period_us = (woke - previous).as_micros().min(HISTOGRAM_US as u128) as usize;
            histogram[period_us] += 1;
            whole_run[period_us] += 1;
            window_count += 1;
            whole_count += 1;
            if lateness_us as f64 > step_s * 1e6 {
                shared.overruns.fetch_add(1, Ordering::Relaxed);
            }
        }
        previous = woke;
        // Inputs that arrived during step k−1 take effect now, at step k.
        let send = |event: RtEvent| {
            if let Err(TrySendError::Full(_)) = queue.try_send(event) {
                shared.queue_drops.fetch_add(1, Ordering::Relaxed);
            }
        };
        let (sequence, airspeed, density) = shared.air.get();
        if sequence != seen_air {
            seen_air = sequence;
            fleet.apply_air_data(airspeed, density);
            send(RtEvent::AirApplied { step: k, airspeed_m_s: airspeed, density_kg_m3: density });
        }
        for (i, slot) in shared.commands.iter().enumerate() {
            let (sequence, deflection, _) = slot.get();
            if sequence != seen_commands[i] {
                seen_commands[i] = sequence;
                fleet.apply_command(i, deflection);
                send(RtEvent::CommandApplied { step: k, surface: i, deflection_rad: deflection });
            }
        }
        fleet.step(k, |sample| {
            send(RtEvent::Sample(*sample));
            if let Some(local) = &mut local {
                if local.is_listened(sample.surface) {
                    local.publish(sample.surface, crate::local::LocalSample::new(sample, crate::local::monotonic_ns()));
                }
            }
        });
        if let Some(local) = &mut local {
            shared.local_drops.store(local.drops, Ordering::Relaxed);
            // Five times a second: who is watching (no allocation, no lock).
            if k % ((0.2 / step_s).max(1.0) as u64) == 0 {
                local.refresh_listeners();
            }
        }
        let busy_us = woke.elapsed().as_micros().min(HISTOGRAM_US as u128) as usize;
        busy[busy_us] += 1;
        whole_busy[busy_us] += 1;
        k += 1;
        shared.steps.store(k, Ordering::Relaxed);
        // Percentiles once a second from the histogram (no allocation).
        if window_count >= (1.0 / step_s) as u64 {
            let (p50, p99, max) = percentiles(&histogram, window_count);
            shared.period_p50_us.store(p50, Ordering::Relaxed);
            shared.period_p99_us.store(p99, Ordering::Relaxed);
            shared.period_max_us.store(max, Ordering::Relaxed);
            let (_, p99, max) = percentiles(&busy, window_count);
            shared.busy_p99_us.store(p99, Ordering::Relaxed);
            shared.busy_max_us.store(max, Ordering::Relaxed);
            histogram.iter_mut().for_each(|n| *n = 0);
            busy.iter_mut().for_each(|n| *n = 0);
            window_count = 0;
        }
    }
    let (p50, p99, max) = percentiles(&whole_run, whole_count);
    shared.run_p50_us.store(p50, Ordering::Relaxed);
    shared.run_p99_us.store(p99, Ordering::Relaxed);
    shared.run_max_us.store(max, Ordering::Relaxed);
    let (p50, p99, max) = percentiles(&whole_busy, k);
    shared.run_busy_p50_us.store(p50, Ordering::Relaxed);
    shared.run_busy_p99_us.store(p99, Ordering::Relaxed);
    shared.run_busy_max_us.store(max, Ordering::Relaxed);
    shared.done.store(true, Ordering::Release);
}

struct Outputs {
    state: Publisher<AeroelasticState>,
    status: Publisher<FlutterStatus>,
    flag: Publisher<msgs::Bool>,
}

fn unix_ns() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos() as i64).unwrap_or(0)
}

/// Steps between periodic flutter-status messages.
pub fn status_every(settings: &NodeSettings, step_s: f64) -> u64 {
    ((1.0 / settings.status_rate_hz) / step_s).max(1.0).round() as u64
}

/// The metadata record of a recording: everything replay needs, and what a
/// reviewer wants to know (DESIGN.md, MCAP recordings).
pub fn run_metadata(config: &Config, fleet: &Fleet) -> Result<std::collections::BTreeMap<String, String>, NodeError> {
    let toml = toml::to_string(config).map_err(|e| NodeError::Config(format!("serialising the configuration: {e}")))?;
    let spec = &config.fleet;
    let model = serde_json::json!({
        "section": spec.section,
        "scaling": spec.scaling,
        "surfaces": spec.surfaces.iter().zip(fleet.surfaces()).map(|(s, f)| serde_json::json!({
            "name": s.name,
            "stiffness": s.stiffness.to_string(),
            "linear_flutter_airspeed_m_s": f.linear_flutter_airspeed_m_s(spec.scaling.reference_density_kg_m3),
        })).collect::<Vec<_>>(),
    });
    Ok(std::collections::BTreeMap::from([
        ("config".to_string(), toml),
        ("model".to_string(), model.to_string()),
        ("integrator".to_string(), format!("rk4 fixed step in matrix form (integrate::semilinear): step_s = {:e}, substeps = {}", 1.0 / spec.step_rate_hz, spec.substeps)),
        ("software_version".to_string(), format!("freeplay {}", env!("CARGO_PKG_VERSION"))),
        ("node_name".to_string(), config.node.name.clone()),
    ]))
}

/// Runs the node until `stop` is set or `duration_s` of simulated time has
/// passed. Blocks the calling thread (it is the I/O thread). With `record`
/// set, everything is recorded to MCAP (see [`crate::record`]).
pub fn run(config: Config, duration_s: Option<f64>, stop: Arc<AtomicBool>, record: bool) -> Result<RunSummary, NodeError> {
    let settings = config.node.clone();
    if settings.state_decimation == 0 || !(settings.status_rate_hz > 0.0) || !(settings.diagnostics_rate_hz > 0.0) || settings.queue_capacity == 0 {
        return Err(NodeError::Config("state_decimation, status_rate_hz, diagnostics_rate_hz and queue_capacity must be positive".into()));
    }
    let fleet = Fleet::new(config.fleet.clone())?;
    raise_open_file_limit();
    let validator: Validator = fleet.validator();
    let names: Vec<String> = fleet.surfaces().iter().map(|s| s.name.clone()).collect();
    let step_s = 1.0 / config.fleet.step_rate_hz;

    let ctx = context(&settings)?;
    let mut node = ctx
        .new_node(NodeName::new("/", &settings.name).map_err(|e| NodeError::Config(format!("node name: {e:?}")))?, NodeOptions::new().enable_rosout(true))
        .map_err(|e| NodeError::Dds(format!("creating the node: {e:?}")))?;
    let air_topic = topic(&mut node, &settings.airspeed_topic, "freeplay_msgs", "Airspeed", &best_effort_qos())?;
    let air_sub: Subscription<Airspeed> = node.create_subscription(&air_topic, None).map_err(|e| NodeError::Dds(format!("{e:?}")))?;
    let mut command_subs: Vec<Subscription<SurfaceCommand>> = Vec::new();
    let mut outputs = Vec::new();
    for name in &names {
        let t = topic(&mut node, &format!("/{name}/command"), "freeplay_msgs", "SurfaceCommand", &best_effort_qos())?;
        command_subs.push(node.create_subscription(&t, None).map_err(|e| NodeError::Dds(format!("{e:?}")))?);
        let st = topic(&mut node, &format!("/{name}/state"), "freeplay_msgs", "AeroelasticState", &best_effort_qos())?;
        let fs = topic(&mut node, &format!("/{name}/flutter_status"), "freeplay_msgs", "FlutterStatus", &latched_qos())?;
        let lf = topic(&mut node, &format!("/{name}/lco_flag"), "std_msgs", "Bool", &latched_qos())?;
        outputs.push(Outputs {
            state: node.create_publisher(&st, None).map_err(|e| NodeError::Dds(format!("{e:?}")))?,
            status: node.create_publisher(&fs, None).map_err(|e| NodeError::Dds(format!("{e:?}")))?,
            flag: node.create_publisher(&lf, None).map_err(|e| NodeError::Dds(format!("{e:?}")))?,
        });
    }
    let diag_topic = topic(&mut node, "/diagnostics", "diagnostic_msgs", "DiagnosticArray", &reliable_qos())?;
    let diagnostics: Publisher<DiagnosticArray> = node.create_publisher(&diag_topic, None).map_err(|e| NodeError::Dds(format!("{e:?}")))?;

    let shared = Arc::new(Shared { commands: names.iter().map(|_| Slot::default()).collect(), ..Default::default() });
    let (tx, rx): (SyncSender<RtEvent>, Receiver<RtEvent>) = sync_channel(settings.queue_capacity);
    let max_steps = duration_s.map(|d| (d / step_s).round() as u64);
    let start_ns = unix_ns();
    let metadata = if record { Some(run_metadata(&config, &fleet)?) } else { None };
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let local_surfaces = settings.local_samples.then(|| names.clone());
    let rt_cpu = match (settings.rt_cpu, settings.wait) {
        (Some(cpu), _) if cpu >= cpu_count() => {
            return Err(NodeError::Config(format!("rt_cpu = {cpu}, but this machine has CPUs 0 to {}", cpu_count() - 1)));
        }
        (Some(cpu), _) => Some(cpu),
        (None, WaitMode::Spin) if cpu_count() >= 2 => Some(default_rt_cpu()),
        (None, _) => None,
    };
    let rt = {
        let (shared, stop, wait) = (shared.clone(), stop.clone(), settings.wait);
        std::thread::Builder::new()
            .name("freeplay-rt".into())
            .spawn(move || rt_loop(fleet, shared, tx, step_s, max_steps, stop, local_surfaces, wait, rt_cpu, ready_tx))
            .map_err(|e| NodeError::Dds(format!("spawning the real-time thread: {e}")))?
    };
    match ready_rx.recv() {
        Ok(Ok(rt_tid)) => {
            #[cfg(target_os = "linux")]
            if let Some(cpu) = rt_cpu {
                if let Err(reason) = keep_off_cpu(cpu, rt_tid) {
                    eprintln!("freeplay: note: could not keep the other threads off CPU {cpu} ({reason})");
                }
            }
            #[cfg(not(target_os = "linux"))]
            let _ = rt_tid;
        }
        Ok(Err(e)) => {
            let _ = rt.join();
            return Err(e.into());
        }
        Err(_) => return Err(NodeError::Dds("the real-time thread ended before starting".into())),
    }
    let recorder = if let Some(metadata) = metadata {
        let run_name = if names.len() == 1 { names[0].clone() } else { settings.name.clone() };
        let info = RunInfo {
            run_name,
            surfaces: names.clone(),
            airspeed_topic: settings.airspeed_topic.clone(),
            start_unix_ns: start_ns,
            metadata,
        };
        let r = Recorder::start(config.record.clone(), info)?;
        eprintln!("freeplay: recording to {}", r.path().display());
        Some(r)
    } else {
        None
    };
    let log = |payload: Payload, publish_time: msgs::Time| {
        if let Some(r) = &recorder {
            r.record(Entry { log_time_ns: unix_ns() as u64, publish_time_ns: publish_time.to_nanos().max(0) as u64, payload });
        }
    };

    let mut accepted = 0u64;
    let mut rejected = [0u64; 6];
    let mut last_warning = [None::<Instant>; 6];
    let mut reject = |error: InputError, rejected: &mut [u64; 6]| {
        let cause = error.cause();
        rejected[cause] += 1;
        if last_warning[cause].map_or(true, |t: Instant| t.elapsed() >= Duration::from_secs(1)) {
            last_warning[cause] = Some(Instant::now());
            eprintln!("freeplay: warning: input refused ({}; {} so far): {error}", InputError::CAUSES[cause], rejected[cause]);
        }
    };
    let mut stage = OutputStage::new(names.clone(), start_ns, settings.state_decimation as u64, status_every(&settings, step_s));
    let mut last_states: Vec<&'static str> = vec!["STABLE"; names.len()];
    let mut latest: Vec<Option<Sample>> = vec![None; names.len()];
    let mut next_diagnostics = Instant::now();
    let diagnostics_period = Duration::from_secs_f64(1.0 / settings.diagnostics_rate_hz);
    loop {
        // Inputs: validate, then hand to the real-time thread.
        while let Ok(Some((msg, _info))) = air_sub.take() {
            if recorder.is_some() {
                log(Payload::Airspeed(msg.clone()), msg.header.stamp);
            }
            match validator.validate_air_data(msg.true_airspeed_m_s, msg.air_density_kg_m3) {
                Ok((airspeed, density)) => {
                    shared.air.put(airspeed, density);
                    accepted += 1;
                }
                Err(e) => reject(e, &mut rejected),
            }
        }
        for (i, sub) in command_subs.iter().enumerate() {
            while let Ok(Some((msg, _info))) = sub.take() {
                if recorder.is_some() {
                    log(Payload::Command(i, msg.clone()), msg.header.stamp);
                }
                match validator.validate_command(msg.deflection_rad) {
                    Ok(deflection) => {
                        shared.commands[i].put(deflection, 0.0);
                        accepted += 1;
                    }
                    Err(e) => reject(e, &mut rejected),
                }
            }
        }
        // Outputs.
        let mut received = 0;
        loop {
            // Polled, never blocked on: a blocked receiver turns every
            // try_send of the real-time thread into a futex wake-up (a system
            // call on the real-time path). The loop sleeps 200 µs when idle.
            let sample = match rx.try_recv() {
                Ok(RtEvent::Sample(s)) => s,
                Ok(RtEvent::AirApplied { step, airspeed_m_s, density_kg_m3 }) => {
                    let header = Header { stamp: stamp(start_ns, step as f64 * step_s), frame_id: String::new() };
                    let t = header.stamp;
                    log(Payload::Applied(InputEvent { header, step, kind: InputEvent::AIR_DATA, true_airspeed_m_s: airspeed_m_s, air_density_kg_m3: density_kg_m3, deflection_rad: 0.0 }), t);
                    continue;
                }
                Ok(RtEvent::CommandApplied { step, surface, deflection_rad }) => {
                    let header = Header { stamp: stamp(start_ns, step as f64 * step_s), frame_id: names[surface].clone() };
                    let t = header.stamp;
                    log(Payload::Applied(InputEvent { header, step, kind: InputEvent::COMMAND, true_airspeed_m_s: 0.0, air_density_kg_m3: 0.0, deflection_rad }), t);
                    continue;
                }
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => break,
            };
            received += 1;
            let i = sample.surface;
            let out = stage.on_sample(&sample);
            if out.changed {
                println!("{}", stage.status_line(&sample));
            }
            if let Some(state) = out.state {
                let t = state.header.stamp;
                if recorder.is_some() {
                    log(Payload::State(i, state.clone()), t);
                }
                if let Err(e) = outputs[i].state.publish(state) {
                    eprintln!("freeplay: warning: publishing state: {e:?}");
                }
            }
            if let Some(status) = out.status {
                last_states[i] = sample.status.state.name();
                let t = status.header.stamp;
                if recorder.is_some() {
                    log(Payload::Status(i, status.clone()), t);
                }
                if let Err(e) = outputs[i].status.publish(status) {
                    eprintln!("freeplay: warning: publishing flutter status: {e:?}");
                }
                if let Some(flag) = out.flag {
                    log(Payload::Flag(i, flag), t);
                    if let Err(e) = outputs[i].flag.publish(flag) {
                        eprintln!("freeplay: warning: publishing the LCO flag: {e:?}");
                    }
                }
            }
            latest[i] = Some(sample);
            if received > 4096 {
                break;
            }
        }
        if Instant::now() >= next_diagnostics {
            next_diagnostics += diagnostics_period;
            let load = |a: &AtomicU64| a.load(Ordering::Relaxed).to_string();
            let rejected_total: u64 = rejected.iter().sum();
            let status = names
                .iter()
                .enumerate()
                .map(|(i, name)| {
                    let mut values = vec![
                        KeyValue { key: "steps".into(), value: load(&shared.steps) },
                        KeyValue { key: "overruns".into(), value: load(&shared.overruns) },
                        KeyValue { key: "worst_lateness_us".into(), value: load(&shared.worst_lateness_us) },
                        KeyValue { key: "period_p50_us".into(), value: load(&shared.period_p50_us) },
                        KeyValue { key: "period_p99_us".into(), value: load(&shared.period_p99_us) },
                        KeyValue { key: "period_max_us".into(), value: load(&shared.period_max_us) },
                        KeyValue { key: "busy_p99_us".into(), value: load(&shared.busy_p99_us) },
                        KeyValue { key: "busy_max_us".into(), value: load(&shared.busy_max_us) },
                        KeyValue { key: "inputs_accepted".into(), value: accepted.to_string() },
                        KeyValue { key: "inputs_rejected".into(), value: rejected_total.to_string() },
                        KeyValue { key: "queue_drops".into(), value: load(&shared.queue_drops) },
                        KeyValue { key: "record_drops".into(), value: recorder.as_ref().map_or(0, |r| r.drops()).to_string() },
                        KeyValue { key: "local_drops".into(), value: load(&shared.local_drops) },
                    ];
                    for (cause, n) in InputError::CAUSES.iter().zip(rejected) {
                        values.push(KeyValue { key: format!("rejected_{cause}"), value: n.to_string() });
                    }
                    if let Some(s) = &latest[i] {
                        values.push(KeyValue { key: "state".into(), value: s.status.state.name().into() });
                        values.push(KeyValue { key: "resets".into(), value: s.resets.to_string() });
                    }
                    let level = if rejected_total > 0 || shared.queue_drops.load(Ordering::Relaxed) > 0 { 1 } else { 0 };
                    DiagnosticStatus { level, name: format!("{}: {name}", settings.name), message: last_states[i].to_string(), hardware_id: name.clone(), values }
                })
                .collect();
            let array = DiagnosticArray { header: Header { stamp: msgs::Time::from_nanos(unix_ns()), frame_id: String::new() }, status };
            if recorder.is_some() {
                log(Payload::Diagnostics(array.clone()), array.header.stamp);
            }
            if let Err(e) = diagnostics.publish(array) {
                eprintln!("freeplay: warning: publishing diagnostics: {e:?}");
            }
        }
        if shared.done.load(Ordering::Acquire) && received == 0 {
            break;
        }
        if received == 0 {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    rt.join().map_err(|_| NodeError::Dds("the real-time thread panicked".into()))?;
    // Finish the file (summary, index) and report its error, if any.
    let recording = recorder.map(|r| r.finish()).transpose()?;
    Ok(RunSummary {
        steps: shared.steps.load(Ordering::Relaxed),
        overruns: shared.overruns.load(Ordering::Relaxed),
        period_p50_us: shared.run_p50_us.load(Ordering::Relaxed),
        period_p99_us: shared.run_p99_us.load(Ordering::Relaxed),
        period_max_us: shared.run_max_us.load(Ordering::Relaxed),
        worst_lateness_us: shared.worst_lateness_us.load(Ordering::Relaxed),
        busy_p50_us: shared.run_busy_p50_us.load(Ordering::Relaxed),
        busy_p99_us: shared.run_busy_p99_us.load(Ordering::Relaxed),
        busy_max_us: shared.run_busy_max_us.load(Ordering::Relaxed),
        queue_drops: shared.queue_drops.load(Ordering::Relaxed),
        inputs_accepted: accepted,
        inputs_rejected: rejected.iter().sum(),
        final_states: names.into_iter().zip(last_states).collect(),
        cpu_s: process_cpu_s(),
        recording,
    })
}
