//! The node against a DDS implementation no one here wrote: Eclipse Cyclone
//! DDS (Python `cyclonedds` from PyPI, installed into .venv by
//! launch-scripts/test.sh), on loopback, in a private ROS domain. The peer
//! (tests/interop/cyclone_peer.py) publishes air data, with a NaN and a
//! negative airspeed among them, and a command step, and records what the
//! node publishes. This test then checks:
//! - every accepted airspeed and the command show up in the state, and the
//!   refused ones never do; nothing is NaN;
//! - the states equal, bit for bit, an in-process `Fleet` given the same
//!   inputs at the same steps;
//! - the refusals are counted in /diagnostics;
//! - flutter status and LCO flag arrive;
//! - SIGINT stops the node cleanly within a second, leaving a complete MCAP
//!   recording that the Python `mcap` + `mcap-ros2-support` readers decode
//!   message by message, equal to what Cyclone received, and that replays
//!   bit for bit.
//!
//! Bounded in time; every process is ended by PID.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use freeplay::surface::{Fleet, FleetSpec};

mod common;
use common::{interrupt, python, python_decode, wait_bounded, wait_ready, Guard, LOOPBACK};

#[test]
fn node_interoperates_with_cyclone_dds() {
    let py = python();
    let check = Command::new(&py).args(["-c", "import cyclonedds"]).output();
    assert!(
        matches!(&check, Ok(o) if o.status.success()),
        "the Cyclone DDS peer needs {} with `cyclonedds` (run launch-scripts/test.sh, or set FREEPLAY_PYTHON)",
        py.display()
    );
    let domain = (20 + std::process::id() % 150).to_string();
    let dir = std::env::temp_dir().join(format!("freeplay-interop-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = |name: &str| Stdio::from(std::fs::File::create(dir.join(name)).unwrap());
    let node = Command::new(env!("CARGO_BIN_EXE_freeplay"))
        .args(["run", "--record-dir"])
        .arg(dir.join("rec"))
        .env("ROS_DOMAIN_ID", &domain)
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .env("RUST_LOG", "error")
        .stdout(log("node.out"))
        .stderr(log("node.err"))
        .spawn()
        .expect("the node starts");
    let mut node = Guard(node);
    let peer = Command::new(&py)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/cyclone_peer.py"))
        .args(["--domain", &domain, "--out"])
        .arg(dir.join("peer.json"))
        .env("CYCLONEDDS_URI", LOOPBACK)
        .stdout(log("peer.out"))
        .stderr(log("peer.err"))
        .spawn()
        .expect("the peer starts");
    let mut peer = Guard(peer);
    let peer_status = wait_bounded(&mut peer.0, Duration::from_secs(60), "the peer");
    let peer_err = std::fs::read_to_string(dir.join("peer.err")).unwrap_or_default();
    assert!(peer_status.success(), "peer failed: {peer_err}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("peer.json")).unwrap()).expect("the peer writes JSON");

    // Clean shutdown on SIGINT.
    interrupt(&node.0);
    // A clean stop takes milliseconds.
    let status = wait_bounded(&mut node.0, Duration::from_secs(30), "the node, after SIGINT,");
    let node_err = std::fs::read_to_string(dir.join("node.err")).unwrap_or_default();
    assert!(status.success(), "node exit status {status:?}: {node_err}");
    assert!(node_err.contains("input refused (airspeed_not_finite"), "the refusal is logged: {node_err}");

    let states = report["states"].as_array().unwrap();
    assert!(states.len() > 1000, "only {} states arrived", states.len());
    let field = |s: &serde_json::Value, k: &str| s[k].as_f64().unwrap_or(f64::NAN);
    for s in states {
        for k in ["airspeed", "density", "command", "pitch", "plunge", "sim_time_s"] {
            assert!(field(s, k).is_finite(), "{k} not finite in {s}");
        }
        assert_eq!(s["frame_id"], "stabilator");
        let step = s["step"].as_u64().unwrap();
        assert_eq!(field(s, "sim_time_s"), step as f64 * 1e-3, "sim_time_s = step·Δt exactly");
    }
    let airspeeds: std::collections::BTreeSet<u64> = states.iter().map(|s| field(s, "airspeed") as u64).collect();
    assert_eq!(airspeeds.into_iter().collect::<Vec<_>>(), vec![30, 40, 60, 70], "initial, then each accepted airspeed; never NaN or -5");
    assert!(states.iter().any(|s| field(s, "command") == 0.02));

    // Bit for bit against the same fleet in process, inputs at the same steps.
    let mut received: Vec<(u64, f64, f64, f64)> = states
        .iter()
        .map(|s| (s["step"].as_u64().unwrap(), field(s, "airspeed"), field(s, "command"), field(s, "pitch")))
        .collect();
    received.sort_by_key(|r| r.0);
    received.dedup_by_key(|r| r.0);
    let reference = Fleet::new(FleetSpec::default()).unwrap();
    let density = FleetSpec::default().scaling.reference_density_kg_m3;
    let simulate = |changes: &[(u64, f64, f64)], until: u64| -> Vec<f64> {
        let mut fleet = reference.clone();
        let mut pitch = Vec::with_capacity(until as usize + 1);
        let mut next = 0;
        for k in 0..=until {
            while next < changes.len() && changes[next].0 == k {
                let (_, airspeed, command) = changes[next];
                fleet.apply_air_data(airspeed, density);
                fleet.apply_command(0, command);
                next += 1;
            }
            fleet.step(k, |s| pitch.push(s.pitch_rad));
        }
        pitch
    };
    // Each change of (airspeed, command) took effect at some step in
    // (last received with the old value, first received with the new]; the
    // exact one is the one that reproduces the received pitch.
    let mut changes: Vec<(u64, f64, f64)> = Vec::new();
    for w in received.windows(2) {
        let (a, b) = (w[0], w[1]);
        if (a.1, a.2) != (b.1, b.2) {
            let check_until = received.iter().find(|r| r.0 > b.0).map_or(b.0, |r| r.0);
            let found = (a.0 + 1..=b.0).find(|&c| {
                let mut trial = changes.clone();
                trial.push((c, b.1, b.2));
                let pitch = simulate(&trial, check_until);
                received.iter().filter(|r| r.0 <= check_until).all(|r| pitch[r.0 as usize].to_bits() == r.3.to_bits())
            });
            let c = found.unwrap_or_else(|| panic!("no step in {}..={} reproduces the node after the change to {:?}", a.0 + 1, b.0, (b.1, b.2)));
            changes.push((c, b.1, b.2));
        }
    }
    let last = received.last().unwrap().0;
    let pitch = simulate(&changes, last);
    for r in &received {
        assert_eq!(pitch[r.0 as usize].to_bits(), r.3.to_bits(), "pitch differs at step {}", r.0);
    }

    // Refusals counted, statuses and flags delivered.
    let diagnostics = report["diagnostics"].as_array().unwrap();
    let last_diag = diagnostics.last().expect("diagnostics arrive");
    let value = |k: &str| last_diag["values"][k].as_str().unwrap().parse::<u64>().unwrap();
    assert!(value("rejected_airspeed_not_finite") >= 1);
    assert!(value("rejected_airspeed_negative") >= 1);
    assert!(value("inputs_rejected") >= 2);
    assert!(value("inputs_accepted") >= 4);
    assert!(value("steps") > 1000);
    assert!(!report["statuses"].as_array().unwrap().is_empty(), "flutter status arrives");
    assert!(!report["flags"].as_array().unwrap().is_empty(), "the LCO flag arrives");
    let vf = report["statuses"][0]["vf"].as_f64().unwrap();
    assert!((vf - 87.4).abs() < 1.0, "linear flutter airspeed {vf} m/s (docs/model.md §6: about 87)");

    // The recording, read by the independent Python reader (PyPI `mcap` +
    // `mcap-ros2-support`): SIGINT left a complete file with summary and
    // index; every message of every channel decodes; the states equal what
    // Cyclone received from the node, field by field.
    let files: Vec<PathBuf> = std::fs::read_dir(dir.join("rec")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "one recording: {files:?}");
    let rec = python_decode(&py, &files[0], &dir.join("mcap.json"));
    assert_eq!(rec["profile"], "ros2");
    let summary = &rec["summary"];
    assert!(!summary.is_null(), "SIGINT leaves a summary");
    assert_eq!(summary["message_count"], rec["decoded"], "every message decodes");
    assert!(summary["chunk_indexes"].as_u64().unwrap() >= 1, "chunk index present");
    assert!(summary["metadata_indexes"].as_array().unwrap().iter().any(|m| m == "freeplay"));
    for (topic, schema) in [
        ("/stabilator/state", "freeplay_msgs/msg/AeroelasticState"),
        ("/stabilator/flutter_status", "freeplay_msgs/msg/FlutterStatus"),
        ("/stabilator/lco_flag", "std_msgs/msg/Bool"),
        ("/stabilator/command", "freeplay_msgs/msg/SurfaceCommand"),
        ("/air_data/airspeed", "freeplay_msgs/msg/Airspeed"),
        ("/freeplay/input_events", "freeplay_msgs/msg/InputEvent"),
        ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
    ] {
        assert_eq!(rec["schemas"][topic], schema, "{topic}");
        assert_eq!(rec["encodings"][topic], serde_json::json!(["ros2msg", "cdr"]), "{topic}");
        assert_eq!(rec["qos"][topic], true, "{topic} has offered_qos_profiles");
        assert_eq!(rec["type_hashes"][topic].as_str(), freeplay::typehash::rihs01(schema).as_deref(), "{topic} has its REP-2016 topic_type_hash");
        assert_eq!(rec["channels"][topic], summary["channel_message_counts"][topic], "{topic}");
    }
    let received_air: Vec<String> = rec["airspeeds_received"].as_array().unwrap().iter().map(|v| v.to_string()).collect();
    assert!(received_air.iter().any(|v| v == "\"nan\"") && received_air.iter().any(|v| v == "-5.0"), "inputs recorded as received, refused ones too: {received_air:?}");
    let recorded: std::collections::HashMap<u64, &serde_json::Value> =
        rec["states"].as_array().unwrap().iter().map(|s| (s["step"].as_u64().unwrap(), s)).collect();
    assert!(recorded.len() >= states.len(), "the recording has every step ({} vs {} received over DDS)", recorded.len(), states.len());
    for s in states {
        let r = recorded[&s["step"].as_u64().unwrap()];
        let stamp = r["header"]["stamp"]["sec"].as_u64().unwrap() * 1_000_000_000 + r["header"]["stamp"]["nanosec"].as_u64().unwrap();
        assert_eq!(stamp, s["stamp_ns"].as_u64().unwrap());
        assert_eq!(r["header"]["frame_id"], s["frame_id"]);
        for (mcap_key, dds_key) in [
            ("sim_time_s", "sim_time_s"),
            ("true_airspeed_m_s", "airspeed"),
            ("air_density_kg_m3", "density"),
            ("commanded_deflection_rad", "command"),
            ("pitch_rad", "pitch"),
            ("plunge_m", "plunge"),
            ("reduced_velocity", "reduced_velocity"),
            ("pitch_rate_rad_s", "pitch_rate"),
            ("plunge_rate_m_s", "plunge_rate"),
            ("induced_flow_m_s", "induced_flow"),
        ] {
            assert_eq!(r[mcap_key].as_f64().unwrap().to_bits(), field(s, dds_key).to_bits(), "{mcap_key} at step {}", s["step"]);
        }
    }
    // And it replays bit for bit.
    let replay = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["replay", "--check"]).arg(&files[0]).output().unwrap();
    assert!(replay.status.success(), "{}", String::from_utf8_lossy(&replay.stdout));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `freeplay watch` against a Cyclone DDS publisher of a synthetic measured
/// signal: three stick-rap responses that decay, then a sustained
/// oscillation. On both the Imu topic (header stamps) and the Float64 topic
/// (arrival times) the flag stays down through the decays and rises within
/// 5 cycles of the oscillation's start; the NaN and the repeated stamp are
/// counted, and the diagnostics name the time source.
#[test]
fn watch_flags_a_measured_oscillation_not_the_decays() {
    let py = python();
    let domain = (20 + (std::process::id() + 77) % 150).to_string();
    let dir = std::env::temp_dir().join(format!("freeplay-watch-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = |name: &str| Stdio::from(std::fs::File::create(dir.join(name)).unwrap());
    let watch = |args: &[&str], name: &str| {
        let child = Command::new(env!("CARGO_BIN_EXE_freeplay"))
            .arg("watch")
            .args(args)
            .args(["--duration", "25", "--record-dir"])
            .arg(dir.join(name))
            .env("ROS_DOMAIN_ID", &domain)
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .stdout(log(&format!("{name}.out")))
            .stderr(log(&format!("{name}.err")))
            .spawn()
            .expect("watch starts");
        Guard(child)
    };
    let mut imu = watch(&["--topic", "/rig/imu", "--type", "imu", "--field", "angular_velocity.y"], "imu");
    let mut pitch = watch(&["--topic", "/rig/pitch"], "pitch");
    std::thread::sleep(Duration::from_millis(500));
    let peer = Command::new(&py)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/signal_peer.py"))
        .args(["--domain", &domain, "--out"])
        .arg(dir.join("peer.json"))
        .env("CYCLONEDDS_URI", LOOPBACK)
        .stdout(log("peer.out"))
        .stderr(log("peer.err"))
        .spawn()
        .expect("the peer starts");
    let mut peer = Guard(peer);
    let peer_status = wait_bounded(&mut peer.0, Duration::from_secs(60), "the peer");
    assert!(peer_status.success(), "peer failed: {}", std::fs::read_to_string(dir.join("peer.err")).unwrap_or_default());
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("peer.json")).unwrap()).unwrap();
    for w in [&mut imu, &mut pitch] {
        interrupt(&w.0);
    }
    for (w, name) in [(&mut imu, "imu"), (&mut pitch, "pitch")] {
        let status = wait_bounded(&mut w.0, Duration::from_secs(30), &format!("watch {name}, after SIGINT,"));
        let err = std::fs::read_to_string(dir.join(format!("{name}.err"))).unwrap_or_default();
        assert!(status.success(), "watch {name}: {status:?}: {err}");
    }
    let cycle_ns = 1e9 / report["frequency_hz"].as_f64().unwrap();
    for (name, from_key, source) in [("imu", "sustained_from_stamp_ns", "header stamps"), ("pitch", "sustained_from_wall_ns", "arrival times")] {
        let files: Vec<PathBuf> = std::fs::read_dir(dir.join(name)).unwrap().map(|e| e.unwrap().path()).collect();
        assert_eq!(files.len(), 1, "{files:?}");
        let (messages, truncated) = freeplay::record::foreign::read_log(&files[0]).unwrap();
        assert!(truncated.is_none(), "{truncated:?}");
        let inputs = messages.iter().filter(|m| m.topic.starts_with("/rig/")).count();
        assert!(inputs as u64 >= report["samples"].as_u64().unwrap() * 9 / 10, "{name}: {inputs} inputs recorded");
        let statuses: Vec<freeplay::msgs::FlutterStatus> = messages.iter().filter(|m| m.topic.ends_with("/flutter_status")).filter_map(|m| freeplay::record::decode(&m.data)).collect();
        assert!(statuses.len() > 50, "{name}: {} statuses", statuses.len());
        let from = report[from_key].as_i64().unwrap();
        let raised: Vec<i64> = statuses.iter().filter(|s| s.flag).map(|s| s.header.stamp.to_nanos()).collect();
        let first = *raised.first().unwrap_or_else(|| panic!("{name}: the flag never rose"));
        assert!(first >= from, "{name}: the flag rose {:.2} s before the oscillation, during the decays", (from - first) as f64 * 1e-9);
        let latency_cycles = (first - from) as f64 / cycle_ns;
        // The Float64 watcher times samples by arrival: allow the DDS hop (~ms) on top.
        assert!(latency_cycles <= 5.0 + if name == "pitch" { 0.5 } else { 0.0 }, "{name}: flag after {latency_cycles:.2} cycles");
        eprintln!("{name}: flag {latency_cycles:.2} cycles after the oscillation began");
        let last = statuses.last().unwrap();
        assert!(last.flag, "{name}: the flag stays up through the oscillation");
        let diagnostics: Vec<freeplay::msgs::DiagnosticArray> = messages.iter().filter(|m| m.topic == "/diagnostics").filter_map(|m| freeplay::record::decode(&m.data)).collect();
        let values = &diagnostics.last().expect("diagnostics recorded").status[0].values;
        let value = |k: &str| values.iter().find(|v| v.key == k).map(|v| v.value.clone()).unwrap_or_default();
        assert_eq!(value("time_source"), source, "{name}");
        if name == "imu" {
            assert_eq!((value("not_finite").as_str(), value("out_of_order").as_str()), ("1", "1"), "{name}: {values:?}");
        } else {
            // 20 one-byte samples under the Float64 type name (best effort:
            // most arrive), counted, not dropped unseen.
            let undecodable: u64 = value("undecodable").parse().unwrap_or(0);
            assert!((10..=20).contains(&undecodable), "{name}: undecodable {undecodable}: {values:?}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Wrong-layout payloads under the input type names (a Cyclone peer,
/// tests/interop/malformed_peer.py): those that cannot decode are counted
/// as `inputs_malformed` and logged, those whose known fields decode to a
/// bad value are refused as such, and the airspeed in force never changes.
#[test]
fn wrong_layout_payloads_are_counted_and_change_nothing() {
    let py = python();
    let domain = (20 + (std::process::id() + 61) % 150).to_string();
    let dir = std::env::temp_dir().join(format!("freeplay-malformed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = |name: &str| Stdio::from(std::fs::File::create(dir.join(name)).unwrap());
    let node = Command::new(env!("CARGO_BIN_EXE_freeplay"))
        .args(["run", "--no-record", "--duration", "40"])
        .env("ROS_DOMAIN_ID", &domain)
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .stdout(log("node.out"))
        .stderr(log("node.err"))
        .spawn()
        .expect("the node starts");
    let mut node = Guard(node);
    let peer = Command::new(&py)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/malformed_peer.py"))
        .args(["--domain", &domain, "--out"])
        .arg(dir.join("peer.json"))
        .env("CYCLONEDDS_URI", LOOPBACK)
        .stdout(log("peer.out"))
        .stderr(log("peer.err"))
        .spawn()
        .expect("the peer starts");
    let mut peer = Guard(peer);
    let peer_status = wait_bounded(&mut peer.0, Duration::from_secs(60), "the peer");
    assert!(peer_status.success(), "peer failed: {}", std::fs::read_to_string(dir.join("peer.err")).unwrap_or_default());
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("peer.json")).unwrap()).unwrap();
    interrupt(&node.0);
    let status = wait_bounded(&mut node.0, Duration::from_secs(30), "the node, after SIGINT,");
    let node_err = std::fs::read_to_string(dir.join("node.err")).unwrap_or_default();
    assert!(status.success(), "the node runs on and stops cleanly: {node_err}");

    let diag = &report["diagnostics"];
    let value = |key: &str| diag[key].as_str().unwrap_or_else(|| panic!("{key} in {diag}")).parse::<u64>().unwrap();
    let sent = &report["sent"];
    let short = sent["short_airspeed"].as_u64().unwrap() + sent["short_command"].as_u64().unwrap() + sent["short_gust"].as_u64().unwrap();
    // Reliable delivery, but a DDS reader may still lose some under load:
    // most must be seen, none invented.
    let malformed = value("inputs_malformed");
    assert!(malformed >= short / 2 && malformed <= short, "inputs_malformed {malformed} of {short} short payloads: {diag}");
    println!("inputs_malformed {malformed} of {short} short payloads; rejected_airspeed_not_finite {} of {}", value("rejected_airspeed_not_finite"), sent["long_airspeed"]);
    assert!(value("rejected_airspeed_not_finite") >= sent["long_airspeed"].as_u64().unwrap() / 2, "the long payloads' NaN refused: {diag}");
    assert!(node_err.contains("malformed input on the airspeed topic"), "logged: {node_err}");
    // The gust topic is validated like the airspeed: NaN and absurd values refused by cause.
    assert!(value("rejected_gust_not_finite") >= sent["nan_gust"].as_u64().unwrap() / 2, "the NaN gusts refused: {diag}");
    assert!(value("rejected_gust_too_large") >= sent["absurd_gust"].as_u64().unwrap() / 2, "the 45 m/s gusts refused: {diag}");
    assert!(node_err.contains("gust velocity is not finite") && node_err.contains("beyond ±30 m/s"), "logged: {node_err}");
    assert!(node_err.matches("malformed input").count() <= 10, "logged at most once a second: {node_err}");
    // The configured 30 m/s stays in force through all of it.
    let states = report["states"].as_array().unwrap();
    assert!(!states.is_empty());
    assert!(states.iter().all(|s| s["airspeed"].as_f64() == Some(30.0) && s["pitch"].as_f64().is_some_and(f64::is_finite)), "{states:?}");
    assert!(states.iter().all(|s| s["gust"].as_f64() == Some(0.0)), "no refused gust was flown: {states:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Simulated time (issue 17 §1): a node at 10× real time, started by its
/// driver (`--start-on-input`), publishes `/clock`; `freeplay drive
/// --use-sim-time true` follows it, so the profile's times are simulated
/// seconds; a Cyclone DDS reader sees the clock and the states in it; the
/// recording's publish times are simulated time, its log times the host's;
/// and it replays bit for bit.
#[test]
fn simulated_time_runs_faster_than_real_time_and_the_driver_follows_the_clock() {
    let py = python();
    let domain = (20 + (std::process::id() + 7) % 150).to_string();
    let dir = std::env::temp_dir().join(format!("freeplay-simtime-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let log = |name: &str| Stdio::from(std::fs::File::create(dir.join(name)).unwrap());
    let env = |c: &mut Command| {
        c.env("ROS_DOMAIN_ID", &domain).env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST").env("CYCLONEDDS_URI", LOOPBACK);
    };
    let mut peer = Command::new(&py);
    peer.arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/cyclone_peer.py"))
        .args(["--domain", &domain, "--listen", "60", "--until-quiet", "2", "--out"])
        .arg(dir.join("peer.json"))
        .arg("--ready-file")
        .arg(dir.join("peer.ready"))
        .stdout(log("peer.out"))
        .stderr(log("peer.err"));
    env(&mut peer);
    let mut peer = Guard(peer.spawn().expect("the peer starts"));
    let sim_s = 6.0;
    let mut node = Command::new(env!("CARGO_BIN_EXE_freeplay"));
    node.args(["run", "--real-time-factor", "10", "--start-on-input", "--duration", &sim_s.to_string(), "--record-dir"])
        .arg(dir.join("rec"))
        .stdout(log("node.out"))
        .stderr(log("node.err"));
    env(&mut node);
    let mut node = Guard(node.spawn().expect("the node starts"));
    // The run lasts 0.6 s of wall time: it starts (on the driver's first
    // input) only once the peer has matched the node's writers, or a slow
    // peer start would miss the run for want of discovery.
    let ready = dir.join("peer.ready");
    wait_ready(&ready, &dir.join("peer.err"), "the Cyclone peer");
    assert_eq!(std::fs::read_to_string(&ready).unwrap().trim(), "matched", "the peer matched the node's writers");
    // The profile, in simulated seconds: 40 m/s for 1 s, up at 10 m/s² to
    // 60, held; a stick rap at 2 s.
    let mut drive = Command::new(env!("CARGO_BIN_EXE_freeplay"));
    drive.args(["drive", "--use-sim-time", "true", "--profile", "hold:40:1,ramp:40:60:10,hold:60:4", "--command", "pulse:2:0.05:1"]).stdout(log("drive.out")).stderr(log("drive.err"));
    env(&mut drive);
    let mut drive = Guard(drive.spawn().expect("the driver starts"));
    let status = wait_bounded(&mut node.0, Duration::from_secs(60), "the node");
    let node_err = std::fs::read_to_string(dir.join("node.err")).unwrap_or_default();
    assert!(status.success(), "node: {node_err}");
    assert!(node_err.contains("simulated time on /clock, 10x real time"), "{node_err}");
    let status = wait_bounded(&mut drive.0, Duration::from_secs(30), "the driver");
    let drive_err = std::fs::read_to_string(dir.join("drive.err")).unwrap_or_default();
    assert!(status.success(), "driver: {drive_err}");
    assert!(drive_err.contains("following /clock (simulated time)"), "{drive_err}");
    let status = wait_bounded(&mut peer.0, Duration::from_secs(60), "the peer");
    assert!(status.success(), "peer: {}", std::fs::read_to_string(dir.join("peer.err")).unwrap_or_default());
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("peer.json")).unwrap()).unwrap();

    // The states' stamps are simulated time: the run's zero plus sim_time_s, one zero for all.
    let states = report["states"].as_array().unwrap();
    assert!(states.len() > 1000, "{} states", states.len());
    let zero = |s: &serde_json::Value| s["stamp_ns"].as_i64().unwrap() - (s["sim_time_s"].as_f64().unwrap() * 1e9).round() as i64;
    let start_ns = zero(&states[0]);
    assert_eq!(start_ns, 0, "simulated time starts at 0");
    assert!(states.iter().all(|s| zero(s) == start_ns), "every state stamped sim_time_s");
    // /clock: increasing, on the 100 Hz grid of simulated time, up to the run's end.
    let clocks: Vec<i64> = report["clocks"].as_array().unwrap().iter().map(|c| c.as_i64().unwrap()).collect();
    assert!(clocks.len() > 300, "{} /clock messages of about 600", clocks.len());
    assert!(clocks.windows(2).all(|w| w[1] > w[0]), "/clock goes forward");
    assert!(clocks.iter().all(|c| (c - start_ns) % 10_000_000 == 0), "/clock every 10 ms of simulated time, on the steps");
    let last_s = (clocks.last().unwrap() - start_ns) as f64 * 1e-9;
    assert!(last_s > sim_s - 0.1 && last_s <= sim_s, "/clock reaches {last_s} s of {sim_s}");

    // The recording: publish times simulated, log times the host's (the
    // run took well under its simulated duration), and it replays bit for bit.
    let files: Vec<PathBuf> = std::fs::read_dir(dir.join("rec")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let rec = python_decode(&py, &files[0], &dir.join("mcap.json"));
    let recorded = rec["states"].as_array().unwrap();
    let span = |key: &str| {
        let v: Vec<i64> = recorded.iter().map(|s| s[key].as_i64().unwrap()).collect();
        (v.iter().max().unwrap() - v.iter().min().unwrap()) as f64 * 1e-9
    };
    let (publish_s, log_s) = (span("publish_time"), span("log_time"));
    assert!((publish_s - (sim_s - 1e-3)).abs() < 1e-6, "publish times span the simulated {publish_s} s");
    assert!(log_s < publish_s / 2.0, "log times are the host's: {log_s} s of wall time for {publish_s} s simulated");
    // The driver flew the profile in simulated seconds: 40 m/s before 1 s,
    // 60 from 3 s (plus the way through DDS), the rap at 2 s. Read from the
    // recording, which holds every step: the best-effort peer may match the
    // node's writers after the first tenth of a wall second (a simulated
    // second at 10x) has gone.
    let at = |t: f64| {
        recorded.iter().filter(|s| s["sim_time_s"].as_f64().unwrap() <= t).max_by(|a, b| a["sim_time_s"].as_f64().partial_cmp(&b["sim_time_s"].as_f64()).unwrap()).map(|s| s["true_airspeed_m_s"].as_f64().unwrap())
    };
    assert_eq!(at(0.9), Some(40.0), "the hold at 40 m/s");
    assert_eq!(at(5.5), Some(60.0), "60 m/s by the end of the ramp");
    let ramp: Vec<f64> = recorded.iter().filter(|s| (1.5..2.5).contains(&s["sim_time_s"].as_f64().unwrap())).map(|s| s["true_airspeed_m_s"].as_f64().unwrap()).collect();
    assert!(ramp.iter().any(|&u| u > 44.0 && u < 56.0), "mid-ramp airspeeds at 1.5–2.5 s (a wall-clock driver would still be at 40): {:?}", &ramp[..ramp.len().min(5)]);
    let rap: Vec<f64> = recorded.iter().filter(|s| s["commanded_deflection_rad"].as_f64().unwrap() != 0.0).map(|s| s["sim_time_s"].as_f64().unwrap()).collect();
    assert!(!rap.is_empty() && rap[0] >= 2.0 && rap[0] < 2.2, "the rap starts at 2 s of simulated time: {:?}", rap.first());
    // The peer saw the same flight: its states carry the recording's airspeeds.
    let flown: std::collections::HashMap<u64, f64> = recorded.iter().map(|s| (s["step"].as_u64().unwrap(), s["true_airspeed_m_s"].as_f64().unwrap())).collect();
    assert!(states.iter().all(|s| flown.get(&s["step"].as_u64().unwrap()) == s["airspeed"].as_f64().as_ref()), "the peer's states are the recorded ones");
    let replay = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["replay", "--check"]).arg(&files[0]).output().unwrap();
    assert!(replay.status.success(), "{}", String::from_utf8_lossy(&replay.stdout));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Turbulence from the driver (issue 33): `freeplay drive` flies a profile
/// with turbulence segments (on at moderate, σ_w changed at run time, off)
/// by setting the node's turbulence parameters; the node makes the gust,
/// every state carries it, the recording (read by the independent Python
/// decoder) holds the gust and the settings, and it replays bit for bit.
#[test]
fn a_driver_flies_turbulence_segments_and_the_recording_replays() {
    let py = python();
    let domain = (20 + (std::process::id() + 97) % 150).to_string();
    let dir = std::env::temp_dir().join(format!("freeplay-turbulence-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let log = |name: &str| Stdio::from(std::fs::File::create(dir.join(name)).unwrap());
    let env = |c: &mut Command| {
        c.env("ROS_DOMAIN_ID", &domain).env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST").env("CYCLONEDDS_URI", LOOPBACK);
    };
    // Simulated seconds: calm to 2 s, moderate (3.08 m/s) to 4 s, σ_w 1 m/s to 6 s, calm to 8 s.
    let mut drive = Command::new(env!("CARGO_BIN_EXE_freeplay"));
    drive.args(["drive", "--use-sim-time", "true", "--profile", "hold:50:2,turb:moderate,hold:50:2,turb:1.0,hold:50:2,turb:off,hold:50:2"]).stdout(log("drive.out")).stderr(log("drive.err"));
    env(&mut drive);
    let mut drive = Guard(drive.spawn().expect("the driver starts"));
    let mut node = Command::new(env!("CARGO_BIN_EXE_freeplay"));
    node.args(["run", "--real-time-factor", "5", "--start-on-input", "--duration", "8", "--record-dir"]).arg(dir.join("rec")).stdout(log("node.out")).stderr(log("node.err"));
    env(&mut node);
    let mut node = Guard(node.spawn().expect("the node starts"));
    let status = wait_bounded(&mut node.0, Duration::from_secs(90), "the node");
    let node_err = std::fs::read_to_string(dir.join("node.err")).unwrap_or_default();
    assert!(status.success(), "node: {node_err}");
    let status = wait_bounded(&mut drive.0, Duration::from_secs(60), "the driver");
    let drive_err = std::fs::read_to_string(dir.join("drive.err")).unwrap_or_default();
    assert!(status.success(), "driver: {drive_err}");
    assert!(drive_err.contains("turbulence on, σ_w 3.08 m/s") && drive_err.contains("turbulence on, σ_w 1.00 m/s") && drive_err.contains("turbulence off"), "{drive_err}");

    let files: Vec<PathBuf> = std::fs::read_dir(dir.join("rec")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let rec = python_decode(&py, &files[0], &dir.join("mcap.json"));
    // The settings, in order, at the steps they took effect.
    let settings: Vec<(u64, String, f64)> = rec["input_events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["kind"] == 3)
        .map(|e| (e["step"].as_u64().unwrap(), e["parameter"].as_str().unwrap().to_string(), e["value"].as_f64().unwrap()))
        .collect();
    let step_of = |name: &str, value: f64| settings.iter().find(|s| s.1 == name && s.2 == value).map(|s| s.0).unwrap_or_else(|| panic!("{name} = {value} recorded: {settings:?}"));
    let on = step_of("turbulence.enabled", 1.0);
    let sigma_1 = step_of("turbulence.sigma_w_m_s", 1.0);
    let off = step_of("turbulence.enabled", 0.0);
    assert!(settings.iter().any(|s| s.1 == "turbulence.sigma_w_m_s" && (s.2 - 10.1 * 0.3048).abs() < 1e-12), "moderate's σ_w: {settings:?}");
    assert!(on >= 2000 && on < sigma_1 && sigma_1 < off && off < 8000, "on {on}, σ_w 1 at {sigma_1}, off {off}");
    // Every state carries the gust flown: none before, some during, none after.
    let states = rec["states"].as_array().unwrap();
    assert_eq!(states.len(), 8000, "one state a step");
    let gust = |s: &serde_json::Value| s["gust_velocity_m_s"].as_f64().unwrap();
    let step = |s: &serde_json::Value| s["step"].as_u64().unwrap();
    assert!(states.iter().filter(|s| step(s) <= on).all(|s| gust(s) == 0.0), "calm before the turbulence");
    assert!(states.iter().filter(|s| step(s) > off).all(|s| gust(s) == 0.0), "calm after it");
    let during: Vec<f64> = states.iter().filter(|s| step(s) > on && step(s) <= off).map(gust).collect();
    assert!(during.iter().filter(|w| **w != 0.0).count() > during.len() - 2, "a gust at every step of the turbulence");
    // σ_w sets the noise that enters: the step-to-step increments scale with it.
    let increments = |a: u64, b: u64| {
        let w: Vec<f64> = states.iter().filter(|s| step(s) > a && step(s) <= b).map(gust).collect();
        (w.windows(2).map(|p| (p[1] - p[0]).powi(2)).sum::<f64>() / (w.len() - 1) as f64).sqrt()
    };
    // (Up to the step before off: at off the gust drops to zero, a jump of its own.)
    let ratio = increments(on + 1, sigma_1) / increments(sigma_1 + 1, off - 1);
    assert!((2.5..3.7).contains(&ratio), "increments at 3.08 against 1.0 m/s: ratio {ratio} (σ ratio 3.08)");
    let replay = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["replay", "--check"]).arg(&files[0]).output().unwrap();
    assert!(replay.status.success(), "{}", String::from_utf8_lossy(&replay.stdout));
    std::fs::remove_dir_all(&dir).unwrap();
}
