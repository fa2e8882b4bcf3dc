//! Zenoh as rmw_zenoh speaks it: the session, keys, attachments, liveliness
//! tokens and publishers, for the node (`zenoh_transport`) and the tools.
//!
//! Written here, not through ros2-client's zenoh backend: in 0.12.1 that
//! backend is crate-private and keys custom types with a placeholder hash,
//! so an rmw_zenoh subscriber (which matches on the type hash) would never
//! see freeplay's messages. The conventions, from rmw_zenoh_cpp (Jazzy and
//! later, Zenoh 1.x):
//!
//! - **Data keys**: `<domain>/<topic without leading slash>/<DDS type
//!   name>/<RIHS01 hash>`, e.g.
//!   `0/wing/state/freeplay_msgs::msg::dds_::AeroelasticState_/RIHS01_…`;
//!   the payload is the CDR a DDS sample carries (encapsulation header and
//!   all). The hash is [`crate::typehash::rihs01`] of the `.msg` text.
//!   Publishers put on that key; subscriptions take any hash under the
//!   type's name (see [`ZenohNode::subscriber`]).
//! - **Attachment** on every sample: `sequence_number` (i64), `source_timestamp`
//!   (i64, ns), `source_gid` (16 bytes), in zenoh-ext serialization (little
//!   endian, the array without a length). Received attachments are not
//!   needed to decode a sample; an older layout with string keys is read too.
//! - **Liveliness tokens** under `@ros2_lv/<domain>/<zid>/<node id>/<entity
//!   id>/<NN|MP|MS>/<enclave>/<namespace>/<node>[/<topic>/<type>/<hash>/<qos>]`,
//!   `/` in names written `%`: how `ros2 node list` and `ros2 topic list`
//!   over rmw_zenoh find the node and its endpoints.
//! - **Session**: peer mode, connected to the router at `tcp/localhost:7447`
//!   (`[node] zenoh_connect`), multicast scouting off, listening on
//!   loopback only; `ZENOH_CONFIG_OVERRIDE` (`key=value;…`, JSON5 values)
//!   on top, as rmw_zenoh reads it.
//!
//! - **Transient local** (status, flag): as rmw_zenoh does it since it left
//!   zenoh-ext's deprecated PublicationCache, the publisher is an
//!   `AdvancedPublisher` with a cache of the QoS depth and publisher
//!   detection, so a late `AdvancedSubscriber` with history (a late
//!   rmw_zenoh subscription) gets the last sample at once. The cache is
//!   ordered by the samples' timestamps, so the session has timestamping on,
//!   as rmw_zenoh's default configuration does.
//!
//! Used by the node (`zenoh_transport`; services in `zenoh_services`),
//! `drive`, `watch`, `replay --publish`.

use serde::Serialize;
use zenoh::Wait;
use zenoh_ext::AdvancedPublisherBuilderExt;

use crate::config::NodeSettings;
use crate::topics::Qos;

/// Why the Zenoh session or an endpoint could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ZenohError {
    #[error("Zenoh configuration: {0}")]
    Config(String),
    #[error("opening the Zenoh session: {0}")]
    Open(String),
    #[error("declaring {what} on Zenoh: {reason}")]
    Declare { what: String, reason: String },
    #[error("no RIHS01 type hash for {0} (freeplay has no definition of it)")]
    UnknownType(String),
}

/// The session configuration: rmw_zenoh's defaults for a node, then
/// `ZENOH_CONFIG_OVERRIDE`.
pub fn session_config(settings: &NodeSettings) -> Result<zenoh::Config, ZenohError> {
    let bad = |e: &dyn std::fmt::Display| ZenohError::Config(e.to_string());
    let mut config = zenoh::Config::default();
    let endpoints = serde_json::to_string(&settings.zenoh_connect).map_err(|e| bad(&e))?;
    for (key, value) in [("mode", "\"peer\"".to_string()), ("connect/endpoints", endpoints), ("listen/endpoints", "[\"tcp/localhost:0\"]".into()), ("scouting/multicast/enabled", "false".into()), ("timestamping/enabled", "true".into())] {
        config.insert_json5(key, &value).map_err(|e| bad(&format!("{key} = {value}: {e}")))?;
    }
    if let Ok(overrides) = std::env::var("ZENOH_CONFIG_OVERRIDE") {
        for pair in overrides.split(';').map(str::trim).filter(|p| !p.is_empty()) {
            let (key, value) = pair.split_once('=').ok_or_else(|| ZenohError::Config(format!("ZENOH_CONFIG_OVERRIDE: `{pair}` is not key=value")))?;
            config.insert_json5(key.trim(), value.trim()).map_err(|e| bad(&format!("ZENOH_CONFIG_OVERRIDE {key}: {e}")))?;
        }
    }
    Ok(config)
}

/// `freeplay_msgs::msg::dds_::Airspeed_` of `freeplay_msgs/msg/Airspeed`.
pub fn dds_type_name(full_name: &str) -> String {
    match full_name.split_once("/msg/") {
        Some((package, name)) => format!("{package}::msg::dds_::{name}_"),
        None => full_name.to_string(),
    }
}

/// A name in a liveliness key: `/` written `%` (an empty one is `%`).
pub(crate) fn mangle(name: &str) -> String {
    if name.is_empty() {
        "%".into()
    } else {
        name.replace('/', "%")
    }
}

/// rmw_zenoh's QoS field of a liveliness key: reliability, durability,
/// history and depth, deadline, lifespan, liveliness; a value equal to the
/// default profile (reliable, volatile, keep last 10) is left empty.
pub(crate) fn qos_key(qos: Qos) -> &'static str {
    match qos {
        Qos::BestEffort => "2::,:,:,:,,",
        Qos::Latched => "1:1:,1:,:,:,,",
        Qos::Reliable => "::,:,:,:,,",
        Qos::Clock => "2::,1:,:,:,,",
        Qos::ParameterEvents => "::,1000:,:,:,,",
    }
}

/// A topic as rmw_zenoh keys it.
struct Keyed {
    data_key: String,
    /// The liveliness key's topic part: `<topic>/<type>/<hash>/<qos>`.
    token_tail: String,
}

fn keyed(domain: u16, topic: &str, type_name: &str, qos: Qos) -> Result<Keyed, ZenohError> {
    let hash = crate::typehash::rihs01(type_name).ok_or_else(|| ZenohError::UnknownType(type_name.into()))?;
    let dds = dds_type_name(type_name);
    Ok(Keyed { data_key: format!("{domain}/{}/{dds}/{hash}", topic.trim_matches('/')), token_tail: format!("{}/{dds}/{hash}/{}", mangle(topic), qos_key(qos)) })
}

/// The 32-byte attachment rmw_zenoh puts on a sample.
pub fn attachment(sequence_number: i64, source_timestamp_ns: i64, gid: &[u8; 16]) -> [u8; 32] {
    let mut out = [0u8; 32];
    out[..8].copy_from_slice(&sequence_number.to_le_bytes());
    out[8..16].copy_from_slice(&source_timestamp_ns.to_le_bytes());
    out[16..].copy_from_slice(gid);
    out
}

/// (sequence number, source timestamp) of an rmw_zenoh attachment: the
/// current layout, or the earlier one with a string key before each value.
pub fn read_attachment(bytes: &[u8]) -> Option<(i64, i64)> {
    let i64_at = |at: usize| bytes.get(at..at + 8).map(|b| i64::from_le_bytes(b.try_into().expect("8 bytes")));
    const KEYED: &[u8] = b"\x0fsequence_number";
    if bytes.starts_with(KEYED) {
        let ts_key = KEYED.len() + 8;
        return Some((i64_at(KEYED.len())?, i64_at(ts_key + 1 + bytes.get(ts_key).copied()? as usize)?));
    }
    (bytes.len() == 32).then(|| Some((i64_at(0)?, i64_at(8)?))).flatten()
}

/// A ROS 2 node on Zenoh: the session, the node's liveliness token, and
/// the endpoints declared through it (each with a token of its own). The
/// node (`run`) and the tools (`drive`) both make theirs here.
pub struct ZenohNode {
    pub(crate) session: zenoh::Session,
    tokens: Vec<zenoh::liveliness::LivelinessToken>,
    pub(crate) domain: u16,
    /// `@ros2_lv/<domain>/<zid>/0`.
    prefix: String,
    /// `<enclave>/<namespace>/<node name>`.
    node_part: String,
    next_id: usize,
}

pub(crate) fn declare_err(what: &str, e: &dyn std::fmt::Display) -> ZenohError {
    ZenohError::Declare { what: what.into(), reason: e.to_string() }
}

impl ZenohNode {
    /// Opens the session (see [`session_config`]) and announces the node
    /// `settings.name`. Without a router yet, it warns and goes on: Zenoh
    /// connects when one appears.
    pub fn open(settings: &NodeSettings, domain: u16) -> Result<Self, ZenohError> {
        let session = zenoh::open(session_config(settings)?).wait().map_err(|e| ZenohError::Open(e.to_string()))?;
        if session.info().routers_zid().wait().next().is_none() {
            eprintln!("freeplay: warning: no Zenoh router at {} yet (rmw_zenoh needs one: `ros2 run rmw_zenoh_cpp rmw_zenohd`); going on, connecting when it appears", settings.zenoh_connect.join(", "));
        }
        let prefix = format!("@ros2_lv/{domain}/{}/0", session.zid());
        let enclave = mangle(settings.enclave.as_deref().unwrap_or("/"));
        let node_part = format!("{enclave}/%/{}", mangle(&settings.name));
        let mut node = Self { session, tokens: Vec::new(), domain, prefix, node_part, next_id: 0 };
        node.token("NN", None, "the node")?;
        Ok(node)
    }

    /// Declares the next entity's liveliness token; returns its key.
    pub(crate) fn token(&mut self, kind: &str, tail: Option<&str>, what: &str) -> Result<String, ZenohError> {
        let key = match tail {
            Some(tail) => format!("{}/{}/{kind}/{}/{tail}", self.prefix, self.next_id, self.node_part),
            None => format!("{}/{}/{kind}/{}", self.prefix, self.next_id, self.node_part),
        };
        self.next_id += 1;
        self.tokens.push(self.session.liveliness().declare_token(key.clone()).wait().map_err(|e| declare_err(what, &e))?);
        Ok(key)
    }

    /// A publisher of `type_name` on `topic`.
    pub fn publisher(&mut self, topic: &str, type_name: &str, qos: Qos) -> Result<ZenohPublisher, ZenohError> {
        let k = keyed(self.domain, topic, type_name, qos)?;
        let congestion = if matches!(qos, Qos::BestEffort | Qos::Clock) { zenoh::qos::CongestionControl::Drop } else { zenoh::qos::CongestionControl::Block };
        let builder = self.session.declare_publisher(k.data_key).congestion_control(congestion).express(true);
        let publisher = match qos {
            Qos::Latched => builder.cache(zenoh_ext::CacheConfig::default().max_samples(qos.depth())).publisher_detection(),
            _ => builder.advanced(),
        }
        .wait()
        .map_err(|e| declare_err(topic, &e))?;
        let key = self.token("MP", Some(&k.token_tail), topic)?;
        // rmw_zenoh's gid is a hash of the entity's liveliness key.
        let digest = <sha2::Sha256 as sha2::Digest>::digest(key.as_bytes());
        Ok(ZenohPublisher { publisher, gid: digest[..16].try_into().expect("16 bytes"), sequence: 0, buffer: Vec::with_capacity(1024) })
    }

    /// A subscription to `type_name` on `topic`: each sample's payload goes
    /// to `on_payload` (on a Zenoh thread; it must not block).
    pub fn subscriber(&mut self, topic: &str, type_name: &str, qos: Qos, on_payload: impl Fn(Vec<u8>) + Send + Sync + 'static) -> Result<zenoh::pubsub::Subscriber<()>, ZenohError> {
        let k = keyed(self.domain, topic, type_name, qos)?;
        // Any hash under the type's name: as DDS matches on the name alone, a
        // publisher whose definition hashes differently still reaches the
        // decoder, which counts what does not decode. The token says ours.
        let any_hash = format!("{}/*", k.data_key.rsplit_once('/').map_or(k.data_key.as_str(), |(head, _)| head));
        let subscriber = self.session.declare_subscriber(any_hash).callback(move |sample| on_payload(sample.payload().to_bytes().into_owned())).wait().map_err(|e| declare_err(topic, &e))?;
        self.token("MS", Some(&k.token_tail), topic)?;
        Ok(subscriber)
    }
}

/// A publisher with rmw_zenoh's attachment state.
pub struct ZenohPublisher {
    publisher: zenoh_ext::AdvancedPublisher<'static>,
    gid: [u8; 16],
    sequence: i64,
    buffer: Vec<u8>,
}

impl ZenohPublisher {
    /// Serialises `message` (CDR, as DDS carries it) and puts it with its
    /// attachment.
    pub fn publish<M: Serialize>(&mut self, message: &M) -> Result<(), String> {
        let mut buffer = std::mem::take(&mut self.buffer);
        buffer.clear();
        let result = crate::record::format::encode(message, &mut buffer).map_err(|e| e.to_string()).and_then(|()| self.publish_cdr(&buffer));
        self.buffer = buffer;
        result
    }

    /// Puts an already serialised message (a recording's CDR, played back).
    /// The attachment's source timestamp is the host's time of publication,
    /// as rmw_zenoh's (and DDS's) is, whatever the header's stamp says.
    pub fn publish_cdr(&mut self, cdr: &[u8]) -> Result<(), String> {
        self.sequence += 1;
        let attachment = attachment(self.sequence, crate::node::clock::unix_now_ns(), &self.gid);
        self.publisher.put(cdr).attachment(attachment.as_slice()).wait().map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_rmw_zenohs() {
        let k = keyed(7, "/wing/state", "freeplay_msgs/msg/AeroelasticState", Qos::BestEffort).unwrap();
        let hash = crate::typehash::rihs01("freeplay_msgs/msg/AeroelasticState").unwrap();
        assert_eq!(k.data_key, format!("7/wing/state/freeplay_msgs::msg::dds_::AeroelasticState_/{hash}"));
        assert_eq!(k.token_tail, format!("%wing%state/freeplay_msgs::msg::dds_::AeroelasticState_/{hash}/2::,:,:,:,,"));
        assert_eq!(dds_type_name("rosgraph_msgs/msg/Clock"), "rosgraph_msgs::msg::dds_::Clock_");
        assert!(matches!(keyed(0, "/x", "nope_msgs/msg/Nope", Qos::Reliable), Err(ZenohError::UnknownType(_))));
    }

    #[test]
    fn attachments_round_trip_in_both_layouts() {
        let gid = [9u8; 16];
        let a = attachment(42, -5, &gid);
        assert_eq!(read_attachment(&a), Some((42, -5)));
        assert_eq!(&a[16..], &gid);
        // The earlier layout: a zenoh-ext string (LEB128 length) before each value.
        let mut keyed = Vec::new();
        for (key, value) in [("sequence_number", 7i64), ("source_timestamp", 99)] {
            keyed.push(key.len() as u8);
            keyed.extend_from_slice(key.as_bytes());
            keyed.extend_from_slice(&value.to_le_bytes());
        }
        assert_eq!(read_attachment(&keyed), Some((7, 99)));
        assert_eq!(read_attachment(&a[..20]), None);
    }

    #[test]
    fn the_session_stays_local_and_takes_overrides() {
        let settings = NodeSettings::default();
        let c = session_config(&settings).unwrap();
        let json = c.get_json("connect/endpoints").unwrap();
        assert!(json.contains("tcp/localhost:7447"), "{json}");
        std::env::set_var("ZENOH_CONFIG_OVERRIDE", "connect/endpoints=[\"tcp/127.0.0.1:7999\"];scouting/multicast/enabled=false");
        let c = session_config(&settings).unwrap().get_json("connect/endpoints").unwrap();
        std::env::remove_var("ZENOH_CONFIG_OVERRIDE");
        assert!(c.contains("tcp/127.0.0.1:7999") && !c.contains("7447"), "{c}");
    }
}
