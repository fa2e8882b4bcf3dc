//! REP-2016 type hashes (`RIHS01_…`) of the messages freeplay speaks,
//! computed from their `.msg` texts ([`crate::msgs::DEFINITIONS`]) the way
//! `rosidl_generator_type_description` computes them: the SHA-256 of the
//! canonical JSON of the type description. That JSON holds the fields with
//! their type ids and capacities, and the referenced types in name order;
//! default values and constants are left out. Jazzy's rosbag2 writes the
//! hash as each channel's `topic_type_hash`, and rmw_zenoh puts it in every
//! key expression.
//!
//! Written here rather than taken from a crate: the algorithm is a wire
//! contract of ROS 2 itself, and ros2-client's implementation is
//! crate-private. It is checked against the published hashes of
//! `std_msgs/msg/String`, `builtin_interfaces/msg/Time`,
//! `std_msgs/msg/Header` and `geometry_msgs/msg/Vector3`.

use sha2::{Digest, Sha256};

use crate::msgs::{definition, fields, resolve};

/// `type_description_interfaces/msg/FieldType` ids of the base types.
fn primitive_id(t: &str) -> Option<u8> {
    Some(match t {
        "int8" => 2,
        "uint8" | "char" => 3, // `char` is uint8 in ROS 2 .msg
        "int16" => 4,
        "uint16" => 5,
        "int32" => 6,
        "uint32" => 7,
        "int64" => 8,
        "uint64" => 9,
        "float32" => 10,
        "float64" => 11,
        "bool" => 15,
        "byte" => 16, // octet
        "string" => 17,
        "wstring" => 18,
        _ => return None,
    })
}

const NESTED: u8 = 1;
const BOUNDED_STRING: u8 = 21;
const ARRAY: u8 = 48;
const BOUNDED_SEQUENCE: u8 = 96;
const UNBOUNDED_SEQUENCE: u8 = 144;

/// One field's type: (type id, capacity, string capacity, nested type).
fn field_type(package: &str, written: &str) -> Option<(u8, u64, u64, String)> {
    let (base, offset, capacity) = match written.split_once('[') {
        None => (written, 0, 0),
        Some((base, rest)) => {
            let inner = rest.strip_suffix(']')?;
            match inner.strip_prefix("<=") {
                Some(n) => (base, BOUNDED_SEQUENCE, n.parse().ok()?),
                None if inner.is_empty() => (base, UNBOUNDED_SEQUENCE, 0),
                None => (base, ARRAY, inner.parse().ok()?),
            }
        }
    };
    if let Some((_, n)) = base.split_once("<=").filter(|(s, _)| *s == "string") {
        return Some((BOUNDED_STRING + offset, capacity, n.parse().ok()?, String::new()));
    }
    match primitive_id(base) {
        Some(id) => Some((id + offset, capacity, 0, String::new())),
        None => Some((NESTED + offset, capacity, 0, resolve(package, base)?)),
    }
}

fn json_string(s: &str, out: &mut String) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 || !c.is_ascii() => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
}

/// Where the `.msg` texts come from (the table; tests add their own).
type Lookup<'a> = &'a dyn Fn(&str) -> Option<&'static str>;

/// The individual description of `full_name` as JSON, and its nested types.
fn individual(full_name: &str, lookup: Lookup) -> Option<(String, Vec<String>)> {
    let package = full_name.split('/').next()?;
    let mut out = String::from("{\"type_name\": ");
    json_string(full_name, &mut out);
    out.push_str(", \"fields\": [");
    let mut nested = Vec::new();
    for (i, (ty, name)) in fields(lookup(full_name)?).into_iter().enumerate() {
        let (id, capacity, string_capacity, nested_name) = field_type(package, &ty)?;
        if i > 0 {
            out.push_str(", ");
        }
        out.push_str("{\"name\": ");
        json_string(&name, &mut out);
        out.push_str(&format!(", \"type\": {{\"type_id\": {id}, \"capacity\": {capacity}, \"string_capacity\": {string_capacity}, \"nested_type_name\": "));
        json_string(&nested_name, &mut out);
        out.push_str("}}");
        if !nested_name.is_empty() {
            nested.push(nested_name);
        }
    }
    out.push_str("]}");
    Some((out, nested))
}

/// The canonical JSON that is hashed (None: a type, or a type it uses,
/// that freeplay has no definition of).
pub fn hashable_json(full_name: &str) -> Option<String> {
    hashable_json_from(full_name, &definition)
}

fn hashable_json_from(full_name: &str, lookup: Lookup) -> Option<String> {
    let (top, mut pending) = individual(full_name, lookup)?;
    let mut referenced: Vec<(String, String)> = Vec::new();
    while let Some(name) = pending.pop() {
        if name == full_name || referenced.iter().any(|(n, _)| *n == name) {
            continue;
        }
        let (json, more) = individual(&name, lookup)?;
        referenced.push((name, json));
        pending.extend(more);
    }
    referenced.sort();
    let refs: Vec<String> = referenced.into_iter().map(|(_, json)| json).collect();
    Some(format!("{{\"type_description\": {top}, \"referenced_type_descriptions\": [{}]}}", refs.join(", ")))
}

/// `RIHS01_` + the lowercase hex SHA-256 of [`hashable_json`].
pub fn rihs01(full_name: &str) -> Option<String> {
    rihs01_of(&hashable_json(full_name)?)
}

fn rihs01_of(json: &str) -> Option<String> {
    let digest = Sha256::digest(json.as_bytes());
    Some(format!("RIHS01_{}", digest.iter().map(|b| format!("{b:02x}")).collect::<String>()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_published_hashes_are_reproduced() {
        for (name, hash) in [
            ("builtin_interfaces/msg/Time", "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197"),
            ("std_msgs/msg/Header", "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01"),
            ("geometry_msgs/msg/Vector3", "RIHS01_cc12fe83e4c02719f1ce8070bfd14aecd40f75a96696a67a2a1f37f7dbb0765d"),
        ] {
            assert_eq!(rihs01(name).as_deref(), Some(hash), "{name}: {:?}", hashable_json(name));
        }
    }

    #[test]
    fn std_msgs_string_is_reproduced_from_its_definition() {
        let lookup = |n: &str| if n == "std_msgs/msg/String" { Some("string data\n") } else { definition(n) };
        let json = hashable_json_from("std_msgs/msg/String", &lookup).unwrap();
        assert_eq!(rihs01_of(&json).unwrap(), "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18", "{json}");
    }

    #[test]
    fn a_type_outside_the_table_gets_none_and_the_field_types_parse() {
        assert_eq!(rihs01("std_msgs/msg/String"), None);
        assert_eq!(field_type("p", "float64[9]"), Some((11 + ARRAY, 9, 0, String::new())));
        assert_eq!(field_type("p", "string<=8[<=3]"), Some((BOUNDED_STRING + BOUNDED_SEQUENCE, 3, 8, String::new())));
        assert_eq!(field_type("diagnostic_msgs", "diagnostic_msgs/KeyValue[]"), Some((NESTED + UNBOUNDED_SEQUENCE, 0, 0, "diagnostic_msgs/msg/KeyValue".into())));
        assert_eq!(field_type("p", "byte"), Some((16, 0, 0, String::new())));
    }

    #[test]
    fn every_message_of_freeplay_has_a_hash() {
        for (name, _) in crate::msgs::DEFINITIONS {
            let h = rihs01(name).unwrap_or_else(|| panic!("{name}"));
            assert!(h.len() == 71 && h.starts_with("RIHS01_"), "{name}: {h}");
        }
    }
}
