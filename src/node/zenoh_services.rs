//! The node's services over Zenoh, as rmw_zenoh serves them: a queryable
//! per service at `<domain>/<service>/<DDS service type>/<hash>`, the
//! request's CDR as the query's payload and an rmw_zenoh attachment
//! (sequence number, timestamp, client gid) beside it; the reply carries
//! the response's CDR and an attachment with the request's sequence number
//! and gid, by which the client matches it. A liveliness token (`SS`) per
//! service lets `ros2 service list` find it. The same six parameter
//! services and `/<surface>/reset` as over DDS, answered by the same
//! [`crate::node::control`] through [`services::answer_cdr`].
//!
//! The queryables take any hash under the type's name, as the
//! subscriptions do; their tokens carry the service type's own RIHS01
//! ([`crate::typehash`], checked against Jazzy's published hashes).

use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};

use zenoh::Wait;

use crate::node::control::{Reply, Request};
use crate::node::rmw_zenoh::{attachment, declare_err, mangle, qos_key, ZenohError, ZenohNode};
use crate::node::services::{answer_cdr, PARAMETER_SERVICES};
use crate::topics::Qos;

/// Requests the queryables may hold for the I/O thread; beyond that a
/// request is answered at once with an error (the node is busy).
const QUERIES: usize = 64;

/// The queryables of one node and the requests they have received.
pub struct ZenohServices {
    _queryables: Vec<zenoh::query::Queryable<()>>,
    queries: Receiver<(usize, zenoh::query::Query)>,
}

/// rmw_zenoh's DDS-style name of a service type: `pkg::srv::dds_::Name_`.
fn dds_service_type(package: &str, name: &str) -> String {
    format!("{package}::srv::dds_::{name}_")
}

impl ZenohServices {
    /// Declares the parameter services of node `node_name` and a reset
    /// per surface. `wake` is told of each request (index `usize::MAX`, no
    /// payload), so that the I/O thread's wait for input ends.
    pub fn new(node: &mut ZenohNode, node_name: &str, surfaces: &[String], wake: SyncSender<(usize, Vec<u8>)>) -> Result<Self, ZenohError> {
        let (tx, queries) = sync_channel(QUERIES);
        let mut services: Vec<(String, &str, &str)> = PARAMETER_SERVICES.iter().map(|(name, t)| (format!("/{node_name}/{name}"), "rcl_interfaces", *t)).collect();
        services.extend(surfaces.iter().map(|s| (format!("/{s}/reset"), "std_srvs", "Trigger")));
        let mut queryables = Vec::new();
        for (index, (service, package, name)) in services.into_iter().enumerate() {
            let dds_type = dds_service_type(package, name);
            let full_name = format!("{package}/srv/{name}");
            let hash = crate::typehash::rihs01(&full_name).ok_or(ZenohError::UnknownType(full_name))?;
            let key = format!("{}/{}/{dds_type}/*", node.domain, service.trim_matches('/'));
            let (tx, wake) = (tx.clone(), wake.clone());
            let queryable = node
                .session
                .declare_queryable(key)
                .complete(true)
                .callback(move |query: zenoh::query::Query| match tx.try_send((index, query)) {
                    Ok(()) => {
                        let _ = wake.try_send((usize::MAX, Vec::new()));
                    }
                    Err(TrySendError::Full((_, query)) | TrySendError::Disconnected((_, query))) => {
                        let _ = query.reply_err("freeplay: too many requests waiting; try again").wait();
                    }
                })
                .wait()
                .map_err(|e| declare_err(&service, &e))?;
            node.token("SS", Some(&format!("{}/{dds_type}/{hash}/{}", mangle(&service), qos_key(Qos::Reliable))), &service)?;
            queryables.push(queryable);
        }
        Ok(Self { _queryables: queryables, queries })
    }

    /// Answers every request waiting (at most [`QUERIES`] a pass).
    pub fn serve(&mut self, handle: &mut dyn FnMut(Request) -> Reply) {
        for _ in 0..QUERIES {
            let Ok((index, query)) = self.queries.try_recv() else { return };
            let request = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
            // The reply's attachment: the request's sequence number and gid
            // (the client's), and the time of the reply.
            let (sequence, gid) = match query.attachment().map(|a| a.to_bytes().into_owned()) {
                Some(a) if a.len() == 32 => (i64::from_le_bytes(a[..8].try_into().expect("8 bytes")), <[u8; 16]>::try_from(&a[16..]).expect("16 bytes")),
                _ => {
                    eprintln!("freeplay: warning: a Zenoh service request without rmw_zenoh's attachment (refused)");
                    let _ = query.reply_err("freeplay: a request needs rmw_zenoh's attachment (sequence number, timestamp, gid)").wait();
                    continue;
                }
            };
            let sent = match answer_cdr(index, &request, handle) {
                Ok(response) => query.reply(query.key_expr().clone(), response).attachment(attachment(sequence, crate::node::clock::unix_now_ns(), &gid).as_slice()).wait(),
                Err(reason) => {
                    eprintln!("freeplay: warning: a Zenoh service request refused: {reason}");
                    query.reply_err(format!("freeplay: {reason}")).wait()
                }
            };
            if let Err(e) = sent {
                eprintln!("freeplay: warning: answering a Zenoh service request: {e}");
            }
        }
    }
}
