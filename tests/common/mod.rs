//! Helpers shared by the test crates that start processes.

// Each test crate uses some of these; none uses all.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// Cyclone DDS on loopback only, no multicast (`CYCLONEDDS_URI`).
pub const LOOPBACK: &str = r#"<General><Interfaces><NetworkInterface name="lo"/></Interfaces><AllowMulticast>false</AllowMulticast></General>"#;

/// The Python with the peers' packages: `$FREEPLAY_PYTHON`, else `.venv`
/// (launch-scripts/test.sh makes it).
pub fn python() -> PathBuf {
    std::env::var_os("FREEPLAY_PYTHON").map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python"), PathBuf::from)
}

/// A recording decoded by the independent Python reader
/// (tests/interop/mcap_reader.py: PyPI `mcap` + `mcap-ros2-support`).
pub fn python_decode(py: &Path, file: &Path, report: &Path) -> serde_json::Value {
    let status = Command::new(py).arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/mcap_reader.py")).arg("decode").arg(file).arg("--out").arg(report).status().unwrap();
    assert!(status.success(), "the Python reader reads {}", file.display());
    serde_json::from_str(&std::fs::read_to_string(report).unwrap()).unwrap()
}

/// SIGINT to a child, as Ctrl-C would.
pub fn interrupt(child: &Child) {
    // SAFETY: sending a signal to our own child process.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
}

/// Ends a child by PID on drop (a failing assertion must not leak processes).
pub struct Guard(pub Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Waits for a child to exit, at most `limit` (a hang catcher, not a timing test).
pub fn wait_bounded(child: &mut Child, limit: Duration, what: &str) -> ExitStatus {
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(started.elapsed() < limit, "{what} did not finish within {limit:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
}
