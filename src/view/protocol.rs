//! The Foxglove WebSocket protocol (`foxglove.sdk.v1`, and its earlier name
//! `foxglove.websocket.v1`, which Foxglove's app, Lichtblick and
//! PlotJuggler still offer), as pure data: the JSON operations the server
//! sends and takes, and the binary frames. Written from the protocol's
//! specification (github.com/foxglove/ws-protocol, docs/spec.md); no I/O.

use serde::Serialize;
use serde_json::{json, Value as Json};

use crate::step::settings::Kind;
use crate::step::Value;

/// The subprotocols this server speaks, preferred first.
pub const SUBPROTOCOLS: &[&str] = &["foxglove.sdk.v1", "foxglove.websocket.v1"];

/// Binary opcodes, server to client.
pub const OP_MESSAGE_DATA: u8 = 0x01;
pub const OP_TIME: u8 = 0x02;
pub const OP_SERVICE_RESPONSE: u8 = 0x03;
/// Binary opcodes, client to server.
pub const OP_CLIENT_MESSAGE: u8 = 0x01;
pub const OP_SERVICE_REQUEST: u8 = 0x02;

/// The subprotocol to answer with, from the client's
/// `Sec-WebSocket-Protocol` header (comma-separated), if one is ours.
pub fn choose_subprotocol(offered: &str) -> Option<&'static str> {
    let offered: Vec<&str> = offered.split(',').map(str::trim).collect();
    SUBPROTOCOLS.iter().copied().find(|p| offered.contains(p))
}

/// One advertised channel: a topic, its ros2msg schema and CDR messages.
#[derive(Debug, Clone, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct Channel {
    pub id: u32,
    pub topic: String,
    pub encoding: &'static str,
    pub schema_name: String,
    pub schema: String,
    pub schema_encoding: &'static str,
}

/// One advertised service.
#[derive(Debug, Clone)]
pub struct Service {
    pub id: u32,
    pub name: String,
    pub type_name: String,
    pub request_schema: String,
    pub response_schema: String,
}

pub fn server_info(name: &str, capabilities: &[&str], session_id: &str, metadata: &[(&str, String)]) -> String {
    let metadata: serde_json::Map<String, Json> = metadata.iter().map(|(k, v)| (k.to_string(), Json::String(v.clone()))).collect();
    json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": capabilities,
        "supportedEncodings": ["cdr", "json"],
        "metadata": metadata,
        "sessionId": session_id,
    })
    .to_string()
}

pub fn advertise(channels: &[Channel]) -> String {
    json!({ "op": "advertise", "channels": channels }).to_string()
}

/// Services, in both of the spec's forms: `request`/`response` objects
/// (current) and `requestSchema`/`responseSchema` strings (earlier clients).
pub fn advertise_services(services: &[Service]) -> String {
    let services: Vec<Json> = services
        .iter()
        .map(|s| {
            let part = |suffix: &str, schema: &str| json!({ "encoding": "cdr", "schemaName": format!("{}_{suffix}", s.type_name), "schemaEncoding": "ros2msg", "schema": schema });
            json!({
                "id": s.id,
                "name": s.name,
                "type": s.type_name,
                "request": part("Request", &s.request_schema),
                "response": part("Response", &s.response_schema),
                "requestSchema": s.request_schema,
                "responseSchema": s.response_schema,
            })
        })
        .collect();
    json!({ "op": "advertiseServices", "services": services }).to_string()
}

/// `level`: 0 info, 1 warning, 2 error.
pub fn status(level: u8, message: &str) -> String {
    json!({ "op": "status", "level": level, "message": message }).to_string()
}

pub fn service_call_failure(service_id: u32, call_id: u32, message: &str) -> String {
    json!({ "op": "serviceCallFailure", "serviceId": service_id, "callId": call_id, "message": message }).to_string()
}

/// A parameter's value in the protocol: a number or a bool, with its type
/// (`float64` tells a double that happens to be whole from an integer).
pub fn parameter(name: &str, value: Value) -> Json {
    match value {
        Value::Bool(b) => json!({ "name": name, "value": b }),
        Value::Integer(i) => json!({ "name": name, "value": i }),
        Value::Double(x) if x.is_finite() => json!({ "name": name, "value": x, "type": "float64" }),
        // JSON has no NaN or infinity: the protocol's way is no value.
        Value::Double(_) => json!({ "name": name, "type": "float64" }),
    }
}

pub fn parameter_values(values: &[(String, Value)], id: Option<&str>) -> String {
    let parameters: Vec<Json> = values.iter().map(|(n, v)| parameter(n, *v)).collect();
    let mut op = json!({ "op": "parameterValues", "parameters": parameters });
    if let Some(id) = id {
        op["id"] = Json::String(id.to_string());
    }
    op.to_string()
}

/// A client's parameter value as the node's type for it, `kind`: JSON
/// numbers carry no type, so a whole number sets a double too.
pub fn value_of(json: &Json, kind: Kind) -> Result<Value, String> {
    match (kind, json) {
        (Kind::Bool, Json::Bool(b)) => Ok(Value::Bool(*b)),
        (Kind::Integer, Json::Number(n)) => n.as_i64().map(Value::Integer).ok_or_else(|| format!("{n} is not an integer")),
        (Kind::Double, Json::Number(n)) => n.as_f64().map(Value::Double).ok_or_else(|| format!("{n} is not a number")),
        (kind, other) => Err(format!("{other} is not a value of type {}", kind.name())),
    }
}

/// Message Data: opcode, subscription id, receive time (ns), payload.
pub fn message_data(subscription: u32, time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(13 + payload.len());
    out.push(OP_MESSAGE_DATA);
    out.extend_from_slice(&subscription.to_le_bytes());
    out.extend_from_slice(&time_ns.to_le_bytes());
    out.extend_from_slice(payload);
    out
}

pub fn time(time_ns: u64) -> Vec<u8> {
    let mut out = Vec::with_capacity(9);
    out.push(OP_TIME);
    out.extend_from_slice(&time_ns.to_le_bytes());
    out
}

pub fn service_response(service_id: u32, call_id: u32, encoding: &str, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(13 + encoding.len() + payload.len());
    out.push(OP_SERVICE_RESPONSE);
    out.extend_from_slice(&service_id.to_le_bytes());
    out.extend_from_slice(&call_id.to_le_bytes());
    out.extend_from_slice(&(encoding.len() as u32).to_le_bytes());
    out.extend_from_slice(encoding.as_bytes());
    out.extend_from_slice(payload);
    out
}

/// A binary frame from a client.
#[derive(Debug, Clone, PartialEq)]
pub enum ClientBinary<'a> {
    Message { channel: u32, payload: &'a [u8] },
    ServiceRequest { service: u32, call: u32, encoding: &'a str, payload: &'a [u8] },
}

/// Parses a client's binary frame; `Err` says what is wrong with it.
pub fn parse_binary(frame: &[u8]) -> Result<ClientBinary<'_>, String> {
    let u32_at = |at: usize| frame.get(at..at + 4).map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")));
    match frame.first() {
        Some(&OP_CLIENT_MESSAGE) => {
            let channel = u32_at(1).ok_or("a message frame shorter than its header")?;
            Ok(ClientBinary::Message { channel, payload: &frame[5..] })
        }
        Some(&OP_SERVICE_REQUEST) => {
            let (service, call, len) = match (u32_at(1), u32_at(5), u32_at(9)) {
                (Some(s), Some(c), Some(l)) => (s, c, l as usize),
                _ => return Err("a service request shorter than its header".into()),
            };
            let encoding = frame.get(13..13 + len).ok_or("a service request's encoding runs past its end")?;
            let encoding = std::str::from_utf8(encoding).map_err(|_| "a service request's encoding is not UTF-8")?;
            Ok(ClientBinary::ServiceRequest { service, call, encoding, payload: &frame[13 + len..] })
        }
        Some(op) => Err(format!("unknown binary opcode {op:#04x}")),
        None => Err("an empty binary frame".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_have_the_spec_layout() {
        let m = message_data(7, 0x0102030405060708, b"ab");
        assert_eq!(m, [1, 7, 0, 0, 0, 8, 7, 6, 5, 4, 3, 2, 1, b'a', b'b']);
        assert_eq!(time(1), [2, 1, 0, 0, 0, 0, 0, 0, 0]);
        let r = service_response(3, 9, "cdr", b"x");
        assert_eq!(r, [3, 3, 0, 0, 0, 9, 0, 0, 0, 3, 0, 0, 0, b'c', b'd', b'r', b'x']);
    }

    #[test]
    fn client_frames_parse_and_malformed_ones_say_why() {
        assert_eq!(parse_binary(&[1, 2, 0, 0, 0, 9]).unwrap(), ClientBinary::Message { channel: 2, payload: &[9] });
        let req = [2, 4, 0, 0, 0, 5, 0, 0, 0, 4, 0, 0, 0, b'j', b's', b'o', b'n', b'{', b'}'];
        assert_eq!(parse_binary(&req).unwrap(), ClientBinary::ServiceRequest { service: 4, call: 5, encoding: "json", payload: b"{}" });
        assert!(parse_binary(&[1, 2]).unwrap_err().contains("shorter"));
        assert!(parse_binary(&req[..14]).unwrap_err().contains("past its end"));
        assert!(parse_binary(&[9]).unwrap_err().contains("0x09"));
        assert!(parse_binary(&[]).is_err());
    }

    #[test]
    fn subprotocol_is_ours_or_none() {
        assert_eq!(choose_subprotocol("foxglove.websocket.v1"), Some("foxglove.websocket.v1"));
        assert_eq!(choose_subprotocol("x, foxglove.sdk.v1"), Some("foxglove.sdk.v1"));
        assert_eq!(choose_subprotocol("chat"), None);
    }

    #[test]
    fn parameter_values_keep_their_types() {
        assert_eq!(value_of(&json!(2), Kind::Double).unwrap(), Value::Double(2.0));
        assert_eq!(value_of(&json!(2), Kind::Integer).unwrap(), Value::Integer(2));
        assert!(value_of(&json!(2.5), Kind::Integer).is_err());
        assert!(value_of(&json!("x"), Kind::Bool).unwrap_err().contains("bool"));
        let v: Json = serde_json::from_str(&parameter_values(&[("a".into(), Value::Double(f64::NAN))], Some("q"))).unwrap();
        assert_eq!(v["id"], "q");
        assert!(v["parameters"][0].get("value").is_none());
    }
}
