//! The live view, from outside: an independent Foxglove WebSocket client
//! (tests/interop/view_client.py, written from the protocol's
//! specification), Debian's headless Chromium on the node's page
//! (tests/interop/browser_view.py), a slow client, and `replay --view`.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{interrupt, python, wait_bounded, Guard};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("freeplay-view-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn log(dir: &Path, name: &str) -> Stdio {
    Stdio::from(std::fs::File::create(dir.join(name)).unwrap())
}

/// Waits for the line naming the view's address in a child's stderr log.
fn view_addr(child: &mut Child, stderr_log: &Path) -> String {
    let start = Instant::now();
    loop {
        let text = std::fs::read_to_string(stderr_log).unwrap_or_default();
        if let Some(rest) = text.split("on http://").nth(1) {
            return rest.split('/').next().unwrap().to_string();
        }
        assert!(child.try_wait().unwrap().is_none(), "exited before its view started: {text}");
        assert!(start.elapsed() < Duration::from_secs(30), "no view address: {text}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The node with its view on a free port (record with `--record-dir`).
fn node(dir: &Path, extra: &[&str]) -> (Guard, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_freeplay"))
        .args(["run", "--view-listen", "127.0.0.1:0"])
        .args(extra)
        .env("ROS_DOMAIN_ID", (30 + std::process::id() % 150).to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .stdout(log(dir, "node.out"))
        .stderr(log(dir, "node.err"))
        .spawn()
        .expect("the node starts");
    let addr = view_addr(&mut child, &dir.join("node.err"));
    (Guard(child), addr)
}

fn run_py(dir: &Path, script: &str, args: &[&str], limit: Duration) -> serde_json::Value {
    let mut child = Command::new(python())
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop").join(script))
        .args(args)
        .arg("--out")
        .arg(dir.join("report.json"))
        .stdout(log(dir, "py.out"))
        .stderr(log(dir, "py.err"))
        .spawn()
        .expect("the Python peer starts");
    let status = wait_bounded(&mut child, limit, script);
    assert!(status.success(), "{script} failed: {}", std::fs::read_to_string(dir.join("py.err")).unwrap_or_default());
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

fn stop(mut node: Guard, dir: &Path) -> (String, serde_json::Value) {
    interrupt(&node.0);
    let status = wait_bounded(&mut node.0, Duration::from_secs(30), "the node, after SIGINT,");
    let err = std::fs::read_to_string(dir.join("node.err")).unwrap_or_default();
    assert!(status.success(), "the node stops cleanly: {err}");
    let summary = std::fs::read_to_string(dir.join("summary.json")).map(|s| serde_json::from_str(&s).unwrap()).unwrap_or_default();
    (err, summary)
}

fn recording(dir: &Path) -> PathBuf {
    let files: Vec<PathBuf> = std::fs::read_dir(dir.join("rec")).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "mcap")).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    files[0].clone()
}

#[test]
fn an_independent_foxglove_client_reads_flies_sets_and_resets_the_node_and_the_run_replays() {
    let dir = scratch("session");
    let rec = dir.join("rec");
    let (node, addr) = node(&dir, &["--duration", "60", "--record-dir", rec.to_str().unwrap()]);
    let r = run_py(&dir, "view_client.py", &["session", &format!("ws://{addr}")], Duration::from_secs(90));
    let (err, _) = stop(node, &dir);

    // The handshake and what the server says it is.
    assert_eq!(r["subprotocol"], "foxglove.sdk.v1");
    let caps: Vec<&str> = r["server_info"]["capabilities"].as_array().unwrap().iter().map(|c| c.as_str().unwrap()).collect();
    for c in ["clientPublish", "parameters", "parametersSubscribe", "services"] {
        assert!(caps.contains(&c), "{c} in {caps:?}");
    }
    assert_eq!(r["server_info"]["supportedEncodings"], serde_json::json!(["cdr", "json"]));
    // Every topic the node publishes, with its ros2msg schema.
    let topics: Vec<&str> = r["channels"].as_array().unwrap().iter().map(|c| c["topic"].as_str().unwrap()).collect();
    assert_eq!(topics, ["/diagnostics", "/stabilator/state", "/stabilator/flutter_status", "/stabilator/lco_flag"]);
    for c in r["channels"].as_array().unwrap() {
        assert_eq!((c["encoding"].as_str(), c["schemaEncoding"].as_str()), (Some("cdr"), Some("ros2msg")), "{c}");
        assert!(c["schema_len"].as_u64().unwrap() > 0, "{c}");
    }
    // Decoded by mcap-ros2-support from those schemas: states at the view's
    // 30 Hz, statuses and flags at the node's 10 Hz.
    let states = r["states_in_2s"].as_u64().unwrap();
    assert!((45..=75).contains(&states), "states in 2 s: {states}");
    assert!(r["statuses_in_2s"].as_u64().unwrap() >= 15 && r["flags_in_2s"].as_u64().unwrap() >= 15, "{r}");
    assert_eq!(r["first_state"]["true_airspeed_m_s"], 30.0, "the default surface starts at 30 m/s");
    assert_eq!(r["status_state"], 0, "STABLE");

    // Client publish: taken, flown and validated as a DDS input is.
    assert_eq!(r["airspeed_42_taken"], true, "{r}");
    assert_eq!((r["rejected_before"][0].as_str(), r["inputs_rejected"][0].as_str(), r["rejected_not_finite"][0].as_str()), (Some("0"), Some("1"), Some("1")), "the NaN is refused and counted: {r}");
    assert_eq!(r["airspeeds_after_nan"], serde_json::json!([42.0]), "the node flies on at 42 m/s");
    assert_eq!(r["any_nan_state"], false);
    assert_eq!(r["airspeed_44_json_taken"], true, "JSON is taken too");
    assert!(r["not_an_input_warning"].as_array().unwrap().len() == 1, "advertising a topic the node does not take is answered: {r}");
    assert!(err.contains("input refused"), "logged: {err}");
    assert_eq!(r["view_keys"], serde_json::json!(["view_clients", "view_events_dropped", "view_inputs_dropped", "view_offer_drops", "view_states_skipped"]));

    // Parameters through the same checks as the ROS 2 services.
    let params = r["parameters"].as_object().unwrap();
    assert_eq!(params.len(), 6 + 4 + 22 + 4 + 1, "every parameter: {params:?}");
    assert_eq!(params["status_rate_hz"], 10.0);
    assert_eq!(r["set_state_decimation"], serde_json::json!({"state_decimation": 2}));
    assert_eq!(r["set_bad_status_rate"], serde_json::json!({"status_rate_hz": 10.0}), "a refused set changes nothing");
    assert!(r["refusals"][0].as_str().unwrap().contains("status_rate_hz"), "{r}");
    assert!(r["parameter_update"].as_array().unwrap().iter().any(|u| u[0]["name"] == "state_decimation" && u[0]["value"] == 2), "the subscribed update: {r}");
    // The reset service.
    assert_eq!(r["reset_response"]["success"], true, "{r}");
    assert_eq!(r["reset_response"]["call"], 7);

    // Recorded as inputs: the run replays bit for bit, with the view's
    // airspeeds, the reset and the parameter in its input events.
    let file = recording(&dir);
    let replay = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["replay", "--check", "--json"]).arg(&file).output().unwrap();
    let report: serde_json::Value = serde_json::from_slice(&replay.stdout).unwrap_or_default();
    assert!(replay.status.success(), "{}", String::from_utf8_lossy(&replay.stdout));
    assert_eq!(report["identical"], true, "{report}");
    let rec = freeplay::record::replay::Recording::open(&[file]).unwrap();
    let mut airspeeds = Vec::new();
    let mut events = Vec::new();
    rec.for_each_message(|m| {
        match &*m.topic {
            "/air_data/airspeed" => airspeeds.push(freeplay::record::decode::<freeplay::msgs::Airspeed>(&m.data).unwrap().true_airspeed_m_s),
            "/freeplay/input_events" => events.push(freeplay::record::decode_input_event(&m.data).unwrap()),
            _ => {}
        }
        true
    })
    .unwrap();
    assert_eq!(airspeeds.len(), 3, "{airspeeds:?}");
    assert_eq!((airspeeds[0], airspeeds[1].is_nan(), airspeeds[2]), (42.0, true, 44.0), "recorded as received, the NaN too");
    let kinds: Vec<u8> = events.iter().map(|e| e.kind).collect();
    assert_eq!(kinds, [0, 0, 3, 2], "air data 42 and 44, the parameter, the reset: {events:?}");
}

#[test]
fn the_page_in_headless_chromium_shows_the_surfaces_live_and_its_last_pitch_is_the_recordings() {
    let chromium = ["/usr/bin/chromium", "/usr/bin/chromium-browser"].into_iter().find(|p| Path::new(p).exists()).expect("Debian's chromium (launch-scripts/test.sh installs it)");
    let dir = scratch("browser");
    let rec = dir.join("rec");
    let (node, addr) = node(&dir, &["--duration", "60", "--record-dir", rec.to_str().unwrap()]);
    let artifacts = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("view-artifacts");
    std::fs::create_dir_all(&artifacts).unwrap();
    let shot = artifacts.join("page.png");
    let r = run_py(&dir, "browser_view.py", &[&format!("http://{addr}/"), "--chromium", chromium, "--screenshot", shot.to_str().unwrap()], Duration::from_secs(90));
    let _ = stop(node, &dir);
    eprintln!("the page's screenshot: {}", shot.display());
    assert!(std::fs::metadata(&shot).unwrap().len() > 10_000, "a screenshot of a drawn page");
    let (first, second) = (&r["first"], &r["second"]);
    assert_eq!(first["connected"], "true", "{r}");
    assert_eq!(second["rows"], serde_json::json!(["stabilator"]));
    let panel = &second["panels"][0];
    assert_eq!(panel["surface"], "stabilator");
    let (n1, n2) = (first["samples"].as_u64().unwrap(), second["samples"].as_u64().unwrap());
    assert!(n1 >= 10 && n2 >= n1 + 15, "a growing sample count, a second apart at 30 Hz: {n1} then {n2}");
    assert_eq!(panel["state"], "STABLE");
    for field in ["amplitude", "frequency", "damping", "flutter margin", "airspeed", "30.0 m/s"] {
        assert!(panel["text"].as_str().unwrap().contains(field), "{field} shown: {}", panel["text"]);
    }
    // The last pitch the page shows is the recording's at that step, to the bit
    // (JavaScript prints the shortest string that reads back the same double).
    let step = panel["last_step"].as_u64().unwrap();
    let shown: f64 = panel["last_pitch_rad"].as_str().unwrap().parse().unwrap();
    let rec = freeplay::record::replay::Recording::open(&[recording(&dir)]).unwrap();
    let mut recorded = None;
    rec.for_each_message(|m| {
        if &*m.topic == "/stabilator/state" {
            let s = freeplay::record::replay::fields::decode_state(&m.data).unwrap();
            if s.step == step {
                recorded = Some(s.pitch_rad);
                return false;
            }
        }
        true
    })
    .unwrap();
    assert_eq!(recorded, Some(shown), "step {step}");
}

#[test]
fn a_slow_client_loses_only_states_and_does_not_slow_the_node() {
    // States at 500 Hz (75 kB/s) fill the client's socket within a second;
    // it reads 150 messages a second, more than the 20 of statuses and flags.
    let config = "[view]\nstate_rate_hz = 500.0\n";
    // Two nodes side by side, so that both meet the same load from the rest
    // of the suite: one with the slow client, one without.
    let start = |name: &str| {
        let dir = scratch(name);
        std::fs::write(dir.join("view.toml"), config).unwrap();
        let summary = dir.join("summary.json");
        let (node, addr) = node(&dir, &["--duration", "12", "--config", dir.join("view.toml").to_str().unwrap(), "--summary-json", summary.to_str().unwrap(), "--no-record"]);
        (dir, node, addr)
    };
    let finish = |mut node: Guard, dir: &Path| -> serde_json::Value {
        assert!(wait_bounded(&mut node.0, Duration::from_secs(60), "the node").success());
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
    };
    let (alone_dir, alone_node, _) = start("alone");
    let (slow_dir, slow_node, addr) = start("slow");
    let r = run_py(&slow_dir, "view_client.py", &["slow", &format!("ws://{addr}"), "--seconds", "9", "--read-hz", "150"], Duration::from_secs(60));
    let (alone, slow) = (finish(alone_node, &alone_dir), finish(slow_node, &slow_dir));
    eprintln!("alone: overruns {}, period p99 {} µs, busy p99 {} µs; with a slow client: {}, {} µs, {} µs", alone["overruns"], alone["period_p99_us"], alone["busy_p99_us"], slow["overruns"], slow["period_p99_us"], slow["busy_p99_us"]);
    // The node never waited for the client: no added overruns.
    // (A margin for a shared 2-CPU host; BENCHMARKS.md has the measurement.)
    let (o_alone, o_slow) = (alone["overruns"].as_u64().unwrap(), slow["overruns"].as_u64().unwrap());
    assert!(o_slow <= 2 * o_alone + 10, "overruns alone {o_alone}, with the slow client {o_slow}");
    let (p_alone, p_slow) = (alone["period_p99_us"].as_u64().unwrap(), slow["period_p99_us"].as_u64().unwrap());
    assert!(p_slow <= p_alone + 100, "step period p99 alone {p_alone} µs, with the slow client {p_slow} µs");
    let d = &r["last_diagnostics"];
    let skipped: u64 = d["view_states_skipped"].as_str().unwrap().parse().unwrap();
    let states = r["received"]["/stabilator/state"].as_u64().unwrap_or(0);
    assert!(skipped > 1000, "a slow client's states are skipped and counted: {skipped} (it got {states})");
    assert_eq!(d["view_events_dropped"], "0", "no status, flag or diagnostics lost");
    // Every status arrived: none more than 100 steps apart (10 Hz of a
    // 1 kHz run, and on change).
    let steps: Vec<u64> = r["status_steps"]["/stabilator/flutter_status"].as_array().unwrap().iter().map(|s| s.as_u64().unwrap()).collect();
    // Its own buffers (websockets', the socket's) hold a second or two of
    // what was sent; the rest of the 9 s came through.
    assert!(steps.len() >= 60, "{steps:?}");
    for w in steps.windows(2).skip(1) {
        assert!(w[1] - w[0] <= 100, "a status missing between steps {} and {}", w[0], w[1]);
    }
}

#[test]
fn replay_view_serves_a_recording_with_pause_and_speed() {
    let dir = scratch("replay");
    let file = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("recordings/freeplay-ramp.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["replay", "--view", "--view-listen", "127.0.0.1:0"]).arg(&file).stdout(log(&dir, "replay.out")).stderr(log(&dir, "replay.err")).spawn().unwrap();
    let addr = view_addr(&mut child, &dir.join("replay.err"));
    let child = Guard(child);
    let r = run_py(&dir, "view_client.py", &["replay", &format!("ws://{addr}")], Duration::from_secs(60));
    interrupt(&child.0);
    let mut child = child;
    assert!(wait_bounded(&mut child.0, Duration::from_secs(20), "replay --view").success());
    assert_eq!(r["server_info"]["metadata"]["mode"], "replay");
    assert!(r["server_info"]["capabilities"].as_array().unwrap().iter().any(|c| c == "time"), "{r}");
    assert!(r["states_playing"].as_u64().unwrap() > 20, "{r}");
    assert!(r["time_messages"].as_u64().unwrap() > 5, "{r}");
    assert_eq!(r["pause_reply"]["playback.paused"], true);
    assert_eq!(r["states_while_paused"], 0, "{r}");
    let speed = r["run_s_per_wall_s_at_speed_4"].as_f64().unwrap();
    assert!((2.5..=5.0).contains(&speed), "about 4 s of the run a second: {speed}");
}

#[test]
fn the_foxglove_layout_plots_topics_and_fields_the_default_node_publishes() {
    let text = std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("launch-scripts/foxglove-layout.json")).unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).unwrap();
    let config = freeplay::config::Config::default();
    let table = config.node.topics(&config.fleet.surface_names());
    let mut paths = Vec::new();
    fn walk(v: &serde_json::Value, out: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, v) in m {
                    match (k.as_str(), v.as_str()) {
                        ("value" | "path" | "topicPath", Some(p)) if p.starts_with('/') => out.push(p.to_string()),
                        _ => walk(v, out),
                    }
                }
            }
            serde_json::Value::Array(a) => a.iter().for_each(|v| walk(v, out)),
            _ => {}
        }
    }
    walk(&layout["configById"], &mut paths);
    assert!(paths.len() >= 6, "{paths:?}");
    for p in paths {
        let (topic, field) = p.split_once('.').unwrap_or((&p, ""));
        let spec = table.specs().iter().find(|s| s.topic == topic).unwrap_or_else(|| panic!("{topic} is not a topic of the default node"));
        if !field.is_empty() {
            let schema = freeplay::msgs::schema_text(spec.type_name).unwrap();
            assert!(schema.lines().any(|l| l.split_whitespace().nth(1) == Some(field)), "{field} is not a field of {}", spec.type_name);
        }
    }
}

#[test]
fn the_page_lists_a_fleet_and_draws_each_surface_of_a_served_recording() {
    let chromium = ["/usr/bin/chromium", "/usr/bin/chromium-browser"].into_iter().find(|p| Path::new(p).exists()).expect("Debian's chromium (launch-scripts/test.sh installs it)");
    let dir = scratch("fleet");
    let file = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("recordings/two-surfaces.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["replay", "--view", "--view-listen", "127.0.0.1:0"]).arg(&file).stdout(log(&dir, "replay.out")).stderr(log(&dir, "replay.err")).spawn().unwrap();
    let addr = view_addr(&mut child, &dir.join("replay.err"));
    let mut child = Guard(child);
    let shot = dir.join("fleet.png");
    let r = run_py(&dir, "browser_view.py", &[&format!("http://{addr}/"), "--chromium", chromium, "--screenshot", shot.to_str().unwrap(), "--wait-samples", "20"], Duration::from_secs(90));
    interrupt(&child.0);
    assert!(wait_bounded(&mut child.0, Duration::from_secs(20), "replay --view").success());
    let rec = freeplay::record::replay::Recording::open(&[file]).unwrap();
    let names = rec.config.fleet.surface_names();
    assert_eq!(names.len(), 2);
    let second = &r["second"];
    assert_eq!(second["rows"], serde_json::json!(names), "the fleet table lists every surface: {second}");
    let panels: Vec<&str> = second["panels"].as_array().unwrap().iter().map(|p| p["surface"].as_str().unwrap()).collect();
    assert_eq!(panels, names, "a panel each");
    for p in second["panels"].as_array().unwrap() {
        assert!(p["samples"].as_u64().unwrap() > 5, "{p}");
    }
    assert!(second["title"].as_str().unwrap().contains("two-surfaces"), "{second}");
}
