//! rmw_zenoh interop (issue 17 §3) against an implementation no one here
//! wrote: the `eclipse-zenoh` Python package (installed into .venv by
//! launch-scripts/test.sh), a session in router mode standing in for
//! `rmw_zenohd` and a client session playing a ROS 2 node on rmw_zenoh
//! (tests/interop/zenoh_peer.py). With `RMW_IMPLEMENTATION=rmw_zenoh_cpp`
//! the node
//! - announces itself and each endpoint with rmw_zenoh's liveliness tokens
//!   (the peer finds its airspeed subscription by token, and only so learns
//!   the key to publish on);
//! - publishes its states on `<domain>/<topic>/<DDS type>/<RIHS01>`, the
//!   hash freeplay's own, as CDR the peer decodes, with 32-byte attachments
//!   whose sequence numbers go up;
//! - flies the airspeed the peer publishes (with an rmw_zenoh attachment):
//!   the states follow it; payloads that are no Airspeed and a NaN one are
//!   refused and counted in `/diagnostics`, read over Zenoh;
//! - and records the run, which replays bit for bit.
//!
//! Loopback only (the router listens on 127.0.0.1, no scouting), in a
//! private domain; bounded in time; every process is ended by PID.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

mod common;
use common::{interrupt, python, wait_bounded, wait_ready, Guard};

/// `tests/interop/zenoh_peer.py ARGS`, logging to `<name>.out` and `<name>.err` in `dir`.
fn zenoh_peer(py: &std::path::Path, dir: &std::path::Path, name: &str, args: &[&str]) -> Guard {
    let log = |ext: &str| Stdio::from(std::fs::File::create(dir.join(format!("{name}.{ext}"))).unwrap());
    let child = Command::new(py)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/zenoh_peer.py"))
        .args(args)
        .stdout(log("out"))
        .stderr(log("err"))
        .spawn()
        .unwrap_or_else(|e| panic!("{name} starts: {e}"));
    Guard(child)
}

/// How the node is put on Zenoh: `RMW_IMPLEMENTATION=rmw_zenoh_cpp`, or
/// `[node] rmw = "zenoh"` in its configuration (with no such variable).
enum Selected {
    ByEnvironment,
    ByConfiguration,
}

/// Runs the node with `config` on Zenoh, recording into `dir/rec`, until
/// the Python `peer` (`name`, at most `limit_s`) exits and succeeds; then
/// stops it by SIGINT and checks it stopped cleanly. Returns its stderr.
fn fly_until_peer_exits(dir: &std::path::Path, config: &std::path::Path, domain: &str, selected: Selected, peer: &mut Guard, name: &str, limit_s: u64) -> String {
    let log = |file: &str| Stdio::from(std::fs::File::create(dir.join(file)).unwrap());
    let mut command = Command::new(env!("CARGO_BIN_EXE_freeplay"));
    command.args(["run", "--duration", "60", "--config"]).arg(config).arg("--record-dir").arg(dir.join("rec")).env("ROS_DOMAIN_ID", domain).env_remove("ZENOH_CONFIG_OVERRIDE");
    match selected {
        Selected::ByEnvironment => command.env("RMW_IMPLEMENTATION", "rmw_zenoh_cpp"),
        Selected::ByConfiguration => command.env_remove("RMW_IMPLEMENTATION"),
    };
    let mut node = Guard(command.stdout(log("node.out")).stderr(log("node.err")).spawn().expect("the node starts"));
    let status = wait_bounded(&mut peer.0, Duration::from_secs(limit_s), name);
    let node_err = || std::fs::read_to_string(dir.join("node.err")).unwrap_or_default();
    assert!(status.success(), "{name} failed: {}\nnode: {}", std::fs::read_to_string(dir.join(format!("{name}.err"))).unwrap_or_default(), node_err());
    interrupt(&node.0);
    let status = wait_bounded(&mut node.0, Duration::from_secs(30), "the node, after SIGINT,");
    assert!(status.success(), "the node stops cleanly: {}", node_err());
    node_err()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

#[test]
fn an_rmw_zenoh_peer_finds_reads_and_flies_the_node() {
    let py = python();
    let dir = std::env::temp_dir().join(format!("freeplay-zenoh-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let domain = (20 + (std::process::id() + 31) % 150).to_string();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let air_hash = freeplay::typehash::rihs01("freeplay_msgs/msg/Airspeed").unwrap();
    let state_hash = freeplay::typehash::rihs01("freeplay_msgs/msg/AeroelasticState").unwrap();
    let (ready, out) = (dir.join("ready"), dir.join("peer.json"));
    let mut peer = zenoh_peer(&py, &dir, "peer", &["--endpoint", &endpoint, "--domain", &domain, "--surface", "wing", "--airspeed-m-s", "31.25", "--seconds", "40", "--ready-file", ready.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    wait_ready(&ready, &dir.join("peer.err"), "peer");
    let config = dir.join("zenoh.toml");
    std::fs::write(
        &config,
        format!("[node]\nname = \"zenoh_wing\"\nlocal_samples = false\nstatus_rate_hz = 0.05\nzenoh_connect = [\"{endpoint}\"]\n[fleet]\ninitial_airspeed_m_s = 20.0\n[[fleet.surfaces]]\nname = \"wing\"\nstiffness = \"linear\"\n"),
    )
    .unwrap();
    let node_err = fly_until_peer_exits(&dir, &config, &domain, Selected::ByEnvironment, &mut peer, "peer", 60);
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("peer.json")).unwrap()).unwrap();

    // Liveliness: the node and its endpoints, in rmw_zenoh's layout.
    let tokens: Vec<&str> = r["tokens"].as_array().unwrap().iter().map(|t| t.as_str().unwrap()).collect();
    let has = |kind: &str, tail: &str| tokens.iter().any(|t| t.starts_with(&format!("@ros2_lv/{domain}/")) && t.split('/').nth(5) == Some(kind) && t.ends_with(tail));
    assert!(has("NN", "/%/%/zenoh_wing"), "the node's token: {tokens:#?}");
    assert!(has("MP", &format!("/%/%/zenoh_wing/%wing%state/freeplay_msgs::msg::dds_::AeroelasticState_/{state_hash}/2::,:,:,:,,")), "the state publisher's token: {tokens:#?}");
    assert!(has("MS", &format!("/zenoh_wing/%wing%command/freeplay_msgs::msg::dds_::SurfaceCommand_/{}/2::,:,:,:,,", freeplay::typehash::rihs01("freeplay_msgs/msg/SurfaceCommand").unwrap())), "the command subscription's token: {tokens:#?}");
    assert_eq!(r["airspeed_key"], format!("{domain}/air_data/airspeed/freeplay_msgs::msg::dds_::Airspeed_/{air_hash}"));

    // The states: one key, with the hash; CDR that decodes; attachments.
    assert_eq!(r["state_keys"], serde_json::json!([format!("{domain}/wing/state/freeplay_msgs::msg::dds_::AeroelasticState_/{state_hash}")]));
    let states = r["states"].as_array().unwrap();
    assert!(states.len() > 100, "{} states", states.len());
    assert!(states.iter().all(|s| s["finite"].as_bool().unwrap()));
    let steps: Vec<u64> = states.iter().map(|s| s["step"].as_u64().unwrap()).collect();
    assert!(steps.windows(2).all(|w| w[1] > w[0]), "steps count up");
    let attachments = r["attachments"].as_array().unwrap();
    assert!(attachments.len() >= 10);
    let seqs: Vec<i64> = attachments
        .iter()
        .map(|a| {
            let bytes: Vec<u8> = a.as_array().unwrap().iter().map(|b| b.as_u64().unwrap() as u8).collect();
            assert_eq!(bytes.len(), 32, "sequence number, timestamp, gid");
            freeplay::node::rmw_zenoh::read_attachment(&bytes).unwrap().0
        })
        .collect();
    // States are best effort (dropped, not queued, under congestion): the
    // numbers go up, by one but where a sample was dropped.
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "sequence numbers go up: {seqs:?}");
    assert!(seqs.windows(2).filter(|w| w[1] == w[0] + 1).count() * 10 >= (seqs.len() - 1) * 8, "mostly by one: {seqs:?}");

    // The peer flew it: states at its airspeed, after states at the initial one.
    assert_eq!(r["followed"], true, "the states never showed the peer's airspeed: {node_err}");
    assert!(states.iter().any(|s| s["true_airspeed_m_s"] == 20.0), "states before the peer's airspeed");
    let err = node_err.clone();
    assert!(err.contains("middleware Zenoh"), "{err}");
    // The two payloads that are no Airspeed and the NaN: refused, counted
    // (in /diagnostics, over Zenoh), never flown; the node stepped on.
    let d = &r["diagnostics"];
    let count = |k: &str| d[k].as_str().and_then(|v| v.parse::<u64>().ok()).unwrap_or_else(|| panic!("no {k} in /diagnostics: {d}"));
    assert!(count("inputs_malformed") >= 2, "{d}");
    assert!(count("rejected_airspeed_not_finite") >= 1, "the NaN refused: {d}");
    assert!(states.iter().all(|s| s["true_airspeed_m_s"].as_f64().is_some_and(f64::is_finite)), "no NaN airspeed flown");

    // Transient local: the late AdvancedSubscriber got the flag at once,
    // from the publisher's cache (published before it existed: the flag
    // goes out every 20 s here, and the run is shorter).
    let late = &r["late_flag"];
    assert!(late.is_object(), "a late subscriber with history got no flag: {node_err}");
    assert_eq!(late["key"], format!("{domain}/wing/lco_flag/std_msgs::msg::dds_::Bool_/{}", freeplay::typehash::rihs01("std_msgs/msg/Bool").unwrap()));
    assert_eq!(late["data"], "00", "the stable wing's flag is down");
    let bytes: Vec<u8> = late["attachment"].as_array().expect("an rmw_zenoh attachment").iter().map(|b| b.as_u64().unwrap() as u8).collect();
    let (_, published_ns) = freeplay::node::rmw_zenoh::read_attachment(&bytes).unwrap();
    let declared_ns = r["late_declared_ns"].as_i64().unwrap();
    assert!(published_ns < declared_ns - 1_000_000_000, "published {} ms before the late subscriber: from the cache", (declared_ns - published_ns) / 1_000_000);
    assert!(tokens.iter().any(|t| t.starts_with(&format!("@ros2_lv/{domain}/")) && t.split('/').nth(5) == Some("MP") && t.contains("%wing%lco_flag/std_msgs::msg::dds_::Bool_/")), "the flag's token: {tokens:#?}");

    // Recorded, and the recording replays bit for bit.
    let recording = std::fs::read_dir(dir.join("rec")).unwrap().map(|e| e.unwrap().path()).find(|p| p.extension().is_some_and(|x| x == "mcap")).expect("a recording");
    let out = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["replay", "--check"]).arg(&recording).output().unwrap();
    assert!(out.status.success(), "replay --check: {}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn drive_flies_a_faster_than_real_time_node_over_zenoh_on_its_clock() {
    // Everything over Zenoh: the node at 10x real time publishes /clock,
    // `freeplay drive` follows it and flies a profile with a stick rap,
    // through the eclipse-zenoh router; the recording (read by the Python
    // mcap reader) shows the profile in simulated seconds, replays, and
    // plays back over Zenoh with `replay --publish`.
    let py = python();
    let dir = std::env::temp_dir().join(format!("freeplay-zenoh-drive-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let log = |name: &str| Stdio::from(std::fs::File::create(dir.join(name)).unwrap());
    let domain = (20 + (std::process::id() + 53) % 150).to_string();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let ready = dir.join("ready");
    let _router = zenoh_peer(&py, &dir, "router", &["--router-only", "--endpoint", &endpoint, "--domain", &domain, "--surface", "wing", "--seconds", "90", "--ready-file", ready.to_str().unwrap()]);
    wait_ready(&ready, &dir.join("router.err"), "router");
    // Both find the router through rmw_zenoh's own override variable.
    let zenoh_env = |c: &mut Command| {
        c.env("RMW_IMPLEMENTATION", "rmw_zenoh_cpp").env("ROS_DOMAIN_ID", &domain).env("ZENOH_CONFIG_OVERRIDE", format!("connect/endpoints=[\"{endpoint}\"]"));
    };
    let mut drive = Command::new(env!("CARGO_BIN_EXE_freeplay"));
    drive.args(["drive", "--use-sim-time", "true", "--surface", "wing", "--profile", "hold:30:10,ramp:30:45:10,hold:45:3", "--command", "pulse:11.5:0.05:1"]).stdout(log("drive.out")).stderr(log("drive.err"));
    zenoh_env(&mut drive);
    let mut drive = Guard(drive.spawn().expect("the driver starts"));
    let config = dir.join("wing.toml");
    std::fs::write(&config, "[node]\nname = \"zenoh_sim\"\nlocal_samples = false\n[[fleet.surfaces]]\nname = \"wing\"\nstiffness = \"linear\"\n").unwrap();
    // 14 simulated seconds, 1.4 s of wall time: the first 10 at 30 m/s, as
    // long as Zenoh peers take to open their direct links (gossip through
    // the router; until then the driver's samples wait).
    let sim_s = 14.0;
    let mut node = Command::new(env!("CARGO_BIN_EXE_freeplay"));
    node.args(["run", "--config"]).arg(&config).args(["--real-time-factor", "10", "--start-on-input", "--duration", &sim_s.to_string(), "--record-dir"]).arg(dir.join("rec")).stdout(log("node.out")).stderr(log("node.err"));
    zenoh_env(&mut node);
    let mut node = Guard(node.spawn().expect("the node starts"));
    let status = wait_bounded(&mut node.0, Duration::from_secs(60), "the node");
    let node_err = std::fs::read_to_string(dir.join("node.err")).unwrap_or_default();
    assert!(status.success() && node_err.contains("middleware Zenoh"), "node: {node_err}");
    let status = wait_bounded(&mut drive.0, Duration::from_secs(30), "the driver");
    let drive_err = std::fs::read_to_string(dir.join("drive.err")).unwrap_or_default();
    assert!(status.success(), "driver: {drive_err}");
    assert!(drive_err.contains("middleware Zenoh") && drive_err.contains("following /clock (simulated time)"), "{drive_err}");

    let files: Vec<PathBuf> = std::fs::read_dir(dir.join("rec")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let rec = common::python_decode(&py, &files[0], &dir.join("mcap.json"));
    let states = rec["states"].as_array().unwrap();
    let at = |t: f64| states.iter().rfind(|s| s["sim_time_s"].as_f64().unwrap() <= t).map(|s| s["true_airspeed_m_s"].as_f64().unwrap());
    assert_eq!(at(0.9), Some(30.0), "the hold at 30 m/s");
    assert_eq!(at(13.9), Some(45.0), "45 m/s after the ramp");
    let mid: Vec<f64> = states.iter().filter(|s| (10.4..11.0).contains(&s["sim_time_s"].as_f64().unwrap())).map(|s| s["true_airspeed_m_s"].as_f64().unwrap()).collect();
    assert!(mid.iter().any(|&u| u > 33.0 && u < 42.0), "mid-ramp airspeeds in simulated time: {:?}", &mid[..mid.len().min(5)]);
    let rap: Vec<f64> = states.iter().filter(|s| s["commanded_deflection_rad"].as_f64().unwrap() != 0.0).map(|s| s["sim_time_s"].as_f64().unwrap()).collect();
    assert!(!rap.is_empty() && rap[0] >= 11.5 && rap[0] < 11.7, "the rap at 11.5 s of simulated time: {:?}", rap.first());
    let replay = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["replay", "--check"]).arg(&files[0]).output().unwrap();
    assert!(replay.status.success(), "{}", String::from_utf8_lossy(&replay.stdout));

    // And `replay --publish` plays it back over Zenoh: the same states, in
    // order, from a node of its own, to a peer behind another router.
    let endpoint2 = format!("tcp/127.0.0.1:{}", free_port());
    let ready2 = dir.join("listen");
    let listen_out = dir.join("listen.json");
    let mut listener = zenoh_peer(&py, &dir, "listen", &["--listen-only", "--endpoint", &endpoint2, "--domain", &domain, "--surface", "wing", "--seconds", "60", "--ready-file", ready2.to_str().unwrap(), "--out", listen_out.to_str().unwrap()]);
    wait_ready(&dir.join("listen.listening"), &dir.join("listen.err"), "listen");
    let play = Command::new(env!("CARGO_BIN_EXE_freeplay"))
        .args(["replay", "--publish", "--rate", "5"])
        .arg(&files[0])
        .env("RMW_IMPLEMENTATION", "rmw_zenoh_cpp")
        .env("ROS_DOMAIN_ID", &domain)
        .env("ZENOH_CONFIG_OVERRIDE", format!("connect/endpoints=[\"{endpoint2}\"]"))
        .output()
        .unwrap();
    assert!(play.status.success(), "replay --publish over Zenoh: {}", String::from_utf8_lossy(&play.stderr));
    let status = wait_bounded(&mut listener.0, Duration::from_secs(30), "the listener");
    assert!(status.success(), "listener: {}", std::fs::read_to_string(dir.join("listen.err")).unwrap_or_default());
    let l: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("listen.json")).unwrap()).unwrap();
    let played = l["states"].as_array().unwrap();
    assert!(played.len() * 10 >= states.len() * 9, "{} of {} recorded states played back", played.len(), states.len());
    assert!(played.windows(2).all(|w| w[1]["step"].as_u64() > w[0]["step"].as_u64()), "in order");
    let tokens: Vec<&str> = l["tokens"].as_array().unwrap().iter().map(|t| t.as_str().unwrap()).collect();
    assert!(tokens.iter().any(|t| t.contains("/MP/%/%/freeplay_replay/%wing%state/")), "the playback's own publisher token: {tokens:#?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn watch_flags_a_measured_oscillation_over_zenoh() {
    // A rig's Float64 signal over Zenoh (noise, two decays, then a
    // sustained oscillation); `freeplay watch` on Zenoh raises the flag on
    // the oscillation, not on the decays, and records what it saw.
    let py = python();
    let dir = std::env::temp_dir().join(format!("freeplay-zenoh-watch-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let log = |name: &str| Stdio::from(std::fs::File::create(dir.join(name)).unwrap());
    let domain = (20 + (std::process::id() + 71) % 150).to_string();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let ready = dir.join("ready");
    let _router = zenoh_peer(&py, &dir, "router", &["--router-only", "--endpoint", &endpoint, "--domain", &domain, "--surface", "rig", "--seconds", "60", "--ready-file", ready.to_str().unwrap()]);
    wait_ready(&ready, &dir.join("router.err"), "router");
    let watch = Command::new(env!("CARGO_BIN_EXE_freeplay"))
        .args(["watch", "--topic", "/rig/pitch", "--duration", "30", "--record-dir"])
        .arg(dir.join("watch"))
        .env("RMW_IMPLEMENTATION", "rmw_zenoh_cpp")
        .env("ROS_DOMAIN_ID", &domain)
        .env("ZENOH_CONFIG_OVERRIDE", format!("connect/endpoints=[\"{endpoint}\"]"))
        .stdout(log("watch.out"))
        .stderr(log("watch.err"))
        .spawn()
        .expect("watch starts");
    let mut watch = Guard(watch);
    // The signal comes from a client of the same router (routed at once).
    std::thread::sleep(Duration::from_millis(1500));
    let (hash, signal_out) = (freeplay::typehash::rihs01("std_msgs/msg/Float64").unwrap(), dir.join("signal.json"));
    let mut signal = zenoh_peer(&py, &dir, "signal", &["--signal", "/rig/pitch", "--float64-hash", &hash, "--no-router", "--endpoint", &endpoint, "--domain", &domain, "--surface", "rig", "--seconds", "40", "--out", signal_out.to_str().unwrap()]);
    let status = wait_bounded(&mut signal.0, Duration::from_secs(60), "the signal");
    assert!(status.success(), "signal: {}", std::fs::read_to_string(dir.join("signal.err")).unwrap_or_default());
    interrupt(&watch.0);
    let status = wait_bounded(&mut watch.0, Duration::from_secs(30), "watch, after SIGINT,");
    let err = std::fs::read_to_string(dir.join("watch.err")).unwrap_or_default();
    assert!(status.success() && err.contains("middleware Zenoh"), "watch: {err}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("signal.json")).unwrap()).unwrap();
    let files: Vec<PathBuf> = std::fs::read_dir(dir.join("watch")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let (messages, _) = freeplay::record::foreign::read_log(&files[0]).unwrap();
    let inputs = messages.iter().filter(|m| m.topic == "/rig/pitch").count();
    assert!(inputs as u64 >= report["samples"].as_u64().unwrap() * 9 / 10, "{inputs} samples recorded");
    let statuses: Vec<freeplay::msgs::FlutterStatus> = messages.iter().filter(|m| m.topic.ends_with("/flutter_status")).filter_map(|m| freeplay::record::decode(&m.data)).collect();
    let from = report["sustained_from_wall_ns"].as_i64().unwrap();
    let raised: Vec<i64> = statuses.iter().filter(|s| s.flag).map(|s| s.header.stamp.to_nanos()).collect();
    let first = *raised.first().unwrap_or_else(|| panic!("the flag never rose: {err}"));
    assert!(first >= from, "the flag rose {:.2} s before the oscillation, during the decays", (from - first) as f64 * 1e-9);
    let cycles = (first - from) as f64 / 0.2e9;
    // As over DDS: within 5 cycles, plus the hop (the watcher times a Float64 by arrival).
    assert!(cycles <= 5.5, "flag after {cycles:.2} cycles");
    assert!(statuses.last().unwrap().flag, "the flag stays up");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The parameter services and `/<surface>/reset` over Zenoh, called as
/// rmw_zenoh calls them (tests/interop/zenoh_param_client.py): found by
/// their `SS` tokens, queried under a hash freeplay never computed, each
/// reply matched to its call by the attachment's sequence number and gid.
/// The same calls and checks as tests/services.rs over DDS; then a request
/// that does not decode and one without an attachment are answered with
/// errors, and the node answers the next one. The run replays bit for bit.
#[test]
fn an_rmw_zenoh_client_reads_sets_and_resets_the_node() {
    let py = python();
    let dir = std::env::temp_dir().join(format!("freeplay-zenoh-services-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let log = |name: &str| Stdio::from(std::fs::File::create(dir.join(name)).unwrap());
    let domain = (20 + (std::process::id() + 53) % 150).to_string();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let (ready, out) = (dir.join("ready"), dir.join("client.json"));
    let client = Command::new(&py)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/zenoh_param_client.py"))
        .args(["--endpoint", &endpoint, "--domain", &domain, "--ready-file", ready.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .stdout(log("client.out"))
        .stderr(log("client.err"))
        .spawn()
        .expect("the client starts");
    let mut client = Guard(client);
    wait_ready(&ready, &dir.join("client.err"), "client");
    let config = dir.join("zenoh.toml");
    std::fs::write(&config, format!("[node]\nrmw = \"zenoh\"\nlocal_samples = false\nzenoh_connect = [\"{endpoint}\"]\n")).unwrap();
    let node_err = fly_until_peer_exits(&dir, &config, &domain, Selected::ByConfiguration, &mut client, "client", 90);
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();

    // The services' tokens, in rmw_zenoh's layout (entity kind SS).
    let tokens: Vec<&str> = r["tokens"].as_array().unwrap().iter().map(|t| t.as_str().unwrap()).collect();
    // Each with its type's hash: where a Jazzy build publishes the hash
    // (generated describe_parameters__description.c, trigger__struct.h),
    // that value, which a client's own type support computes; the others
    // as freeplay computes them.
    for (service, srv, hash) in [
        ("%freeplay%describe_parameters", "rcl_interfaces::srv::dds_::DescribeParameters_", "RIHS01_845b484d71eb0673dae682f2e3ba3c4851a65a3dcfb97bddd82c5b57e91e4cff".to_string()),
        ("%stabilator%reset", "std_srvs::srv::dds_::Trigger_", "RIHS01_eeff2cd6fa5ad9d27cdf4dec64818317839b62f212a91e6b5304b634b2062c5f".to_string()),
        ("%freeplay%set_parameters", "rcl_interfaces::srv::dds_::SetParameters_", freeplay::typehash::rihs01("rcl_interfaces/srv/SetParameters").unwrap()),
    ] {
        assert!(
            tokens.iter().any(|t| t.starts_with(&format!("@ros2_lv/{domain}/")) && t.split('/').nth(5) == Some("SS") && t.contains(&format!("/%/%/freeplay/{service}/{srv}/{hash}/"))),
            "{service}'s token: {tokens:#?}"
        );
    }
    common::check_parameter_session(&r);
    // /parameter_events over Zenoh, keyed by the hash a Jazzy build
    // publishes for rcl_interfaces/msg/ParameterEvent (its generated
    // parameter_event__description.c), which a Jazzy subscription asks for.
    assert_eq!(r["event_keys"], serde_json::json!([format!("{domain}/parameter_events/rcl_interfaces::msg::dds_::ParameterEvent_/RIHS01_043e627780fcad87a22d225bc2a037361dba713fca6a6b9f4b869a5aa0393204")]));
    // Its publisher's token: rclcpp's parameter-events QoS (keep last 1000).
    assert!(
        tokens.iter().any(|t| t.split('/').nth(5) == Some("MP") && t.ends_with("/%parameter_events/rcl_interfaces::msg::dds_::ParameterEvent_/RIHS01_043e627780fcad87a22d225bc2a037361dba713fca6a6b9f4b869a5aa0393204/::,1000:,:,:,,")),
        "/parameter_events' token: {tokens:#?}"
    );
    // The bad requests: each refused with the reason; the node answered on.
    assert!(r["malformed_error"].as_str().unwrap_or_default().contains("does not decode"), "{}", r["malformed_error"]);
    assert!(r["unattached_error"].as_str().unwrap_or_default().contains("attachment"), "{}", r["unattached_error"]);
    assert_eq!(r["get_last"], serde_json::json!([5]));
    assert!(node_err.contains("parameter stabilator.stiffness.delta_deg = 0.5"), "logged: {node_err}");

    let files: Vec<PathBuf> = std::fs::read_dir(dir.join("rec")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let replay = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["replay", "--check", "--json"]).arg(&files[0]).output().unwrap();
    let report: serde_json::Value = serde_json::from_slice(&replay.stdout).unwrap_or_default();
    assert!(replay.status.success(), "{}", String::from_utf8_lossy(&replay.stdout));
    assert_eq!((report["identical"].as_bool(), report["input_events"].as_u64()), (Some(true), Some(3)), "the reset and the two changes: {report}");
    std::fs::remove_dir_all(&dir).unwrap();
}
