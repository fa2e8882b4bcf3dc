//! The real-time thread: owns the [`StepDriver`], waits for absolute
//! monotonic deadlines ([`WaitMode`]), picks up the latest inputs from
//! seqlock [`Slot`]s (no lock), steps, and hands every [`StepEvent`] to a
//! bounded queue (`try_send`; a full queue counts a drop, never waits). It
//! publishes on the local iceoryx2 path itself (see `crate::local`). Timing
//! statistics live in histograms allocated before the loop and leave
//! through atomics. Nothing here allocates, locks, logs or does I/O once
//! the loop runs. In simulated time at a factor other than 1 (see
//! [`RealTimeFactor`]) the loop is a simulation, not a real-time system: its
//! deadlines are Δt / F apart (none at `max`) and it waits for a full queue
//! rather than drop.

use std::sync::atomic::{fence, AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::config::{RealTimeFactor, WaitMode};
use crate::local::{monotonic_ns, LocalError, LocalPublisher, LocalSample};
use crate::node::os;
use crate::stats::p50_p99_max;
use crate::step::{Input, StepDriver, StepEvent};

/// The slot an input travels in to the real-time thread: a seqlock over two
/// values' bits, all atomics (no lock on the real-time path). One writer
/// (the I/O thread); the reader retries while a write is under way, so it
/// never pairs one message's airspeed with another's density.
#[derive(Debug, Default)]
pub struct Slot {
    sequence: AtomicU64,
    a: AtomicU64,
    b: AtomicU64,
}

/// Reads of a slot under way before giving up for this step (a write is
/// three stores: in practice a read succeeds on the first or second try).
const SLOT_TRIES: usize = 64;

impl Slot {
    /// Stores a pair. Single writer only.
    pub fn put(&self, a: f64, b: f64) {
        let s = self.sequence.load(Ordering::Relaxed);
        self.sequence.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        self.a.store(a.to_bits(), Ordering::Relaxed);
        self.b.store(b.to_bits(), Ordering::Relaxed);
        self.sequence.store(s.wrapping_add(2), Ordering::Release);
    }

    /// The last complete pair and its version (the number of puts), or None
    /// if a write kept it busy (the caller takes it at its next step).
    pub fn get(&self) -> Option<(u64, f64, f64)> {
        for _ in 0..SLOT_TRIES {
            let s1 = self.sequence.load(Ordering::Acquire);
            if s1 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let a = self.a.load(Ordering::Relaxed);
            let b = self.b.load(Ordering::Relaxed);
            fence(Ordering::Acquire);
            if self.sequence.load(Ordering::Relaxed) == s1 {
                return Some((s1 / 2, f64::from_bits(a), f64::from_bits(b)));
            }
        }
        None
    }
}

/// Shared between the threads.
#[derive(Debug, Default)]
pub struct Shared {
    pub air: Slot,
    /// The measured gust (m/s; the second value unused).
    pub gust: Slot,
    pub commands: Vec<Slot>,
    pub steps: AtomicU64,
    pub overruns: AtomicU64,
    pub worst_lateness_us: AtomicU64,
    pub period_p50_us: AtomicU64,
    pub period_p99_us: AtomicU64,
    pub period_max_us: AtomicU64,
    pub queue_drops: AtomicU64,
    pub local_drops: AtomicU64,
    /// Per surface, why it runs without local samples (None: it has them),
    /// set once before the first step.
    pub local_unpublished: std::sync::OnceLock<Vec<Option<String>>>,
    // Whole-run period percentiles, written once when the loop ends.
    pub run_p50_us: AtomicU64,
    pub run_p99_us: AtomicU64,
    pub run_max_us: AtomicU64,
    // Work per step (wake-up to the end of the step), µs: the load itself,
    // apart from how late the machine woke the thread.
    pub busy_p99_us: AtomicU64,
    pub busy_max_us: AtomicU64,
    /// The monotonic time (`crate::local::monotonic_ns`) of the deadline the
    /// loop waits for next; 0 while there is none (before the first step,
    /// at `max`). The I/O thread sleeps until just after it, when the step's
    /// events are in the queue: a plain store, no wake-up of anyone.
    pub next_deadline_ns: AtomicU64,
    /// Parameter changes and resets sent to the loop, not yet applied
    /// (the I/O thread adds, the loop takes away).
    pub changes_in_flight: AtomicU64,
    pub run_busy_p50_us: AtomicU64,
    pub run_busy_p99_us: AtomicU64,
    pub run_busy_max_us: AtomicU64,
    pub done: AtomicBool,
    /// Set before the first step when the loop is a simulation (factor ≠ 1):
    /// the I/O thread then waits in whole milliseconds, not step by step.
    pub simulation: AtomicBool,
}

impl Shared {
    pub fn new(surfaces: usize) -> Self {
        Self { commands: (0..surfaces).map(|_| Slot::default()).collect(), ..Default::default() }
    }
}

/// Histogram range, µs (longer periods land in the last bin).
const HISTOGRAM_US: usize = 20_000;

/// What the real-time thread is given besides the driver.
pub struct RtSetup {
    pub shared: Arc<Shared>,
    pub queue: SyncSender<StepEvent>,
    /// Parameter changes and resets, validated by the I/O thread.
    pub changes: Receiver<Input>,
    pub step_s: f64,
    pub max_steps: Option<u64>,
    pub stop: Arc<AtomicBool>,
    /// The ROS domain and the surfaces to publish on the local path (None: off).
    pub local_surfaces: Option<(u16, Vec<String>)>,
    pub wait: WaitMode,
    /// Steps per wall-clock step (see [`RealTimeFactor`]).
    pub pace: RealTimeFactor,
    /// Wait for the first valid airspeed before the first step.
    pub start_on_input: bool,
    pub rt_cpu: Option<usize>,
    /// The thread's id once it is ready, or why it could not start.
    pub ready: std::sync::mpsc::Sender<Result<i32, LocalError>>,
    /// Then, from the node, step 0's deadline: the instant at which it took
    /// the host's start time, from which the stamps count. (The loop used to
    /// take its own, after its set-up: every stamp was behind the step it
    /// stamped by that set-up, some 5–10 ms.) With simulated time the stamps
    /// count from 0 and the loop starts when it is told, or at the first
    /// input.
    pub start: Receiver<Instant>,
}

/// The loop. Returns when `stop` is set or `max_steps` are done.
pub fn rt_loop(mut driver: StepDriver, setup: RtSetup) {
    let RtSetup { shared, queue, changes, step_s, max_steps, stop, local_surfaces, wait, pace, start_on_input, rt_cpu, ready, start } = setup;
    // Deadlines are `wall_period_s` apart (none at "max"); a real-time run
    // drops what the queue cannot take, a simulation waits for it.
    let wall_period_s = pace.wall_period_s(step_s);
    let real_time = pace.is_real_time();
    shared.simulation.store(!real_time, Ordering::Relaxed);
    let tid = os::current_tid();
    // Spinning, the loop has its CPU to itself: the kernel's default slice,
    // not the I/O threads' short one it inherited, which would hand the CPU
    // sooner to a stray thread woken on it. Sleeping, it keeps the short
    // one, which wakes it ahead of others where no real-time priority is
    // granted.
    if wait == WaitMode::Spin {
        let _ = os::request_fair_slice(0);
    }
    if let Some(cpu) = rt_cpu {
        if let Err(reason) = os::pin_current_thread(cpu) {
            eprintln!("freeplay: note: could not pin the step loop to CPU {cpu} ({reason})");
        }
    }
    // The iceoryx2 publishers are made here: their ports stay on the thread
    // that created them. The outcome goes back before the first step.
    // The local path is never fatal: a surface whose service another node
    // on the same domain holds, or a machine where iceoryx2 cannot start,
    // runs without local samples, said here and in /diagnostics.
    let local = local_surfaces.and_then(|(domain, names)| match LocalPublisher::new(domain, &names) {
        Ok(local) => {
            for (name, why) in names.iter().zip(&local.unpublished) {
                if let Some(why) = why {
                    eprintln!("freeplay: warning: surface {name} runs without local samples: {why}");
                }
            }
            let _ = shared.local_unpublished.set(local.unpublished.iter().map(|w| w.as_ref().map(|e| e.to_string())).collect());
            Some(local)
        }
        Err(e) => {
            eprintln!("freeplay: warning: no local samples (freeplay monitor) for any surface: {e}");
            let _ = shared.local_unpublished.set(names.iter().map(|_| Some(e.to_string())).collect());
            None
        }
    });
    let mut local = local;
    let _ = ready.send(Ok(tid));
    if wait == WaitMode::Sleep && wall_period_s.is_some() {
        if let Err(reason) = os::request_realtime_priority(50) {
            eprintln!("freeplay: note: no real-time priority for the step loop ({reason}); timing will jitter under load");
        }
    }
    // Wake-up precision: no timer slack, and the last SPIN of each wait
    // spent polling the clock.
    let _ = os::minimal_timer_slack();
    const SPIN: Duration = Duration::from_micros(150);
    let mut histogram = vec![0u32; HISTOGRAM_US + 1]; // allocated before the loop
    let mut whole_run = vec![0u32; HISTOGRAM_US + 1];
    let mut busy = vec![0u32; HISTOGRAM_US + 1];
    let mut whole_busy = vec![0u32; HISTOGRAM_US + 1];
    let mut whole_count = 0u64;
    let mut seen_air = 0u64;
    let mut seen_gust = 0u64;
    let mut seen_commands = vec![0u64; shared.commands.len()];
    // Before the loop: waiting here is not on the real-time path. A node
    // that gave up before the start drops its sender.
    let Ok(mut start) = start.recv() else { return };
    if start_on_input {
        // Simulated time only (the configuration insists): no stamp counts
        // from the instant the node sent.
        while !stop.load(Ordering::Relaxed) && shared.air.get().map_or(true, |(version, ..)| version == 0) {
            std::thread::sleep(Duration::from_millis(1));
        }
        start = Instant::now();
    }
    let start_ns = monotonic_ns().saturating_sub(start.elapsed().as_nanos() as u64);
    let mut previous = start;
    let mut window_count = 0u64;
    let mut k: u64 = 0;
    let send = |event: StepEvent| {
        if real_time {
            if let Err(TrySendError::Full(_)) = queue.try_send(event) {
                shared.queue_drops.fetch_add(1, Ordering::Relaxed);
            }
        } else {
            // A simulation loses nothing: it waits for the I/O thread. The
            // receiver outlives the loop, so this fails only if it panicked.
            let _ = queue.send(event);
        }
    };
    let period_s = wall_period_s.unwrap_or(step_s);
    // Deadlines count from an anchor: the start, and in a simulation paced
    // faster or slower than the wall clock, the last step that woke more
    // than SLIP late. A real-time run owes the wall clock every step and
    // catches up; a simulation owes it nothing, and a burst of catch-up steps
    // would run simulated time past peers that follow /clock (a driver's
    // stick rap lost in the jump), so it slips instead.
    const SLIP: Duration = Duration::from_millis(2);
    let (mut anchor, mut anchor_ns, mut anchor_k) = (start, start_ns, 0u64);
    while !stop.load(Ordering::Relaxed) && max_steps.map_or(true, |m| k < m) {
        let deadline = match wall_period_s {
            Some(p) => {
                let since = (k - anchor_k) as f64 * p;
                let deadline = anchor + Duration::from_secs_f64(since);
                shared.next_deadline_ns.store(anchor_ns + (since * 1e9) as u64, Ordering::Relaxed);
                let now = Instant::now();
                if wait == WaitMode::Sleep && deadline > now + SPIN {
                    std::thread::sleep(deadline - now - SPIN);
                }
                while Instant::now() < deadline {
                    std::hint::spin_loop();
                }
                deadline
            }
            None => Instant::now(),
        };
        let woke = Instant::now();
        let lateness_us = woke.saturating_duration_since(deadline).as_micros() as u64;
        shared.worst_lateness_us.fetch_max(lateness_us, Ordering::Relaxed);
        if k > 0 {
            let period_us = (woke - previous).as_micros().min(HISTOGRAM_US as u128) as usize;
            histogram[period_us] += 1;
            whole_run[period_us] += 1;
            window_count += 1;
            whole_count += 1;
            if wall_period_s.is_some() && lateness_us as f64 > period_s * 1e6 {
                shared.overruns.fetch_add(1, Ordering::Relaxed);
            }
        }
        previous = woke;
        if !real_time && woke > deadline + SLIP {
            (anchor, anchor_ns, anchor_k) = (woke, start_ns + woke.duration_since(start).as_nanos() as u64, k);
        }
        // Inputs that arrived during step k−1 take effect now, at step k.
        if let Some((version, airspeed_m_s, density_kg_m3)) = shared.air.get() {
            if version != seen_air {
                seen_air = version;
                driver.apply(Input::AirData { airspeed_m_s, density_kg_m3 }, send);
            }
        }
        if let Some((version, gust_velocity_m_s, _)) = shared.gust.get() {
            if version != seen_gust {
                seen_gust = version;
                driver.apply(Input::Gust { gust_velocity_m_s }, send);
            }
        }
        for (surface, slot) in shared.commands.iter().enumerate() {
            if let Some((version, deflection_rad, _)) = slot.get() {
                if version != seen_commands[surface] {
                    seen_commands[surface] = version;
                    driver.apply(Input::Command { surface, deflection_rad }, send);
                }
            }
        }
        // Parameter changes and resets (rare; at most the queue's capacity).
        while let Ok(input) = changes.try_recv() {
            shared.changes_in_flight.fetch_sub(1, Ordering::Relaxed);
            driver.apply(input, send);
        }
        driver.step(|event| {
            send(event);
            if let (StepEvent::Sample(sample), Some(local)) = (&event, &mut local) {
                if local.is_listened(sample.surface) {
                    local.publish(sample.surface, LocalSample::new(sample, monotonic_ns()));
                }
            }
        });
        if let Some(local) = &mut local {
            shared.local_drops.store(local.drops, Ordering::Relaxed);
            // Five times a second: who is watching (no allocation, no lock).
            if k % ((0.2 / period_s).max(1.0) as u64) == 0 {
                local.refresh_listeners();
            }
        }
        let busy_us = woke.elapsed().as_micros().min(HISTOGRAM_US as u128) as usize;
        busy[busy_us] += 1;
        whole_busy[busy_us] += 1;
        k += 1;
        shared.steps.store(k, Ordering::Relaxed);
        // Percentiles once a second from the histogram (no allocation).
        if window_count >= (1.0 / period_s) as u64 {
            let (p50, p99, max) = p50_p99_max(&histogram, window_count);
            shared.period_p50_us.store(p50, Ordering::Relaxed);
            shared.period_p99_us.store(p99, Ordering::Relaxed);
            shared.period_max_us.store(max, Ordering::Relaxed);
            let (_, p99, max) = p50_p99_max(&busy, window_count);
            shared.busy_p99_us.store(p99, Ordering::Relaxed);
            shared.busy_max_us.store(max, Ordering::Relaxed);
            histogram.iter_mut().for_each(|n| *n = 0);
            busy.iter_mut().for_each(|n| *n = 0);
            window_count = 0;
        }
    }
    let (p50, p99, max) = p50_p99_max(&whole_run, whole_count);
    shared.run_p50_us.store(p50, Ordering::Relaxed);
    shared.run_p99_us.store(p99, Ordering::Relaxed);
    shared.run_max_us.store(max, Ordering::Relaxed);
    let (p50, p99, max) = p50_p99_max(&whole_busy, k);
    shared.run_busy_p50_us.store(p50, Ordering::Relaxed);
    shared.run_busy_p99_us.store(p99, Ordering::Relaxed);
    shared.run_busy_max_us.store(max, Ordering::Relaxed);
    shared.done.store(true, Ordering::Release);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slot_never_pairs_values_of_two_writes() {
        // The writer stores (x, −x); a torn read would show a pair that is
        // not of that form. Bounded by count, not time.
        let slot = Arc::new(Slot::default());
        let writer = {
            let slot = slot.clone();
            std::thread::spawn(move || {
                for i in 1..=200_000u64 {
                    slot.put(i as f64, -(i as f64));
                }
            })
        };
        let mut last_version = 0;
        let mut reads = 0u64;
        while !writer.is_finished() || reads == 0 {
            if let Some((version, a, b)) = slot.get() {
                assert_eq!(a, -b, "torn read at version {version}");
                assert!(version >= last_version, "versions go forward");
                if version > 0 {
                    assert_eq!(a, version as f64, "the pair is the one of its version");
                }
                last_version = version;
                reads += 1;
            }
        }
        writer.join().unwrap();
        assert_eq!(slot.get(), Some((200_000, 200_000.0, -200_000.0)));
    }

    #[test]
    fn an_empty_slot_reads_version_zero() {
        assert_eq!(Slot::default().get(), Some((0, 0.0, 0.0)));
    }
}
