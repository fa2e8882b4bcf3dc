//! Parameters and services (issue 17 §2) against a client no one here
//! wrote: Eclipse Cyclone DDS (Python `cyclonedds`, installed into .venv by
//! launch-scripts/test.sh) making the calls `ros2 param` makes, with
//! rmw_cyclonedds' request header (tests/interop/param_client.py), on
//! loopback in a private ROS domain. It checks:
//! - list, get, get types and describe answer from the run's settings;
//! - a valid set takes effect at a step boundary (the state decimation
//!   shows in the states' steps), a set the configuration would refuse, or
//!   of the wrong type, is refused with the reason and changes nothing, and
//!   an atomic set with one bad value changes none;
//! - `/<surface>/reset` puts the section back at its initial pitch;
//! - `/parameter_events` announces the accepted changes;
//! - the recording holds the changes and the reset as input events, the
//!   Python `mcap` reader decodes them, and the run replays bit for bit.
//!
//! Bounded in time; every process is ended by PID.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

mod common;
use common::{interrupt, python, python_decode, wait_bounded, Guard, LOOPBACK};

#[test]
fn an_independent_client_reads_sets_and_resets_and_the_run_replays() {
    let py = python();
    let domain = (20 + (std::process::id() + 97) % 150).to_string();
    let dir = std::env::temp_dir().join(format!("freeplay-services-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let log = |name: &str| Stdio::from(std::fs::File::create(dir.join(name)).unwrap());
    let node = Command::new(env!("CARGO_BIN_EXE_freeplay"))
        .args(["run", "--duration", "60", "--record-dir"])
        .arg(dir.join("rec"))
        .env("ROS_DOMAIN_ID", &domain)
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .stdout(log("node.out"))
        .stderr(log("node.err"))
        .spawn()
        .expect("the node starts");
    let mut node = Guard(node);
    let client = Command::new(&py)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/param_client.py"))
        .args(["--domain", &domain, "--out"])
        .arg(dir.join("client.json"))
        .env("CYCLONEDDS_URI", LOOPBACK)
        .stdout(log("client.out"))
        .stderr(log("client.err"))
        .spawn()
        .expect("the client starts");
    let mut client = Guard(client);
    let status = wait_bounded(&mut client.0, Duration::from_secs(90), "the client");
    assert!(status.success(), "client failed: {}", std::fs::read_to_string(dir.join("client.err")).unwrap_or_default());
    interrupt(&node.0);
    let status = wait_bounded(&mut node.0, Duration::from_secs(30), "the node, after SIGINT,");
    let node_err = std::fs::read_to_string(dir.join("node.err")).unwrap_or_default();
    assert!(status.success(), "the node stops cleanly: {node_err}");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("client.json")).unwrap()).unwrap();

    common::check_parameter_session(&r);

    assert!(node_err.contains("parameter stabilator.stiffness.delta_deg = 0.5") && node_err.contains("refused"), "logged: {node_err}");

    // The recording: the reset and the two changes as input events, read
    // by the independent Python reader, and a replay bit for bit.
    let files: Vec<PathBuf> = std::fs::read_dir(dir.join("rec")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let rec = python_decode(&py, &files[0], &dir.join("mcap.json"));
    let events: Vec<(u64, &str, &str, f64)> = rec["input_events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| (e["kind"].as_u64().unwrap(), e["header"]["frame_id"].as_str().unwrap(), e["parameter"].as_str().unwrap(), e["value"].as_f64().unwrap()))
        .collect();
    assert_eq!(events, [(2, "stabilator", "", 0.0), (3, "", "state_decimation", 5.0), (3, "stabilator", "stiffness.delta_deg", 0.5)]);
    let replay = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["replay", "--check", "--json"]).arg(&files[0]).output().unwrap();
    let report: serde_json::Value = serde_json::from_slice(&replay.stdout).unwrap_or_default();
    assert!(replay.status.success(), "{}", String::from_utf8_lossy(&replay.stdout));
    assert_eq!((report["identical"].as_bool(), report["input_events"].as_u64()), (Some(true), Some(3)), "{report}");
    std::fs::remove_dir_all(&dir).unwrap();
}
