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
//!
//! A service type (`pkg/srv/Name`, [`crate::msgs::SERVICE_DEFINITIONS`])
//! is hashed as rosidl describes it: a type with the fields
//! `request_message`, `response_message` and `event_message`, whose
//! implicit types are `Name_Request` and `Name_Response` (the two halves of
//! the `.srv`; an empty half gets rosidl's one `uint8` placeholder) and
//! `Name_Event` (`service_msgs/ServiceEventInfo info`, then at most one
//! request and one response). rmw_zenoh keys services by that hash.

use sha2::{Digest, Sha256};

use crate::msgs::{definition, fields, resolve, SERVICE_DEFINITIONS};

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

/// Where the `.msg` texts come from (the tables; tests add their own).
type Lookup<'a> = &'a dyn Fn(&str) -> Option<String>;

/// The `.msg`-style text of a message, or of a service type or one of its
/// implicit parts, from the `.srv` texts `services` holds.
fn with_services(full_name: &str, services: &dyn Fn(&str) -> Option<&'static str>) -> Option<String> {
    if let Some(text) = definition(full_name) {
        return Some(text.to_string());
    }
    let (package, rest) = full_name.split_once("/srv/")?;
    for (suffix, part) in [("_Request", 0), ("_Response", 1)] {
        if let Some(service) = rest.strip_suffix(suffix) {
            let srv = services(&format!("{package}/srv/{service}"))?;
            let (request, response) = srv.split_once("\n---").map(|(q, r)| (q, r.trim_start_matches('-'))).or_else(|| srv.strip_prefix("---").map(|r| ("", r)))?;
            let half = if part == 0 { request } else { response };
            return Some(if fields(half).is_empty() { "uint8 structure_needs_at_least_one_member\n".to_string() } else { half.to_string() });
        }
    }
    if let Some(service) = rest.strip_suffix("_Event") {
        services(&format!("{package}/srv/{service}"))?;
        let name = format!("{package}/srv/{service}");
        return Some(format!("service_msgs/ServiceEventInfo info\n{name}_Request[<=1] request\n{name}_Response[<=1] response\n"));
    }
    services(full_name)?;
    Some(format!("{full_name}_Request request_message\n{full_name}_Response response_message\n{full_name}_Event event_message\n"))
}

fn table(full_name: &str) -> Option<String> {
    with_services(full_name, &|name| SERVICE_DEFINITIONS.iter().find(|(n, _)| *n == name).map(|(_, text)| *text))
}

/// The individual description of `full_name` as JSON, and its nested types.
fn individual(full_name: &str, lookup: Lookup) -> Option<(String, Vec<String>)> {
    let package = full_name.split('/').next()?;
    let mut out = String::from("{\"type_name\": ");
    json_string(full_name, &mut out);
    out.push_str(", \"fields\": [");
    let mut nested = Vec::new();
    for (i, (ty, name)) in fields(&lookup(full_name)?).into_iter().enumerate() {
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
/// that freeplay has no definition of). `full_name` is a message
/// (`pkg/msg/Type`) or a service (`pkg/srv/Type`).
pub fn hashable_json(full_name: &str) -> Option<String> {
    hashable_json_from(full_name, &table)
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
            ("rosgraph_msgs/msg/Clock", "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564"),
        ] {
            assert_eq!(rihs01(name).as_deref(), Some(hash), "{name}: {:?}", hashable_json(name));
        }
    }

    #[test]
    fn std_msgs_string_is_reproduced_from_its_definition() {
        let lookup = |n: &str| if n == "std_msgs/msg/String" { Some("string data\n".to_string()) } else { table(n) };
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

    /// Published hashes (the generated `*__description.c` of Jazzy builds)
    /// of the parameter types, the service event info, the six parameter
    /// services (`describe_parameters`' and `set_parameters`' with every
    /// part), and `example_interfaces/srv/Trigger` with every part, which
    /// is `std_srvs/srv/Trigger` under another package's name (the `.srv`
    /// text with its comments).
    #[test]
    fn the_published_parameter_and_service_hashes_are_reproduced() {
        let example = |n: &str| {
            with_services(n, &|name| match name {
                "example_interfaces/srv/Trigger" => Some("# An example of a trigger service.\n\n---\nbool success   # indicate successful run\nstring message # informational\n"),
                _ => SERVICE_DEFINITIONS.iter().find(|(m, _)| *m == name).map(|(_, t)| *t),
            })
        };
        let of = |name: &str| rihs01_of(&hashable_json_from(name, &example).unwrap_or_else(|| panic!("{name}")));
        for (name, hash) in [
            ("rcl_interfaces/msg/ParameterEvent", "043e627780fcad87a22d225bc2a037361dba713fca6a6b9f4b869a5aa0393204"),
            ("rcl_interfaces/msg/ParameterDescriptor", "52175dbfda6c51153101d33d2a9da05743f66f02d5ab2ca9ec4709b46b73d704"),
            ("rcl_interfaces/msg/FloatingPointRange", "e6af23a23c177fee5f3075c8b1e435162a9b63c863d78c06017460b49684262d"),
            ("rcl_interfaces/msg/IntegerRange", "f7b7fdc0f65f07702e099218e13288c3963bcb9345bde78b560e6cd19800fc5a"),
            ("service_msgs/msg/ServiceEventInfo", "41bcbbe07a75c9b52bc96bfd5c24d7f0fc0a08c0cb7921b3373c5732345a6f45"),
            ("example_interfaces/srv/Trigger", "cfeeee47f8105dd7685e4c92d46d4074669cb1c477402be1dea37486542a69e0"),
            ("example_interfaces/srv/Trigger_Request", "2521571bb7fb4de94da045720b069b2859084c689ee27382f48414ebf4dd3a8d"),
            ("example_interfaces/srv/Trigger_Response", "3faa1e36b834f5705a7e9aa990c4720c082f0630bf28abedf315cc69f01dc8fc"),
            ("example_interfaces/srv/Trigger_Event", "37216e82646e85e9dacb76811000fc4c5e303dd4ef29b4151c189a3fa734296f"),
            ("rcl_interfaces/srv/DescribeParameters", "845b484d71eb0673dae682f2e3ba3c4851a65a3dcfb97bddd82c5b57e91e4cff"),
            ("rcl_interfaces/srv/DescribeParameters_Request", "05dd1c2bc87dec2627105c8070d6f9725c781a4f2ab852975bf105462b82b644"),
            ("rcl_interfaces/srv/DescribeParameters_Response", "ad6747319613c6131589e062e095b469a46cc764f7d0f12a001a49e6cd893995"),
            ("rcl_interfaces/srv/DescribeParameters_Event", "3deba64c035093033c690184834441551a53128ea2539f71f2596fbc4ed9de43"),
            // The other five parameter services, and SetParameters' parts and
            // messages, from the same generated `__description.c` files.
            ("rcl_interfaces/srv/SetParameters", "56eed9a67e169f9cb6c1f987bc88f868c14a8fc9f743a263bc734c154015d7e0"),
            ("rcl_interfaces/srv/SetParameters_Request", "130d46386b7e84ea9ecf60608a4d83cbe5e5cb7c6cc5b712b7a4e3a6c254e932"),
            ("rcl_interfaces/srv/SetParameters_Response", "7a0e8140a0b8d98308fa81a5403a766e610af29a239caf54b7553227906fc266"),
            ("rcl_interfaces/srv/SetParameters_Event", "5060f52369bcff7f9dbd6eca21ee521859e471e71b33a8a8df26d5236fe54a80"),
            ("rcl_interfaces/msg/Parameter", "ddfe6442cffc462317adb5c92536a7b6dd55858c5c3e1e328165a6b73c2831af"),
            ("rcl_interfaces/msg/ParameterValue", "115fc089a387e23c7ecd3525c9189c379109119d6ab82e8dfbde0fdf6a7f9b68"),
            ("rcl_interfaces/msg/SetParametersResult", "cfcc0fb0371ee5159b403960ef4300f8f9d2f1fd6117c8666b7f9654d528a9b1"),
            ("rcl_interfaces/srv/GetParameters", "bf9803d5c74cf989a5de3e0c2e99444599a627c7ff75f97b8c05b01003675cbc"),
            ("rcl_interfaces/srv/ListParameters", "3e6062bfbb27bfb8730d4cef2558221f51a11646d78e7bb30a1e83afac3aad9d"),
            ("rcl_interfaces/srv/GetParameterTypes", "da199c878688b3e530bdfe3ca8f74cb9fa0c303101e980a9e8f260e25e1c80ca"),
            ("rcl_interfaces/srv/SetParametersAtomically", "0e192ef259c07fc3c07a13191d27002222e65e00ccec653ca05e856f79285fcd"),
        ] {
            assert_eq!(of(name), Some(format!("RIHS01_{hash}")), "{name}");
        }
    }

    /// From a Jazzy build's generated `trigger__struct.h`. (Another
    /// generator's headers found beside them carry different values for
    /// every type, `builtin_interfaces/msg/Time` included, so they are not
    /// REP-2016's.)
    #[test]
    fn std_srvs_trigger_from_the_table_matches_jazzy() {
        for (name, hash) in [
            ("std_srvs/srv/Trigger", "eeff2cd6fa5ad9d27cdf4dec64818317839b62f212a91e6b5304b634b2062c5f"),
            ("std_srvs/srv/Trigger_Request", "d010825374ce8918e72bfd826c82603e60f45419e932ea976f807b74a863a199"),
            ("std_srvs/srv/Trigger_Response", "2d946c21e2fc3f1e9ca6986a8191d85fcc70097a8bb7771a053564bc47009cdf"),
            ("std_srvs/srv/Trigger_Event", "ec4a1d26b0575e61906890342aba9523a2360e9845857c5590fa6e23bc39e1c2"),
        ] {
            assert_eq!(rihs01(name), Some(format!("RIHS01_{hash}")), "{name}: {:?}", hashable_json(name));
        }
    }

    #[test]
    fn every_service_the_node_serves_has_a_hash() {
        for (name, _) in SERVICE_DEFINITIONS {
            let h = rihs01(name).unwrap_or_else(|| panic!("{name}"));
            assert!(h.len() == 71 && h.starts_with("RIHS01_"), "{name}: {h}");
        }
        assert_eq!(rihs01("std_srvs/srv/NoSuch"), None);
    }

    #[test]
    fn every_message_of_freeplay_has_a_hash() {
        for (name, _) in crate::msgs::DEFINITIONS {
            let h = rihs01(name).unwrap_or_else(|| panic!("{name}"));
            assert!(h.len() == 71 && h.starts_with("RIHS01_"), "{name}: {h}");
        }
    }
}
