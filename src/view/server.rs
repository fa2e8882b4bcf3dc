//! The view's server, on a current-thread tokio runtime: an accept loop (each
//! connection is the page's HTTP or a Foxglove WebSocket, told apart by its
//! request), the hub (encodes what the node offers, keeps the newest state
//! per channel, queues the rest to each subscriber), and a task per client.

use std::collections::{HashMap, HashSet};
use std::sync::atomic::Ordering;
use std::sync::mpsc::SyncSender;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use serde_json::Value as Json;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::handshake::derive_accept_key;
use tokio_tungstenite::tungstenite::protocol::Role as WsRole;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::WebSocketStream;

use super::protocol::{self, Channel, ClientBinary, Service};
use super::{channel_roles, Answer, Asked, Body, Offer, Replier, ViewInput, ViewSetup, ViewStats};
use crate::msgs::{Airspeed, Gust, Header, SurfaceCommand, Time};
use crate::step::settings::Kind;
use crate::topics::Role;

/// How long a question waits for the node's answer.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(3);
/// The longest HTTP request head read before the connection is refused.
const MAX_REQUEST: usize = 16 * 1024;
/// Least interval between two time messages, ns of the run's time.
const TIME_EVERY_NS: u64 = 50_000_000;
/// Bytes a client's socket may hold unsent before a state tick is skipped:
/// a slow reader must not fill the kernel's buffers with stale states, or
/// every status after them would wait behind seconds of them.
const STATE_BACKLOG_BYTES: i32 = 8 * 1024;

/// Bytes written to a socket and not yet sent (Linux SIOCOUTQ); 0 if the
/// kernel does not say.
fn unsent_bytes(fd: std::os::fd::RawFd) -> i32 {
    let mut n: libc::c_int = 0;
    // SAFETY: TIOCOUTQ (= SIOCOUTQ on a socket) writes one int; fd is the
    // client's socket, open for as long as its task runs.
    match unsafe { libc::ioctl(fd, libc::TIOCOUTQ, &mut n) } {
        0 => n,
        _ => 0,
    }
}

/// One encoded message, shared by every client that gets it.
#[derive(Debug)]
struct Encoded {
    channel: usize,
    stamp_ns: u64,
    /// Per channel, increasing: tells a client's tick what it has not sent.
    seq: u64,
    cdr: Vec<u8>,
}

enum Event {
    Data(Arc<Encoded>),
    Frame(Message),
}

/// What one client subscribed to.
#[derive(Default)]
struct Subscriptions {
    /// Channel index → the client's subscription id.
    channels: HashMap<usize, u32>,
    parameters: HashSet<String>,
}

struct ClientLink {
    events: mpsc::Sender<Event>,
    subs: Arc<Mutex<Subscriptions>>,
}

/// A topic clients may publish on.
#[derive(Debug, Clone, Copy)]
enum InputTopic {
    Air,
    Gust,
    Command(usize),
}

pub(super) struct Server {
    setup: ViewSetup,
    stats: Arc<ViewStats>,
    inputs: SyncSender<ViewInput>,
    channels: Vec<Channel>,
    is_state: Vec<bool>,
    services: Vec<Service>,
    input_topics: HashMap<String, InputTopic>,
    kinds: HashMap<String, Kind>,
    latest: Vec<Mutex<Option<Arc<Encoded>>>>,
    clients: Mutex<Vec<ClientLink>>,
    session_id: String,
}

/// Locks a mutex that a panicked holder may have poisoned: the data are
/// plain values, still usable.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Server {
    pub(super) fn new(setup: ViewSetup, stats: Arc<ViewStats>, inputs: SyncSender<ViewInput>) -> Self {
        let roles = channel_roles(&setup.table);
        let channels: Vec<Channel> = roles
            .iter()
            .enumerate()
            .map(|(i, (_, topic, type_name))| Channel {
                id: i as u32 + 1,
                topic: topic.clone(),
                encoding: "cdr",
                schema_name: type_name.to_string(),
                schema: crate::msgs::schema_text(type_name).unwrap_or_default(),
                schema_encoding: "ros2msg",
            })
            .collect();
        let is_state = roles.iter().map(|(r, ..)| matches!(r, Role::State(_))).collect();
        let trigger = crate::msgs::definition("std_srvs/srv/Trigger").unwrap_or("---\nbool success\nstring message\n");
        let (request_schema, response_schema) = trigger.split_once("---\n").map_or((String::new(), String::new()), |(a, b)| (a.to_string(), b.to_string()));
        let services = match setup.live {
            true => setup.surfaces.iter().enumerate().map(|(i, s)| Service { id: i as u32 + 1, name: format!("/{s}/reset"), type_name: "std_srvs/srv/Trigger".into(), request_schema: request_schema.clone(), response_schema: response_schema.clone() }).collect(),
            false => Vec::new(),
        };
        let input_topics = match setup.live {
            true => setup
                .table
                .specs()
                .iter()
                .filter_map(|s| match s.role {
                    Role::AirData => Some((s.topic.clone(), InputTopic::Air)),
                    Role::Gust => Some((s.topic.clone(), InputTopic::Gust)),
                    Role::Command(i) => Some((s.topic.clone(), InputTopic::Command(i))),
                    _ => None,
                })
                .collect(),
            false => HashMap::new(),
        };
        let kinds = setup.parameters.iter().cloned().collect();
        let latest = channels.iter().map(|_| Mutex::new(None)).collect();
        let session_id = format!("{}-{}", setup.name, std::process::id());
        Self { setup, stats, inputs, channels, is_state, services, input_topics, kinds, latest, clients: Mutex::new(Vec::new()), session_id }
    }

    /// Serves until the node drops its handle.
    pub(super) fn run(self, listener: std::net::TcpListener, offers: mpsc::Receiver<Offer>) {
        let runtime = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
            Ok(rt) => rt,
            Err(e) => {
                eprintln!("freeplay: error: the view cannot start its runtime ({e}); running without it");
                return;
            }
        };
        let server = Arc::new(self);
        runtime.block_on(async move {
            let listener = match tokio::net::TcpListener::from_std(listener) {
                Ok(l) => l,
                Err(e) => {
                    eprintln!("freeplay: error: the view's socket: {e}; running without it");
                    return;
                }
            };
            let accept = {
                let server = server.clone();
                async move {
                    loop {
                        match listener.accept().await {
                            Ok((stream, _)) => {
                                let _ = stream.set_nodelay(true);
                                tokio::spawn(server.clone().connection(stream));
                            }
                            // Out of descriptors and the like: wait, don't spin.
                            Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
                        }
                    }
                }
            };
            tokio::select! {
                _ = server.clone().hub(offers) => {}
                _ = accept => {}
            }
        });
    }

    /// Takes what the node offers: states become each channel's newest;
    /// everything else is queued to the clients subscribed to it.
    async fn hub(self: Arc<Self>, mut offers: mpsc::Receiver<Offer>) {
        let mut seq = vec![0u64; self.channels.len()];
        let mut next_time_ns = 0u64;
        let mut cdr = Vec::new();
        while let Some(offer) = offers.recv().await {
            match offer {
                Offer::Stop => break,
                Offer::Parameters(values) => {
                    let clients = lock(&self.clients);
                    for c in clients.iter() {
                        let wanted: Vec<_> = {
                            let subs = lock(&c.subs);
                            values.iter().filter(|(n, _)| subs.parameters.contains(n)).cloned().collect()
                        };
                        if !wanted.is_empty() {
                            self.queue(c, Event::Frame(Message::text(protocol::parameter_values(&wanted, None))));
                        }
                    }
                }
                Offer::Message { channel, stamp_ns, body } => {
                    let Some(slot) = seq.get_mut(channel) else { continue };
                    let bytes = match body {
                        Body::Cdr(bytes) => bytes,
                        Body::Payload(p) => match p.encode(&mut cdr) {
                            Ok(()) => cdr.clone(),
                            Err(_) => continue,
                        },
                    };
                    *slot += 1;
                    let encoded = Arc::new(Encoded { channel, stamp_ns, seq: *slot, cdr: bytes });
                    // The newest of every channel: states go out from it at
                    // each client's rate; a new subscriber to a status or
                    // flag gets it at once (the ROS 2 topics are latched).
                    *lock(&self.latest[channel]) = Some(encoded.clone());
                    if !self.is_state[channel] {
                        let clients = lock(&self.clients);
                        for c in clients.iter().filter(|c| lock(&c.subs).channels.contains_key(&channel)) {
                            self.queue(c, Event::Data(encoded.clone()));
                        }
                    }
                    if self.setup.time && stamp_ns >= next_time_ns {
                        next_time_ns = stamp_ns + TIME_EVERY_NS;
                        let clients = lock(&self.clients);
                        for c in clients.iter() {
                            self.queue(c, Event::Frame(Message::binary(protocol::time(stamp_ns))));
                        }
                    }
                }
            }
        }
    }

    fn queue(&self, client: &ClientLink, event: Event) {
        if client.events.try_send(event).is_err() {
            self.stats.events_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// One connection: the page's files over HTTP, or a WebSocket.
    async fn connection(self: Arc<Self>, mut stream: TcpStream) {
        let mut head = Vec::with_capacity(1024);
        let mut buf = [0u8; 2048];
        let read = tokio::time::timeout(Duration::from_secs(10), async {
            loop {
                let n = stream.read(&mut buf).await.ok()?;
                if n == 0 {
                    return None;
                }
                head.extend_from_slice(&buf[..n]);
                if head.windows(4).any(|w| w == b"\r\n\r\n") {
                    return Some(());
                }
                if head.len() > MAX_REQUEST {
                    return None;
                }
            }
        });
        if !matches!(read.await, Ok(Some(()))) {
            return;
        }
        let mut headers = [httparse::EMPTY_HEADER; 64];
        let mut request = httparse::Request::new(&mut headers);
        if !matches!(request.parse(&head), Ok(httparse::Status::Complete(_))) {
            let _ = stream.write_all(b"HTTP/1.1 400 Bad Request\r\nConnection: close\r\nContent-Length: 0\r\n\r\n").await;
            return;
        }
        let header = |name: &str| request.headers.iter().find(|h| h.name.eq_ignore_ascii_case(name)).and_then(|h| std::str::from_utf8(h.value).ok()).map(str::to_string);
        let upgrade = header("upgrade").is_some_and(|u| u.eq_ignore_ascii_case("websocket"));
        let path = request.path.unwrap_or("/").to_string();
        if !upgrade {
            let _ = self.http(&mut stream, request.method.unwrap_or("GET"), &path).await;
            return;
        }
        let Some(key) = header("sec-websocket-key") else {
            let _ = stream.write_all(b"HTTP/1.1 400 Bad Request\r\nConnection: close\r\nContent-Length: 0\r\n\r\n").await;
            return;
        };
        let Some(subprotocol) = protocol::choose_subprotocol(&header("sec-websocket-protocol").unwrap_or_default()) else {
            let body = format!("this server speaks the Foxglove WebSocket protocol: ask for one of {}", protocol::SUBPROTOCOLS.join(", "));
            let _ = stream.write_all(format!("HTTP/1.1 400 Bad Request\r\nConnection: close\r\nContent-Type: text/plain\r\nContent-Length: {}\r\n\r\n{body}", body.len()).as_bytes()).await;
            return;
        };
        let accept = derive_accept_key(key.as_bytes());
        let response = format!("HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {accept}\r\nSec-WebSocket-Protocol: {subprotocol}\r\n\r\n");
        if stream.write_all(response.as_bytes()).await.is_err() {
            return;
        }
        let ws = WebSocketStream::from_raw_socket(stream, WsRole::Server, None).await;
        self.stats.clients.fetch_add(1, Ordering::Relaxed);
        self.clone().client(ws).await;
        self.stats.clients.fetch_sub(1, Ordering::Relaxed);
    }

    async fn http(&self, stream: &mut TcpStream, method: &str, path: &str) -> std::io::Result<()> {
        let path = path.split('?').next().unwrap_or("/");
        let (status, content_type, body): (&str, &str, std::borrow::Cow<'static, [u8]>) = match super::page::asset(path) {
            _ if method != "GET" && method != "HEAD" => ("405 Method Not Allowed", "text/plain", b"GET only".as_slice().into()),
            Some((content_type, body)) => ("200 OK", content_type, body.into()),
            None => ("404 Not Found", "text/plain", format!("no {path} here: the page is at /").into_bytes().into()),
        };
        let head = format!("HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nCache-Control: no-cache\r\nConnection: close\r\n\r\n", body.len());
        stream.write_all(head.as_bytes()).await?;
        if method == "GET" {
            stream.write_all(&body).await?;
        }
        stream.shutdown().await
    }

    fn capabilities(&self) -> Vec<&'static str> {
        let mut caps = vec!["parameters", "parametersSubscribe"];
        if self.setup.live {
            caps.extend(["clientPublish", "services"]);
        }
        if self.setup.time {
            caps.push("time");
        }
        caps
    }

    /// One WebSocket client until it goes.
    async fn client(self: Arc<Self>, ws: WebSocketStream<TcpStream>) {
        let fd = std::os::fd::AsRawFd::as_raw_fd(ws.get_ref());
        let (mut sink, mut stream) = ws.split();
        let (events_tx, mut events) = mpsc::channel(self.setup.settings.client_queue);
        let subs = Arc::new(Mutex::new(Subscriptions::default()));
        let metadata: Vec<(&str, String)> = self.setup.metadata.iter().map(|(k, v)| (*k, v.clone())).chain([("surfaces", self.setup.surfaces.join(","))]).collect();
        let hello = [protocol::server_info(&self.setup.name, &self.capabilities(), &self.session_id, &metadata), protocol::advertise(&self.channels)];
        for text in hello {
            if sink.send(Message::text(text)).await.is_err() {
                return;
            }
        }
        if !self.services.is_empty() && sink.send(Message::text(protocol::advertise_services(&self.services))).await.is_err() {
            return;
        }
        lock(&self.clients).push(ClientLink { events: events_tx.clone(), subs: subs.clone() });
        let period = Duration::from_secs_f64(1.0 / self.setup.settings.state_rate_hz);
        let mut tick = tokio::time::interval(period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut last_tick = tokio::time::Instant::now();
        let mut sent_seq: HashMap<usize, u64> = HashMap::new();
        let mut client_channels: HashMap<u32, (InputTopic, bool)> = HashMap::new();
        loop {
            tokio::select! {
                biased;
                event = events.recv() => {
                    let message = match event {
                        Some(Event::Data(e)) => match lock(&subs).channels.get(&e.channel) {
                            Some(&sub) => Message::binary(protocol::message_data(sub, e.stamp_ns, &e.cdr)),
                            None => continue,
                        },
                        Some(Event::Frame(m)) => m,
                        None => break,
                    };
                    if sink.send(message).await.is_err() {
                        break;
                    }
                    self.stats.sent.fetch_add(1, Ordering::Relaxed);
                }
                incoming = stream.next() => match incoming {
                    Some(Ok(Message::Text(text))) => self.on_text(&text, &subs, &events_tx, &mut client_channels),
                    Some(Ok(Message::Binary(bytes))) => self.on_binary(&bytes, &events_tx, &client_channels),
                    Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                    Some(Ok(_)) => {}
                },
                now = tick.tick() => {
                    // A tick later than one period: the ones between were
                    // skipped, because the client read too slowly.
                    let missed = (now.duration_since(last_tick).as_secs_f64() / period.as_secs_f64()).round() as u64;
                    last_tick = now;
                    let wanted: Vec<(usize, u32)> = lock(&subs).channels.iter().filter(|(c, _)| self.is_state[**c]).map(|(c, s)| (*c, *s)).collect();
                    let mut news = 0;
                    let mut failed = false;
                    let backlogged = unsent_bytes(fd) > STATE_BACKLOG_BYTES;
                    for (channel, sub) in wanted {
                        let Some(e) = lock(&self.latest[channel]).clone() else { continue };
                        if sent_seq.get(&channel).is_some_and(|&s| s >= e.seq) {
                            continue;
                        }
                        if backlogged {
                            self.stats.states_skipped.fetch_add(1, Ordering::Relaxed);
                            continue;
                        }
                        news += 1;
                        sent_seq.insert(channel, e.seq);
                        if sink.send(Message::binary(protocol::message_data(sub, e.stamp_ns, &e.cdr))).await.is_err() {
                            failed = true;
                            break;
                        }
                        self.stats.sent.fetch_add(1, Ordering::Relaxed);
                    }
                    if missed > 1 {
                        self.stats.states_skipped.fetch_add((missed - 1) * news, Ordering::Relaxed);
                    }
                    if failed {
                        break;
                    }
                }
            }
        }
        lock(&self.clients).retain(|c| !c.events.same_channel(&events_tx));
    }

    fn reply_text(&self, events: &mpsc::Sender<Event>, text: String) {
        if events.try_send(Event::Frame(Message::text(text))).is_err() {
            self.stats.events_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Sends a question to the node and the answer, when it comes, to the
    /// client as `reply` makes it (or `failed` if the node does not answer).
    fn ask(&self, asked: Asked, events: &mpsc::Sender<Event>, reply: impl FnOnce(Answer) -> Message + Send + 'static, failed: impl FnOnce(&str) -> Message + Send + 'static) {
        let (tx, rx) = tokio::sync::oneshot::channel();
        if self.inputs.try_send(ViewInput::Ask(asked, Replier(tx))).is_err() {
            self.stats.inputs_dropped.fetch_add(1, Ordering::Relaxed);
            let _ = events.try_send(Event::Frame(failed("the node is busy: try again")));
            return;
        }
        let events = events.clone();
        tokio::spawn(async move {
            let message = match tokio::time::timeout(ANSWER_TIMEOUT, rx).await {
                Ok(Ok(answer)) => reply(answer),
                _ => failed("the node did not answer in time"),
            };
            let _ = events.try_send(Event::Frame(message));
        });
    }

    fn on_text(&self, text: &str, subs: &Arc<Mutex<Subscriptions>>, events: &mpsc::Sender<Event>, client_channels: &mut HashMap<u32, (InputTopic, bool)>) {
        let warn = |message: String| self.reply_text(events, protocol::status(1, &message));
        let Ok(op) = serde_json::from_str::<Json>(text) else {
            return warn("a text message that is not JSON".into());
        };
        let list = |key: &str| op.get(key).and_then(Json::as_array).cloned().unwrap_or_default();
        let names = |key: &str| list(key).iter().filter_map(|v| v.as_str().map(str::to_string)).collect::<Vec<_>>();
        match op.get("op").and_then(Json::as_str).unwrap_or("") {
            "subscribe" => {
                let mut s = lock(subs);
                for sub in list("subscriptions") {
                    match (sub.get("id").and_then(Json::as_u64), sub.get("channelId").and_then(Json::as_u64)) {
                        (Some(id), Some(ch)) if ch >= 1 && (ch as usize) <= self.channels.len() => {
                            let channel = ch as usize - 1;
                            s.channels.insert(channel, id as u32);
                            if let (false, Some(latest)) = (self.is_state[channel], lock(&self.latest[channel]).clone()) {
                                if events.try_send(Event::Data(latest)).is_err() {
                                    self.stats.events_dropped.fetch_add(1, Ordering::Relaxed);
                                }
                            }
                        }
                        _ => warn(format!("subscribe: no channel {sub}")),
                    }
                }
            }
            "unsubscribe" => {
                let ids: HashSet<u64> = list("subscriptionIds").iter().filter_map(Json::as_u64).collect();
                lock(subs).channels.retain(|_, id| !ids.contains(&(*id as u64)));
            }
            "advertise" => {
                for ch in list("channels") {
                    let topic = ch.get("topic").and_then(Json::as_str).unwrap_or("");
                    let encoding = ch.get("encoding").and_then(Json::as_str).unwrap_or("");
                    let Some(id) = ch.get("id").and_then(Json::as_u64) else { continue };
                    match (self.input_topics.get(topic), encoding) {
                        (Some(&input), "cdr" | "json") => {
                            client_channels.insert(id as u32, (input, encoding == "json"));
                        }
                        (Some(_), other) => warn(format!("advertise {topic}: encoding {other:?}: this server takes cdr or json")),
                        (None, _) => {
                            let inputs: Vec<&str> = self.input_topics.keys().map(String::as_str).collect();
                            warn(format!("advertise {topic}: not an input of this node (its inputs: {})", inputs.join(", ")))
                        }
                    }
                }
            }
            "unadvertise" => {
                for id in list("channelIds").iter().filter_map(Json::as_u64) {
                    client_channels.remove(&(id as u32));
                }
            }
            "getParameters" => {
                let id = op.get("id").and_then(Json::as_str).map(str::to_string);
                let reply_id = id.clone();
                self.ask(
                    Asked::Get(names("parameterNames")),
                    events,
                    move |answer| match answer {
                        Answer::Values(v) => Message::text(protocol::parameter_values(&v, reply_id.as_deref())),
                        _ => Message::text(protocol::status(2, "getParameters: an unexpected answer")),
                    },
                    |why| Message::text(protocol::status(2, &format!("getParameters: {why}"))),
                );
            }
            "setParameters" => {
                let id = op.get("id").and_then(Json::as_str).map(str::to_string);
                let mut set = Vec::new();
                for p in list("parameters") {
                    let name = p.get("name").and_then(Json::as_str).unwrap_or("").to_string();
                    match (self.kinds.get(&name), p.get("value")) {
                        (None, _) => warn(format!("setParameters: no parameter {name} on this node")),
                        (Some(_), None) => warn(format!("setParameters: {name}: a value is needed (parameters cannot be deleted)")),
                        (Some(&kind), Some(v)) => match protocol::value_of(v, kind) {
                            Ok(value) => set.push((name, value)),
                            Err(why) => warn(format!("setParameters: {name}: {why}")),
                        },
                    }
                }
                if set.is_empty() {
                    return;
                }
                let events_for_refusals = events.clone();
                self.ask(
                    Asked::Set(set),
                    events,
                    move |answer| match answer {
                        Answer::Set(results, values) => {
                            for (name, result) in results {
                                if let Err(why) = result {
                                    let _ = events_for_refusals.try_send(Event::Frame(Message::text(protocol::status(1, &format!("setParameters: {name} refused: {why}")))));
                                }
                            }
                            Message::text(protocol::parameter_values(&values, id.as_deref()))
                        }
                        _ => Message::text(protocol::status(2, "setParameters: an unexpected answer")),
                    },
                    |why| Message::text(protocol::status(2, &format!("setParameters: {why}"))),
                );
            }
            "subscribeParameterUpdates" => lock(subs).parameters.extend(names("parameterNames")),
            "unsubscribeParameterUpdates" => {
                let gone: HashSet<String> = names("parameterNames").into_iter().collect();
                lock(subs).parameters.retain(|n| !gone.contains(n));
            }
            other => warn(format!("operation {other:?} is not supported by this server")),
        }
    }

    fn on_binary(&self, frame: &[u8], events: &mpsc::Sender<Event>, client_channels: &HashMap<u32, (InputTopic, bool)>) {
        match protocol::parse_binary(frame) {
            Err(why) => self.reply_text(events, protocol::status(1, &why)),
            Ok(ClientBinary::Message { channel, payload }) => {
                let Some(&(topic, json)) = client_channels.get(&channel) else {
                    return self.reply_text(events, protocol::status(1, &format!("a message on channel {channel}, which was not advertised")));
                };
                let input = decode_input(topic, json, payload);
                if self.inputs.try_send(input).is_err() {
                    self.stats.inputs_dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
            Ok(ClientBinary::ServiceRequest { service, call, encoding, .. }) => {
                let failed = move |why: &str| Message::text(protocol::service_call_failure(service, call, why));
                let Some(surface) = (service as usize).checked_sub(1).filter(|&i| i < self.services.len()) else {
                    return self.reply_text(events, protocol::service_call_failure(service, call, "no such service"));
                };
                let encoding = encoding.to_string();
                if encoding != "cdr" && encoding != "json" {
                    return self.reply_text(events, protocol::service_call_failure(service, call, "this server answers in cdr or json"));
                }
                self.ask(
                    Asked::Reset(surface),
                    events,
                    move |answer| {
                        let (success, message) = match answer {
                            Answer::Reset(Ok(m)) => (true, m),
                            Answer::Reset(Err(m)) => (false, m),
                            _ => (false, "an unexpected answer".into()),
                        };
                        Message::binary(protocol::service_response(service, call, &encoding, &trigger_response(&encoding, success, &message)))
                    },
                    failed,
                );
            }
        }
    }
}

/// `std_srvs/srv/Trigger_Response` in the request's encoding.
fn trigger_response(encoding: &str, success: bool, message: &str) -> Vec<u8> {
    #[derive(serde::Serialize)]
    struct TriggerResponse<'a> {
        success: bool,
        message: &'a str,
    }
    let response = TriggerResponse { success, message };
    match encoding {
        "json" => serde_json::to_vec(&response).unwrap_or_default(),
        _ => {
            let mut out = Vec::new();
            let _ = crate::record::format::encode(&response, &mut out);
            out
        }
    }
}

/// A client's input message, decoded: CDR as on the wire, or JSON with the
/// message's field names (the header may be left out: it is stamped now).
fn decode_input(topic: InputTopic, json: bool, payload: &[u8]) -> ViewInput {
    fn now() -> Header {
        let ns = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64);
        Header { stamp: Time::from_nanos(ns), frame_id: String::new() }
    }
    fn decode<T: serde::de::DeserializeOwned>(json: bool, payload: &[u8]) -> Result<T, String> {
        if json {
            serde_json::from_slice(payload).map_err(|e| format!("JSON that is not this message: {e}"))
        } else {
            crate::record::format::decode(payload).ok_or_else(|| "CDR that does not decode as this message".to_string())
        }
    }
    #[derive(serde::Deserialize)]
    struct AirJson {
        header: Option<Header>,
        true_airspeed_m_s: f64,
        #[serde(default)]
        air_density_kg_m3: f64,
    }
    #[derive(serde::Deserialize)]
    struct GustJson {
        header: Option<Header>,
        vertical_velocity_m_s: f64,
    }
    #[derive(serde::Deserialize)]
    struct CommandJson {
        header: Option<Header>,
        deflection_rad: f64,
    }
    match (topic, json) {
        (InputTopic::Air, false) => ViewInput::Air(decode(false, payload)),
        (InputTopic::Air, true) => ViewInput::Air(decode::<AirJson>(true, payload).map(|m| Airspeed { header: m.header.unwrap_or_else(now), true_airspeed_m_s: m.true_airspeed_m_s, air_density_kg_m3: m.air_density_kg_m3 })),
        (InputTopic::Gust, false) => ViewInput::Gust(decode(false, payload)),
        (InputTopic::Gust, true) => ViewInput::Gust(decode::<GustJson>(true, payload).map(|m| Gust { header: m.header.unwrap_or_else(now), vertical_velocity_m_s: m.vertical_velocity_m_s })),
        (InputTopic::Command(i), false) => ViewInput::Command(i, decode(false, payload)),
        (InputTopic::Command(i), true) => ViewInput::Command(i, decode::<CommandJson>(true, payload).map(|m| SurfaceCommand { header: m.header.unwrap_or_else(now), deflection_rad: m.deflection_rad })),
    }
}
