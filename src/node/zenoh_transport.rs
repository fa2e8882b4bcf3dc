//! The node's [`Transport`] over Zenoh: its inputs through subscriber
//! callbacks into an inbox, its outputs through rmw_zenoh-style publishers
//! ([`crate::node::rmw_zenoh`]), its services as queryables
//! ([`crate::node::zenoh_services`]).

use std::collections::VecDeque;
use std::sync::mpsc::{sync_channel, Receiver, TrySendError};
use std::sync::Arc;
use std::time::Duration;

use crate::config::NodeSettings;
use crate::msgs::{Airspeed, Clock, DiagnosticArray, Gust, SurfaceCommand, Time};
use crate::node::rmw_zenoh::{ZenohError, ZenohNode, ZenohPublisher};
use crate::node::transport::Transport;
use crate::node::zenoh_services::ZenohServices;
use crate::step::Output;
use crate::topics::{Qos, Role, TopicSpec, TopicTable, CLOCK_TOPIC};

/// Samples the subscriber callbacks may hold for the I/O thread; beyond
/// that they are dropped and counted (callbacks on Zenoh's threads never block).
const INBOX: usize = 4096;

/// The node's [`Transport`] over Zenoh.
pub struct ZenohTransport {
    /// Kept for the endpoints below: closed when dropped.
    _node: ZenohNode,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    /// (input index: 0 = airspeed, 1 + i = surface i's command, then the gust; payload).
    inbox: Receiver<(usize, Vec<u8>)>,
    pending: Vec<VecDeque<Vec<u8>>>,
    /// Per surface: state, status, flag.
    outputs: Vec<[ZenohPublisher; 3]>,
    diagnostics: ZenohPublisher,
    clock: Option<ZenohPublisher>,
    services: ZenohServices,
    /// `/parameter_events`, and the node's fully qualified name it names.
    events: ZenohPublisher,
    node_name: String,
    /// Samples the inbox had no room for.
    pub inbox_drops: Arc<std::sync::atomic::AtomicU64>,
}

impl ZenohTransport {
    /// Opens the session and declares the node's endpoints, services
    /// (for surfaces `names`) and tokens.
    pub fn new(settings: &NodeSettings, domain: u16, names: &[String], table: &TopicTable, sim_time: bool) -> Result<Self, ZenohError> {
        let mut node = ZenohNode::open(settings, domain)?;
        let (tx, inbox) = sync_channel::<(usize, Vec<u8>)>(INBOX);
        let inbox_drops = Arc::new(std::sync::atomic::AtomicU64::new(0));
        // Index 0 the airspeed, 1 + i surface i's command, then the gust.
        let inputs: Vec<&TopicSpec> =
            std::iter::once(table.spec(Role::AirData)).chain((0..table.surfaces()).map(|i| table.spec(Role::Command(i)))).chain(std::iter::once(table.spec(Role::Gust))).collect();
        let mut subscribers = Vec::new();
        for (index, spec) in inputs.iter().enumerate() {
            let (tx, drops) = (tx.clone(), inbox_drops.clone());
            subscribers.push(node.subscriber(&spec.topic, spec.type_name, spec.qos, move |payload| {
                if let Err(TrySendError::Full(_)) = tx.try_send((index, payload)) {
                    drops.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            })?);
        }
        let mut publisher = |role: Role| {
            let spec = table.spec(role);
            node.publisher(&spec.topic, spec.type_name, spec.qos)
        };
        let mut outputs = Vec::new();
        for i in 0..table.surfaces() {
            outputs.push([publisher(Role::State(i))?, publisher(Role::Status(i))?, publisher(Role::Flag(i))?]);
        }
        let diagnostics = publisher(Role::Diagnostics)?;
        let clock = if sim_time { Some(node.publisher(CLOCK_TOPIC, "rosgraph_msgs/msg/Clock", Qos::Clock)?) } else { None };
        let services = ZenohServices::new(&mut node, &settings.name, names, tx)?;
        let events = node.publisher("/parameter_events", "rcl_interfaces/msg/ParameterEvent", Qos::ParameterEvents)?;
        let pending = vec![VecDeque::new(); inputs.len()];
        Ok(Self { _node: node, _subscribers: subscribers, inbox, pending, outputs, diagnostics, clock, services, events, node_name: format!("/{}", settings.name), inbox_drops })
    }

    /// Moves what has arrived into `pending` (a service's wake-up, index
    /// `usize::MAX`, has done its work by ending the wait).
    fn drain(&mut self) {
        while let Ok(item) = self.inbox.try_recv() {
            self.file(item);
        }
    }

    fn file(&mut self, (index, payload): (usize, Vec<u8>)) {
        if let Some(p) = self.pending.get_mut(index) {
            p.push_back(payload);
        }
    }

    fn take<M: serde::de::DeserializeOwned>(&mut self, index: usize, type_name: &str) -> Option<Result<M, String>> {
        self.drain();
        let payload = self.pending[index].pop_front()?;
        Some(crate::record::format::decode::<M>(&payload).ok_or_else(|| format!("a {}-byte sample that does not decode as {type_name}", payload.len())))
    }
}

impl Transport for ZenohTransport {
    fn take_air(&mut self) -> Option<Result<Airspeed, String>> {
        self.take(0, "freeplay_msgs/msg/Airspeed")
    }
    fn take_command(&mut self, surface: usize) -> Option<Result<SurfaceCommand, String>> {
        self.take(1 + surface, "freeplay_msgs/msg/SurfaceCommand")
    }
    fn take_gust(&mut self) -> Option<Result<Gust, String>> {
        let index = self.pending.len() - 1;
        self.take(index, "freeplay_msgs/msg/Gust")
    }
    fn publish(&mut self, output: Output) -> Result<(), String> {
        match output {
            Output::InputEvent(_) => Ok(()),
            Output::State(i, m) => self.outputs[i][0].publish(&m),
            Output::Status(i, m) => self.outputs[i][1].publish(&m),
            Output::Flag(i, m, _) => self.outputs[i][2].publish(&m),
        }
    }
    fn publish_diagnostics(&mut self, array: DiagnosticArray) -> Result<(), String> {
        self.diagnostics.publish(&array)
    }
    fn publish_clock(&mut self, time: Time) -> Result<(), String> {
        match &mut self.clock {
            Some(clock) => clock.publish(&Clock { clock: time }),
            None => Ok(()),
        }
    }
    fn wait_for_input(&mut self, timeout: Duration) {
        self.drain();
        if self.pending.iter().any(|p| !p.is_empty()) {
            return;
        }
        if let Ok(item) = self.inbox.recv_timeout(timeout) {
            self.file(item);
        }
    }
    fn wakes_on_input(&self) -> bool {
        true
    }
    fn input_drops(&self) -> u64 {
        self.inbox_drops.load(std::sync::atomic::Ordering::Relaxed)
    }
    fn serve(&mut self, handle: &mut dyn FnMut(crate::node::control::Request) -> crate::node::control::Reply) {
        self.services.serve(handle);
    }
    fn publish_parameter_event(&mut self, changed: &[(String, crate::step::Value)], stamp: Time) -> Result<(), String> {
        self.events.publish(&crate::node::services::parameter_event(&self.node_name, changed, stamp))
    }
}
