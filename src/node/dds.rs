//! DDS through ros2-client: the participant (confined to loopback unless
//! configured otherwise), the QoS profiles of the topic table, endpoint
//! creation with typed errors, and the `ros2_client::Message` impls of the
//! plain message structs (kept here so that `msgs` stays middleware-free).
//!
//! DDS stays on loopback unless configured otherwise: `discovery_range =
//! "localhost"` by default, and `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` or
//! `ROS_LOCALHOST_ONLY=1` force it. `ROS_DOMAIN_ID` picks the domain.

use std::net::Ipv4Addr;

use ros2_client::{
    names::NameError,
    qos::{Durability, History, WhenFull},
    Context, MessageTypeName, Name, Node, NodeCreateError, NodeName, NodeOptions, Publisher, QosProfile, Subscription,
};
use ros2_client::CreateError;
use rustdds::dds::CreateError as DdsCreateError;
use thiserror::Error;

use crate::config::NodeSettings;
use crate::node::security::{self, Security};
use crate::msgs::{AeroelasticState, Airspeed, Bool, Clock, DiagnosticArray, Float64, FlutterStatus, Gust, Imu, InputEvent, SurfaceCommand};
use crate::topics::{Qos, TopicSpec};

macro_rules! ros_message {
    ($($t:ty),*) => { $(impl ros2_client::Message for $t {})* };
}
ros_message!(Airspeed, SurfaceCommand, AeroelasticState, FlutterStatus, InputEvent, Bool, Clock, DiagnosticArray, Float64, Imu, Gust);

/// What DDS refused, with ros2-client's or RustDDS's own error as the source.
#[derive(Debug, Error)]
pub enum DdsError {
    #[error("creating the DDS participant")]
    Participant(#[source] DdsCreateError),
    #[error("creating the ROS 2 context")]
    Context(#[source] CreateError),
    #[error("node name `{name}`")]
    NodeName { name: String, source: NameError },
    #[error("creating the node")]
    Node(#[source] NodeCreateError),
    #[error("topic name `{topic}`")]
    TopicName { topic: String, source: NameError },
    #[error("topic {topic}")]
    Topic { topic: String, source: CreateError },
    #[error("subscribing to {topic}")]
    Subscribe { topic: String, source: CreateError },
    #[error("publishing on {topic}")]
    Advertise { topic: String, source: CreateError },
    #[error("SROS2 security")]
    Security(#[from] crate::node::security::SecurityError),
}

/// Whether DDS must stay on loopback (the environment can force it, never
/// lift it).
pub fn localhost_only(settings: &NodeSettings) -> bool {
    let env_range = std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE").unwrap_or_default();
    let env_legacy = std::env::var("ROS_LOCALHOST_ONLY").unwrap_or_default();
    env_range.eq_ignore_ascii_case("LOCALHOST") || env_legacy == "1" || settings.discovery_range != "subnet"
}

/// The ROS domain: the configured one, else `ROS_DOMAIN_ID`, else 0.
pub fn domain_id(settings: &NodeSettings) -> u16 {
    settings.domain_id.unwrap_or_else(|| std::env::var("ROS_DOMAIN_ID").ok().and_then(|v| v.parse().ok()).unwrap_or(0))
}

/// A DDS context confined as configured, secured as the ROS 2 security
/// variables say (see [`crate::node::security`]).
pub fn context(settings: &NodeSettings) -> Result<Context, DdsError> {
    let builder = || {
        let builder = rustdds::DomainParticipantBuilder::new(domain_id(settings));
        if localhost_only(settings) {
            builder.with_only_networks([Ipv4Addr::LOCALHOST])
        } else {
            builder
        }
    };
    let env = |k: &str| std::env::var(k).ok();
    let (security, warning) = security::resolve(settings, &env)?;
    if let Some(w) = warning {
        eprintln!("freeplay: warning: SROS2 security: {w}; running unsecured (ROS_SECURITY_STRATEGY is not Enforce)");
    }
    let participant = match security {
        Security::Off => builder().build(),
        Security::On { enclave, dir, enforce } => {
            let files = rustdds::DomainParticipantSecurityConfigFiles::with_ros_default_names(&dir, String::new());
            match builder().builtin_security(files).build() {
                Ok(p) => {
                    eprintln!("freeplay: SROS2 security on: enclave {enclave} ({})", dir.display());
                    Ok(p)
                }
                // RustDDS checks the certificates, signatures and documents here.
                Err(e) if enforce => return Err(security::SecurityError { enclave, what: dir.display().to_string(), reason: format!("the credentials were refused: {e}") }.into()),
                Err(e) => {
                    eprintln!("freeplay: warning: SROS2 security (enclave {enclave}): the credentials in {} were refused ({e}); running unsecured (ROS_SECURITY_STRATEGY is not Enforce)", dir.display());
                    builder().build()
                }
            }
        }
    }
    .map_err(DdsError::Participant)?;
    Context::from_domain_participant(participant).map_err(DdsError::Context)
}

/// A node of `name` in the root namespace.
pub fn node(ctx: &Context, name: &str, rosout: bool) -> Result<Node, DdsError> {
    let node_name = NodeName::new("/", name).map_err(|source| DdsError::NodeName { name: name.to_string(), source })?;
    ctx.new_node(node_name, NodeOptions::new().enable_rosout(rosout)).map_err(DdsError::Node)
}

/// The QoS profile of a table entry (docs/design.md).
pub fn profile(qos: Qos) -> QosProfile {
    // The depth is the table's (`Qos::depth`), as Zenoh's cache and the
    // recorded rosbag2 QoS take it.
    let history = History::KeepLast { depth: qos.depth() };
    match qos {
        Qos::BestEffort => QosProfile::subscription_default().reliability_best_effort().durability(Durability::Volatile).history(history),
        Qos::Latched => QosProfile::publisher_default().reliability_reliable(WhenFull::Fail).durability(Durability::TransientLocal).history(history),
        Qos::Reliable | Qos::ParameterEvents => QosProfile::publisher_default().reliability_reliable(WhenFull::Fail).durability(Durability::Volatile).history(history),
        Qos::Clock => QosProfile::subscription_default().reliability_best_effort().durability(Durability::Volatile).history(history),
    }
}

/// The DDS topic of a table entry (`rt/<name>`, ROS 2 type naming).
pub fn topic(node: &mut Node, spec: &TopicSpec) -> Result<rustdds::Topic, DdsError> {
    let (package, type_name) = spec.package_and_type();
    topic_named(node, &spec.topic, package, type_name, spec.qos)
}

/// A ROS 2 topic name, absolute (`/a/b` or `b`, which is `/b`).
fn ros_name(name: &str) -> Result<Name, DdsError> {
    let (ns, base) = match name.rsplit_once('/') {
        Some(("", base)) => ("/", base),
        Some((ns, base)) => (ns, base),
        None => ("/", name),
    };
    Name::new(ns, base).map_err(|source| DdsError::TopicName { topic: name.to_string(), source })
}

/// A DDS topic by ROS 2 name and type (`freeplay watch` subscribes to
/// topics outside the node's table).
pub fn topic_named(node: &mut Node, name: &str, package: &str, type_name: &str, qos: Qos) -> Result<rustdds::Topic, DdsError> {
    let ros_name = ros_name(name)?;
    node.create_topic(&ros_name, MessageTypeName::new(package, type_name), &profile(qos)).map_err(|source| DdsError::Topic { topic: name.to_string(), source })
}

/// A subscription to a topic outside the table.
pub fn subscription_named<M: 'static>(node: &mut Node, name: &str, package: &str, type_name: &str, qos: Qos) -> Result<Subscription<M>, DdsError> {
    let t = topic_named(node, name, package, type_name, qos)?;
    node.create_subscription(&t, None).map_err(|source| DdsError::Subscribe { topic: name.to_string(), source })
}

/// The DDS QoS of a writer: the table's profile, and a resource limit of
/// [`WRITER_MAX_SAMPLES`].
///
/// Why: RustDDS 0.15 keeps a reliable writer's samples until every matched
/// reader has acknowledged them, and with no reader matched it counts none
/// as acknowledged (`Writer::remove_all_acked_changes_but_keep_depth`: the
/// minimum over no readers is sequence number zero). A reliable writer that
/// nobody reads (the node's flutter status, LCO flag, diagnostics, in most
/// runs) so keeps up to `DEFAULT_WRITER_MAX_SAMPLES` (8192) samples each:
/// `freeplay bench --soak` measured the node growing 850 KiB/s with 100
/// surfaces, towards ~650 MiB, and a late joiner of a latched topic would
/// be sent the backlog. The resource limit is the backstop that bounds it.
/// ros2-client's `QosProfile` has no resource limits, so the topic is made
/// on the participant directly, with the same DDS name and type name.
///
/// The limit is not the depth itself: RustDDS also refuses a reliable write
/// ("would block") while that many samples are unacknowledged by a matched
/// reader, and a reader acknowledges on the writer's heartbeats, so a limit
/// of 1 failed `replay --publish` at 5× in CI. 256 leaves seconds of slack
/// at the node's rates and still bounds an unread writer to 256 samples.
/// A deeper history (`/parameter_events`' 1000, rare samples) raises the
/// limit to the depth: a limit below the depth is an inconsistent QoS.
fn writer_qos(qos: Qos) -> rustdds::QosPolicies {
    let max = WRITER_MAX_SAMPLES.max(i32::try_from(qos.depth()).unwrap_or(i32::MAX));
    let limits = rustdds::policy::ResourceLimits { max_samples: max, max_instances: 1, max_samples_per_instance: max };
    rustdds::QosPolicies::from(profile(qos)).modify_by(&rustdds::QosPolicyBuilder::new().resource_limits(limits).build())
}

/// Samples a writer keeps at most (see [`writer_qos`]).
pub const WRITER_MAX_SAMPLES: i32 = 256;

/// A writer's topic (see [`writer_qos`]).
fn writer_topic(ctx: &Context, name: &str, package: &str, type_name: &str, qos: Qos) -> Result<rustdds::Topic, DdsError> {
    let ros_name = ros_name(name)?;
    // The name is absolute, so the node's name plays no part in it.
    let any_node = NodeName::new("/", "freeplay").map_err(|source| DdsError::NodeName { name: "freeplay".into(), source })?;
    ctx.domain_participant()
        .create_topic(ros_name.to_dds_name("rt", &any_node, ""), MessageTypeName::new(package, type_name).dds_msg_type(), &writer_qos(qos), rustdds::TopicKind::NoKey)
        .map_err(|source| DdsError::Topic { topic: name.to_string(), source: source.into() })
}

/// A publisher on a topic outside the table.
pub fn publisher_named<M: serde::Serialize>(ctx: &Context, node: &mut Node, name: &str, package: &str, type_name: &str, qos: Qos) -> Result<Publisher<M>, DdsError> {
    let t = writer_topic(ctx, name, package, type_name, qos)?;
    node.create_publisher(&t, None).map_err(|source| DdsError::Advertise { topic: name.to_string(), source })
}

pub fn publisher<M: serde::Serialize>(ctx: &Context, node: &mut Node, spec: &TopicSpec) -> Result<Publisher<M>, DdsError> {
    let (package, type_name) = spec.package_and_type();
    publisher_named(ctx, node, &spec.topic, package, type_name, spec.qos)
}

pub fn subscription<M: 'static>(node: &mut Node, spec: &TopicSpec) -> Result<Subscription<M>, DdsError> {
    let t = topic(node, spec)?;
    node.create_subscription(&t, None).map_err(|source| DdsError::Subscribe { topic: spec.topic.clone(), source })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bound that keeps unread reliable writers from holding 8192
    /// samples each (see [`writer_qos`]; measured by `bench --soak`).
    #[test]
    fn writers_keep_no_more_samples_than_their_history() {
        for (qos, depth, max) in [(Qos::Latched, 1, WRITER_MAX_SAMPLES), (Qos::Reliable, 10, WRITER_MAX_SAMPLES), (Qos::BestEffort, 10, WRITER_MAX_SAMPLES), (Qos::ParameterEvents, 1000, 1000)] {
            let policies = writer_qos(qos);
            assert_eq!(policies.history(), Some(rustdds::policy::History::KeepLast { depth }), "{qos:?}");
            let limits = policies.resource_limits().expect("a resource limit");
            assert_eq!((limits.max_samples, limits.max_samples_per_instance), (max, max), "{qos:?}");
            // Everything else is the table's profile.
            assert_eq!(policies.reliability(), rustdds::QosPolicies::from(profile(qos)).reliability(), "{qos:?}");
            assert_eq!(policies.durability(), rustdds::QosPolicies::from(profile(qos)).durability(), "{qos:?}");
        }
    }
}
