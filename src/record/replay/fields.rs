//! Naming the first differing field of two messages, bit for bit (a
//! mismatch names `pitch_rad`, not "bytes differ").

use crate::msgs::{AeroelasticState, Bool, FlutterStatus, Time};
use crate::record::format::decode;

/// A field value, compared bit for bit.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    F(u64),
    U(u64),
    I(i64),
    B(bool),
    S(String),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::F(bits) => write!(f, "{:?} (0x{bits:016x})", f64::from_bits(*bits)),
            Value::U(v) => write!(f, "{v}"),
            Value::I(v) => write!(f, "{v}"),
            Value::B(v) => write!(f, "{v}"),
            Value::S(v) => write!(f, "{v:?}"),
        }
    }
}

fn time_fields(t: &Time, out: &mut Vec<(&'static str, Value)>) {
    out.push(("header.stamp.sec", Value::I(t.sec as i64)));
    out.push(("header.stamp.nanosec", Value::U(t.nanosec as u64)));
}

/// Flattened fields, in wire order, for naming the first difference.
pub trait Fields {
    fn fields(&self) -> Vec<(&'static str, Value)>;
}

impl Fields for AeroelasticState {
    fn fields(&self) -> Vec<(&'static str, Value)> {
        let mut v = Vec::new();
        time_fields(&self.header.stamp, &mut v);
        v.push(("header.frame_id", Value::S(self.header.frame_id.clone())));
        v.push(("step", Value::U(self.step)));
        for (name, x) in [
            ("sim_time_s", self.sim_time_s),
            ("true_airspeed_m_s", self.true_airspeed_m_s),
            ("air_density_kg_m3", self.air_density_kg_m3),
            ("reduced_velocity", self.reduced_velocity),
            ("commanded_deflection_rad", self.commanded_deflection_rad),
            ("pitch_rad", self.pitch_rad),
            ("pitch_rate_rad_s", self.pitch_rate_rad_s),
            ("plunge_m", self.plunge_m),
            ("plunge_rate_m_s", self.plunge_rate_m_s),
            ("induced_flow_m_s", self.induced_flow_m_s),
            ("gust_velocity_m_s", self.gust_velocity_m_s),
        ] {
            v.push((name, Value::F(x.to_bits())));
        }
        v
    }
}

impl Fields for FlutterStatus {
    fn fields(&self) -> Vec<(&'static str, Value)> {
        let mut v = Vec::new();
        time_fields(&self.header.stamp, &mut v);
        v.push(("header.frame_id", Value::S(self.header.frame_id.clone())));
        v.push(("step", Value::U(self.step)));
        v.push(("state", Value::U(self.state as u64)));
        v.push(("flag", Value::B(self.flag)));
        v.push(("amplitude_rad", Value::F(self.amplitude_rad.to_bits())));
        v.push(("frequency_hz", Value::F(self.frequency_hz.to_bits())));
        v.push(("period", Value::U(self.period as u64)));
        for (name, x) in [
            ("growth_rate_per_s", self.growth_rate_per_s),
            ("damping_ratio", self.damping_ratio),
            ("linear_flutter_airspeed_m_s", self.linear_flutter_airspeed_m_s),
            ("flutter_margin", self.flutter_margin),
            ("measured_flutter_airspeed_m_s", self.measured_flutter_airspeed_m_s),
            ("measured_flutter_margin", self.measured_flutter_margin),
        ] {
            v.push((name, Value::F(x.to_bits())));
        }
        v
    }
}

impl Fields for Bool {
    fn fields(&self) -> Vec<(&'static str, Value)> {
        vec![("data", Value::B(self.data))]
    }
}

/// Names the first field where `recorded` (CDR) differs from `replayed`.
pub fn first_difference<T: Fields + serde::de::DeserializeOwned>(recorded: &[u8], replayed: &T) -> (String, String, String) {
    match decode::<T>(recorded) {
        None => ("payload".into(), format!("{} undecodable bytes", recorded.len()), "a valid message".into()),
        Some(r) => {
            for ((name, a), (_, b)) in r.fields().into_iter().zip(replayed.fields()) {
                if a != b {
                    return (name.to_string(), a.to_string(), b.to_string());
                }
            }
            ("payload".into(), "bytes differ".into(), "(no field differs: padding or trailing bytes)".into())
        }
    }
}


/// The first field where `recorded` and `replayed` differ, bit for bit,
/// leaving out the fields named in `ignored` (None: they agree).
pub fn first_difference_ignoring<T: Fields>(recorded: &T, replayed: &T, ignored: &[String]) -> Option<(String, String, String)> {
    recorded
        .fields()
        .into_iter()
        .zip(replayed.fields())
        .find(|((name, a), (_, b))| a != b && !ignored.iter().any(|i| i == name))
        .map(|((name, a), (_, b))| (name.to_string(), a.to_string(), b.to_string()))
}

/// Decodes a state, also of recordings made before `gust_velocity_m_s` was
/// added to it (their CDR ends after `induced_flow_m_s`; the gust was zero).
pub fn decode_state(data: &[u8]) -> Option<AeroelasticState> {
    decode::<AeroelasticState>(data).or_else(|| decode::<crate::msgs::AeroelasticStateBeforeGust>(data).map(Into::into))
}
