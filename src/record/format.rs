//! What makes a file a freeplay recording (the metadata record's name and
//! format tag), the CDR encoding of its payloads, and the recorder's errors.

use std::path::PathBuf;

use byteorder::LittleEndian;
use serde::Serialize;
use thiserror::Error;

/// Name of the metadata record that makes a file a freeplay recording.
pub const METADATA_NAME: &str = "freeplay";
/// Format of the recording, bumped on an incompatible change of layout.
pub const FORMAT: &str = "freeplay-recording/1";
/// The metadata record that ends a part the recorder could not finish (a
/// full disk, an I/O error): its `reason` says why, and readers report it
/// instead of a crash. See [`crate::record::writer`].
pub const STOPPED_NAME: &str = "freeplay.recorder_stopped";

/// Errors of the recorder.
#[derive(Debug, Error)]
pub enum RecordError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: MCAP: {source}")]
    Mcap { path: PathBuf, source: mcap::McapError },
    #[error("encoding a message")]
    Encode(#[from] cdr_encoding::Error),
    #[error("no message definition of {0}")]
    NoDefinition(&'static str),
    #[error("recording configuration")]
    Config(#[from] crate::config::ConfigError),
    #[error("the recorder thread panicked")]
    Panicked,
}

/// CDR with the 4-byte encapsulation header (little endian), as on the wire.
pub fn encode<T: Serialize>(message: &T, out: &mut Vec<u8>) -> Result<(), RecordError> {
    out.clear();
    out.extend_from_slice(&[0, 1, 0, 0]);
    Ok(cdr_encoding::to_writer::<_, LittleEndian, _>(&mut *out, message)?)
}

/// The inverse of [`encode`]: a little-endian CDR payload with its
/// encapsulation header, or None if it is not one or does not decode.
pub fn decode<T: serde::de::DeserializeOwned>(data: &[u8]) -> Option<T> {
    if data.len() < 4 || data[..2] != [0, 1] {
        return None;
    }
    cdr_encoding::from_bytes::<T, LittleEndian>(&data[4..]).ok().map(|(m, _)| m)
}

/// Decodes an input event, also of recordings made before `parameter` and
/// `value` were added to it (their CDR ends after `deflection_rad`).
pub fn decode_input_event(data: &[u8]) -> Option<crate::msgs::InputEvent> {
    #[derive(serde::Deserialize)]
    struct Before {
        header: crate::msgs::Header,
        step: u64,
        kind: u8,
        true_airspeed_m_s: f64,
        air_density_kg_m3: f64,
        deflection_rad: f64,
    }
    decode::<crate::msgs::InputEvent>(data).or_else(|| {
        decode::<Before>(data).map(|b| crate::msgs::InputEvent {
            header: b.header,
            step: b.step,
            kind: b.kind,
            true_airspeed_m_s: b.true_airspeed_m_s,
            air_density_kg_m3: b.air_density_kg_m3,
            deflection_rad: b.deflection_rad,
            parameter: String::new(),
            value: 0.0,
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{Airspeed, Header, Time};

    #[test]
    fn encode_and_decode_are_inverse_and_refuse_what_is_not_cdr_le() {
        let m = Airspeed { header: Header { stamp: Time { sec: 3, nanosec: 7 }, frame_id: "air".into() }, true_airspeed_m_s: 41.5, air_density_kg_m3: 1.2 };
        let mut bytes = Vec::new();
        encode(&m, &mut bytes).unwrap();
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(decode::<Airspeed>(&bytes), Some(m));
        assert_eq!(decode::<Airspeed>(&bytes[..10]), None);
        let mut big_endian = bytes.clone();
        big_endian[1] = 0;
        assert_eq!(decode::<Airspeed>(&big_endian), None);
    }
}
