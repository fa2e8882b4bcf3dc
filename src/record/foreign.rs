//! Reading any rosbag2 MCAP (`ros2msg` schemas, `cdr` messages), not only
//! freeplay's own recordings: a log from `ros2 bag record` on an aircraft or
//! a rig. `analyze` takes measured signals from it and `resim` takes the
//! airspeed and commands to fly the model through.
//!
//! A message is decoded by its channel's schema name into the mirror of one
//! of the types below, then a field is picked by a dotted path
//! (`angular_velocity.y`) through its serde form, so every field of every
//! supported type is reachable without a hand-written table.

use std::path::{Path, PathBuf};

use byteorder::{BigEndian, LittleEndian};
use thiserror::Error;

use crate::msgs::{AeroelasticState, Airspeed, Float64, Imu, SurfaceCommand};

/// Why a log cannot be read, or a field taken from it.
#[derive(Debug, Error)]
pub enum ForeignError {
    #[error("{path}: cannot read: {reason}")]
    Unreadable { path: PathBuf, reason: String },
    #[error("topic {topic}: type {schema} is not one freeplay reads (supported: {})", SUPPORTED.join(", "))]
    UnsupportedType { topic: String, schema: String },
    #[error("topic {topic}: {schema} has no numeric field {field:?} (fields: {available})")]
    NoField { topic: String, schema: String, field: String, available: String },
}

/// The types whose fields can be read.
pub const SUPPORTED: &[&str] = &[
    "std_msgs/msg/Float64",
    "sensor_msgs/msg/Imu",
    "freeplay_msgs/msg/AeroelasticState",
    "freeplay_msgs/msg/Airspeed",
    "freeplay_msgs/msg/SurfaceCommand",
];

/// One message of a log.
#[derive(Debug, Clone)]
pub struct LogMessage {
    pub topic: String,
    /// The channel's schema name, `pkg/msg/Type`.
    pub schema: String,
    pub log_time_ns: u64,
    pub data: Vec<u8>,
}

/// Every message of an MCAP file, in file order. A file cut short is read
/// up to its last complete record, and the second value says why it ended.
pub fn read_log(path: &Path) -> Result<(Vec<LogMessage>, Option<String>), ForeignError> {
    let bytes = std::fs::read(path).map_err(|e| ForeignError::Unreadable { path: path.to_path_buf(), reason: e.to_string() })?;
    if bytes.len() < 8 || &bytes[..8] != mcap::MAGIC {
        return Err(ForeignError::Unreadable { path: path.to_path_buf(), reason: "no MCAP magic at the start".into() });
    }
    // The replay's reader, with every CRC checked and record lengths bounded
    // (the `mcap` crate's MessageStream would try to allocate whatever a
    // damaged length field says).
    let mut reader = crate::record::replay::integrity::Sans::new(&bytes);
    let mut schemas: std::collections::HashMap<u16, String> = Default::default();
    let mut channels: std::collections::HashMap<u16, (String, String)> = Default::default();
    let mut out = Vec::new();
    let damaged = |out: Vec<LogMessage>, why: String| Ok((out, Some(format!("{}: read up to a damaged or missing record ({why})", path.display()))));
    while let Some(record) = reader.next() {
        match record {
            Ok(mcap::records::Record::Schema { header, .. }) => {
                schemas.insert(header.id, header.name);
            }
            Ok(mcap::records::Record::Channel(c)) => {
                let schema = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                channels.insert(c.id, (c.topic, schema));
            }
            Ok(mcap::records::Record::Message { header, data }) => {
                let Some((topic, schema)) = channels.get(&header.channel_id) else {
                    return damaged(out, format!("a message on unknown channel {}", header.channel_id));
                };
                out.push(LogMessage { topic: topic.clone(), schema: schema.clone(), log_time_ns: header.log_time, data: data.into_owned() });
            }
            Ok(_) => {}
            Err(mcap::McapError::UnexpectedEof) => return damaged(out, "the file ends inside a record".into()),
            Err(e) => {
                let why = reader.corruption(e).to_string();
                return damaged(out, why);
            }
        }
    }
    Ok((out, None))
}

/// The topics of a log with their types, in first-seen order.
#[derive(Debug, Clone, Default)]
pub struct LogTopics(Vec<(String, String)>);

impl LogTopics {
    pub fn of(messages: &[LogMessage]) -> Self {
        let mut seen: Vec<(String, String)> = Vec::new();
        for m in messages {
            if !seen.iter().any(|(t, _)| *t == m.topic) {
                seen.push((m.topic.clone(), m.schema.clone()));
            }
        }
        Self(seen)
    }

    /// The schema name of `topic`, if the log has it.
    pub fn schema(&self, topic: &str) -> Option<&str> {
        self.0.iter().find(|(t, _)| t == topic).map(|(_, s)| s.as_str())
    }

    /// `topic [type], …`, for error messages.
    pub fn listing(&self) -> String {
        self.0.iter().map(|(t, s)| format!("{t} [{s}]")).collect::<Vec<_>>().join(", ")
    }
}

/// CDR with either encapsulation (little or big endian).
fn decode<T: serde::de::DeserializeOwned>(data: &[u8]) -> Option<T> {
    if data.len() < 4 {
        return None;
    }
    match data[..2] {
        [0, 1] => cdr_encoding::from_bytes::<T, LittleEndian>(&data[4..]).ok().map(|(m, _)| m),
        [0, 0] => cdr_encoding::from_bytes::<T, BigEndian>(&data[4..]).ok().map(|(m, _)| m),
        _ => None,
    }
}

/// The message as JSON (its serde form), or None if it does not decode.
pub fn to_value(schema: &str, data: &[u8]) -> Option<Result<serde_json::Value, ()>> {
    fn json<T: serde::Serialize>(m: Option<T>) -> Option<Result<serde_json::Value, ()>> {
        m.map(|m| serde_json::to_value(m).map_err(|_| ()))
    }
    match schema {
        "std_msgs/msg/Float64" => json(decode::<Float64>(data)),
        "sensor_msgs/msg/Imu" => json(decode::<Imu>(data)),
        // Recordings made before the gust field end their states without it.
        "freeplay_msgs/msg/AeroelasticState" => json(decode::<AeroelasticState>(data).or_else(|| decode::<crate::msgs::AeroelasticStateBeforeGust>(data).map(Into::into))),
        "freeplay_msgs/msg/Airspeed" => json(decode::<Airspeed>(data)),
        "freeplay_msgs/msg/SurfaceCommand" => json(decode::<SurfaceCommand>(data)),
        "freeplay_msgs/msg/Gust" => json(decode::<crate::msgs::Gust>(data)),
        _ => Some(Err(())),
    }
}

/// Picks numeric fields out of one topic's messages.
#[derive(Debug, Clone)]
pub struct FieldReader {
    pub topic: String,
    pub schema: String,
    path: Vec<String>,
}

/// One value read: the message stamp (header, else the log time) and the value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    pub stamp_ns: i64,
    /// Whether the stamp came from the message's header.
    pub stamped: bool,
    pub value: f64,
}

impl FieldReader {
    /// A reader of `field` (dotted) on `topic`, whose type is `schema`.
    /// Checks the type is supported and the field exists and is numeric,
    /// on a default message of the type.
    pub fn new(topic: &str, schema: &str, field: &str) -> Result<Self, ForeignError> {
        let probe = default_value(schema).ok_or_else(|| ForeignError::UnsupportedType { topic: topic.into(), schema: schema.into() })?;
        let path: Vec<String> = field.split('.').map(str::to_string).collect();
        if lookup(&probe, &path).and_then(|v| v.as_f64()).is_none() {
            return Err(ForeignError::NoField { topic: topic.into(), schema: schema.into(), field: field.into(), available: numeric_fields(&probe, "").join(", ") });
        }
        Ok(Self { topic: topic.into(), schema: schema.into(), path })
    }

    /// The field of one message (None: the message does not decode). A
    /// non-finite value is returned as it is, for the caller to count.
    pub fn read(&self, message: &LogMessage) -> Option<Reading> {
        let value = to_value(&self.schema, &message.data)?.ok()?;
        let number = lookup(&value, &self.path)?.as_f64().unwrap_or(f64::NAN);
        let stamp = value.get("header").and_then(|h| h.get("stamp")).and_then(|s| Some(s.get("sec")?.as_i64()? * 1_000_000_000 + s.get("nanosec")?.as_i64()?));
        Some(match stamp {
            Some(ns) if ns > 0 => Reading { stamp_ns: ns, stamped: true, value: number },
            _ => Reading { stamp_ns: message.log_time_ns as i64, stamped: false, value: number },
        })
    }
}

fn default_value(schema: &str) -> Option<serde_json::Value> {
    let v = match schema {
        "std_msgs/msg/Float64" => serde_json::to_value(Float64::default()),
        "sensor_msgs/msg/Imu" => serde_json::to_value(Imu::default()),
        "freeplay_msgs/msg/AeroelasticState" => serde_json::to_value(AeroelasticState::default()),
        "freeplay_msgs/msg/Airspeed" => serde_json::to_value(Airspeed::default()),
        "freeplay_msgs/msg/SurfaceCommand" => serde_json::to_value(SurfaceCommand::default()),
        "freeplay_msgs/msg/Gust" => serde_json::to_value(crate::msgs::Gust::default()),
        _ => return None,
    };
    v.ok()
}

fn lookup<'v>(value: &'v serde_json::Value, path: &[String]) -> Option<&'v serde_json::Value> {
    path.iter().try_fold(value, |v, key| v.get(key.as_str()))
}

/// The dotted names of every numeric field (the header's stamp excepted).
fn numeric_fields(value: &serde_json::Value, prefix: &str) -> Vec<String> {
    match value {
        serde_json::Value::Object(map) => map
            .iter()
            .filter(|(k, _)| k.as_str() != "header")
            .flat_map(|(k, v)| numeric_fields(v, &if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") }))
            .collect(),
        serde_json::Value::Number(_) => vec![prefix.to_string()],
        _ => Vec::new(),
    }
}

/// The default field of a type when `--field` is not given.
pub fn default_field(schema: &str) -> Option<&'static str> {
    match schema {
        "std_msgs/msg/Float64" => Some("data"),
        "sensor_msgs/msg/Imu" => Some("angular_velocity.y"),
        "freeplay_msgs/msg/AeroelasticState" => Some("pitch_rad"),
        "freeplay_msgs/msg/Airspeed" => Some("true_airspeed_m_s"),
        "freeplay_msgs/msg/SurfaceCommand" => Some("deflection_rad"),
        "freeplay_msgs/msg/Gust" => Some("vertical_velocity_m_s"),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn imu_fields_are_found_by_dotted_path_and_unknown_ones_listed() {
        let reader = FieldReader::new("/imu", "sensor_msgs/msg/Imu", "angular_velocity.y").unwrap();
        let imu = Imu { angular_velocity: crate::msgs::Vector3 { x: 0.0, y: 1.5, z: 0.0 }, ..Default::default() };
        let mut data = Vec::new();
        crate::record::format::encode(&imu, &mut data).unwrap();
        let m = LogMessage { topic: "/imu".into(), schema: "sensor_msgs/msg/Imu".into(), log_time_ns: 7, data };
        let r = reader.read(&m).unwrap();
        assert_eq!((r.value, r.stamped, r.stamp_ns), (1.5, false, 7));
        let e = FieldReader::new("/imu", "sensor_msgs/msg/Imu", "angular_velocity.q").unwrap_err().to_string();
        assert!(e.contains("angular_velocity.y") && e.contains("linear_acceleration.z"), "{e}");
        assert!(FieldReader::new("/x", "nav_msgs/msg/Odometry", "a").is_err());
    }
}
