//! The local zero-copy path (iceoryx2): every surface's samples, state and
//! detector status in one plain-data record, on the publish/subscribe
//! service `freeplay/<surface>/sample`, for `freeplay monitor` and other
//! tools on the machine that runs the node (no DDS, no ROS needed). The
//! service is `freeplay/<domain>/<surface>/sample`: nodes on different ROS
//! domains share a machine with the same surface names, as they do on DDS.
//!
//! The real-time thread publishes here itself (a departure from docs/design.md's
//! "from the same bounded hand-off", recorded here and in the node): an
//! iceoryx2 publish *is* a bounded, lock-free, non-blocking hand-off. The
//! sample is written into a fixed shared-memory pool and a subscriber whose
//! queue is full loses the sample (`DiscardData`), counted, and never makes
//! the publisher wait. A second hop through the I/O thread would add its
//! 200 µs polling interval, four times the 50 µs latency target.
//!
//! Stale resources of a killed node are removed when the next one starts
//! ([`remove_stale_nodes`]); each service admits one publisher, so a second
//! node with the same surface names on the same domain does not interleave
//! samples with the first: it warns, and that surface runs without local
//! samples (counted in /diagnostics). The local path is never fatal: DDS, the
//! product's interface, does not depend on it.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use thiserror::Error;

use crate::surface::Sample;

/// Prefix and suffix of the service names.
pub const SERVICE_PREFIX: &str = "freeplay/";
pub const SERVICE_SUFFIX: &str = "/sample";
/// Samples a subscriber may hold before the oldest is lost (one second at 1 kHz).
pub const SUBSCRIBER_BUFFER: usize = 1024;

/// Errors of the local path.
#[derive(Debug, Error)]
pub enum LocalError {
    #[error("iceoryx2: {0}")]
    Iceoryx(String),
    #[error("another freeplay node is already publishing surface `{surface}` on ROS domain {domain} on this machine (service {}); stop it, rename the surface or use another domain", service_name(*domain, surface))]
    AlreadyPublished { domain: u16, surface: String },
}

fn iox(e: impl std::fmt::Debug) -> LocalError {
    LocalError::Iceoryx(format!("{e:?}"))
}

/// One sample of one surface, as plain data (`#[repr(C)]`, no pointers).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct LocalSample {
    pub step: u64,
    /// CLOCK_MONOTONIC when the real-time thread published it, ns (the
    /// same clock in every process of the machine: one-way latency).
    pub published_monotonic_ns: u64,
    pub sim_time_s: f64,
    pub true_airspeed_m_s: f64,
    pub air_density_kg_m3: f64,
    pub reduced_velocity: f64,
    pub commanded_deflection_rad: f64,
    pub pitch_rad: f64,
    pub pitch_rate_rad_s: f64,
    pub plunge_m: f64,
    pub plunge_rate_m_s: f64,
    pub amplitude_rad: f64,
    pub frequency_hz: f64,
    pub growth_rate_per_s: f64,
    pub damping_ratio: f64,
    pub linear_flutter_airspeed_m_s: f64,
    pub flutter_margin: f64,
    /// NaN while unknown (as the status message).
    pub measured_flutter_airspeed_m_s: f64,
    pub measured_flutter_margin: f64,
    pub resets: u64,
    pub period: u32,
    /// `FlutterStatus` state: 0 STABLE, 1 LCO, 2 IRREGULAR, 3 DIVERGENT.
    pub state: u8,
    pub flag: u8,
    pub _reserved: [u8; 2],
}

fn finite_or_zero(v: f64) -> f64 {
    if v.is_finite() {
        v
    } else {
        0.0
    }
}

impl LocalSample {
    pub fn new(sample: &Sample, published_monotonic_ns: u64) -> Self {
        let s = sample.status;
        Self {
            step: sample.step,
            published_monotonic_ns,
            sim_time_s: sample.sim_time_s,
            true_airspeed_m_s: sample.airspeed_m_s,
            air_density_kg_m3: sample.density_kg_m3,
            reduced_velocity: sample.reduced_velocity,
            commanded_deflection_rad: sample.command_rad,
            pitch_rad: finite_or_zero(sample.pitch_rad),
            pitch_rate_rad_s: finite_or_zero(sample.pitch_rate_rad_s),
            plunge_m: finite_or_zero(sample.plunge_m),
            plunge_rate_m_s: finite_or_zero(sample.plunge_rate_m_s),
            amplitude_rad: finite_or_zero(s.amplitude_rad),
            frequency_hz: s.frequency,
            growth_rate_per_s: s.growth_rate,
            damping_ratio: s.damping_ratio,
            linear_flutter_airspeed_m_s: finite_or_zero(sample.linear_flutter_airspeed_m_s),
            flutter_margin: finite_or_zero(sample.flutter_margin),
            measured_flutter_airspeed_m_s: sample.measured_flutter_airspeed_m_s,
            measured_flutter_margin: sample.measured_flutter_margin,
            resets: sample.resets,
            period: s.period,
            state: s.state as u8,
            flag: s.flag as u8,
            _reserved: [0; 2],
        }
    }

    pub fn state_name(&self) -> &'static str {
        match self.state {
            0 => "STABLE",
            1 => "LCO",
            2 => "IRREGULAR",
            3 => "DIVERGENT",
            _ => "?",
        }
    }
}

/// CLOCK_MONOTONIC now, ns.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime fills the struct we own (vDSO, no system call).
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The service of `surface` on ROS domain `domain`.
pub fn service_name(domain: u16, surface: &str) -> String {
    format!("{SERVICE_PREFIX}{domain}/{surface}{SERVICE_SUFFIX}")
}

/// (domain, surface) of a service name of ours.
pub fn parse_service_name(name: &str) -> Option<(u16, &str)> {
    let rest = name.strip_prefix(SERVICE_PREFIX)?.strip_suffix(SERVICE_SUFFIX)?;
    let (domain, surface) = rest.split_once('/')?;
    Some((domain.parse().ok()?, surface)).filter(|(_, s)| !s.is_empty())
}

fn quiet() {
    // iceoryx2 logs at warn level by default (e.g. while sweeping dead nodes); keep stderr ours.
    set_log_level(LogLevel::Error);
}

/// Removes what killed processes left behind (shared memory, node files).
/// Returns how many dead nodes were cleaned.
pub fn remove_stale_nodes() -> usize {
    quiet();
    let mut dead = Vec::new();
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    dead.into_iter().filter(|view| view.clone().try_remove_stale_resources().is_ok()).count()
}

fn node(name: &str) -> Result<Node<ipc::Service>, LocalError> {
    quiet();
    NodeBuilder::new()
        .name(&NodeName::new(name).map_err(iox)?)
        // The process has its own SIGINT/SIGTERM handling; the node is dropped
        // (and its resources removed) on the way out.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(iox)
}

fn open_or_create(node: &Node<ipc::Service>, domain: u16, surface: &str) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, LocalSample, ()>, LocalError> {
    let name = ServiceName::new(&service_name(domain, surface)).map_err(iox)?;
    node.service_builder(&name)
        .publish_subscribe::<LocalSample>()
        .max_publishers(1)
        .max_subscribers(16)
        .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
        .history_size(0)
        .open_or_create()
        .map_err(iox)
}

/// The node's side: one publisher per surface. Created on the real-time
/// thread (iceoryx2 ports stay on the thread that made them).
pub struct LocalPublisher {
    _node: Node<ipc::Service>,
    services: Vec<Option<PubSub>>,
    publishers: Vec<Option<Publisher<ipc::Service, LocalSample, ()>>>,
    /// Why a surface runs without local samples (None: it has them).
    pub unpublished: Vec<Option<LocalError>>,
    /// Whether anyone subscribes to each surface (see [`Self::refresh_listeners`]).
    listening: Vec<bool>,
    /// Samples not delivered (pool exhausted or a subscriber queue full).
    pub drops: u64,
}

type PubSub = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, LocalSample, ()>;

impl LocalPublisher {
    /// One publisher per surface on `domain`. A surface whose service
    /// another node holds, or that iceoryx2 refuses, runs without local
    /// samples (`unpublished` says why); only a failure to make the
    /// iceoryx2 node at all is an error.
    pub fn new(domain: u16, surfaces: &[String]) -> Result<Self, LocalError> {
        remove_stale_nodes();
        let node = node("freeplay")?;
        let mut publishers = Vec::with_capacity(surfaces.len());
        let mut services = Vec::with_capacity(surfaces.len());
        let mut unpublished = Vec::with_capacity(surfaces.len());
        for surface in surfaces {
            let taken = || LocalError::AlreadyPublished { domain, surface: surface.clone() };
            let made = open_or_create(&node, domain, surface).and_then(|service| {
                if service.dynamic_config().number_of_publishers() > 0 {
                    return Err(taken());
                }
                let publisher = service
                    .publisher_builder()
                    .backpressure_strategy(BackpressureStrategy::DiscardData)
                    .create()
                    .map_err(|e| match e {
                        iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers => taken(),
                        other => iox(other),
                    })?;
                Ok((service, publisher))
            });
            match made {
                Ok((service, publisher)) => {
                    services.push(Some(service));
                    publishers.push(Some(publisher));
                    unpublished.push(None);
                }
                Err(e) => {
                    services.push(None);
                    publishers.push(None);
                    unpublished.push(Some(e));
                }
            }
        }
        let listening = vec![false; publishers.len()];
        let mut local = Self { _node: node, services, publishers, unpublished, listening, drops: 0 };
        local.refresh_listeners();
        Ok(local)
    }

    /// Looks up which surfaces have a subscriber (a few atomic loads each).
    /// The node calls it a few times a second: a publish costs about 0.4 µs,
    /// which at a thousand surfaces is 40 % of a 1 ms step, so surfaces no
    /// one watches are skipped. A monitor that subscribes sees samples from
    /// the next refresh on.
    pub fn refresh_listeners(&mut self) {
        for (listening, service) in self.listening.iter_mut().zip(&self.services) {
            *listening = service.as_ref().is_some_and(|s| s.dynamic_config().number_of_subscribers() > 0);
        }
    }

    /// Whether anyone watches `surface` (as of the last refresh).
    pub fn is_listened(&self, surface: usize) -> bool {
        self.listening.get(surface).copied().unwrap_or(false)
    }

    /// Publishes one surface's sample. Never blocks, never allocates.
    pub fn publish(&mut self, surface: usize, sample: LocalSample) {
        let Some(Some(p)) = self.publishers.get(surface) else { return };
        match p.loan_uninit() {
            Ok(slot) => {
                if slot.write_payload(sample).send().is_err() {
                    self.drops += 1;
                }
            }
            Err(_) => self.drops += 1,
        }
    }
}

/// The monitor's side: discovers `freeplay/<domain>/*/sample` services (of
/// one domain, or of all) and holds a subscriber for each.
pub struct LocalSubscriber {
    node: Node<ipc::Service>,
    /// The domain watched (None: every domain).
    domain: Option<u16>,
    pub surfaces: Vec<SubscribedSurface>,
}

/// One surface the monitor follows.
pub struct SubscribedSurface {
    /// The surface's name; `<domain>/<surface>` when every domain is watched.
    pub name: String,
    pub domain: u16,
    pub surface: String,
    service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, LocalSample, ()>,
    subscriber: Subscriber<ipc::Service, LocalSample, ()>,
}

impl SubscribedSurface {
    /// Whether a node is publishing it now.
    pub fn has_publisher(&self) -> bool {
        self.service.dynamic_config().number_of_publishers() > 0
    }

    /// Takes every sample received since the last call.
    pub fn drain(&self, mut f: impl FnMut(&LocalSample)) -> Result<usize, LocalError> {
        let mut n = 0;
        while let Some(sample) = self.subscriber.receive().map_err(iox)? {
            f(&sample);
            n += 1;
        }
        Ok(n)
    }
}

/// (domain, surface) of every `freeplay/<domain>/<surface>/sample` service
/// now, of `domain` or of all.
pub fn discover(domain: Option<u16>) -> Result<Vec<(u16, String)>, LocalError> {
    quiet();
    let mut found = Vec::new();
    ipc::Service::list(Config::global_config(), |details| {
        if let Some((d, surface)) = parse_service_name(details.static_details.name().as_str()) {
            let pubsub = matches!(details.static_details.messaging_pattern(), iceoryx2::service::static_config::messaging_pattern::MessagingPattern::PublishSubscribe(_));
            if pubsub && domain.map_or(true, |want| want == d) && !found.iter().any(|(fd, fs): &(u16, String)| *fd == d && fs == surface) {
                found.push((d, surface.to_string()));
            }
        }
        CallbackProgression::Continue
    })
    .map_err(iox)?;
    found.sort();
    Ok(found)
}

impl LocalSubscriber {
    /// Watches the surfaces of `domain`, or of every domain.
    pub fn new(domain: Option<u16>) -> Result<Self, LocalError> {
        remove_stale_nodes();
        Ok(Self { node: node("freeplay_monitor")?, domain, surfaces: Vec::new() })
    }

    /// Subscribes to surfaces that appeared; forgets those whose service is
    /// gone or has had no publisher (a node that stopped). Returns (new, gone).
    pub fn refresh(&mut self) -> Result<(Vec<String>, Vec<String>), LocalError> {
        // A node killed with SIGKILL stays registered as a publisher until
        // someone sweeps it: do it here, so that its surfaces go away.
        remove_stale_nodes();
        let found = discover(self.domain)?;
        let label = |d: u16, surface: &str| if self.domain.is_some() { surface.to_string() } else { format!("{d}/{surface}") };
        let mut gone = Vec::new();
        self.surfaces.retain(|s| {
            let keep = found.iter().any(|(d, n)| *d == s.domain && *n == s.surface) && s.has_publisher();
            if !keep {
                gone.push(s.name.clone());
            }
            keep
        });
        let mut new = Vec::new();
        for (domain, surface) in found {
            if self.surfaces.iter().any(|s| s.domain == domain && s.surface == surface) {
                continue;
            }
            let Ok(service) = open_or_create(&self.node, domain, &surface) else { continue };
            if service.dynamic_config().number_of_publishers() == 0 {
                continue; // a leftover without a node: nothing to watch
            }
            let subscriber = service.subscriber_builder().buffer_size(SUBSCRIBER_BUFFER).create().map_err(iox)?;
            let name = label(domain, &surface);
            self.surfaces.push(SubscribedSurface { name: name.clone(), domain, surface, service, subscriber });
            new.push(name);
        }
        self.surfaces.sort_by(|a, b| a.name.cmp(&b.name));
        Ok((new, gone))
    }
}
