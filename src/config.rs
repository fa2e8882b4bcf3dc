//! The configuration file (`freeplay.toml`): its types and their one
//! validation, shared by the node, the recorder, synthesis and replay (which
//! rebuilds a run from the configuration a recording carries).
//!
//! Three tables: `[node]` ([`NodeSettings`]), `[fleet]`
//! ([`crate::surface::FleetSpec`]) and `[record]` ([`RecordSettings`]).
//! Unknown keys are errors, so a typo never silently falls back to a default.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::surface::{Fleet, FleetSpec};

/// Why a configuration is refused (exit code 2 at the command line).
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("{0}")]
    Parse(#[from] toml::de::Error),
    #[error("serialising the configuration")]
    Serialize(#[from] toml::ser::Error),
    #[error("{0}")]
    Invalid(String),
    // The reason is in the message, not a `source`: callers turn this into
    // a usage error by its message (`run` printed "the fleet" and no reason).
    #[error("the fleet: {0}")]
    Fleet(crate::error::Error),
}

impl From<crate::error::Error> for ConfigError {
    fn from(e: crate::error::Error) -> Self {
        ConfigError::Fleet(e)
    }
}

fn invalid(reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid(reason.into())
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
    /// The measured gust in (`freeplay_msgs/msg/Gust`, for every surface).
    pub gust_topic: String,
    /// Publish state every n-th step.
    pub state_decimation: u32,
    /// Flutter status and LCO flag: on change and at this rate.
    pub status_rate_hz: f64,
    pub diagnostics_rate_hz: f64,
    /// Capacity of the queue out of the real-time thread, samples.
    pub queue_capacity: usize,
    /// Publish every sample on the local iceoryx2 path (`freeplay/<domain>/<surface>/sample`)
    /// for `freeplay monitor`.
    pub local_samples: bool,
    /// How the real-time thread waits for its next deadline: "sleep"
    /// (default) or "spin". See [`WaitMode`].
    pub wait: WaitMode,
    /// CPU the real-time thread runs on (and every other thread of the node
    /// keeps off). `None`: no pinning with "sleep", the last CPU with "spin".
    pub rt_cpu: Option<usize>,
    /// The fair scheduler's time slice, µs, for the node's other threads
    /// (I/O, middleware, recorder): short, so that a thread woken by an
    /// input or a step runs before a busy neighbour's slice ends (see
    /// `node::os::request_fair_slice`). 0: the kernel's default (it grows
    /// with the CPU count: 1.4 ms on a 2-CPU host); otherwise 100 to 100000
    /// (the kernel's range). Linux 6.12+.
    pub io_slice_us: u32,
    /// Steps per wall-clock step: 1 (real time, the default), any other
    /// factor (faster or slower), or `"max"` (as fast as the host allows).
    /// See [`RealTimeFactor`].
    pub real_time_factor: RealTimeFactor,
    /// Publish simulated time on `/clock` and stamp diagnostics with it even
    /// at factor 1 (any other factor turns it on). See [`Self::sim_time`].
    pub sim_time: bool,
    /// `/clock` messages per second of simulated time (at most the step
    /// rate; it is published at step boundaries).
    pub clock_rate_hz: f64,
    /// Take the first step only once a valid airspeed has arrived: a
    /// driver then sets the start (`freeplay drive --use-sim-time true`
    /// with a node far faster than real time).
    pub start_on_input: bool,
    /// The SROS2 enclave, with security on (`ROS_SECURITY_ENABLE=true`):
    /// `None` = `/<name>`. `ROS_SECURITY_ENCLAVE_OVERRIDE` wins over it.
    pub enclave: Option<String>,
    /// The middleware: "dds" (default) or "zenoh" (rmw_zenoh's wire
    /// conventions, through a router). `RMW_IMPLEMENTATION` wins over it, as
    /// in ROS 2: `rmw_zenoh_cpp` selects Zenoh, any other value DDS. See
    /// [`Self::rmw`].
    pub rmw: String,
    /// Zenoh: the endpoints to connect to (rmw_zenoh's default: the router
    /// on this host, `tcp/localhost:7447`). `ZENOH_CONFIG_OVERRIDE` can
    /// change any key of the session's configuration on top.
    pub zenoh_connect: Vec<String>,
}

/// The middleware the node speaks (see [`NodeSettings::rmw`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rmw {
    Dds,
    Zenoh,
}

/// How fast the node steps against the wall clock.
///
/// At factor 1 the node is a real-time system: a step that finds the queue
/// out of the real-time thread full drops its event and counts it, never
/// waits. At any other factor it is a simulation on the host's time: the
/// step loop waits for the queue instead (nothing is lost, a late step is an
/// overrun), and the run's time is simulated time, published on `/clock`.
/// `Max` never sleeps: the I/O thread (publishing, recording) sets the pace.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RealTimeFactor {
    Times(f64),
    Max,
}

impl Default for RealTimeFactor {
    fn default() -> Self {
        RealTimeFactor::Times(1.0)
    }
}

impl RealTimeFactor {
    /// Whether the node keeps the wall clock's pace (factor 1).
    pub fn is_real_time(self) -> bool {
        self == RealTimeFactor::Times(1.0)
    }

    /// The wall-clock time between step deadlines for steps of `step_s`
    /// (None: no deadlines, `Max`).
    pub fn wall_period_s(self, step_s: f64) -> Option<f64> {
        match self {
            RealTimeFactor::Times(f) => Some(step_s / f),
            RealTimeFactor::Max => None,
        }
    }

    fn validate(self) -> Result<(), ConfigError> {
        match self {
            RealTimeFactor::Times(f) if f.is_finite() && (1e-3..=1e4).contains(&f) => Ok(()),
            RealTimeFactor::Times(f) => Err(invalid(format!("real_time_factor {f}: use a factor from 0.001 to 10000, or \"max\""))),
            RealTimeFactor::Max => Ok(()),
        }
    }
}

impl std::fmt::Display for RealTimeFactor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RealTimeFactor::Times(x) => write!(f, "{x}"),
            RealTimeFactor::Max => f.write_str("max"),
        }
    }
}

impl std::str::FromStr for RealTimeFactor {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, String> {
        let factor = match text.trim() {
            "max" => RealTimeFactor::Max,
            t => RealTimeFactor::Times(t.parse::<f64>().map_err(|_| format!("`{text}`: a factor (20, 0.5) or `max`"))?),
        };
        factor.validate().map_err(|e| e.to_string())?;
        Ok(factor)
    }
}

/// In TOML a number or the string "max".
#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum FactorRepr {
    Number(f64),
    Text(String),
}

impl Serialize for RealTimeFactor {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        match *self {
            RealTimeFactor::Times(f) => FactorRepr::Number(f),
            RealTimeFactor::Max => FactorRepr::Text("max".into()),
        }
        .serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for RealTimeFactor {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        match FactorRepr::deserialize(deserializer)? {
            FactorRepr::Number(f) => Ok(RealTimeFactor::Times(f)),
            FactorRepr::Text(t) if t == "max" => Ok(RealTimeFactor::Max),
            FactorRepr::Text(t) => Err(serde::de::Error::custom(format!("real_time_factor `{t}`: a number or \"max\""))),
        }
    }
}

/// How the real-time thread waits for its deadlines.
///
/// - `Sleep`: SCHED_FIFO when permitted, no timer slack, sleep to 150 µs
///   before the deadline and spin the rest. Costs almost no CPU. On a
///   virtual machine whose idle vCPU halts into the hypervisor the wake-up
///   can be late by milliseconds (see BENCHMARKS.md).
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
            gust_topic: crate::topics::GUST_TOPIC.into(),
            state_decimation: 1,
            status_rate_hz: 10.0,
            diagnostics_rate_hz: 1.0,
            queue_capacity: 1 << 16,
            local_samples: true,
            wait: WaitMode::Sleep,
            rt_cpu: None,
            io_slice_us: 100,
            real_time_factor: RealTimeFactor::default(),
            sim_time: false,
            clock_rate_hz: 100.0,
            start_on_input: false,
            enclave: None,
            rmw: "dds".into(),
            zenoh_connect: vec!["tcp/localhost:7447".into()],
        }
    }
}

impl NodeSettings {
    /// The run's topic table for surfaces `names`.
    pub fn topics(&self, names: &[String]) -> crate::topics::TopicTable {
        crate::topics::TopicTable::with_gust(names, &self.airspeed_topic, &self.gust_topic)
    }

    /// Steps between periodic flutter-status messages at step length `step_s`.
    /// The one formula: the node, synthesis and replay all call it.
    pub fn status_every(&self, step_s: f64) -> u64 {
        crate::step::status_every(self.status_rate_hz, step_s)
    }

    /// Whether the run's time is simulated time (published on `/clock`):
    /// asked for, or any factor but 1.
    pub fn sim_time(&self) -> bool {
        self.sim_time || !self.real_time_factor.is_real_time()
    }

    /// Steps between `/clock` messages at step length `step_s`.
    pub fn clock_every(&self, step_s: f64) -> u64 {
        ((1.0 / self.clock_rate_hz) / step_s).max(1.0).round() as u64
    }

    /// The middleware in use: `RMW_IMPLEMENTATION` (`rmw_zenoh_cpp` =
    /// Zenoh, anything else = DDS), else `rmw`.
    pub fn rmw(&self) -> Rmw {
        match std::env::var("RMW_IMPLEMENTATION") {
            Ok(v) if !v.is_empty() => if v == "rmw_zenoh_cpp" { Rmw::Zenoh } else { Rmw::Dds },
            _ => if self.rmw == "zenoh" { Rmw::Zenoh } else { Rmw::Dds },
        }
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        self.real_time_factor.validate()?;
        if !matches!(self.rmw.as_str(), "dds" | "zenoh") {
            return Err(invalid(format!("rmw `{}`: use \"dds\" or \"zenoh\"", self.rmw)));
        }
        if self.zenoh_connect.iter().any(|e| !e.contains('/')) {
            return Err(invalid(format!("zenoh_connect {:?}: endpoints are `protocol/address:port` (`tcp/localhost:7447`)", self.zenoh_connect)));
        }
        if !(self.clock_rate_hz > 0.0 && self.clock_rate_hz.is_finite()) {
            return Err(invalid(format!("clock_rate_hz {}: must be positive", self.clock_rate_hz)));
        }
        if self.state_decimation == 0 || !(self.status_rate_hz > 0.0) || !(self.diagnostics_rate_hz > 0.0) || self.queue_capacity == 0 {
            return Err(invalid("state_decimation, status_rate_hz, diagnostics_rate_hz and queue_capacity must be positive"));
        }
        if self.io_slice_us != 0 && !(100..=100_000).contains(&self.io_slice_us) {
            return Err(invalid(format!("io_slice_us {}: use 0 (the kernel's default) or 100 to 100000 µs", self.io_slice_us)));
        }
        if !matches!(self.discovery_range.as_str(), "localhost" | "subnet") {
            return Err(invalid(format!("discovery_range `{}`: use \"localhost\" or \"subnet\"", self.discovery_range)));
        }
        // On the host's clock every stamp counts from the node's start, and
        // a start held for a driver would put them all behind the wall clock
        // by the wait; simulated time starts at the first step.
        if self.start_on_input && !self.sim_time() {
            return Err(invalid("start_on_input holds the first step for a driver and needs simulated time (--sim-time, or a real_time_factor other than 1): on the host's clock the stamps count from the node's start"));
        }
        if !self.airspeed_topic.starts_with('/') || self.airspeed_topic.ends_with('/') {
            return Err(invalid(format!("airspeed_topic `{}`: a topic name is absolute (`/air_data/airspeed`)", self.airspeed_topic)));
        }
        if !self.gust_topic.starts_with('/') || self.gust_topic.ends_with('/') || self.gust_topic == self.airspeed_topic {
            return Err(invalid(format!("gust_topic `{}`: a topic name is absolute (`/air_data/gust`) and not the airspeed's", self.gust_topic)));
        }
        Ok(())
    }
}

/// Recording settings (the `[record]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordSettings {
    /// Directory of the recordings (created if missing).
    pub dir: PathBuf,
    /// Start a new part when a file reaches this size, MiB.
    pub max_file_mib: f64,
    /// Start a new part after this long, seconds of wall time.
    pub max_file_s: f64,
    /// Close the open chunk at least this often, seconds (what a crash can lose).
    pub flush_interval_s: f64,
    /// Capacity of the queue into the recorder thread, messages.
    pub queue_capacity: usize,
    /// zstd level (1 fast … 19 small).
    pub zstd_level: u32,
    /// Record into a rosbag2 bag directory (`<bag>/<bag>_<n>.mcap` and a
    /// `metadata.yaml`) instead of loose `.mcap` files.
    pub bag_directory: bool,
}

impl Default for RecordSettings {
    fn default() -> Self {
        Self { dir: PathBuf::from("recordings"), max_file_mib: 512.0, max_file_s: 3600.0, flush_interval_s: 0.5, queue_capacity: 1 << 17, zstd_level: 3, bag_directory: false }
    }
}

impl RecordSettings {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !ok(self.max_file_mib) || !ok(self.max_file_s) || !ok(self.flush_interval_s) || self.flush_interval_s > 1.0 || self.queue_capacity == 0 {
            return Err(invalid("max_file_mib, max_file_s and queue_capacity must be positive, flush_interval_s in (0, 1]"));
        }
        if !(1..=19).contains(&self.zstd_level) {
            return Err(invalid(format!("zstd_level {} is outside 1..=19", self.zstd_level)));
        }
        Ok(())
    }
}

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub node: NodeSettings,
    pub fleet: FleetSpec,
    pub record: RecordSettings,
    pub view: ViewSettings,
}

/// The live view (the `[view]` table): a Foxglove WebSocket server and the
/// node's own page on one port (see [`crate::view`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ViewSettings {
    /// `None` (the default): on, unless SROS2 enforces security
    /// (`ROS_SECURITY_STRATEGY=Enforce`), where an unauthenticated socket
    /// must be asked for explicitly. `--no-view` turns it off.
    pub enabled: Option<bool>,
    /// Address and port. Loopback by default: the WebSocket has no
    /// authentication (docs/view.md). Port 0 picks a free one.
    pub listen: String,
    /// States per second and surface to each client (the rest are left
    /// out, not queued).
    pub state_rate_hz: f64,
    /// Messages queued into the view's thread (more are dropped and counted).
    pub queue_capacity: usize,
    /// Status, flag, diagnostics and replies queued per client (more are
    /// dropped and counted).
    pub client_queue: usize,
}

impl Default for ViewSettings {
    fn default() -> Self {
        Self { enabled: None, listen: "127.0.0.1:8765".into(), state_rate_hz: 30.0, queue_capacity: 16384, client_queue: 4096 }
    }
}

impl ViewSettings {
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.listen.parse::<std::net::SocketAddr>().is_err() {
            return Err(invalid(format!("[view] listen = {:?}: an address and port, such as \"127.0.0.1:8765\"", self.listen)));
        }
        if !(self.state_rate_hz.is_finite() && self.state_rate_hz > 0.0 && self.state_rate_hz <= 1000.0) {
            return Err(invalid(format!("[view] state_rate_hz = {}: must be in (0, 1000]", self.state_rate_hz)));
        }
        if self.queue_capacity == 0 || self.client_queue == 0 {
            return Err(invalid("[view] queue_capacity and client_queue must be positive"));
        }
        Ok(())
    }

    /// Whether the view runs, given whether SROS2 enforces security.
    pub fn runs(&self, security_enforced: bool) -> bool {
        self.enabled.unwrap_or(!security_enforced)
    }
}

impl Config {
    /// Parses TOML; unknown keys are errors. Values are checked by
    /// [`Config::validate`], not here, so that a recording's configuration
    /// can be read back and reported even if a later version would refuse it.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        Ok(toml::from_str(text)?)
    }

    pub fn to_toml(&self) -> Result<String, ConfigError> {
        Ok(toml::to_string(self)?)
    }

    /// The run-time settings of a run of this configuration on `fleet`
    /// (see [`crate::step::Tunables`]).
    pub fn tunables(&self, fleet: &Fleet, use_sim_time: bool) -> crate::step::Tunables {
        crate::step::Tunables::new(&fleet.spec, fleet.max_airspeed_m_s(), self.node.state_decimation as u64, self.node.status_rate_hz, use_sim_time)
    }

    /// The one validation of everything a run needs: node and record
    /// settings here, the fleet by building it (what [`Fleet::new`] refuses).
    pub fn validate(&self) -> Result<Fleet, ConfigError> {
        self.node.validate()?;
        self.record.validate()?;
        self.view.validate()?;
        Ok(Fleet::new(self.fleet.clone())?)
    }

    /// The step length, seconds.
    pub fn step_s(&self) -> f64 {
        1.0 / self.fleet.step_rate_hz
    }

    /// The metadata record of a recording: everything replay needs, and
    /// what a reviewer wants to know (the configuration, the model constants
    /// and each surface's linear flutter airspeed, the integrator, the
    /// software version).
    pub fn run_metadata(&self, fleet: &Fleet) -> Result<BTreeMap<String, String>, ConfigError> {
        let spec = &self.fleet;
        let model = serde_json::json!({
            "section": spec.section,
            "scaling": spec.scaling,
            "surfaces": spec.surfaces.iter().zip(fleet.surfaces()).map(|(s, f)| serde_json::json!({
                "name": s.name,
                "stiffness": s.stiffness.to_string(),
                "linear_flutter_airspeed_m_s": f.linear_flutter_airspeed_m_s(spec.scaling.reference_density_kg_m3),
            })).collect::<Vec<_>>(),
        });
        Ok(BTreeMap::from([
            ("config".to_string(), self.to_toml()?),
            ("model".to_string(), model.to_string()),
            ("integrator".to_string(), format!("rk4 fixed step in matrix form (integrate::semilinear): step_s = {:e}, substeps = {}", self.step_s(), spec.substeps)),
            ("software_version".to_string(), format!("freeplay {}", env!("CARGO_PKG_VERSION"))),
            ("node_name".to_string(), self.node.name.clone()),
        ]))
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn the_view_is_on_unless_off_and_under_enforce_only_if_asked_for() {
        let mut v = ViewSettings::default();
        assert!(v.runs(false) && !v.runs(true));
        v.enabled = Some(true);
        assert!(v.runs(true));
        v.enabled = Some(false);
        assert!(!v.runs(false));
        v.listen = "localhost".into();
        assert!(v.validate().unwrap_err().to_string().contains("address and port"));
    }

    use super::*;

    #[test]
    fn the_default_configuration_is_valid_and_round_trips() {
        let config = Config::default();
        assert!(config.validate().is_ok());
        let back = Config::from_toml(&config.to_toml().unwrap()).unwrap();
        assert_eq!(back, config);
    }

    #[test]
    fn unknown_keys_and_bad_values_are_refused_with_the_reason() {
        let e = Config::from_toml("[node]\nstatus_rate = 3\n").unwrap_err();
        assert!(e.to_string().contains("status_rate"), "{e}");
        let mut config = Config::default();
        config.node.status_rate_hz = 0.0;
        assert!(config.validate().unwrap_err().to_string().contains("status_rate_hz"));
        let mut config = Config::default();
        config.record.zstd_level = 22;
        assert!(config.validate().unwrap_err().to_string().contains("zstd_level 22"));
        // A held start on the host's clock would put every stamp behind it.
        let mut config = Config::default();
        config.node.start_on_input = true;
        assert!(config.validate().unwrap_err().to_string().contains("needs simulated time"));
        config.node.sim_time = true;
        assert!(config.validate().is_ok(), "start_on_input with simulated time");
        // The kernel's slices run from 100 µs to 100 ms; 0 is its default.
        for (slice_us, ok) in [(0, true), (50, false), (100, true), (100_000, true), (200_000, false)] {
            let mut config = Config::default();
            config.node.io_slice_us = slice_us;
            let result = config.validate();
            assert_eq!(result.is_ok(), ok, "io_slice_us = {slice_us}: {result:?}");
            if !ok {
                assert!(result.unwrap_err().to_string().contains("io_slice_us"));
            }
        }
        let mut config = Config::default();
        config.node.discovery_range = "everywhere".into();
        assert!(config.validate().unwrap_err().to_string().contains("everywhere"));
        // Detector thresholds: each refused with its name.
        let surface = "[[fleet.surfaces]]\nname = \"s\"\n[fleet.surfaces.detector]\n";
        for (key, value) in [("hysteresis_rad", "-1e-4"), ("noise_floor_rad", "nan"), ("max_period", "40"), ("confirm_cycles", "0"), ("noise_floor_sigmas", "-2")] {
            let config = Config::from_toml(&format!("{surface}{key} = {value}\n")).unwrap();
            let e = config.validate().unwrap_err();
            let chain = format!("{e}: {}", std::error::Error::source(&e).map(|s| s.to_string()).unwrap_or_default());
            assert!(chain.contains(key), "{key} = {value}: {chain}");
        }
        assert!(Config::from_toml(&format!("{surface}noise_hysteresis_sigmas = 0\n")).unwrap().validate().is_ok(), "0: fixed thresholds");
    }

    #[test]
    fn the_real_time_factor_is_a_number_or_max_in_toml_and_on_the_command_line() {
        let config = Config::from_toml("[node]\nreal_time_factor = 20.0\n").unwrap();
        assert_eq!(config.node.real_time_factor, RealTimeFactor::Times(20.0));
        assert!(config.node.sim_time(), "any factor but 1 is simulated time");
        assert_eq!(config.node.real_time_factor.wall_period_s(1e-3), Some(5e-5));
        let config = Config::from_toml("[node]\nreal_time_factor = \"max\"\n").unwrap();
        assert_eq!(config.node.real_time_factor, RealTimeFactor::Max);
        assert_eq!(config.node.real_time_factor.wall_period_s(1e-3), None);
        assert_eq!(Config::from_toml(&config.to_toml().unwrap()).unwrap(), config, "max round-trips");
        assert!(Config::from_toml("[node]\nreal_time_factor = \"fast\"\n").unwrap_err().to_string().contains("fast"));
        let mut config = Config::default();
        assert!(!config.node.sim_time(), "real time by default");
        config.node.real_time_factor = RealTimeFactor::Times(-2.0);
        assert!(config.validate().unwrap_err().to_string().contains("real_time_factor -2"));
        config.node.real_time_factor = RealTimeFactor::Times(f64::NAN);
        assert!(config.validate().is_err());
        assert_eq!("max".parse::<RealTimeFactor>(), Ok(RealTimeFactor::Max));
        assert_eq!("0.5".parse::<RealTimeFactor>(), Ok(RealTimeFactor::Times(0.5)));
        assert!("0".parse::<RealTimeFactor>().unwrap_err().contains("0.001 to 10000"));
        assert!("inf".parse::<RealTimeFactor>().is_err());
    }

    #[test]
    fn the_clock_goes_out_on_whole_steps() {
        let mut settings = NodeSettings::default();
        assert_eq!(settings.clock_every(1e-3), 10, "100 Hz of simulated time at 1 kHz");
        settings.clock_rate_hz = 1e6;
        assert_eq!(settings.clock_every(1e-3), 1, "never more than every step");
        settings.clock_rate_hz = 0.0;
        assert!(settings.validate().unwrap_err().to_string().contains("clock_rate_hz"));
    }

    #[test]
    fn status_every_rounds_to_whole_steps_and_is_never_zero() {
        let mut settings = NodeSettings::default();
        assert_eq!(settings.status_every(1e-3), 100);
        settings.status_rate_hz = 3.0;
        assert_eq!(settings.status_every(1e-3), 333);
        settings.status_rate_hz = 1e6;
        assert_eq!(settings.status_every(1e-3), 1);
    }
}
