//! The node's services over DDS: the six `rcl_interfaces` parameter
//! services at `/<node>/…` (what `ros2 param` calls), `std_srvs/Trigger` at
//! `/<surface>/reset`, and `/parameter_events`. Decoding and encoding only;
//! the answers come from [`crate::node::control`].
//!
//! Why not ros2-client's `Spinner`, which serves the same six: it
//! hard-codes `ServiceMapping::Enhanced` (the request id in the RTPS sample
//! identity, node.rs:658 in 0.12.1), which an rmw_cyclonedds client cannot
//! call, and it would need an async executor beside the I/O thread for a
//! handful of requests that the I/O thread's pass answers as well. These
//! servers use `ServiceMapping::Cyclone`: rmw_cyclonedds' request header
//! (the client GUID's last 8 bytes, the sequence number) in the payload,
//! so a client on rmw_cyclonedds, the independent peer the tests use, can
//! call them. An rmw_fastrtps client uses the enhanced mapping and cannot.

use ros2_client::parameters::raw;
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::rcl_interfaces as rcl;
use ros2_client::{Name, Node, QosProfile, RmwRequestId, Server, ServiceMapping, ServiceTypeName};
use serde::{Deserialize, Serialize};

use crate::msgs::Time;
use crate::node::control::{Reply, Request};
use crate::node::dds::{publisher_named, DdsError};
use crate::step::settings::{Descriptor, Kind};
use crate::step::Value;
use crate::topics::Qos;

/// `std_srvs/srv/Trigger` request (an empty ROS 2 struct has one octet).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TriggerRequest {
    pub structure_needs_at_least_one_member: u8,
}
impl ros2_client::Message for TriggerRequest {}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TriggerResponse {
    pub success: bool,
    pub message: String,
}
impl ros2_client::Message for TriggerResponse {}

/// `rcl_interfaces/srv/SetParametersAtomically` request (ros2-client has
/// the response only).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SetParametersAtomicallyRequest {
    pub parameters: Vec<raw::Parameter>,
}
impl ros2_client::Message for SetParametersAtomicallyRequest {}

/// The servers of one node.
pub struct Services {
    list: Server<rcl::ListParametersRequest, rcl::ListParametersResponse>,
    get: Server<rcl::GetParametersRequest, rcl::GetParametersResponse>,
    types: Server<rcl::GetParameterTypesRequest, rcl::GetParameterTypesResponse>,
    set: Server<rcl::SetParametersRequest, rcl::SetParametersResponse>,
    set_atomically: Server<SetParametersAtomicallyRequest, rcl::SetParametersAtomicallyResponse>,
    describe: Server<rcl::DescribeParametersRequest, rcl::DescribeParametersResponse>,
    reset: Vec<Server<TriggerRequest, TriggerResponse>>,
    events: ros2_client::Publisher<raw::ParameterEvent>,
    /// The node's fully qualified name (`/freeplay`).
    node_name: String,
}

/// Services QoS, as rclcpp's `rmw_qos_profile_services_default`: reliable,
/// volatile, keep last 10.
fn service_qos() -> QosProfile {
    QosProfile::publisher_default().reliability_reliable(WhenFull::Fail).durability(Durability::Volatile).history(History::KeepLast { depth: 10 })
}

fn server<Req: ros2_client::Message + Clone + 'static, Resp: ros2_client::Message + 'static>(
    node: &mut Node,
    namespace: &str,
    name: &str,
    package: &str,
    type_name: &str,
) -> Result<Server<Req, Resp>, DdsError> {
    let full = format!("{namespace}/{name}");
    let ros_name = Name::new(namespace, name).map_err(|source| DdsError::TopicName { topic: full.clone(), source })?;
    node.create_server(ServiceMapping::Cyclone, &ros_name, &ServiceTypeName::new(package, type_name), service_qos(), service_qos()).map_err(|source| DdsError::Advertise { topic: full, source })
}

fn value_in(v: &raw::ParameterValue) -> Option<Value> {
    match v.ptype {
        raw::ParameterType::BOOL => Some(Value::Bool(v.boolean_value)),
        raw::ParameterType::INTEGER => Some(Value::Integer(v.int_value)),
        raw::ParameterType::DOUBLE => Some(Value::Double(v.double_value)),
        _ => None,
    }
}

/// A parameter value as rcl_interfaces carries it (None: NOT_SET).
pub fn value_out(v: Option<Value>) -> raw::ParameterValue {
    let mut out = raw::ParameterValue {
        ptype: raw::ParameterType::NOT_SET,
        boolean_value: false,
        int_value: 0,
        double_value: 0.0,
        string_value: String::new(),
        byte_array: vec![],
        bool_array: vec![],
        int_array: vec![],
        double_array: vec![],
        string_array: vec![],
    };
    match v {
        Some(Value::Bool(b)) => (out.ptype, out.boolean_value) = (raw::ParameterType::BOOL, b),
        Some(Value::Integer(i)) => (out.ptype, out.int_value) = (raw::ParameterType::INTEGER, i),
        Some(Value::Double(d)) => (out.ptype, out.double_value) = (raw::ParameterType::DOUBLE, d),
        None => {}
    }
    out
}

fn type_out(kind: Option<Kind>) -> u8 {
    match kind {
        Some(Kind::Bool) => raw::ParameterType::BOOL,
        Some(Kind::Integer) => raw::ParameterType::INTEGER,
        Some(Kind::Double) => raw::ParameterType::DOUBLE,
        None => raw::ParameterType::NOT_SET,
    }
}

fn descriptor_out(name: &str, d: Option<Descriptor>) -> raw::ParameterDescriptor {
    let (kind, description, read_only) = d.map_or((None, String::new(), false), |d| (Some(d.kind), d.description, d.read_only));
    raw::ParameterDescriptor {
        name: name.to_string(),
        r#type: type_out(kind),
        description,
        additional_constraints: String::new(),
        read_only,
        dynamic_typing: false,
        floating_point_range: vec![],
        integer_range: vec![],
    }
}

fn result_out(r: Result<(), String>) -> raw::SetParametersResult {
    match r {
        Ok(()) => raw::SetParametersResult { successful: true, reason: String::new() },
        Err(reason) => raw::SetParametersResult { successful: false, reason },
    }
}

fn params_in(params: Vec<raw::Parameter>) -> Vec<(String, Option<Value>)> {
    params.into_iter().map(|p| (p.name, value_in(&p.value))).collect()
}

// Each service's request in, and reply out, in the terms of
// `crate::node::control`: shared by the DDS servers here and the Zenoh
// queryables (`crate::node::zenoh_services`).
fn list_in(r: rcl::ListParametersRequest) -> Request {
    Request::List { prefixes: r.prefixes, depth: r.depth }
}
fn list_out(a: Reply) -> Option<rcl::ListParametersResponse> {
    match a {
        Reply::List { names, prefixes } => Some(rcl::ListParametersResponse { result: rcl::ListParametersResult { names, prefixes } }),
        _ => None,
    }
}
fn get_in(r: rcl::GetParametersRequest) -> Request {
    Request::Get(r.names)
}
fn get_out(a: Reply) -> Option<rcl::GetParametersResponse> {
    match a {
        Reply::Get(values) => Some(rcl::GetParametersResponse { values: values.into_iter().map(value_out).collect() }),
        _ => None,
    }
}
fn types_in(r: rcl::GetParameterTypesRequest) -> Request {
    Request::Types(r.names)
}
fn types_out(a: Reply) -> Option<rcl::GetParameterTypesResponse> {
    match a {
        Reply::Types(kinds) => Some(rcl::GetParameterTypesResponse { values: kinds.into_iter().map(type_out).collect() }),
        _ => None,
    }
}
fn set_in(r: rcl::SetParametersRequest) -> Request {
    Request::Set(params_in(r.parameter))
}
fn set_out(a: Reply) -> Option<rcl::SetParametersResponse> {
    match a {
        Reply::Set(results) => Some(rcl::SetParametersResponse { results: results.into_iter().map(result_out).collect() }),
        _ => None,
    }
}
fn set_atomically_in(r: SetParametersAtomicallyRequest) -> Request {
    Request::SetAtomically(params_in(r.parameters))
}
fn set_atomically_out(a: Reply) -> Option<rcl::SetParametersAtomicallyResponse> {
    match a {
        Reply::SetAtomically(r) => Some(rcl::SetParametersAtomicallyResponse { result: result_out(r) }),
        _ => None,
    }
}
fn describe_in(r: rcl::DescribeParametersRequest) -> Request {
    Request::Describe(r.names)
}
fn describe_out(a: Reply) -> Option<rcl::DescribeParametersResponse> {
    match a {
        Reply::Describe(ds) => Some(rcl::DescribeParametersResponse { values: ds.into_iter().map(|(n, d)| descriptor_out(&n, d)).collect() }),
        _ => None,
    }
}
fn reset_out(a: Reply) -> Option<TriggerResponse> {
    match a {
        Reply::Reset(Ok(message)) => Some(TriggerResponse { success: true, message }),
        Reply::Reset(Err(message)) => Some(TriggerResponse { success: false, message }),
        _ => None,
    }
}

/// The parameter services under `/<node>/`, in the order of
/// [`answer_cdr`]'s index: (name, `rcl_interfaces` service type). Then a
/// `/<surface>/reset` (`std_srvs/srv/Trigger`) per surface.
pub const PARAMETER_SERVICES: [(&str, &str); 6] = [
    ("list_parameters", "ListParameters"),
    ("get_parameters", "GetParameters"),
    ("get_parameter_types", "GetParameterTypes"),
    ("set_parameters", "SetParameters"),
    ("set_parameters_atomically", "SetParametersAtomically"),
    ("describe_parameters", "DescribeParameters"),
];

/// A request to service `index` (see [`PARAMETER_SERVICES`]; 6 + i is
/// surface i's reset) as CDR in, its reply as CDR out, answered by
/// `handle`: what a transport without typed servers (Zenoh) calls.
pub fn answer_cdr(index: usize, request: &[u8], handle: &mut dyn FnMut(Request) -> Reply) -> Result<Vec<u8>, String> {
    use crate::record::format::{decode, encode};
    fn run<Req: serde::de::DeserializeOwned, Resp: Serialize>(
        request: &[u8],
        decode_in: impl FnOnce(Req) -> Request,
        encode_out: impl FnOnce(Reply) -> Option<Resp>,
        handle: &mut dyn FnMut(Request) -> Reply,
    ) -> Result<Vec<u8>, String> {
        let req: Req = decode(request).ok_or_else(|| format!("a {}-byte request that does not decode", request.len()))?;
        let reply = encode_out(handle(decode_in(req))).ok_or("no reply of this service's type")?;
        let mut out = Vec::new();
        encode(&reply, &mut out).map_err(|e| e.to_string())?;
        Ok(out)
    }
    match index {
        0 => run(request, list_in, list_out, handle),
        1 => run(request, get_in, get_out, handle),
        2 => run(request, types_in, types_out, handle),
        3 => run(request, set_in, set_out, handle),
        4 => run(request, set_atomically_in, set_atomically_out, handle),
        5 => run(request, describe_in, describe_out, handle),
        i => run(request, |_: TriggerRequest| Request::Reset(i - 6), reset_out, handle),
    }
}

/// Takes one request of `server`, has it answered, sends the reply.
/// Returns whether there was one. A request that does not decode is
/// dropped by RustDDS (reported here, once per occurrence).
fn serve_one<Req: ros2_client::Message + Clone + 'static, Resp: ros2_client::Message + 'static>(
    server: &Server<Req, Resp>,
    what: &str,
    decode: impl FnOnce(Req) -> Request,
    encode: impl FnOnce(Reply) -> Option<Resp>,
    handle: &mut dyn FnMut(Request) -> Reply,
) -> bool {
    let (id, request): (RmwRequestId, Req) = match server.receive_request() {
        Ok(Some(r)) => r,
        Ok(None) => return false,
        Err(e) => {
            eprintln!("freeplay: warning: a {what} request that does not decode: {e}");
            return true;
        }
    };
    if let Some(response) = encode(handle(decode(request))) {
        if let Err(e) = server.send_response(id, response) {
            eprintln!("freeplay: warning: answering {what}: {e:?}");
        }
    }
    true
}

impl Services {
    /// The servers of node `node_name` (root namespace) and a reset per surface.
    pub fn new(ctx: &ros2_client::Context, node: &mut Node, node_name: &str, surfaces: &[String]) -> Result<Self, DdsError> {
        let ns = format!("/{node_name}");
        let rcl = "rcl_interfaces";
        Ok(Self {
            list: server(node, &ns, "list_parameters", rcl, "ListParameters")?,
            get: server(node, &ns, "get_parameters", rcl, "GetParameters")?,
            types: server(node, &ns, "get_parameter_types", rcl, "GetParameterTypes")?,
            set: server(node, &ns, "set_parameters", rcl, "SetParameters")?,
            set_atomically: server(node, &ns, "set_parameters_atomically", rcl, "SetParametersAtomically")?,
            describe: server(node, &ns, "describe_parameters", rcl, "DescribeParameters")?,
            reset: surfaces.iter().map(|s| server(node, &format!("/{s}"), "reset", "std_srvs", "Trigger")).collect::<Result<_, _>>()?,
            events: publisher_named(ctx, node, "/parameter_events", rcl, "ParameterEvent", Qos::ParameterEvents)?,
            node_name: ns,
        })
    }

    /// Registers every server with `registry` from token `first` on (a
    /// request wakes the I/O thread). Returns the next free token.
    pub fn register(&mut self, registry: &rustdds::mio1::Registry, first: usize) -> std::io::Result<usize> {
        use rustdds::mio1::{Interest, Token};
        let mut t = first;
        let mut next = || {
            t += 1;
            Token(t - 1)
        };
        registry.register(&mut self.list, next(), Interest::READABLE)?;
        registry.register(&mut self.get, next(), Interest::READABLE)?;
        registry.register(&mut self.types, next(), Interest::READABLE)?;
        registry.register(&mut self.set, next(), Interest::READABLE)?;
        registry.register(&mut self.set_atomically, next(), Interest::READABLE)?;
        registry.register(&mut self.describe, next(), Interest::READABLE)?;
        for r in &mut self.reset {
            registry.register(r, next(), Interest::READABLE)?;
        }
        Ok(next().0)
    }

    /// Answers every request waiting, with `handle`.
    pub fn serve(&mut self, handle: &mut dyn FnMut(Request) -> Reply) {
        // Bounded: a flood of requests waits for the next pass.
        for _ in 0..64 {
            let mut any = false;
            any |= serve_one(&self.list, "list_parameters", list_in, list_out, handle);
            any |= serve_one(&self.get, "get_parameters", get_in, get_out, handle);
            any |= serve_one(&self.types, "get_parameter_types", types_in, types_out, handle);
            any |= serve_one(&self.set, "set_parameters", set_in, set_out, handle);
            any |= serve_one(&self.set_atomically, "set_parameters_atomically", set_atomically_in, set_atomically_out, handle);
            any |= serve_one(&self.describe, "describe_parameters", describe_in, describe_out, handle);
            for (i, server) in self.reset.iter().enumerate() {
                any |= serve_one(server, "reset", |_| Request::Reset(i), reset_out, handle);
            }
            if !any {
                break;
            }
        }
    }

    /// Publishes the accepted changes (all as `changed_parameters`: every
    /// parameter is declared at start).
    pub fn publish_event(&self, changed: &[(String, Value)], stamp: Time) -> Result<(), String> {
        self.events.publish(parameter_event(&self.node_name, changed, stamp)).map_err(|e| e.to_string())
    }
}

/// The `/parameter_events` message announcing `changed` for node
/// `node_name` (fully qualified, `/freeplay`): all as `changed_parameters`,
/// since every parameter is declared at start. DDS and Zenoh send the same.
pub fn parameter_event(node_name: &str, changed: &[(String, Value)], stamp: Time) -> raw::ParameterEvent {
    raw::ParameterEvent {
        stamp: ros2_client::builtin_interfaces::Time::new(stamp.sec, stamp.nanosec),
        node: node_name.to_string(),
        new_parameters: vec![],
        changed_parameters: changed.iter().map(|(n, v)| raw::Parameter { name: n.clone(), value: value_out(Some(*v)) }).collect(),
        deleted_parameters: vec![],
    }
}
