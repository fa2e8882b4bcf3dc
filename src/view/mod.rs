//! The live view: a Foxglove WebSocket server (`foxglove.sdk.v1`) and the
//! node's own page (`/`, uPlot vendored) on one port, on a tokio runtime in
//! a thread of its own (`freeplay-view`), never on the real-time thread.
//! The node and `replay --view` feed it; docs/view.md is the user's guide
//! and the threat model.
//!
//! Files: [`protocol`] (the wire format, pure), `server` (tokio: HTTP or
//! WebSocket on each connection, the hub, one task per client), [`page`]
//! (the page's files), [`replay`] (`replay --view`), this file (the handle
//! the node holds).
//!
//! **Why not the `foxglove` crate's server.** It gives each client one data
//! queue that drops the oldest message, with no count the node can read,
//! and no per-channel rate: a fleet's states would push its status changes
//! out (foxglove_bridge met this, ros-foxglove-bridge #174). Here each
//! client has two paths:
//! - states: the newest per surface, sent at `[view] state_rate_hz` (a slow
//!   client skips ticks, counted as `view_states_skipped`);
//! - status, flag, diagnostics, replies: a queue of their own, sent before
//!   any state (a full one is counted as `view_events_dropped`).
//!
//! The protocol is small (a dozen JSON operations, three binary frames), and
//! a page on the same port needs the HTTP request before the WebSocket
//! handshake, which that crate does not expose. tokio-tungstenite does the
//! WebSocket framing.
//!
//! What goes out is the CDR the recorder writes (the same encoder, the same
//! ros2msg schema text): no second encoding of any message.

pub mod page;
pub mod protocol;
pub mod replay;
mod server;

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender};
use std::sync::Arc;

use thiserror::Error;

use crate::config::ViewSettings;
use crate::msgs::{Airspeed, Gust, SurfaceCommand};
use crate::record::Payload;
use crate::step::settings::Kind;
use crate::step::Value;
use crate::topics::{Role, TopicTable};

#[derive(Debug, Error)]
pub enum ViewError {
    #[error("cannot listen on {addr}: {source}")]
    Listen { addr: String, source: std::io::Error },
    #[error("starting the view's thread: {0}")]
    Spawn(std::io::Error),
}

/// What a client asked of the node (parameters, a reset), answered on the
/// node's I/O thread through the same paths as the ROS 2 services.
#[derive(Debug, Clone, PartialEq)]
pub enum Asked {
    /// The values of these parameters (empty: all of them).
    Get(Vec<String>),
    /// Set these, typed to the node's parameter types already.
    Set(Vec<(String, Value)>),
    /// `/<surface>/reset`, by surface index.
    Reset(usize),
}

/// The answer to an [`Asked`].
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    /// Values by name (unknown names are left out).
    Values(Vec<(String, Value)>),
    /// Per parameter: accepted, or why not; then the values now.
    Set(Vec<(String, Result<(), String>)>, Vec<(String, Value)>),
    Reset(Result<String, String>),
}

/// Where an answer goes back to the client that asked.
#[derive(Debug)]
pub struct Replier(tokio::sync::oneshot::Sender<Answer>);

impl Replier {
    pub fn answer(self, answer: Answer) {
        // The client may have gone: nobody to tell.
        let _ = self.0.send(answer);
    }
}

/// What a client sent the node: an input (decoded, or why it does not
/// decode), or a question.
#[derive(Debug)]
pub enum ViewInput {
    Air(Result<Airspeed, String>),
    Gust(Result<Gust, String>),
    Command(usize, Result<SurfaceCommand, String>),
    Ask(Asked, Replier),
}

/// Counters the node puts in `/diagnostics`.
#[derive(Debug, Default)]
pub struct ViewStats {
    pub clients: AtomicU64,
    /// Messages the node could not hand to the view's thread (its queue full).
    pub offer_drops: AtomicU64,
    /// State messages a slow client did not get at its rate (ticks skipped
    /// × the state channels it subscribed to that had news).
    pub states_skipped: AtomicU64,
    /// Status, flag, diagnostics and replies a client's queue had no room for.
    pub events_dropped: AtomicU64,
    /// Client inputs the node's queue had no room for.
    pub inputs_dropped: AtomicU64,
    /// States and events sent, all clients.
    pub sent: AtomicU64,
}

/// A snapshot of [`ViewStats`] for `/diagnostics`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ViewCounters {
    pub clients: u64,
    pub offer_drops: u64,
    pub states_skipped: u64,
    pub events_dropped: u64,
    pub inputs_dropped: u64,
}

impl ViewStats {
    pub fn counters(&self) -> ViewCounters {
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        ViewCounters { clients: l(&self.clients), offer_drops: l(&self.offer_drops), states_skipped: l(&self.states_skipped), events_dropped: l(&self.events_dropped), inputs_dropped: l(&self.inputs_dropped) }
    }
}

/// What the server serves and takes.
#[derive(Debug, Clone)]
pub struct ViewSetup {
    /// The node's (or the recording's) name, in serverInfo and on the page.
    pub name: String,
    pub settings: ViewSettings,
    pub table: TopicTable,
    /// Surface names, fleet order.
    pub surfaces: Vec<String>,
    /// The parameters clients may get and set, with their types.
    pub parameters: Vec<(String, Kind)>,
    /// Clients may publish inputs and call resets (false in replay).
    pub live: bool,
    /// Send the run's time as the protocol's time (simulated time, replay).
    pub time: bool,
    /// Shown on the page and in serverInfo's metadata.
    pub metadata: Vec<(&'static str, String)>,
}

/// A message for the view: what the recorder gets (encoded on the view's
/// thread), or a recording's CDR as it is.
#[derive(Debug, Clone)]
pub enum Body {
    Payload(Payload),
    Cdr(Vec<u8>),
}

#[derive(Debug)]
pub(crate) enum Offer {
    Message { channel: usize, stamp_ns: u64, body: Body },
    Parameters(Vec<(String, Value)>),
    Stop,
}

/// The node's handle on the running view. Dropping it stops the server.
pub struct View {
    offers: tokio::sync::mpsc::Sender<Offer>,
    inputs: Receiver<ViewInput>,
    stats: Arc<ViewStats>,
    addr: SocketAddr,
    /// Output role → channel index.
    channels: std::collections::HashMap<Role, usize>,
    /// Per surface: the stamp of the last state offered, and the least
    /// spacing of two (no client gets more than `state_rate_hz`, so more
    /// need not cross to the view's thread).
    last_state_ns: Vec<u64>,
    state_every_ns: u64,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// The roles the view serves, in channel order.
pub fn channel_roles(table: &TopicTable) -> Vec<(Role, String, &'static str)> {
    table.specs().iter().filter(|s| matches!(s.role, Role::Diagnostics | Role::State(_) | Role::Status(_) | Role::Flag(_))).map(|s| (s.role, s.topic.clone(), s.type_name)).collect()
}

impl View {
    /// Binds the listening socket now (so a busy port is an error here, with
    /// its address), then serves on a thread of its own.
    pub fn start(setup: ViewSetup) -> Result<Self, ViewError> {
        let listener = std::net::TcpListener::bind(&setup.settings.listen).map_err(|source| ViewError::Listen { addr: setup.settings.listen.clone(), source })?;
        listener.set_nonblocking(true).map_err(|source| ViewError::Listen { addr: setup.settings.listen.clone(), source })?;
        let addr = listener.local_addr().map_err(|source| ViewError::Listen { addr: setup.settings.listen.clone(), source })?;
        let (offers, offers_rx) = tokio::sync::mpsc::channel(setup.settings.queue_capacity);
        let (inputs_tx, inputs): (SyncSender<ViewInput>, _) = std::sync::mpsc::sync_channel(1024);
        let stats = Arc::new(ViewStats::default());
        let channels = channel_roles(&setup.table).into_iter().enumerate().map(|(i, (role, ..))| (role, i)).collect();
        let last_state_ns = vec![0; setup.surfaces.len()];
        // A little under the period, so that stamps on the step grid do not
        // alias against it.
        let state_every_ns = (0.9e9 / setup.settings.state_rate_hz) as u64;
        let server = server::Server::new(setup, stats.clone(), inputs_tx);
        let thread = std::thread::Builder::new().name("freeplay-view".into()).spawn(move || server.run(listener, offers_rx)).map_err(ViewError::Spawn)?;
        Ok(Self { offers, inputs, stats, addr, channels, last_state_ns, state_every_ns, thread: Some(thread) })
    }

    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    pub fn stats(&self) -> &ViewStats {
        &self.stats
    }

    /// Hands a message to the view's thread; never waits (a full queue
    /// drops it and counts it).
    fn offer(&self, offer: Offer) {
        if self.offers.try_send(offer).is_err() {
            self.stats.offer_drops.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// One of the node's outputs or its diagnostics (inputs are not
    /// served), if a client is connected.
    pub fn offer_payload(&self, payload: &Payload, stamp_ns: u64) {
        if self.stats.clients.load(Ordering::Relaxed) == 0 {
            return;
        }
        if let Some(&channel) = self.channels.get(&payload.role()) {
            self.offer(Offer::Message { channel, stamp_ns, body: Body::Payload(payload.clone()) });
        }
    }

    /// One of the node's outputs: states at most at the clients' rate;
    /// nothing while no client is connected (a fleet's outputs would cost
    /// the I/O thread a copy each, for nobody; statuses and flags go out at
    /// their rate, so a new client has them within a period).
    pub fn offer_output(&mut self, output: &crate::step::Output) {
        if self.stats.clients.load(Ordering::Relaxed) == 0 {
            return;
        }
        let stamp_ns = output.stamp().to_nanos().max(0) as u64;
        if let crate::step::Output::State(i, _) = output {
            match self.last_state_ns.get_mut(*i) {
                Some(last) if *last != 0 && stamp_ns < *last + self.state_every_ns && stamp_ns >= *last => return,
                Some(last) => *last = stamp_ns.max(1),
                None => return,
            }
        }
        self.offer_payload(&Payload::Output(output.clone()), stamp_ns);
    }

    /// A recorded message of channel `channel` ([`channel_roles`] order).
    pub fn offer_cdr(&self, channel: usize, stamp_ns: u64, cdr: Vec<u8>) {
        self.offer(Offer::Message { channel, stamp_ns, body: Body::Cdr(cdr) });
    }

    /// Accepted parameter changes, for clients subscribed to them.
    pub fn parameters_changed(&self, values: &[(String, Value)]) {
        self.offer(Offer::Parameters(values.to_vec()));
    }

    /// The next thing a client sent, if any.
    pub fn try_input(&self) -> Option<ViewInput> {
        self.inputs.try_recv().ok()
    }
}

impl Drop for View {
    fn drop(&mut self) {
        // A full queue cannot take the stop: closing it ends the hub too.
        let _ = self.offers.try_send(Offer::Stop);
        if let Some(thread) = self.thread.take() {
            let (offers, _) = tokio::sync::mpsc::channel(1);
            drop(std::mem::replace(&mut self.offers, offers));
            let _ = thread.join();
        }
    }
}
