//! `freeplay watch`: the node's LCO/flutter detector on a measured signal
//! over ROS 2 (a rig's pitch, an aircraft's IMU). Publishes
//! `/<NAME>/flutter_status` and `/<NAME>/lco_flag` with the node's QoS,
//! diagnostics on `/diagnostics` each second, and records the input and
//! every output to MCAP.
//!
//! Not a fixed-step loop: it takes samples as they come (polling, 200 µs
//! idle sleep, as the node's I/O thread does), so the pure core
//! ([`MeasuredSignal`]) keeps the time base and this file only moves data.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use clap::{Args, ValueEnum};

use super::node::stop_flag;
use super::UsageError;
use freeplay::config::{NodeSettings, Rmw};
use freeplay::detect::measured::MeasuredSignal;
use freeplay::detect::DetectorConfig;
use freeplay::msgs::{AeroelasticState, Bool, DiagnosticArray, DiagnosticStatus, Float64, FlutterStatus, Header, Imu, KeyValue, Time};
use freeplay::node::dds;
use freeplay::node::rmw_zenoh::{ZenohNode, ZenohPublisher};
use freeplay::record::foreign::{FieldReader, LogMessage};
use freeplay::topics::Qos;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SignalType {
    /// std_msgs/msg/Float64 (field `data`; no stamp: arrival times).
    Float64,
    /// sensor_msgs/msg/Imu (e.g. --field angular_velocity.y; header stamps).
    Imu,
    /// freeplay_msgs/msg/AeroelasticState (e.g. --field pitch_rad; header stamps).
    AeroelasticState,
}

impl SignalType {
    fn full_name(self) -> &'static str {
        match self {
            SignalType::Float64 => "std_msgs/msg/Float64",
            SignalType::Imu => "sensor_msgs/msg/Imu",
            SignalType::AeroelasticState => "freeplay_msgs/msg/AeroelasticState",
        }
    }
}

#[derive(Debug, Args)]
#[command(after_long_help = "\
The detector's thresholds are in the signal's units after --scale: by default those of pitch in \
radians (hysteresis 5e-4, noise floor 1e-3, divergence beyond 0.5). For another signal, scale it \
into that range or set --noise-floor and --hysteresis. The sample time is the message's header \
stamp where the type has one (and it is not zero), else the arrival time; the diagnostics say \
which, with the rate, and count NaNs, repeated stamps, gaps and rate changes.

Example (DDS on loopback, as in every test):
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST freeplay watch --topic /rig/imu --type imu --field angular_velocity.y --scale 0.1")]
pub struct WatchArgs {
    /// The topic of the measured signal.
    #[arg(long)]
    pub topic: String,
    /// Its message type.
    #[arg(long = "type", value_enum, default_value_t = SignalType::Float64)]
    pub signal_type: SignalType,
    /// The field to watch, dotted (default: data, angular_velocity.y, pitch_rad).
    #[arg(long)]
    pub field: Option<String>,
    /// Output namespace: /<NAME>/flutter_status, /<NAME>/lco_flag (default: the topic's last part).
    #[arg(long)]
    pub name: Option<String>,
    /// Multiply the signal by this before the detector.
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// Half peak-to-peak below which the signal is at rest (after --scale).
    #[arg(long)]
    pub noise_floor: Option<f64>,
    /// Drop below a running extremum that confirms it (after --scale).
    #[arg(long)]
    pub hysteresis: Option<f64>,
    /// The signal is the response to random forcing (flown in turbulence):
    /// the flag then rests on the damping identified from the signal and on
    /// its envelope, not on the cycles alone, so the forced random response
    /// of a stable structure raises none (docs/analysis.md, "Accel runs and
    /// random excitation"). Leave it off for raps, releases and calm air.
    #[arg(long)]
    pub random_forcing: bool,
    /// Record here (default: recordings/).
    #[arg(long, default_value = "recordings", conflicts_with = "no_record")]
    pub record_dir: PathBuf,
    /// Do not record.
    #[arg(long)]
    pub no_record: bool,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Status messages per second.
    #[arg(long, default_value_t = 10.0)]
    pub status_rate_hz: f64,
    /// DDS discovery: localhost (default) or subnet (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST forces localhost).
    #[arg(long, default_value = "localhost")]
    pub discovery_range: String,
}

enum Source {
    Float64(ros2_client::Subscription<Float64>),
    Imu(ros2_client::Subscription<Imu>),
    State(ros2_client::Subscription<AeroelasticState>),
    /// Over Zenoh: the payloads (CDR) the subscriber's callback handed over.
    Zenoh(std::sync::mpsc::Receiver<Vec<u8>>),
}

impl Source {
    /// The next message, CDR-encoded as it came (for the recording and the
    /// field reader): `Some(false)` for a sample that arrived but did not
    /// decode (ros2-client's read error: RustDDS advances past it), counted
    /// as undecodable rather than dropped unseen.
    fn take(&self, buf: &mut Vec<u8>) -> Option<bool> {
        fn pick<T: serde::Serialize>(taken: ros2_client::ReadResult<Option<(T, ros2_client::MessageInfo)>>, buf: &mut Vec<u8>) -> Option<bool> {
            match taken {
                Ok(Some((m, _))) => Some(freeplay::record::encode(&m, buf).is_ok()),
                Ok(None) => None,
                Err(_) => {
                    buf.clear();
                    Some(false)
                }
            }
        }
        match self {
            Source::Float64(s) => pick(s.take(), buf),
            Source::Imu(s) => pick(s.take(), buf),
            Source::State(s) => pick(s.take(), buf),
            // As it came: the field reader decodes it (or counts it undecodable).
            Source::Zenoh(rx) => rx.try_recv().ok().map(|payload| {
                *buf = payload;
                true
            }),
        }
    }
}

/// Where the watcher's status, flag and diagnostics go.
// One per process: the size of its variants is no cost.
#[allow(clippy::large_enum_variant)]
enum Outputs {
    Dds { status: ros2_client::Publisher<FlutterStatus>, flag: ros2_client::Publisher<Bool>, diagnostics: ros2_client::Publisher<DiagnosticArray> },
    Zenoh { status: ZenohPublisher, flag: ZenohPublisher, diagnostics: ZenohPublisher },
}

impl Outputs {
    fn status(&mut self, m: FlutterStatus) {
        let _ = match self {
            Outputs::Dds { status, .. } => status.publish(m).map_err(|e| e.to_string()),
            Outputs::Zenoh { status, .. } => status.publish(&m),
        };
    }
    fn flag(&mut self, m: Bool) {
        let _ = match self {
            Outputs::Dds { flag, .. } => flag.publish(m).map_err(|e| e.to_string()),
            Outputs::Zenoh { flag, .. } => flag.publish(&m),
        };
    }
    fn diagnostics(&mut self, m: DiagnosticArray) {
        let _ = match self {
            Outputs::Dds { diagnostics, .. } => diagnostics.publish(m).map_err(|e| e.to_string()),
            Outputs::Zenoh { diagnostics, .. } => diagnostics.publish(&m),
        };
    }
}

/// The MCAP the watcher writes: the input as received, statuses, flags, diagnostics.
struct Log {
    writer: mcap::Writer<BufWriter<File>>,
    channels: [u16; 4],
    sequence: u32,
    path: PathBuf,
}

impl Log {
    fn create(dir: &std::path::Path, name: &str, topics: [(&str, &str); 4]) -> anyhow::Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let stamp = humantime::format_rfc3339_seconds(SystemTime::now()).to_string().replace(['-', ':'], "");
        let path = dir.join(format!("watch-{name}-{stamp}.mcap"));
        let file = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        let mut writer = mcap::WriteOptions::new().profile("ros2").create(BufWriter::new(file))?;
        let mut channels = [0u16; 4];
        for (slot, (topic, type_name)) in channels.iter_mut().zip(topics) {
            let text = freeplay::msgs::schema_text(type_name).unwrap_or_default();
            let schema = writer.add_schema(type_name, "ros2msg", text.as_bytes())?;
            *slot = writer.add_channel(schema, topic, "cdr", &BTreeMap::new())?;
        }
        Ok(Self { writer, channels, sequence: 0, path })
    }

    fn write(&mut self, channel: usize, time_ns: i64, data: &[u8]) {
        self.sequence += 1;
        let header = mcap::records::MessageHeader { channel_id: self.channels[channel], sequence: self.sequence, log_time: time_ns.max(0) as u64, publish_time: time_ns.max(0) as u64 };
        if let Err(e) = self.writer.write_to_known_channel(&header, data) {
            eprintln!("freeplay watch: recording: {e}");
        }
    }
}

fn now_ns() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64)
}

pub fn run(args: &WatchArgs) -> anyhow::Result<()> {
    let type_name = args.signal_type.full_name();
    let field = args.field.clone().unwrap_or_else(|| freeplay::record::foreign::default_field(type_name).unwrap_or("data").to_string());
    let reader = FieldReader::new(&args.topic, type_name, &field).map_err(|e| UsageError(e.to_string()))?;
    let name = args.name.clone().unwrap_or_else(|| args.topic.rsplit('/').next().unwrap_or("signal").to_string());
    if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') || name.starts_with(|c: char| c.is_ascii_digit()) {
        return Err(UsageError(format!("--name {name:?}: a ROS 2 name token (letters, digits, underscores, not starting with a digit)")).into());
    }
    if !(args.scale.is_finite() && args.scale != 0.0 && args.status_rate_hz > 0.0) {
        return Err(UsageError("--scale must be finite and non-zero, --status-rate-hz positive".into()).into());
    }
    let mut config = DetectorConfig::default();
    if let Some(v) = args.noise_floor {
        config.noise_floor_rad = v;
    }
    if let Some(v) = args.hysteresis {
        config.hysteresis_rad = v;
    }
    let settings = NodeSettings { name: format!("freeplay_watch_{name}"), discovery_range: args.discovery_range.clone(), ..NodeSettings::default() };
    settings.validate().map_err(|e| UsageError(format!("--discovery-range: {e}")))?;
    let status_topic = format!("/{name}/flutter_status");
    let flag_topic = format!("/{name}/lco_flag");
    // The middleware's participant or session outlives the endpoints made of it.
    let (mut _dds, mut _zenoh) = (None, None);
    let (source, mut outputs) = match settings.rmw() {
        Rmw::Dds => {
            let ctx = dds::context(&settings)?;
            let mut node = dds::node(&ctx, &settings.name, false)?;
            let (package, ty) = type_name.split_once("/msg/").expect("pkg/msg/Type");
            let source = match args.signal_type {
                SignalType::Float64 => Source::Float64(dds::subscription_named(&mut node, &args.topic, package, ty, Qos::BestEffort)?),
                SignalType::Imu => Source::Imu(dds::subscription_named(&mut node, &args.topic, package, ty, Qos::BestEffort)?),
                SignalType::AeroelasticState => Source::State(dds::subscription_named(&mut node, &args.topic, package, ty, Qos::BestEffort)?),
            };
            let outputs = Outputs::Dds {
                status: dds::publisher_named::<FlutterStatus>(&ctx, &mut node, &status_topic, "freeplay_msgs", "FlutterStatus", Qos::Latched)?,
                flag: dds::publisher_named::<Bool>(&ctx, &mut node, &flag_topic, "std_msgs", "Bool", Qos::Latched)?,
                diagnostics: dds::publisher_named::<DiagnosticArray>(&ctx, &mut node, "/diagnostics", "diagnostic_msgs", "DiagnosticArray", Qos::Reliable)?,
            };
            _dds = Some((ctx, node));
            (source, outputs)
        }
        Rmw::Zenoh => {
            eprintln!("freeplay watch: middleware Zenoh (rmw_zenoh conventions)");
            let mut node = ZenohNode::open(&settings, dds::domain_id(&settings))?;
            // A bounded hand-over from Zenoh's thread; what it cannot take is dropped.
            let (tx, rx) = std::sync::mpsc::sync_channel(4096);
            let subscriber = node.subscriber(&args.topic, type_name, Qos::BestEffort, move |payload| drop(tx.try_send(payload)))?;
            let outputs = Outputs::Zenoh {
                status: node.publisher(&status_topic, "freeplay_msgs/msg/FlutterStatus", Qos::Latched)?,
                flag: node.publisher(&flag_topic, "std_msgs/msg/Bool", Qos::Latched)?,
                diagnostics: node.publisher("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", Qos::Reliable)?,
            };
            _zenoh = Some((node, subscriber));
            (Source::Zenoh(rx), outputs)
        }
    };
    let mut log = if args.no_record {
        None
    } else {
        Some(Log::create(&args.record_dir, &name, [(&args.topic, type_name), (&status_topic, "freeplay_msgs/msg/FlutterStatus"), (&flag_topic, "std_msgs/msg/Bool"), ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")])?)
    };
    eprintln!("freeplay watch: {field} of {} ({type_name}) → {status_topic}, {flag_topic}{}", args.topic, log.as_ref().map_or(String::new(), |l| format!("; recording {}", l.path.display())));

    let stop = stop_flag();
    let start = Instant::now();
    let mut signal = MeasuredSignal::new(config, args.scale);
    signal.set_randomly_forced(args.random_forcing);
    let (mut undecodable, mut stamped_samples, mut arrival_samples) = (0u64, 0u64, 0u64);
    let mut last_flag = None;
    let mut buf = Vec::with_capacity(512);
    let mut out = Vec::with_capacity(512);
    let status_period = Duration::from_secs_f64(1.0 / args.status_rate_hz);
    let (mut next_status, mut next_diag, mut next_flush) = (start + status_period, start + Duration::from_secs(1), start + Duration::from_secs(1));
    let mut latest_stamp = Time::default();
    while !stop.load(Ordering::SeqCst) && args.duration.map_or(true, |d| start.elapsed().as_secs_f64() < d) {
        let mut idle = true;
        while let Some(ok) = source.take(&mut buf) {
            idle = false;
            let arrival = now_ns();
            let message = LogMessage { topic: args.topic.clone(), schema: type_name.into(), log_time_ns: arrival as u64, data: std::mem::take(&mut buf) };
            if let Some(l) = log.as_mut().filter(|_| ok) {
                l.write(0, arrival, &message.data);
            }
            let reading = if ok { reader.read(&message) } else { None };
            buf = message.data;
            let Some(r) = reading else {
                undecodable += 1;
                continue;
            };
            if r.stamped { stamped_samples += 1 } else { arrival_samples += 1 }
            latest_stamp = Time::from_nanos(r.stamp_ns);
            let Some(status) = signal.push(r.stamp_ns, r.value).copied() else { continue };
            if last_flag != Some(status.flag) {
                last_flag = Some(status.flag);
                publish(&mut outputs, log.as_mut(), &mut out, &status, latest_stamp, signal.counters().samples, true);
            }
        }
        let now = Instant::now();
        if now >= next_status {
            next_status += status_period;
            if signal.counters().samples > 0 {
                publish(&mut outputs, log.as_mut(), &mut out, signal.status(), latest_stamp, signal.counters().samples, false);
            }
        }
        if now >= next_diag {
            next_diag += Duration::from_secs(1);
            let c = signal.counters();
            let source_text = if stamped_samples >= arrival_samples && stamped_samples > 0 { "header stamps" } else { "arrival times" };
            let kv = |key: &str, value: String| KeyValue { key: key.into(), value };
            let d = DiagnosticArray {
                header: Header { stamp: Time::from_nanos(now_ns()), frame_id: String::new() },
                status: vec![DiagnosticStatus {
                    level: if c.not_finite + c.gaps + undecodable > 0 { 1 } else { 0 },
                    name: format!("freeplay_watch/{name}"),
                    message: format!("{} at {:.1} Hz from {source_text}", signal.status().state.name(), signal.rate_hz()),
                    hardware_id: args.topic.clone(),
                    values: vec![
                        kv("time_source", source_text.into()),
                        kv("rate_hz", format!("{:.3}", signal.rate_hz())),
                        kv("samples", c.samples.to_string()),
                        kv("not_finite", c.not_finite.to_string()),
                        kv("out_of_order", c.out_of_order.to_string()),
                        kv("gaps", c.gaps.to_string()),
                        kv("rate_changes", c.rate_changes.to_string()),
                        kv("undecodable", undecodable.to_string()),
                    ],
                }],
            };
            if freeplay::record::encode(&d, &mut out).is_ok() {
                if let Some(l) = log.as_mut() {
                    l.write(3, now_ns(), &out);
                }
            }
            outputs.diagnostics(d);
        }
        if now >= next_flush {
            next_flush += Duration::from_secs(1);
            if let Some(l) = log.as_mut() {
                let _ = l.writer.flush(); // ends the chunk: a crash loses at most a second
            }
        }
        if idle {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    let c = signal.counters();
    eprintln!(
        "freeplay watch: {} samples ({} from header stamps, {} from arrival times), {} not finite, {} out of order, {} gaps, {} rate changes, {undecodable} undecodable; last state {}",
        c.samples,
        stamped_samples,
        arrival_samples,
        c.not_finite,
        c.out_of_order,
        c.gaps,
        c.rate_changes,
        signal.status().state.name()
    );
    if let Some(mut l) = log {
        l.writer.finish()?;
        eprintln!("freeplay watch: recorded {}", l.path.display());
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn publish(
    outputs: &mut Outputs,
    log: Option<&mut Log>,
    out: &mut Vec<u8>,
    s: &freeplay::detect::Status,
    stamp: Time,
    samples: u64,
    flag_too: bool,
) {
    let status = FlutterStatus {
        header: Header { stamp, frame_id: String::new() },
        step: samples,
        state: s.state as u8,
        flag: s.flag,
        amplitude_rad: if s.amplitude_rad.is_finite() { s.amplitude_rad } else { 0.0 },
        frequency_hz: s.frequency,
        period: s.period,
        growth_rate_per_s: s.growth_rate,
        damping_ratio: s.damping_ratio,
        // No model behind a measured signal: 0 as the node publishes when unknown.
        linear_flutter_airspeed_m_s: 0.0,
        flutter_margin: 0.0,
        measured_flutter_airspeed_m_s: f64::NAN,
        measured_flutter_margin: f64::NAN,
    };
    let flag = Bool { data: s.flag };
    if let Some(l) = log {
        if freeplay::record::encode(&status, out).is_ok() {
            l.write(1, stamp.to_nanos(), out);
        }
        if flag_too && freeplay::record::encode(&flag, out).is_ok() {
            l.write(2, stamp.to_nanos(), out);
        }
    }
    outputs.status(status);
    if flag_too {
        outputs.flag(flag);
    }
}
