//! The operating system's side of real time: scheduling class, CPU
//! affinity, timer slack, the open-file limit and CPU time, through `nix`.
//! Only `sched_setscheduler`, which `nix` does not wrap, is raw libc.
//! Failures are reported to the caller, never fatal: the loop still keeps
//! time without them, only with more jitter.

use std::time::Duration;

/// Asks for real-time scheduling (SCHED_FIFO) for the calling thread. Not
/// having it (no CAP_SYS_NICE) is reported, not fatal.
pub fn request_realtime_priority(priority: i32) -> Result<(), String> {
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param { sched_priority: priority };
        // SAFETY: plain syscall on the current thread with a valid parameter.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error().to_string())
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = priority;
        Err("not supported on this platform".into())
    }
}

/// Asks the kernel's fair scheduler (EEVDF) for a time slice of
/// `slice_us` for the calling thread and every thread it makes later (they
/// inherit it); 0 restores the kernel's default (1.4 ms on a 2-CPU host).
/// A thread with a short slice gets an earlier virtual deadline when it
/// wakes, so it runs before a busy peer on its core rather than after that
/// peer's slice: the node's I/O thread and the middleware's threads wake
/// on every input and every step (measured here with `perf sched`: their
/// wake-up to run delay, p99, fell from about 300 µs to 90–155 µs beside a
/// busy peer). It stays fair: no more CPU for the thread, no privilege, no
/// risk of starving anything, unlike a real-time priority. Linux 6.12 and
/// later; an older kernel accepts the call and ignores it, which is
/// reported as an error.
pub fn request_fair_slice(slice_us: u32) -> Result<(), String> {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: sched_attr is plain integers, for which zero is valid.
        let mut attr: libc::sched_attr = unsafe { std::mem::zeroed() };
        attr.size = std::mem::size_of::<libc::sched_attr>() as u32;
        attr.sched_policy = libc::SCHED_OTHER as u32;
        attr.sched_runtime = u64::from(slice_us) * 1_000;
        // SAFETY: sched_setattr on the calling thread (0) with a valid,
        // sized attribute block.
        let rc = unsafe { libc::syscall(libc::SYS_sched_setattr, 0, &attr as *const libc::sched_attr, 0) };
        if rc != 0 {
            return Err(std::io::Error::last_os_error().to_string());
        }
        if slice_us == 0 {
            return Ok(());
        }
        // SAFETY: as above.
        let mut read: libc::sched_attr = unsafe { std::mem::zeroed() };
        let size = std::mem::size_of::<libc::sched_attr>() as u32;
        // SAFETY: sched_getattr writes at most `size` bytes into `read`.
        let rc = unsafe { libc::syscall(libc::SYS_sched_getattr, 0, &mut read as *mut libc::sched_attr, size, 0) };
        // Since 6.12 the fair class reports its slice as the runtime.
        if rc != 0 || read.sched_runtime != attr.sched_runtime {
            return Err("this kernel has no per-thread slices (Linux 6.12 and later)".into());
        }
        Ok(())
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = slice_us;
        Err("not supported on this platform".into())
    }
}

/// [`request_fair_slice`] for the node's I/O thread, before the
/// middleware's threads start (they inherit it); a refusal is a note.
pub fn apply_io_slice(slice_us: u32) {
    if let (Err(why), true) = (request_fair_slice(slice_us), slice_us > 0) {
        eprintln!("freeplay: note: the I/O threads keep the kernel's default time slice ({why}); io_slice_us = 0 silences this");
    }
}

/// No timer slack for the calling thread (the default 50 µs is added to
/// every sleep).
pub fn minimal_timer_slack() -> Result<(), String> {
    #[cfg(target_os = "linux")]
    {
        nix::sys::prctl::set_timerslack(1).map_err(|e| e.to_string())
    }
    #[cfg(not(target_os = "linux"))]
    {
        Err("not supported on this platform".into())
    }
}

/// Raises the soft open-file limit to the hard one: every surface holds
/// about ten descriptors (RustDDS sockets for its endpoints, iceoryx2
/// services), and the common soft limit of 1024 would cap a node near 100
/// surfaces.
pub fn raise_open_file_limit() {
    use nix::sys::resource::{getrlimit, setrlimit, Resource};
    if let Ok((soft, hard)) = getrlimit(Resource::RLIMIT_NOFILE) {
        if soft < hard {
            let _ = setrlimit(Resource::RLIMIT_NOFILE, hard, hard);
        }
    }
}

/// CPU time used by this process so far (user + system), seconds.
pub fn process_cpu_s() -> f64 {
    use nix::sys::resource::{getrusage, UsageWho};
    match getrusage(UsageWho::RUSAGE_SELF) {
        Ok(usage) => {
            let t = |tv: nix::sys::time::TimeVal| Duration::new(tv.tv_sec() as u64, tv.tv_usec() as u32 * 1000).as_secs_f64();
            t(usage.user_time()) + t(usage.system_time())
        }
        Err(_) => f64::NAN,
    }
}

/// Number of CPUs this process may run on.
pub fn cpu_count() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The CPU a spinning step loop takes when `rt_cpu` is not set: the last.
pub fn default_rt_cpu() -> usize {
    cpu_count() - 1
}

/// The calling thread's id (0 off Linux).
pub fn current_tid() -> i32 {
    #[cfg(target_os = "linux")]
    {
        nix::unistd::gettid().as_raw()
    }
    #[cfg(not(target_os = "linux"))]
    {
        0
    }
}

/// Pins the calling thread to `cpu` (what the step loop does with
/// `rt_cpu`; `freeplay bench --stall-probe` uses it to measure that CPU).
pub fn pin_current_thread(cpu: usize) -> Result<(), String> {
    #[cfg(target_os = "linux")]
    {
        set_affinity(0, std::iter::once(cpu))
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = cpu;
        Err("not supported on this platform".into())
    }
}

/// Pins thread `tid` (0 = the caller) to the CPUs of `cpus`.
#[cfg(target_os = "linux")]
fn set_affinity(tid: i32, cpus: impl Iterator<Item = usize>) -> Result<(), String> {
    use nix::sched::{sched_setaffinity, CpuSet};
    let mut set = CpuSet::new();
    for cpu in cpus.filter(|c| *c < CpuSet::count()) {
        set.set(cpu).map_err(|e| e.to_string())?;
    }
    sched_setaffinity(nix::unistd::Pid::from_raw(tid), &set).map_err(|e| e.to_string())
}

/// Keeps every thread of this process but `rt_tid` off `rt_cpu` (threads
/// made later inherit the mask of the thread that makes them).
pub fn keep_off_cpu(rt_cpu: usize, rt_tid: i32) -> Result<(), String> {
    #[cfg(target_os = "linux")]
    {
        let n = cpu_count();
        if n < 2 {
            return Err("only one CPU".into());
        }
        let others = || (0..n).filter(move |c| *c != rt_cpu);
        let tasks = std::fs::read_dir("/proc/self/task").map_err(|e| e.to_string())?;
        for task in tasks.flatten() {
            if let Some(tid) = task.file_name().to_str().and_then(|t| t.parse::<i32>().ok()) {
                if tid != rt_tid {
                    // A thread that ended meanwhile is not an error.
                    let _ = set_affinity(tid, others());
                }
            }
        }
        Ok(())
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = (rt_cpu, rt_tid);
        Err("not supported on this platform".into())
    }
}

/// A one-shot timer with a file descriptor (Linux `timerfd`), for a poll
/// that must wake at a time finer than a millisecond: epoll's own timeout
/// (and so mio's) counts whole milliseconds, rounded up, which held a
/// step's events in the queue for up to a millisecond after the step.
#[cfg(target_os = "linux")]
pub struct WakeTimer(nix::sys::timerfd::TimerFd);

#[cfg(target_os = "linux")]
impl WakeTimer {
    pub fn new() -> Result<Self, String> {
        use nix::sys::timerfd::{ClockId, TimerFd, TimerFlags};
        TimerFd::new(ClockId::CLOCK_MONOTONIC, TimerFlags::TFD_NONBLOCK | TimerFlags::TFD_CLOEXEC).map(Self).map_err(|e| e.to_string())
    }

    /// Fires once, `after` from now (replacing any earlier setting; a
    /// setting also clears an expiry not yet read).
    pub fn arm(&self, after: Duration) {
        use nix::sys::time::TimeSpec;
        use nix::sys::timerfd::{Expiration, TimerSetTimeFlags};
        // A zero setting would disarm: fire after a nanosecond instead.
        let after = after.max(Duration::from_nanos(1));
        let _ = self.0.set(Expiration::OneShot(TimeSpec::from_duration(after)), TimerSetTimeFlags::empty());
    }

    pub fn raw_fd(&self) -> std::os::fd::RawFd {
        use std::os::fd::{AsFd, AsRawFd};
        self.0.as_fd().as_raw_fd()
    }
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;
    use rustdds::mio1::{unix::SourceFd, Events, Interest, Poll, Token};

    #[test]
    fn a_fair_slice_is_inherited_by_threads_made_after_it_and_can_be_undone() {
        // On a thread of its own: the test harness's threads keep theirs.
        std::thread::spawn(|| {
            let slice = |tid: i32| {
                let sched = std::fs::read_to_string(format!("/proc/self/task/{tid}/sched")).unwrap_or_default();
                sched.lines().find(|l| l.starts_with("se.slice")).and_then(|l| l.split(':').nth(1)).map(|v| v.trim().to_string())
            };
            match request_fair_slice(100) {
                // An older kernel, or no /proc sched file: nothing to check.
                Err(why) => eprintln!("skipped: {why}"),
                Ok(()) => {
                    let own = slice(current_tid());
                    let child = std::thread::spawn(move || slice(current_tid())).join().unwrap();
                    if own.is_some() {
                        assert_eq!(own.as_deref(), Some("100000"), "the caller's slice, ns");
                        assert_eq!(child.as_deref(), Some("100000"), "a thread made after it inherits it");
                    }
                    request_fair_slice(0).unwrap();
                    assert_ne!(slice(current_tid()).as_deref(), Some("100000"), "0 restores the default");
                }
            }
        })
        .join()
        .unwrap();
    }

    #[test]
    fn the_wake_timer_ends_a_poll_before_its_own_timeout_and_rearms() {
        let timer = WakeTimer::new().unwrap();
        let mut poll = Poll::new().unwrap();
        let fd = timer.raw_fd();
        poll.registry().register(&mut SourceFd(&fd), Token(7), Interest::READABLE).unwrap();
        let mut events = Events::with_capacity(4);
        // Three rounds without reading the timer: each setting clears the
        // last expiry, so each wake-up is the new one's (edge-triggered).
        for _ in 0..3 {
            let start = std::time::Instant::now();
            timer.arm(Duration::from_micros(300));
            poll.poll(&mut events, Some(Duration::from_secs(5))).unwrap();
            let woke = start.elapsed();
            assert!(events.iter().any(|e| e.token() == Token(7)), "the timer woke the poll");
            assert!(woke >= Duration::from_micros(300), "not before its time: {woke:?}");
            assert!(woke < Duration::from_secs(5), "before the poll's own timeout: {woke:?}");
        }
    }
}
