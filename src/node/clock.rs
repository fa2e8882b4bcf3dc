//! The I/O thread's clocks (see [`crate::node::io`]): the real ones, and
//! the trait that lets tests run the loop on a clock that moves only when
//! told.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// The I/O thread's time: a monotonic clock for its own timers and the
/// host's Unix time for recording log times.
pub trait Clock {
    fn monotonic(&self) -> Duration;
    fn unix_ns(&self) -> i64;
}

/// The real clocks.
#[derive(Debug, Clone, Copy)]
pub struct SystemClock {
    start: Instant,
}

impl Default for SystemClock {
    fn default() -> Self {
        Self { start: Instant::now() }
    }
}

/// Nanoseconds since the Unix epoch now.
pub fn unix_now_ns() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos() as i64).unwrap_or(0)
}

impl Clock for SystemClock {
    fn monotonic(&self) -> Duration {
        self.start.elapsed()
    }
    fn unix_ns(&self) -> i64 {
        unix_now_ns()
    }
}

/// Simulated time: the run's start (the zero of every stamp) and how often
/// `/clock` goes out, in steps.
#[derive(Debug, Clone, Copy)]
pub struct SimTime {
    pub start_unix_ns: i64,
    pub clock_every: u64,
}
