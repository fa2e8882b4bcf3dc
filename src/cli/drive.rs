//! `freeplay drive`: the flight-test driver. It publishes an airspeed
//! profile (holds, ramps) and command excitations (steps, raps, chirps)
//! over DDS or Zenoh, on the wall clock or on the node's simulated time, and
//! flies turbulence segments by setting the node's `turbulence.*`
//! parameters at their times (the node makes the gust itself, seeded and
//! recorded, so the run replays bit for bit).

use std::sync::atomic::Ordering;
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

use clap::Args;

use super::node::stop_flag;
use super::UsageError;
use freeplay::config::{NodeSettings, Rmw};
use freeplay::excitation::{Excitation, LatchedSchedule};
use freeplay::msgs::{Airspeed, Clock, Header, SurfaceCommand, Time};
use freeplay::node::dds;
use freeplay::node::rmw_zenoh::{ZenohNode, ZenohPublisher};
use freeplay::topics::{Qos, Role, TopicTable, CLOCK_TOPIC};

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

/// A change of the node's turbulence at a profile time: σ_w (on), or off.
#[derive(Debug, Clone, Copy, PartialEq)]
struct TurbulenceEvent {
    at_s: f64,
    sigma_w_m_s: Option<f64>,
}

const PROFILE_SYNTAX: &str = "hold:AIRSPEED_M_S:SECONDS, ramp:FROM_M_S:TO_M_S:RATE_M_S2, turb:LEVEL[:SECONDS] (LEVEL light | moderate | severe | off | SIGMA_W m/s)";

/// The airspeed segments of a profile, and its turbulence changes: a
/// `turb:` item takes no time of its own; it changes the turbulence from
/// where it stands in the profile (for SECONDS, then off, if given).
fn parse_profile(text: &str) -> Result<(Vec<Segment>, Vec<TurbulenceEvent>), UsageError> {
    let (mut segments, mut events) = (Vec::new(), Vec::new());
    let mut at_s = 0.0;
    for part in text.split(',') {
        let fields: Vec<&str> = part.trim().split(':').collect();
        if fields[0] == "turb" {
            let level = fields.get(1).copied().unwrap_or("");
            let sigma_w_m_s = match level {
                "off" => None,
                l => Some(match freeplay::excitation::turbulence::Intensity::from_name(l) {
                    Some(i) => i.sigma_w_m_s(),
                    None => l.parse::<f64>().ok().filter(|v| freeplay::excitation::turbulence::check_sigma_w(*v).is_ok()).ok_or_else(|| {
                        UsageError(format!("`{part}`: LEVEL is light, moderate, severe, off or σ_w in m/s from 0 to 30 (use {PROFILE_SYNTAX})"))
                    })?,
                }),
            };
            events.push(TurbulenceEvent { at_s, sigma_w_m_s });
            match fields.get(2) {
                None => {}
                Some(_) if sigma_w_m_s.is_none() => return Err(UsageError(format!("`{part}`: turb:off takes no duration"))),
                Some(d) => {
                    let seconds = d.parse::<f64>().ok().filter(|v| v.is_finite() && *v > 0.0).ok_or_else(|| UsageError(format!("`{part}`: SECONDS must be a number > 0")))?;
                    events.push(TurbulenceEvent { at_s: at_s + seconds, sigma_w_m_s: None });
                }
            }
            if fields.len() > 3 {
                return Err(UsageError(format!("`{part}`: too many fields (use {PROFILE_SYNTAX})")));
            }
            continue;
        }
        let numbers: Vec<f64> = fields[1..].iter().map(|f| f.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| UsageError(format!("`{part}`: expected numbers (use {PROFILE_SYNTAX})")))?;
        let segment = match (fields[0], numbers.as_slice()) {
            ("hold", [u, s]) => Segment::Hold { airspeed_m_s: *u, seconds: *s },
            ("ramp", [a, b, r]) => Segment::Ramp { from_m_s: *a, to_m_s: *b, rate_m_s2: *r },
            _ => return Err(UsageError(format!("`{part}`: use {PROFILE_SYNTAX}"))),
        };
        if !(segment.seconds().is_finite() && segment.seconds() >= 0.0) || numbers.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(UsageError(format!("`{part}`: numbers must be finite and >= 0, rates > 0")));
        }
        at_s += segment.seconds();
        segments.push(segment);
    }
    if segments.is_empty() {
        return Err(UsageError(format!("the profile has no airspeed segment (use {PROFILE_SYNTAX})")));
    }
    events.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    Ok((segments, events))
}

#[derive(Debug, Args)]
pub struct DriveArgs {
    /// Airspeed profile: segments hold:U:SECONDS and ramp:FROM:TO:RATE (m/s,
    /// m/s²), comma separated, with turbulence changes among them:
    /// turb:LEVEL[:SECONDS] (LEVEL light | moderate | severe | off | σ_w m/s)
    /// turns the node's turbulence on at that point of the profile (for
    /// SECONDS, then off), by setting its turbulence.* parameters; e.g.
    /// hold:40:5,turb:moderate,ramp:40:80:1,turb:off,hold:80:5 is an accel run
    /// through moderate turbulence.
    #[arg(long, default_value = "hold:30:5,ramp:30:100:1,hold:100:10")]
    pub profile: String,
    /// The node whose turbulence parameters the profile's turb: items set.
    #[arg(long, default_value = "freeplay")]
    pub node: String,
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
    let (profile, turbulence) = parse_profile(&args.profile)?;
    let excitations: Vec<Excitation> = args.commands.iter().map(|c| c.parse::<Excitation>()).collect::<Result<_, _>>().map_err(|e| UsageError(format!("--command {e}")))?;
    if !(args.rate > 0.0 && args.rate <= 10_000.0) {
        return Err(UsageError("--rate must be in (0, 10000]".into()).into());
    }
    let settings = NodeSettings { name: "freeplay_drive".into(), discovery_range: args.discovery_range.clone(), ..NodeSettings::default() };
    settings.validate().map_err(|e| UsageError(format!("--discovery-range: {e}")))?;
    // The node's own topic table, for the one surface driven.
    let table = settings.topics(std::slice::from_ref(&args.surface));
    let mut link = DriveLink::new(&settings, &table, args.use_sim_time != SimTimeUse::False, (!turbulence.is_empty()).then_some(args.node.as_str()))?;
    let mut turbulence = TurbulenceSchedule { events: turbulence, next: 0, in_flight: None };
    let total: f64 = profile.iter().map(|s| s.seconds()).sum();
    if let Some(late) = turbulence.events.iter().find(|e| e.at_s > total + 1e-9) {
        eprintln!("freeplay drive: note: a turbulence change at t = {:.1} s lies past the profile's end ({total:.1} s) and is not sent: the node keeps the turbulence it has then", late.at_s);
    }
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
        turbulence.poll(&mut link, t)?;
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
    // A change the profile ends with (turb:off) must still reach the node.
    turbulence.finish(&mut link, total)?;
    Ok(())
}

/// The profile's turbulence changes, sent one at a time as SetParameters
/// requests (`turbulence.sigma_w_m_s` and `turbulence.enabled` together),
/// each resent until the node answers: a request sent before discovery
/// has matched the node's service is lost, and setting twice is harmless.
struct TurbulenceSchedule {
    events: Vec<TurbulenceEvent>,
    next: usize,
    /// The event under way: its index, when last sent, and tries so far.
    in_flight: Option<(usize, Instant, u32)>,
}

/// A request not answered this long is sent again.
const RESEND: Duration = Duration::from_millis(500);
/// Tries before the driver gives up (20 s: discovery takes a second or two).
const TRIES: u32 = 40;

impl TurbulenceSchedule {
    /// Sends what is due at profile time `t`, takes answers, resends.
    fn poll(&mut self, link: &mut DriveLink, t: f64) -> anyhow::Result<()> {
        if let Some((i, sent, tries)) = self.in_flight {
            match link.parameter_reply()? {
                Some(Ok(())) => {
                    let e = self.events[i];
                    match e.sigma_w_m_s {
                        Some(sigma) => eprintln!("freeplay drive: t = {t:6.1} s  turbulence on, σ_w {sigma:.2} m/s"),
                        None => eprintln!("freeplay drive: t = {t:6.1} s  turbulence off"),
                    }
                    self.in_flight = None;
                }
                Some(Err(reason)) => anyhow::bail!("the node refused the turbulence change at profile t = {:.1} s: {reason}", self.events[i].at_s),
                None if sent.elapsed() >= RESEND => {
                    if tries >= TRIES {
                        anyhow::bail!("the node's parameter service (/{}/set_parameters) did not answer the turbulence change at profile t = {:.1} s in {} s", link.node_name(), self.events[i].at_s, (RESEND * TRIES).as_secs());
                    }
                    link.set_turbulence(self.events[i].sigma_w_m_s)?;
                    self.in_flight = Some((i, Instant::now(), tries + 1));
                }
                None => {}
            }
            return Ok(());
        }
        if self.next < self.events.len() && self.events[self.next].at_s <= t {
            // Several due at once (a jump of simulated time): the latest wins.
            while self.next + 1 < self.events.len() && self.events[self.next + 1].at_s <= t {
                self.next += 1;
            }
            link.set_turbulence(self.events[self.next].sigma_w_m_s)?;
            self.in_flight = Some((self.next, Instant::now(), 1));
            self.next += 1;
        }
        Ok(())
    }

    /// Sends what remains up to `end_s` and waits for its answers (bounded by the tries).
    fn finish(&mut self, link: &mut DriveLink, end_s: f64) -> anyhow::Result<()> {
        while self.in_flight.is_some() || (self.next < self.events.len() && self.events[self.next].at_s <= end_s + 1e-9) {
            self.poll(link, end_s + 1e-9)?;
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(())
    }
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
        /// The node's set_parameters, for turbulence segments (rmw_cyclonedds'
        /// request mapping, which the node's servers answer), and its name.
        params: Option<(ros2_client::Client<ros2_client::rcl_interfaces::SetParametersRequest, ros2_client::rcl_interfaces::SetParametersResponse>, String)>,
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
    fn new(settings: &NodeSettings, table: &TopicTable, follow_clock: bool, parameters_of: Option<&str>) -> anyhow::Result<Self> {
        Ok(match settings.rmw() {
            Rmw::Dds => {
                let ctx = dds::context(settings)?;
                let mut node = dds::node(&ctx, &settings.name, false)?;
                let air = dds::publisher::<Airspeed>(&ctx, &mut node, table.spec(Role::AirData))?;
                let command = dds::publisher::<SurfaceCommand>(&ctx, &mut node, table.spec(Role::Command(0)))?;
                let clock = if follow_clock { Some(dds::subscription_named::<Clock>(&mut node, CLOCK_TOPIC, "rosgraph_msgs", "Clock", Qos::Clock)?) } else { None };
                let params = match parameters_of {
                    Some(name) => Some((parameter_client(&mut node, name)?, name.to_string())),
                    None => None,
                };
                DriveLink::Dds { _ctx: ctx, _node: node, air, command, clock, params }
            }
            Rmw::Zenoh => {
                if parameters_of.is_some() {
                    return Err(UsageError("turb: segments set the node's parameters over DDS; over Zenoh set turbulence.* with `ros2 param set` (not yet from drive)".into()).into());
                }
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

    fn node_name(&self) -> &str {
        match self {
            DriveLink::Dds { params: Some((_, name)), .. } => name,
            _ => "",
        }
    }

    /// Sends a turbulence change: σ_w and on, or off.
    fn set_turbulence(&mut self, sigma_w_m_s: Option<f64>) -> anyhow::Result<()> {
        use freeplay::node::services::value_out;
        use freeplay::step::Value;
        use ros2_client::parameters::raw::Parameter;
        let DriveLink::Dds { params: Some((client, _)), .. } = self else { anyhow::bail!("no parameter client") };
        let mut parameter = vec![Parameter { name: "turbulence.enabled".into(), value: value_out(Some(Value::Bool(sigma_w_m_s.is_some()))) }];
        if let Some(sigma) = sigma_w_m_s {
            parameter.insert(0, Parameter { name: "turbulence.sigma_w_m_s".into(), value: value_out(Some(Value::Double(sigma))) });
        }
        client.send_request(ros2_client::rcl_interfaces::SetParametersRequest { parameter }).map_err(|e| anyhow::anyhow!("sending a turbulence change: {e:?}"))?;
        Ok(())
    }

    /// The node's answer to the last turbulence change, if it has come:
    /// Ok, or the reason of the first refusal.
    fn parameter_reply(&mut self) -> anyhow::Result<Option<Result<(), String>>> {
        let DriveLink::Dds { params: Some((client, _)), .. } = self else { return Ok(None) };
        match client.receive_response() {
            Ok(Some((_, response))) => Ok(Some(match response.results.iter().find(|r| !r.successful) {
                Some(r) => Err(r.reason.clone()),
                None => Ok(()),
            })),
            Ok(None) => Ok(None),
            Err(e) => anyhow::bail!("reading the node's answer: {e:?}"),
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


/// A client of node `name`'s set_parameters (rmw_cyclonedds' mapping, which
/// the node serves; services QoS as rclcpp's).
fn parameter_client(
    node: &mut ros2_client::Node,
    name: &str,
) -> anyhow::Result<ros2_client::Client<ros2_client::rcl_interfaces::SetParametersRequest, ros2_client::rcl_interfaces::SetParametersResponse>> {
    use ros2_client::qos::{Durability, History, WhenFull};
    let qos = ros2_client::QosProfile::publisher_default().reliability_reliable(WhenFull::Fail).durability(Durability::Volatile).history(History::KeepLast { depth: 10 });
    let service = ros2_client::Name::new(&format!("/{name}"), "set_parameters").map_err(|e| UsageError(format!("--node {name}: {e}")))?;
    node.create_client(ros2_client::ServiceMapping::Cyclone, &service, &ros2_client::ServiceTypeName::new("rcl_interfaces", "SetParameters"), qos.clone(), qos)
        .map_err(|e| anyhow::anyhow!("a parameter client for /{name}: {e:?}"))
}
