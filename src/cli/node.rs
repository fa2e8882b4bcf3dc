//! `freeplay run` (the node) and `freeplay drive` (the flight-test driver).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Args;

use super::UsageError;
use freeplay::config::{NodeSettings, RealTimeFactor};
use freeplay::excitation::{Excitation, LatchedSchedule};
use freeplay::msgs::{Airspeed, Clock, Header, SurfaceCommand, Time};
use freeplay::config::Rmw;
use freeplay::node::dds;
use freeplay::node::rmw_zenoh::{ZenohNode, ZenohPublisher};
use std::sync::mpsc::Receiver;
use freeplay::topics::{Qos, Role, TopicTable, CLOCK_TOPIC};

/// SIGINT/SIGTERM set the returned flag (signal-hook's async-signal-safe
/// handler stores to it directly); the node and the tools poll it.
pub fn stop_flag() -> Arc<AtomicBool> {
    stop_flag_with(true)
}

/// The stop flag; with `second_exits`, a second signal exits at once (not
/// for the terminal UI, which must restore the terminal on its way out).
pub fn stop_flag_with(second_exits: bool) -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // A second signal while the first's orderly stop is under way (a
        // slow disk flushing the recording) exits at once, with 128 + the
        // signal as a shell reports it. The recording is then left as a
        // crash leaves it: readable up to its last complete chunk (closed
        // every 0.5 s). The conditional exit is registered first, so the
        // first signal only sets the flag.
        if second_exits {
            if let Err(e) = signal_hook::flag::register_conditional_shutdown(signal, 128 + signal, stop.clone()) {
                eprintln!("freeplay: warning: cannot handle a second signal {signal} ({e})");
            }
        }
        if let Err(e) = signal_hook::flag::register(signal, stop.clone()) {
            eprintln!("freeplay: warning: cannot handle signal {signal} ({e}); stop with SIGKILL");
        }
    }
    stop
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// TOML configuration (see launch-scripts/freeplay.toml); default: the
    /// built-in stabilator with a 0.3° free play.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Stop after this much simulated time, seconds (default: until SIGINT/SIGTERM).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Step this many times faster than the wall clock (0.5 is slow
    /// motion), or `max`: as fast as the host allows. Any factor but 1
    /// turns simulated time on. Overrides `[node] real_time_factor`.
    #[arg(long, value_name = "F|max")]
    pub real_time_factor: Option<RealTimeFactor>,
    /// Simulated time even at factor 1: `/clock` (rosgraph_msgs/Clock, every
    /// 1/`[node] clock_rate_hz` s of it) and every stamp in it; the
    /// recording's log times stay the host's. Drivers with `use_sim_time`
    /// (`freeplay drive`) follow `/clock`.
    #[arg(long)]
    pub sim_time: bool,
    /// Take the first step when the first valid airspeed arrives (not at
    /// once): the driver sets the start. Needs simulated time (`--sim-time`
    /// or a factor other than 1). Also `[node] start_on_input`.
    #[arg(long)]
    pub start_on_input: bool,
    /// Record to MCAP in this directory (default: `[record] dir` of the config, `recordings/`).
    #[arg(long, value_name = "DIR", conflicts_with = "no_record")]
    pub record_dir: Option<PathBuf>,
    /// Do not record.
    #[arg(long)]
    pub no_record: bool,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Write the run's summary (steps, overruns, period percentiles, …) as JSON here.
    #[arg(long, value_name = "FILE")]
    pub summary_json: Option<PathBuf>,
}

pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let mut config = super::load_config(args.config.as_deref())?;
    if args.print_config {
        print!("{}", toml::to_string(&config)?);
        return Ok(());
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(UsageError("--duration must be positive".into()).into());
        }
    }
    if let Some(dir) = &args.record_dir {
        config.record.dir = dir.clone();
    }
    if let Some(factor) = args.real_time_factor {
        config.node.real_time_factor = factor;
    }
    config.node.sim_time |= args.sim_time;
    config.node.start_on_input |= args.start_on_input;
    // Refused before the banner, which would say the node is stepping.
    config.validate().map_err(|e| UsageError(e.to_string()))?;
    let stop = stop_flag();
    let surfaces = config.fleet.surface_names();
    let listed = if surfaces.len() > 5 { format!("{}, … ({} more)", surfaces[..5].join(", "), surfaces.len() - 5) } else { surfaces.join(", ") };
    let pace = match config.node.real_time_factor {
        f if f.is_real_time() && config.node.sim_time() => " (simulated time on /clock, real-time pace)".to_string(),
        f if f.is_real_time() => String::new(),
        RealTimeFactor::Max => " (simulated time on /clock, as fast as the host allows)".to_string(),
        f => format!(" (simulated time on /clock, {f}x real time)"),
    };
    eprintln!("freeplay: node `{}` stepping {} surface(s) at {} Hz{pace}: {listed}", config.node.name, surfaces.len(), config.fleet.step_rate_hz);
    let summary = freeplay::node::run(config, args.duration, stop, !args.no_record).map_err(|e| match e {
        freeplay::node::NodeError::Config(e) => anyhow::Error::from(UsageError(e.to_string())),
        other => anyhow::Error::from(other),
    })?;
    eprintln!(
        "freeplay: stopped after {} steps: {} overruns, {} queue drops, {} inputs accepted, {} rejected; final states: {}",
        summary.steps, summary.overruns, summary.queue_drops, summary.inputs_accepted, summary.inputs_rejected,
        final_states_line(&summary.final_states)
    );
    eprintln!(
        "freeplay: step period p50 {} µs, p99 {} µs, max {} µs; worst lateness {} µs; work per step p50 {} µs, p99 {} µs, max {} µs",
        summary.period_p50_us, summary.period_p99_us, summary.period_max_us, summary.worst_lateness_us,
        summary.busy_p50_us, summary.busy_p99_us, summary.busy_max_us
    );
    if let Some(report) = &summary.recording {
        for file in &report.files {
            eprintln!("freeplay: recorded {}", file.display());
        }
        eprintln!(
            "freeplay: recording: {} messages, {:.2} MB{}; check it with `freeplay replay --check {}`",
            report.messages,
            report.bytes as f64 / 1e6,
            match (&report.stopped, report.drops) {
                (Some(_), n) => format!(", STOPPED early ({n} messages unrecorded after it)"),
                (None, 0) => String::new(),
                (None, n) => format!(", {n} DROPPED (queue full)"),
            },
            report.files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(" ")
        );
    }
    if let Some(path) = &args.summary_json {
        std::fs::write(path, serde_json::to_string_pretty(&summary)?).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(why) = summary.recording.as_ref().and_then(|r| r.stopped.as_ref()) {
        anyhow::bail!("the recorder stopped during the run ({why}); the node stepped on, and the recording ends there, sealed");
    }
    Ok(())
}

/// One segment of an airspeed profile.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Segment {
    Hold { airspeed_m_s: f64, seconds: f64 },
    Ramp { from_m_s: f64, to_m_s: f64, rate_m_s2: f64 },
}

impl Segment {
    fn seconds(&self) -> f64 {
        match *self {
            Segment::Hold { seconds, .. } => seconds,
            Segment::Ramp { from_m_s, to_m_s, rate_m_s2 } => (to_m_s - from_m_s).abs() / rate_m_s2,
        }
    }
    fn at(&self, t: f64) -> f64 {
        match *self {
            Segment::Hold { airspeed_m_s, .. } => airspeed_m_s,
            Segment::Ramp { from_m_s, to_m_s, rate_m_s2 } => from_m_s + (to_m_s - from_m_s).signum() * rate_m_s2 * t.min(self.seconds()),
        }
    }
}

fn parse_profile(text: &str) -> Result<Vec<Segment>, UsageError> {
    text.split(',')
        .map(|part| {
            let fields: Vec<&str> = part.trim().split(':').collect();
            let numbers: Vec<f64> = fields[1..].iter().map(|f| f.parse::<f64>()).collect::<Result<_, _>>()
                .map_err(|_| UsageError(format!("`{part}`: expected numbers")))?;
            let segment = match (fields[0], numbers.as_slice()) {
                ("hold", [u, s]) => Segment::Hold { airspeed_m_s: *u, seconds: *s },
                ("ramp", [a, b, r]) => Segment::Ramp { from_m_s: *a, to_m_s: *b, rate_m_s2: *r },
                _ => return Err(UsageError(format!("`{part}`: use hold:AIRSPEED_M_S:SECONDS or ramp:FROM_M_S:TO_M_S:RATE_M_S2"))),
            };
            if !(segment.seconds().is_finite() && segment.seconds() >= 0.0) || numbers.iter().any(|v| !v.is_finite() || *v < 0.0) {
                return Err(UsageError(format!("`{part}`: numbers must be finite and >= 0, rates > 0")));
            }
            Ok(segment)
        })
        .collect()
}

#[derive(Debug, Args)]
pub struct DriveArgs {
    /// Airspeed profile: segments hold:U:SECONDS and ramp:FROM:TO:RATE (m/s, m/s²), comma separated.
    #[arg(long, default_value = "hold:30:5,ramp:30:100:1,hold:100:10")]
    pub profile: String,
    /// Command excitations on --surface (repeatable, summed): step:T_S:DEG,
    /// pulse:T_S:WIDTH_S:DEG (a stick rap) or chirp:T0_S:T1_S:F0_HZ:F1_HZ:AMP_DEG;
    /// seconds from the start of the profile, degrees.
    #[arg(long = "command")]
    pub commands: Vec<String>,
    /// Surface the commands go to.
    #[arg(long, default_value = "stabilator")]
    pub surface: String,
    /// Publication rate, Hz.
    #[arg(long, default_value_t = 50.0)]
    pub rate: f64,
    /// Air density to send (0 = the node's configured one).
    #[arg(long, default_value_t = 0.0)]
    pub density: f64,
    /// Discovery range: localhost (default) or subnet.
    #[arg(long, default_value = "localhost")]
    pub discovery_range: String,
    /// Whose time the profile runs on (the `use_sim_time` convention).
    /// `auto`: the wall clock until a `/clock` message arrives, then
    /// simulated time from where the profile had got to. `true`: profile
    /// time is simulated time (freeplay's starts at 0 with the node's first
    /// step; a clock on the Unix epoch counts from its first tick); until
    /// the first `/clock` the profile's first values go out, which starts a
    /// node run with `--start-on-input`. `false`: the wall clock.
    #[arg(long, value_name = "auto|true|false", default_value = "auto")]
    pub use_sim_time: SimTimeUse,
}

/// `freeplay drive --use-sim-time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SimTimeUse {
    Auto,
    True,
    False,
}

/// A `/clock` past a day is on the Unix epoch (a bag's), not a simulation's.
const EPOCH_CLOCK_NS: i64 = 86_400 * 1_000_000_000;

/// How long the driver waits for a `/clock` that has stopped before it
/// takes the node for gone.
const CLOCK_GONE: Duration = Duration::from_secs(3);

/// The driver's time base: the wall clock, or simulated time from `/clock`.
struct ProfileClock {
    wall_start: Instant,
    /// Simulated time at which the profile was at `at_s` (once `/clock` is followed).
    sim: Option<(i64, f64)>,
    latest_ns: Option<i64>,
    last_tick: Instant,
    mode: SimTimeUse,
}

impl ProfileClock {
    /// Profile time now, s; None while `--use-sim-time true` waits for its first `/clock`.
    fn now_s(&mut self, tick_ns: Option<i64>) -> Option<f64> {
        if let Some(ns) = tick_ns {
            self.latest_ns = Some(ns);
            self.last_tick = Instant::now();
        }
        let wall_s = self.wall_start.elapsed().as_secs_f64();
        match (self.sim, self.latest_ns) {
            (Some((origin_ns, at_s)), Some(now_ns)) => Some(at_s + (now_ns - origin_ns) as f64 * 1e-9),
            (None, Some(now_ns)) => {
                // The first /clock: from here on the profile runs on it.
                // `true`: profile time is simulated time (freeplay's starts
                // at 0 with the first step, so a driver that met the clock
                // late still flies each segment at its time), or, for a
                // clock on the Unix epoch (rosbag2's), time since the first
                // tick. `auto`: it goes on from where the wall clock had got.
                let at_s = match self.mode {
                    SimTimeUse::True if now_ns < EPOCH_CLOCK_NS => now_ns as f64 * 1e-9,
                    SimTimeUse::True => 0.0,
                    _ => wall_s,
                };
                self.sim = Some((now_ns, at_s));
                eprintln!("freeplay drive: following /clock (simulated time) from profile t = {at_s:.2} s");
                Some(at_s)
            }
            (_, None) if self.mode == SimTimeUse::True => None,
            (_, None) => Some(wall_s),
        }
    }

    /// Whether the followed clock has stopped (the node ended).
    fn stalled(&self) -> bool {
        self.sim.is_some() && self.last_tick.elapsed() > CLOCK_GONE
    }
}

pub fn drive(args: &DriveArgs) -> anyhow::Result<()> {
    let profile = parse_profile(&args.profile)?;
    let excitations: Vec<Excitation> = args.commands.iter().map(|c| c.parse::<Excitation>()).collect::<Result<_, _>>().map_err(|e| UsageError(format!("--command {e}")))?;
    if !(args.rate > 0.0 && args.rate <= 10_000.0) {
        return Err(UsageError("--rate must be in (0, 10000]".into()).into());
    }
    let settings = NodeSettings { name: "freeplay_drive".into(), discovery_range: args.discovery_range.clone(), ..NodeSettings::default() };
    settings.validate().map_err(|e| UsageError(format!("--discovery-range: {e}")))?;
    // The node's own topic table, for the one surface driven.
    let table = settings.topics(std::slice::from_ref(&args.surface));
    let mut link = DriveLink::new(&settings, &table, args.use_sim_time != SimTimeUse::False)?;
    let total: f64 = profile.iter().map(|s| s.seconds()).sum();
    let stop = stop_flag();
    eprintln!("freeplay drive: {} s profile at {} Hz{}", total, args.rate, if excitations.is_empty() { String::new() } else { format!(", {} excitation(s) on {}", excitations.len(), args.surface) });
    if args.use_sim_time == SimTimeUse::True {
        eprintln!("freeplay drive: waiting for /clock (sending the profile's first values meanwhile)");
    }
    // Simulated time may run ahead of this process between two samples: a
    // rap it jumps past goes out late rather than not at all.
    let mut commands = LatchedSchedule::new(excitations);
    let mut time = ProfileClock { wall_start: Instant::now(), sim: None, latest_ns: None, last_tick: Instant::now(), mode: args.use_sim_time };
    // Messages go out at profile times k / rate; the loop polls the time
    // base (a fraction of a period on the wall clock; simulated time may
    // run faster, so it polls at least every half millisecond).
    let period = Duration::from_secs_f64(1.0 / args.rate);
    let poll = period.min(Duration::from_micros(500));
    let mut k = 0u64;
    let mut last_print = -1.0;
    let mut next_hold = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        let t = match time.now_s(link.latest_clock_ns()) {
            Some(t) => t,
            None => {
                // Waiting for /clock: the first values, at the rate, on the wall clock.
                if Instant::now() >= next_hold {
                    next_hold += period;
                    send(&mut link, &profile, &mut commands, args.density, 0.0, None);
                }
                std::thread::sleep(poll);
                continue;
            }
        };
        if time.stalled() {
            eprintln!("freeplay drive: /clock stopped at profile t = {t:.2} s (the node ended?); stopping");
            break;
        }
        if t > total {
            break;
        }
        let due = k as f64 / args.rate;
        if t + 1e-9 >= due {
            let stamp = time.latest_ns.filter(|_| time.sim.is_some());
            let airspeed = send(&mut link, &profile, &mut commands, args.density, due, stamp);
            if due - last_print >= 5.0 {
                last_print = due;
                eprintln!("freeplay drive: t = {due:6.1} s  airspeed {airspeed:6.2} m/s");
            }
            // A time base that jumped (simulated time far faster than the
            // rate) sends the current values once, not every missed one.
            k = ((t * args.rate).floor() as u64 + 1).max(k + 1);
            continue;
        }
        match time.sim {
            Some(_) => std::thread::sleep(poll),
            None => {
                let deadline = time.wall_start + Duration::from_secs_f64(due);
                if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait.min(poll.max(Duration::from_millis(5))));
                }
            }
        }
    }
    Ok(())
}

/// Where the driver's messages go: DDS (ros2-client), or Zenoh in
/// rmw_zenoh's conventions (`RMW_IMPLEMENTATION=rmw_zenoh_cpp`, the router
/// at `tcp/localhost:7447` or as `ZENOH_CONFIG_OVERRIDE` says).
// One per process, never moved about: the size of its variants is no cost.
#[allow(clippy::large_enum_variant)]
enum DriveLink {
    Dds {
        // The participant and node outlive their endpoints.
        _ctx: ros2_client::Context,
        _node: ros2_client::Node,
        air: ros2_client::Publisher<Airspeed>,
        command: ros2_client::Publisher<SurfaceCommand>,
        clock: Option<ros2_client::Subscription<Clock>>,
    },
    Zenoh {
        _node: ZenohNode,
        air: ZenohPublisher,
        command: ZenohPublisher,
        /// `/clock`'s subscriber and the payloads it hands over.
        clock: Option<(zenoh::pubsub::Subscriber<()>, Receiver<Vec<u8>>)>,
    },
}

impl DriveLink {
    fn new(settings: &NodeSettings, table: &TopicTable, follow_clock: bool) -> anyhow::Result<Self> {
        Ok(match settings.rmw() {
            Rmw::Dds => {
                let ctx = dds::context(settings)?;
                let mut node = dds::node(&ctx, &settings.name, false)?;
                let air = dds::publisher::<Airspeed>(&ctx, &mut node, table.spec(Role::AirData))?;
                let command = dds::publisher::<SurfaceCommand>(&ctx, &mut node, table.spec(Role::Command(0)))?;
                let clock = if follow_clock { Some(dds::subscription_named::<Clock>(&mut node, CLOCK_TOPIC, "rosgraph_msgs", "Clock", Qos::Clock)?) } else { None };
                DriveLink::Dds { _ctx: ctx, _node: node, air, command, clock }
            }
            Rmw::Zenoh => {
                eprintln!("freeplay drive: middleware Zenoh (rmw_zenoh conventions)");
                let mut node = ZenohNode::open(settings, dds::domain_id(settings))?;
                let spec = |role| table.spec(role);
                let air = node.publisher(&spec(Role::AirData).topic, spec(Role::AirData).type_name, spec(Role::AirData).qos)?;
                let command = node.publisher(&spec(Role::Command(0)).topic, spec(Role::Command(0)).type_name, spec(Role::Command(0)).qos)?;
                let clock = match follow_clock {
                    true => {
                        // Only the newest tick matters: a small queue, the rest dropped.
                        let (tx, rx) = std::sync::mpsc::sync_channel(64);
                        Some((node.subscriber(CLOCK_TOPIC, "rosgraph_msgs/msg/Clock", Qos::Clock, move |p| drop(tx.try_send(p)))?, rx))
                    }
                    false => None,
                };
                DriveLink::Zenoh { _node: node, air, command, clock }
            }
        })
    }

    fn publish_air(&mut self, m: Airspeed) -> Result<(), String> {
        match self {
            DriveLink::Dds { air, .. } => air.publish(m).map_err(|e| e.to_string()),
            DriveLink::Zenoh { air, .. } => air.publish(&m),
        }
    }

    fn publish_command(&mut self, m: SurfaceCommand) -> Result<(), String> {
        match self {
            DriveLink::Dds { command, .. } => command.publish(m).map_err(|e| e.to_string()),
            DriveLink::Zenoh { command, .. } => command.publish(&m),
        }
    }

    /// The newest `/clock` tick that arrived since the last call, ns.
    fn latest_clock_ns(&mut self) -> Option<i64> {
        let mut latest = None;
        match self {
            DriveLink::Dds { clock: Some(sub), .. } => {
                while let Ok(Some((m, _))) = sub.take() {
                    latest = Some(m.clock.to_nanos());
                }
            }
            DriveLink::Zenoh { clock: Some((_, rx)), .. } => {
                while let Ok(payload) = rx.try_recv() {
                    if let Some(m) = freeplay::record::format::decode::<Clock>(&payload) {
                        latest = Some(m.clock.to_nanos());
                    }
                }
            }
            _ => {}
        }
        latest
    }
}

/// Sends the profile's airspeed (and the summed excitations, if any) at
/// profile time `t`, stamped with simulated time when following `/clock`,
/// else the host's time. Returns the airspeed sent.
fn send(
    link: &mut DriveLink,
    profile: &[Segment],
    commands: &mut LatchedSchedule,
    density: f64,
    t: f64,
    sim_stamp_ns: Option<i64>,
) -> f64 {
    let (mut offset, mut airspeed) = (0.0, 0.0);
    for s in profile {
        if t <= offset + s.seconds() {
            airspeed = s.at(t - offset);
            break;
        }
        offset += s.seconds();
        airspeed = s.at(s.seconds());
    }
    let now_ns = sim_stamp_ns.unwrap_or_else(freeplay::node::io::unix_now_ns);
    let header = Header { stamp: Time::from_nanos(now_ns), frame_id: "air_data".into() };
    if let Err(e) = link.publish_air(Airspeed { header: header.clone(), true_airspeed_m_s: airspeed, air_density_kg_m3: density }) {
        eprintln!("freeplay drive: warning: {e}");
    }
    if !commands.is_empty() {
        let deflection = commands.deflection_rad(t);
        if let Err(e) = link.publish_command(SurfaceCommand { header, deflection_rad: deflection }) {
            eprintln!("freeplay drive: warning: {e}");
        }
    }
    airspeed
}

/// "stabilator STABLE" for a few surfaces; counts per state, with the
/// flagged surfaces named (at most ten), for a fleet.
fn final_states_line(states: &[(String, &'static str)]) -> String {
    if states.len() <= 5 {
        return states.iter().map(|(n, s)| format!("{n} {s}")).collect::<Vec<_>>().join(", ");
    }
    let mut counts: Vec<(&str, usize)> = Vec::new();
    for (_, s) in states {
        match counts.iter_mut().find(|(state, _)| state == s) {
            Some((_, n)) => *n += 1,
            None => counts.push((s, 1)),
        }
    }
    let mut line = counts.iter().map(|(s, n)| format!("{n} {s}")).collect::<Vec<_>>().join(", ");
    let flagged: Vec<&str> = states.iter().filter(|(_, s)| *s != "STABLE").map(|(n, _)| n.as_str()).collect();
    if !flagged.is_empty() {
        let shown = flagged.iter().take(10).copied().collect::<Vec<_>>().join(", ");
        let more = if flagged.len() > 10 { format!(", … ({} more)", flagged.len() - 10) } else { String::new() };
        line.push_str(&format!(" (not STABLE: {shown}{more})"));
    }
    line
}
