//! The Rust mirrors cannot drift from the `.msg` files: every message is
//! serialised to CDR exactly as the node sends it, then decoded field by field
//! by a small reader driven by the embedded `.msg` text, and each decoded value
//! is compared with the struct's own field of that name.

use byteorder::LittleEndian;
use freeplay::msgs::*;
use serde_json::{json, Value};

/// A CDR reader driven by `.msg` text (little endian, alignment from the
/// start of the payload, as CDR has it).
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn align(&mut self, n: usize) {
        self.at = self.at.div_ceil(n) * n;
    }
    fn take(&mut self, n: usize) -> &[u8] {
        self.align(n.min(8));
        let s = &self.bytes[self.at..self.at + n];
        self.at += n;
        s
    }
    fn primitive(&mut self, t: &str) -> Value {
        match t {
            "bool" => json!(self.take(1)[0] != 0),
            "byte" | "uint8" | "char" => json!(self.take(1)[0]),
            "int8" => json!(self.take(1)[0] as i8),
            "uint16" => json!(u16::from_le_bytes(self.take(2).try_into().unwrap())),
            "int16" => json!(i16::from_le_bytes(self.take(2).try_into().unwrap())),
            "uint32" => json!(u32::from_le_bytes(self.take(4).try_into().unwrap())),
            "int32" => json!(i32::from_le_bytes(self.take(4).try_into().unwrap())),
            "uint64" => json!(u64::from_le_bytes(self.take(8).try_into().unwrap())),
            "int64" => json!(i64::from_le_bytes(self.take(8).try_into().unwrap())),
            "float32" => json!(f32::from_le_bytes(self.take(4).try_into().unwrap())),
            "float64" => json!(f64::from_le_bytes(self.take(8).try_into().unwrap())),
            "string" => {
                let n = u32::from_le_bytes(self.take(4).try_into().unwrap()) as usize;
                let s = &self.bytes[self.at..self.at + n];
                self.at += n;
                json!(String::from_utf8(s[..n - 1].to_vec()).unwrap())
            }
            other => panic!("unknown primitive {other}"),
        }
    }
    fn message(&mut self, full_name: &str) -> Value {
        let text = definition(full_name).unwrap_or_else(|| panic!("no definition of {full_name}"));
        let package = full_name.split('/').next().unwrap();
        let mut out = serde_json::Map::new();
        for (ty, name) in fields(text) {
            let value = if let Some(base) = ty.strip_suffix("[]") {
                let n = u32::from_le_bytes(self.take(4).try_into().unwrap()) as usize;
                Value::Array((0..n).map(|_| self.value(package, base)).collect())
            } else {
                self.value(package, &ty)
            };
            out.insert(name, value);
        }
        Value::Object(out)
    }
    fn value(&mut self, package: &str, ty: &str) -> Value {
        match resolve(package, ty) {
            None => self.primitive(ty),
            Some(full) => self.message(&full),
        }
    }
}

fn check<T: serde::Serialize>(full_name: &str, message: &T) {
    let bytes = cdr_encoding::to_vec::<T, LittleEndian>(message).unwrap();
    let mut reader = Reader { bytes: &bytes, at: 0 };
    let decoded = reader.message(full_name);
    assert_eq!(reader.at, bytes.len(), "{full_name}: the .msg describes fewer bytes than the struct sends");
    assert_eq!(decoded, serde_json::to_value(message).unwrap(), "{full_name}: field order or types differ from the .msg");
}

fn header() -> Header {
    Header { stamp: Time { sec: 1_765_000_000, nanosec: 123_456_789 }, frame_id: "stabilator".into() }
}

#[test]
fn every_message_matches_its_msg_file() {
    check("freeplay_msgs/msg/Airspeed", &Airspeed { header: header(), true_airspeed_m_s: 87.25, air_density_kg_m3: 1.225 });
    check("freeplay_msgs/msg/SurfaceCommand", &SurfaceCommand { header: header(), deflection_rad: -0.0523 });
    check(
        "freeplay_msgs/msg/AeroelasticState",
        &AeroelasticState {
            header: header(),
            step: 1 << 40,
            sim_time_s: 1.5,
            true_airspeed_m_s: 2.0,
            air_density_kg_m3: 3.0,
            reduced_velocity: 4.0,
            commanded_deflection_rad: 5.0,
            pitch_rad: 6.0,
            pitch_rate_rad_s: 7.0,
            plunge_m: 8.0,
            plunge_rate_m_s: 9.0,
            induced_flow_m_s: 10.0,
            gust_velocity_m_s: -11.0,
        },
    );
    check("freeplay_msgs/msg/Gust", &freeplay::msgs::Gust { header: header(), vertical_velocity_m_s: -1.5 });
    check(
        "freeplay_msgs/msg/FlutterStatus",
        &FlutterStatus {
            header: header(),
            step: 7,
            state: 2,
            flag: true,
            amplitude_rad: 0.1,
            frequency_hz: 4.5,
            period: 3,
            growth_rate_per_s: -0.2,
            damping_ratio: 0.01,
            linear_flutter_airspeed_m_s: 87.4,
            flutter_margin: 0.25,
            measured_flutter_airspeed_m_s: 61.5,
            measured_flutter_margin: 0.2,
        },
    );
    check(
        "freeplay_msgs/msg/InputEvent",
        &InputEvent { header: header(), step: 99, kind: InputEvent::COMMAND, true_airspeed_m_s: 0.5, air_density_kg_m3: 1.1, deflection_rad: 0.02, ..InputEvent::default() },
    );
    check("freeplay_msgs/msg/InputEvent", &InputEvent { header: header(), step: 7, kind: InputEvent::SETTING, parameter: "detector.hysteresis_rad".into(), value: 1e-3, ..InputEvent::default() });
    check("std_msgs/msg/Bool", &Bool { data: true });
    check("rosgraph_msgs/msg/Clock", &Clock { clock: Time { sec: 12, nanosec: 345_000_000 } });
    check(
        "diagnostic_msgs/msg/DiagnosticArray",
        &DiagnosticArray {
            header: header(),
            status: vec![DiagnosticStatus {
                level: 1,
                name: "freeplay: stabilator".into(),
                message: "ok".into(),
                hardware_id: "sim".into(),
                values: vec![KeyValue { key: "steps".into(), value: "1000".into() }],
            }],
        },
    );
}

#[test]
fn schemas_carry_their_dependencies_like_rosbag2() {
    let text = schema_text("freeplay_msgs/msg/AeroelasticState").unwrap();
    let separator = "=".repeat(80);
    assert!(text.starts_with(include_str!("../msgs/msg/AeroelasticState.msg")));
    assert!(text.contains(&format!("{separator}\nMSG: std_msgs/Header\n")));
    assert!(text.contains(&format!("{separator}\nMSG: builtin_interfaces/Time\n")));
    let diagnostics = schema_text("diagnostic_msgs/msg/DiagnosticArray").unwrap();
    assert_eq!(diagnostics.matches("MSG: ").count(), 4, "Header, Time, DiagnosticStatus, KeyValue:\n{diagnostics}");
}
