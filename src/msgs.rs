//! Rust mirrors of the ROS 2 messages the node speaks (`msgs/msg/*.msg` and
//! the standard ones it uses), with the `.msg` text embedded. Plain data:
//! the middleware's trait impls live in the adapter (`node::dds`).
//!
//! The text is also what a recording's `ros2msg` schema carries, and
//! `tests/msgs.rs` decodes CDR produced from these structs with a reader
//! driven by that text, so the two cannot drift apart. Field order is the
//! wire format: keep it exactly.

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds since the Unix epoch.
    pub fn from_nanos(nanos: i64) -> Self {
        Self { sec: nanos.div_euclid(1_000_000_000) as i32, nanosec: nanos.rem_euclid(1_000_000_000) as u32 }
    }
    /// Nanoseconds since the Unix epoch.
    pub fn to_nanos(self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `freeplay_msgs/Airspeed`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Airspeed {
    pub header: Header,
    pub true_airspeed_m_s: f64,
    pub air_density_kg_m3: f64,
}

/// `freeplay_msgs/SurfaceCommand`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SurfaceCommand {
    pub header: Header,
    pub deflection_rad: f64,
}

/// `freeplay_msgs/AeroelasticState`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct AeroelasticState {
    pub header: Header,
    pub step: u64,
    pub sim_time_s: f64,
    pub true_airspeed_m_s: f64,
    pub air_density_kg_m3: f64,
    pub reduced_velocity: f64,
    pub commanded_deflection_rad: f64,
    pub pitch_rad: f64,
    pub pitch_rate_rad_s: f64,
    pub plunge_m: f64,
    pub plunge_rate_m_s: f64,
    pub induced_flow_m_s: f64,
    /// Added after the first recordings: their states end before it.
    pub gust_velocity_m_s: f64,
}

/// `freeplay_msgs/AeroelasticState` as recordings made before the gust
/// field hold it (their CDR ends after `induced_flow_m_s`; the gust was zero).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct AeroelasticStateBeforeGust {
    pub header: Header,
    pub step: u64,
    pub sim_time_s: f64,
    pub true_airspeed_m_s: f64,
    pub air_density_kg_m3: f64,
    pub reduced_velocity: f64,
    pub commanded_deflection_rad: f64,
    pub pitch_rad: f64,
    pub pitch_rate_rad_s: f64,
    pub plunge_m: f64,
    pub plunge_rate_m_s: f64,
    pub induced_flow_m_s: f64,
}

impl From<AeroelasticStateBeforeGust> for AeroelasticState {
    fn from(b: AeroelasticStateBeforeGust) -> Self {
        AeroelasticState {
            header: b.header,
            step: b.step,
            sim_time_s: b.sim_time_s,
            true_airspeed_m_s: b.true_airspeed_m_s,
            air_density_kg_m3: b.air_density_kg_m3,
            reduced_velocity: b.reduced_velocity,
            commanded_deflection_rad: b.commanded_deflection_rad,
            pitch_rad: b.pitch_rad,
            pitch_rate_rad_s: b.pitch_rate_rad_s,
            plunge_m: b.plunge_m,
            plunge_rate_m_s: b.plunge_rate_m_s,
            induced_flow_m_s: b.induced_flow_m_s,
            gust_velocity_m_s: 0.0,
        }
    }
}

/// `freeplay_msgs/Gust`: a measured vertical gust, positive down.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Gust {
    pub header: Header,
    pub vertical_velocity_m_s: f64,
}

/// `freeplay_msgs/FlutterStatus`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FlutterStatus {
    pub header: Header,
    pub step: u64,
    pub state: u8,
    pub flag: bool,
    pub amplitude_rad: f64,
    pub frequency_hz: f64,
    pub period: u32,
    pub growth_rate_per_s: f64,
    pub damping_ratio: f64,
    pub linear_flutter_airspeed_m_s: f64,
    pub flutter_margin: f64,
    pub measured_flutter_airspeed_m_s: f64,
    pub measured_flutter_margin: f64,
}

/// `freeplay_msgs/InputEvent` (recorded only).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct InputEvent {
    pub header: Header,
    pub step: u64,
    pub kind: u8,
    pub true_airspeed_m_s: f64,
    pub air_density_kg_m3: f64,
    pub deflection_rad: f64,
    /// SETTING: the parameter's name (relative to the surface in
    /// `frame_id`, or the node's when that is empty); "" otherwise.
    pub parameter: String,
    /// SETTING: the value set (an integer or a bool as a float64).
    pub value: f64,
}

impl InputEvent {
    pub const AIR_DATA: u8 = 0;
    pub const COMMAND: u8 = 1;
    pub const RESET: u8 = 2;
    pub const SETTING: u8 = 3;
    pub const GUST: u8 = 4;
}

/// `std_msgs/Bool`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Bool {
    pub data: bool,
}

/// `diagnostic_msgs/KeyValue`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// `diagnostic_msgs/DiagnosticStatus`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// OK = 0, WARN = 1, ERROR = 2, STALE = 3.
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/DiagnosticArray`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

/// `rosgraph_msgs/Clock`: simulated time, on `/clock` (the `use_sim_time`
/// convention).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Clock {
    pub clock: Time,
}

/// `std_msgs/Float64`: a measured signal, for `freeplay watch` and `analyze`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Float64 {
    pub data: f64,
}

/// `geometry_msgs/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

/// `geometry_msgs/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `sensor_msgs/Imu`: a measured signal (`angular_velocity.y`, …).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Imu {
    pub header: Header,
    pub orientation: Quaternion,
    pub orientation_covariance: [f64; 9],
    pub angular_velocity: Vector3,
    pub angular_velocity_covariance: [f64; 9],
    pub linear_acceleration: Vector3,
    pub linear_acceleration_covariance: [f64; 9],
}

/// The `.msg` text of every type, by full name (`pkg/msg/Type`).
pub const DEFINITIONS: &[(&str, &str)] = &[
    ("freeplay_msgs/msg/Airspeed", include_str!("../msgs/msg/Airspeed.msg")),
    ("freeplay_msgs/msg/SurfaceCommand", include_str!("../msgs/msg/SurfaceCommand.msg")),
    ("freeplay_msgs/msg/AeroelasticState", include_str!("../msgs/msg/AeroelasticState.msg")),
    ("freeplay_msgs/msg/FlutterStatus", include_str!("../msgs/msg/FlutterStatus.msg")),
    ("freeplay_msgs/msg/InputEvent", include_str!("../msgs/msg/InputEvent.msg")),
    ("freeplay_msgs/msg/Gust", include_str!("../msgs/msg/Gust.msg")),
    ("std_msgs/msg/Header", "builtin_interfaces/Time stamp\nstring frame_id\n"),
    ("builtin_interfaces/msg/Time", "int32 sec\nuint32 nanosec\n"),
    ("std_msgs/msg/Bool", "bool data\n"),
    ("std_msgs/msg/Float64", "float64 data\n"),
    ("rosgraph_msgs/msg/Clock", "builtin_interfaces/Time clock\n"),
    ("geometry_msgs/msg/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"),
    ("geometry_msgs/msg/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
    (
        "sensor_msgs/msg/Imu",
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
    ),
    ("diagnostic_msgs/msg/KeyValue", "string key\nstring value\n"),
    (
        "diagnostic_msgs/msg/DiagnosticStatus",
        "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\nstring message\nstring hardware_id\ndiagnostic_msgs/KeyValue[] values\n",
    ),
    ("diagnostic_msgs/msg/DiagnosticArray", "std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n"),
    // rcl_interfaces (Jazzy): the parameter services and /parameter_events.
    (
        "rcl_interfaces/msg/ParameterValue",
        "uint8 type\nbool bool_value\nint64 integer_value\nfloat64 double_value\nstring string_value\nbyte[] byte_array_value\nbool[] bool_array_value\nint64[] integer_array_value\nfloat64[] double_array_value\nstring[] string_array_value\n",
    ),
    ("rcl_interfaces/msg/Parameter", "string name\nParameterValue value\n"),
    (
        "rcl_interfaces/msg/ParameterEvent",
        "builtin_interfaces/Time stamp\nstring node\nParameter[] new_parameters\nParameter[] changed_parameters\nParameter[] deleted_parameters\n",
    ),
    ("rcl_interfaces/msg/FloatingPointRange", "float64 from_value\nfloat64 to_value\nfloat64 step\n"),
    ("rcl_interfaces/msg/IntegerRange", "int64 from_value\nint64 to_value\nuint64 step\n"),
    (
        "rcl_interfaces/msg/ParameterDescriptor",
        "string name\nuint8 type\nstring description\nstring additional_constraints\nbool read_only false\nbool dynamic_typing false\nFloatingPointRange[<=1] floating_point_range\nIntegerRange[<=1] integer_range\n",
    ),
    ("rcl_interfaces/msg/SetParametersResult", "bool successful\nstring reason\n"),
    ("rcl_interfaces/msg/ListParametersResult", "string[] names\nstring[] prefixes\n"),
    // The introspection event every service type carries (Iron and later).
    (
        "service_msgs/msg/ServiceEventInfo",
        "uint8 REQUEST_SENT = 0\nuint8 REQUEST_RECEIVED = 1\nuint8 RESPONSE_SENT = 2\nuint8 RESPONSE_RECEIVED = 3\nuint8 event_type\nbuiltin_interfaces/Time stamp\nchar[16] client_gid\nint64 sequence_number\n",
    ),
];

/// The `.srv` text of every service type the node serves, by full name
/// (`pkg/srv/Type`): the request's fields, `---`, the response's.
pub const SERVICE_DEFINITIONS: &[(&str, &str)] = &[
    ("rcl_interfaces/srv/ListParameters", "uint64 DEPTH_RECURSIVE=0\nstring[] prefixes\nuint64 depth\n---\nListParametersResult result\n"),
    ("rcl_interfaces/srv/GetParameters", "string[] names\n---\nParameterValue[] values\n"),
    ("rcl_interfaces/srv/GetParameterTypes", "string[] names\n---\nuint8[] types\n"),
    ("rcl_interfaces/srv/SetParameters", "Parameter[] parameters\n---\nSetParametersResult[] results\n"),
    ("rcl_interfaces/srv/SetParametersAtomically", "Parameter[] parameters\n---\nSetParametersResult result\n"),
    ("rcl_interfaces/srv/DescribeParameters", "string[] names\n---\nParameterDescriptor[] descriptors\n"),
    ("std_srvs/srv/Trigger", "---\nbool success\nstring message\n"),
];

/// The `.msg` text of `full_name` (`pkg/msg/Type`).
pub fn definition(full_name: &str) -> Option<&'static str> {
    DEFINITIONS.iter().find(|(name, _)| *name == full_name).map(|(_, text)| *text)
}

/// Field (type, name) pairs of a `.msg` text, constants and comments skipped.
pub fn fields(text: &str) -> Vec<(String, String)> {
    text.lines()
        .map(|line| line.split('#').next().unwrap_or("").trim())
        .filter_map(|line| {
            // A constant has `=` after its type (`uint8 OK=0`); a bounded
            // type has one in it (`string<=8`, `Range[<=1]`).
            let (ty, rest) = line.split_once(char::is_whitespace)?;
            let name = rest.split_whitespace().next()?;
            (!rest.contains('=')).then(|| (ty.to_string(), name.to_string()))
        })
        .collect()
}

/// Resolves a field type as written in `package`'s `.msg` (`Header`,
/// `std_msgs/Header`, `pkg/Type`) to its full name, or None for a primitive.
pub fn resolve(package: &str, field_type: &str) -> Option<String> {
    let base = field_type.trim_end_matches("[]");
    if is_primitive(base) {
        return None;
    }
    Some(match base.split_once('/') {
        // Already full (`pkg/srv/Type_Request`, in a service's own parts).
        Some((_, rest)) if rest.contains('/') => base.to_string(),
        Some((pkg, ty)) => format!("{pkg}/msg/{ty}"),
        None if base == "Header" => "std_msgs/msg/Header".to_string(),
        None => format!("{package}/msg/{base}"),
    })
}

/// Whether `t` is a ROS 2 primitive type.
pub fn is_primitive(t: &str) -> bool {
    matches!(
        t,
        "bool" | "byte" | "char" | "int8" | "uint8" | "int16" | "uint16" | "int32" | "uint32" | "int64" | "uint64"
            | "float32" | "float64" | "string"
    )
}

/// The `ros2msg` schema text rosbag2 writes: the type's `.msg`, then every
/// dependency (depth first, once each) after a line of 80 `=` and
/// `MSG: pkg/msg/Type`.
pub fn schema_text(full_name: &str) -> Option<String> {
    let mut out = definition(full_name)?.to_string();
    let mut seen = vec![full_name.to_string()];
    fn walk(name: &str, out: &mut String, seen: &mut Vec<String>) {
        let Some(text) = definition(name) else { return };
        let package = name.split('/').next().unwrap_or("");
        for (ty, _) in fields(text) {
            if let Some(dep) = resolve(package, &ty) {
                if !seen.contains(&dep) {
                    seen.push(dep.clone());
                    if let Some(dep_text) = definition(&dep) {
                        out.push_str(&"=".repeat(80));
                        out.push('\n');
                        out.push_str(&format!("MSG: {}\n", dep.replace("/msg/", "/")));
                        out.push_str(dep_text);
                    }
                    walk(&dep, out, seen);
                }
            }
        }
    }
    walk(full_name, &mut out, &mut seen);
    Some(out)
}
