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

/// Waits until a helper process has written its ready file `path`, at most
/// 30 s (a hang catcher); on a timeout the assertion shows the helper's
/// stderr log `stderr_log`.
pub fn wait_ready(path: &Path, stderr_log: &Path, what: &str) {
    let start = Instant::now();
    while !path.exists() {
        assert!(start.elapsed() < Duration::from_secs(30), "{what} never got ready: {}", std::fs::read_to_string(stderr_log).unwrap_or_default());
        std::thread::sleep(Duration::from_millis(20));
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

/// What a client that made param_client.py's calls (over DDS, or over
/// Zenoh with zenoh_param_client.py) must have seen, from its JSON `r`:
/// list, get, types and describe answer from the run's settings; valid sets
/// take effect at a step boundary (the decimation shows in the states),
/// refused ones say why and change nothing, an atomic set with one bad
/// value changes none; the reset puts the section back at its initial pitch;
/// `/parameter_events` announces the one accepted request's two changes.
pub fn check_parameter_session(r: &serde_json::Value) {
    // Read: every parameter is listed, with its value, type and description.
    let names: Vec<&str> = r["list"]["names"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert_eq!(names.len(), 6 + 4 + 22 + 4 + 1, "{names:?}");
    for n in ["use_sim_time", "state_decimation", "limits.max_airspeed_m_s", "stabilator.detector.hysteresis_rad", "stabilator.detector.max_period", "stabilator.stiffness.delta_deg"] {
        assert!(names.contains(&n), "{n} listed: {names:?}");
    }
    assert_eq!(r["get"], serde_json::json!([5e-4, 0.3, 1, false, null]));
    assert_eq!(r["types"], serde_json::json!([3, 3, 2, 1, 0]), "double, double, integer, bool, not set");
    let d = r["describe"].as_array().unwrap();
    assert_eq!((d[0]["name"].as_str(), d[0]["type"].as_u64(), d[0]["read_only"].as_bool()), (Some("stabilator.stiffness.delta_deg"), Some(3), Some(false)));
    assert!(d[0]["description"].as_str().unwrap().contains("freeplay:0.3"), "{}", d[0]);
    assert_eq!(d[1]["read_only"], true, "use_sim_time is read only");

    // Set: the valid ones take, the refused ones say why and change nothing.
    let set = r["set"].as_array().unwrap();
    let ok: Vec<bool> = set.iter().map(|s| s["successful"].as_bool().unwrap()).collect();
    assert_eq!(ok, [true, false, true, false], "{set:?}");
    assert!(set[1]["reason"].as_str().unwrap().contains("from 1 to 10"), "{}", set[1]);
    assert!(set[3]["reason"].as_str().unwrap().contains("wrong parameter type"), "{}", set[3]);
    assert_eq!(r["set_atomically"]["successful"], false);
    assert!(r["set_atomically"]["reason"].as_str().unwrap().contains("divergence_limit_rad"), "{}", r["set_atomically"]);
    assert_eq!(r["get_after"], serde_json::json!([5, 8, 0.5, 10.0, 1.0]), "only the valid changes took; the atomic pair neither");
    // The decimation shows in the states from its step on (those in flight
    // at the set excepted: 0.3 s of margin).
    let states = r["states"].as_array().unwrap();
    let late: Vec<u64> = states.iter().filter(|s| s["phase"] == "after_set" && s["after_set_s"].as_f64().unwrap() > 0.3).map(|s| s["step"].as_u64().unwrap()).collect();
    assert!(late.len() > 100, "states after the set: {}", late.len());
    assert!(late.iter().all(|s| s % 5 == 0), "every 5th step only: {:?}", &late[..10.min(late.len())]);
    assert!(states.iter().any(|s| s["phase"] == "before" && s["step"].as_u64().unwrap() % 5 != 0), "every step before");

    // Reset: back at the initial pitch (1°), which the decayed response had left.
    assert_eq!(r["reset"]["success"], true, "{}", r["reset"]);
    let theta0 = 1f64.to_radians();
    let at = |phase: &str| states.iter().filter(|s| s["phase"] == phase).map(|s| s["pitch"].as_f64().unwrap()).collect::<Vec<_>>();
    let before = at("before");
    assert!(before.iter().rev().take(100).all(|p| (p - theta0).abs() > 1e-3), "the response had moved off 1°");
    // A client that labels states as they arrive (the Zenoh one) may see the
    // reset's first states before the reply: those are "during_reset".
    let after: Vec<f64> = at("during_reset").into_iter().chain(at("after_reset")).collect();
    assert!(after.contains(&theta0), "a state at exactly the initial pitch after the reset");
    // /parameter_events: the one request's two accepted changes.
    let events = r["events"].as_array().unwrap();
    assert_eq!(events.len(), 1, "{events:?}");
    assert_eq!(events[0]["node"], "/freeplay");
    assert_eq!(events[0]["changed"], serde_json::json!([["state_decimation", 5], ["stabilator.stiffness.delta_deg", 0.5]]));
}
