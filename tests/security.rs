//! SROS2 security (issue 19) on the ROS 2 environment variables, with a
//! keystore made by launch-scripts/make-keystore.sh (openssl only), on
//! loopback in a private ROS domain:
//! - Enforce without a keystore, or with an enclave missing a file, refuses
//!   to start and names the file; Permissive warns and runs unsecured;
//! - a secured node (enclave /freeplay) is flown by an authenticated driver
//!   (/freeplay_drive);
//! - it takes nothing from, and gives nothing to, participants without
//!   credentials: an unsecured `freeplay drive`, and an independent Cyclone
//!   DDS peer (PyPI `cyclonedds`, no security plugins) that also tries to
//!   read the states;
//! - a participant whose permissions lack the airspeed topic (/observer) is
//!   refused on it; one that forges permissions granting it (signed by a CA
//!   of its own: /forger) passes its own checks and is refused by the node;
//! - the recording made under security replays bit for bit.
//!
//! Bounded in time; every process is ended by PID.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

mod common;
use common::{interrupt, python, python_decode, wait_bounded, Guard, LOOPBACK};

fn freeplay(domain: &str, keystore: Option<&Path>, enforce: bool) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_freeplay"));
    c.env("ROS_DOMAIN_ID", domain).env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST").env_remove("ROS_SECURITY_ENCLAVE_OVERRIDE");
    match keystore {
        Some(k) => c.env("ROS_SECURITY_ENABLE", "true").env("ROS_SECURITY_KEYSTORE", k).env("ROS_SECURITY_STRATEGY", if enforce { "Enforce" } else { "Permissive" }),
        None => c.env_remove("ROS_SECURITY_ENABLE"),
    };
    c
}

fn make_keystore(dir: &Path, enclaves: &[&str]) {
    let status = Command::new("bash").arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("launch-scripts/make-keystore.sh")).arg(dir).args(enclaves).stdout(Stdio::null()).status().unwrap();
    assert!(status.success(), "make-keystore.sh");
}

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn enforce_refuses_to_start_without_credentials_and_names_the_file() {
    let dir = std::env::temp_dir().join(format!("freeplay-sec-refuse-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let domain = (20 + (std::process::id() + 13) % 150).to_string();
    // No keystore at all.
    let o = freeplay(&domain, Some(&dir.join("nowhere")), true).args(["run", "--no-record", "--duration", "1"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("nowhere/enclaves/freeplay") && text(&o).contains("no such enclave directory"), "{}", text(&o));
    // A keystore whose enclave lacks its permissions.
    make_keystore(&dir, &["/freeplay"]);
    std::fs::remove_file(dir.join("enclaves/freeplay/permissions.p7s")).unwrap();
    let o = freeplay(&domain, Some(&dir), true).args(["run", "--no-record", "--duration", "1"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("enclaves/freeplay/permissions.p7s: missing"), "{}", text(&o));
    // A certificate that is not one.
    make_keystore(&dir, &["/freeplay"]);
    std::fs::write(dir.join("enclaves/freeplay/cert.pem"), "not a certificate\n").unwrap();
    let o = freeplay(&domain, Some(&dir), true).args(["run", "--no-record", "--duration", "1"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("the credentials were refused"), "{}", text(&o));
    // The driver too, with its own enclave.
    let o = freeplay(&domain, Some(&dir.join("nowhere")), true).args(["drive", "--profile", "hold:40:1"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("enclave /freeplay_drive"), "{}", text(&o));
    // `watch` (enclave /freeplay_watch_<name>) and `replay --publish` (it
    // publishes what the node does: /freeplay) too.
    let o = freeplay(&domain, Some(&dir.join("nowhere")), true).args(["watch", "--topic", "/probe/pitch", "--type", "float64", "--duration", "1"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("enclave /freeplay_watch_"), "{}", text(&o));
    let recording = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("recordings/cubic-v1.0.mcap");
    let o = freeplay(&domain, Some(&dir.join("nowhere")), true).args(["replay", "--publish"]).arg(&recording).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("enclave /freeplay:"), "{}", text(&o));
    // Permissive: a warning, and the node runs unsecured.
    let o = freeplay(&domain, Some(&dir.join("nowhere")), false).args(["run", "--no-record", "--duration", "1"]).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("running unsecured"), "{}", text(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_secured_node_admits_only_authenticated_permitted_participants() {
    let py = python();
    let dir = std::env::temp_dir().join(format!("freeplay-sec-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let keystore = dir.join("keystore");
    make_keystore(&keystore, &["/freeplay", "/freeplay_drive", "/observer:observer", "/forger:observer"]);
    // /forger has a genuine identity but swaps in permissions of its own,
    // signed by a CA of its own, that grant it the airspeed topic: its own
    // checks pass, so only the node's check of its permissions can stop it.
    let rogue = dir.join("rogue");
    make_keystore(&rogue, &["/forger:peer"]);
    let forger = keystore.join("enclaves/forger");
    for f in ["permissions_ca.cert.pem", "governance.p7s", "permissions.p7s"] {
        std::fs::remove_file(forger.join(f)).unwrap();
    }
    std::fs::copy(rogue.join("public/ca.cert.pem"), forger.join("permissions_ca.cert.pem")).unwrap();
    std::fs::copy(rogue.join("enclaves/governance.p7s"), forger.join("governance.p7s")).unwrap();
    std::fs::copy(rogue.join("enclaves/forger/permissions.p7s"), forger.join("permissions.p7s")).unwrap();
    let domain = (20 + (std::process::id() + 29) % 150).to_string();
    let log = |name: &str| Stdio::from(std::fs::File::create(dir.join(name)).unwrap());
    let node = freeplay(&domain, Some(&keystore), true)
        // RustDDS says at info level what it refuses to match.
        .env("RUST_LOG", "rustdds::discovery=info,rustdds::security=info")
        .args(["run", "--duration", "40", "--record-dir"])
        .arg(dir.join("rec"))
        .stdout(log("node.out"))
        .stderr(log("node.err"))
        .spawn()
        .unwrap();
    let mut node = Guard(node);

    // Without credentials, each with an airspeed of its own: an unsecured
    // driver (46 m/s) and an independent Cyclone DDS peer (48 m/s) that
    // also waits for states.
    let cyclone = Command::new(&py)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/fleet_peer.py"))
        .args(["--domain", &domain, "--surfaces", "stabilator", "--airspeed", "48", "--discover", "8", "--hold", "4", "--out"])
        .arg(dir.join("cyclone.json"))
        .env("CYCLONEDDS_URI", LOOPBACK)
        .stdout(log("cyclone.out"))
        .stderr(log("cyclone.err"))
        .spawn()
        .unwrap();
    let mut cyclone = Guard(cyclone);
    let unsecured = freeplay(&domain, None, false).args(["drive", "--profile", "hold:46:6"]).output().unwrap();
    assert!(unsecured.status.success(), "the unsecured driver runs (and is ignored): {}", text(&unsecured));
    // Outside the permissions: /observer may read the outputs, not publish air data.
    let observer = freeplay(&domain, Some(&keystore), true).env("ROS_SECURITY_ENCLAVE_OVERRIDE", "/observer").args(["drive", "--profile", "hold:47:2"]).output().unwrap();
    assert!(!observer.status.success(), "the observer may not drive");
    assert!(text(&observer).contains("not allowed by security") && text(&observer).contains("rt/air_data/airspeed"), "{}", text(&observer));
    let forged = freeplay(&domain, Some(&keystore), true).env("ROS_SECURITY_ENCLAVE_OVERRIDE", "/forger").args(["drive", "--profile", "hold:49:3"]).output().unwrap();
    assert!(forged.status.success(), "the forger's own checks pass: {}", text(&forged));
    // Authenticated and permitted: flies the node.
    let driver = freeplay(&domain, Some(&keystore), true).args(["drive", "--profile", "hold:45:6"]).output().unwrap();
    assert!(driver.status.success(), "{}", text(&driver));
    assert!(text(&driver).contains("SROS2 security on: enclave /freeplay_drive"), "{}", text(&driver));
    let status = wait_bounded(&mut cyclone.0, Duration::from_secs(40), "the Cyclone peer");
    assert!(status.success(), "{}", std::fs::read_to_string(dir.join("cyclone.err")).unwrap_or_default());

    interrupt(&node.0);
    let status = wait_bounded(&mut node.0, Duration::from_secs(30), "the node, after SIGINT,");
    let node_err = std::fs::read_to_string(dir.join("node.err")).unwrap_or_default();
    assert!(status.success(), "{node_err}");
    assert!(node_err.contains("SROS2 security on: enclave /freeplay"), "{node_err}");
    // The view's WebSocket has no authentication: off under Enforce unless asked for.
    assert!(node_err.contains("the view is off under SROS2 Enforce") && !node_err.contains("view on http://"), "{node_err}");
    assert!(node_err.contains("Remote participant has incompatible Security, not matching with it"), "the refusal of the unsecured participants is logged: {node_err}");
    assert!(node_err.contains("Validating permissions for remote failed"), "the forged permissions are refused, and logged: {node_err}");

    // Nothing out to the peer without credentials.
    let peer: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("cyclone.json")).unwrap()).unwrap();
    assert_eq!(peer["states"]["stabilator"].as_array().map(Vec::len), Some(0), "an unauthenticated peer read states");
    // Nothing in but the authenticated driver's 45 m/s: the recording holds
    // every airspeed the node received, accepted or not.
    let files: Vec<PathBuf> = std::fs::read_dir(dir.join("rec")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1);
    let rec = python_decode(&py, &files[0], &dir.join("mcap.json"));
    let received: Vec<f64> = rec["airspeeds_received"].as_array().unwrap().iter().filter_map(|v| v.as_f64()).collect();
    // 300 sent at 50 Hz; the first second or two go to the handshake
    // (secure discovery, authentication, key exchange), longer under load.
    assert!(received.len() >= 50, "the authenticated driver's airspeeds arrived: {}", received.len());
    assert!(received.iter().all(|v| *v == 45.0), "only the permitted driver's airspeed got in: {:?}", received.iter().filter(|v| **v != 45.0).collect::<Vec<_>>());
    // And the run replays bit for bit.
    let replay = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["replay", "--check", "--json"]).arg(&files[0]).output().unwrap();
    assert!(replay.status.success(), "{}", String::from_utf8_lossy(&replay.stdout));
    let report: serde_json::Value = serde_json::from_slice(&replay.stdout).unwrap();
    assert_eq!(report["identical"], true);
    assert!(report["input_events"].as_u64().unwrap() >= 50);
    let _ = std::fs::remove_dir_all(&dir);
}
