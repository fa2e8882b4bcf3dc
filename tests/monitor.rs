//! The local zero-copy path (iceoryx2) and `freeplay monitor` (issue 7):
//! the snapshot has every surface; a second node with the same surfaces on
//! the same domain warns and runs on without local samples; nodes on two
//! domains with the same surface names both run, and each monitor sees its
//! own (issue 18); a node killed with SIGKILL leaves nothing that stops the next
//! one; the terminal UI, driven under tmux, shows the surfaces live, notices
//! one disappearing, and quits on `q`.
//! Each test uses surface names of its own (iceoryx2 services are
//! machine-wide and tests run in parallel). Bounded in time; every process
//! is ended by PID.

use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

struct Guard(Child);
impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// This test process's ROS domain (the node's and the monitor's).
fn domain() -> u32 {
    20 + (std::process::id() + 101) % 150
}

fn config(tag: &str, surfaces: &[&str]) -> PathBuf {
    config_at(tag, surfaces, 62.83185307179586)
}

fn config_at(tag: &str, surfaces: &[&str], airspeed_m_s: f64) -> PathBuf {
    let path = std::env::temp_dir().join(format!("freeplay-monitor-{tag}-{}.toml", std::process::id()));
    let mut text = format!("[fleet]\ninitial_airspeed_m_s = {airspeed_m_s:?}\n");
    for (i, s) in surfaces.iter().enumerate() {
        text += &format!("[[fleet.surfaces]]\nname = \"{s}\"\nstiffness = \"freeplay:{}\"\ntheta0_deg = 1.0\n", 0.3 + 0.7 * i as f64);
    }
    std::fs::write(&path, text).unwrap();
    path
}

fn node(config: &PathBuf, seconds: u32) -> Child {
    node_on(config, seconds, domain())
}

fn node_on(config: &PathBuf, seconds: u32, domain: u32) -> Child {
    Command::new(env!("CARGO_BIN_EXE_freeplay"))
        .args(["run", "--no-record", "--duration", &seconds.to_string(), "--config"])
        .arg(config)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the node starts")
}

fn snapshot() -> serde_json::Value {
    snapshot_with(&[])
}

/// `monitor --once --json` on this process's domain (from ROS_DOMAIN_ID, as
/// a user's shell would have it), with `extra` flags.
fn snapshot_with(extra: &[&str]) -> serde_json::Value {
    let out: Output =
        Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["monitor", "--once", "--json", "--wait", "5"]).args(extra).env("ROS_DOMAIN_ID", domain().to_string()).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn names_in(snapshot: &serde_json::Value) -> Vec<String> {
    snapshot["surfaces"].as_array().unwrap().iter().map(|s| s["name"].as_str().unwrap().to_string()).collect()
}

/// Waits until the snapshot has all of `names` (the node takes a moment to start).
fn wait_for(names: &[&str]) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let s = snapshot();
        let have = names_in(&s);
        if names.iter().all(|n| have.iter().any(|h| h == n)) {
            return s;
        }
        assert!(Instant::now() < deadline, "surfaces {names:?} did not appear: {have:?}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn snapshot_has_every_surface_with_its_state() {
    let cfg = config("snap", &["mon_snap_left", "mon_snap_right"]);
    let _node = Guard(node(&cfg, 30));
    let s = wait_for(&["mon_snap_left", "mon_snap_right"]);
    // Live: the steps move on. Counted, not timed: wait (bounded) until
    // both surfaces are 300 steps further.
    let step_of = |v: &serde_json::Value, name: &str| v["surfaces"].as_array().unwrap().iter().find(|x| x["name"] == name).and_then(|x| x["step"].as_u64()).unwrap_or(0);
    let deadline = Instant::now() + Duration::from_secs(30);
    let later = loop {
        let later = wait_for(&["mon_snap_left", "mon_snap_right"]);
        if ["mon_snap_left", "mon_snap_right"].iter().all(|n| step_of(&later, n) > step_of(&s, n) + 300) {
            break later;
        }
        assert!(Instant::now() < deadline, "the steps did not move on: {s} then {later}");
        std::thread::sleep(Duration::from_millis(200));
    };
    for name in ["mon_snap_left", "mon_snap_right"] {
        let pick = |v: &serde_json::Value| v["surfaces"].as_array().unwrap().iter().find(|x| x["name"] == name).unwrap().clone();
        let (a, b) = (pick(&s), pick(&later));
        for key in ["name", "step", "state", "flag", "pitch_rad", "plunge_m", "true_airspeed_m_s", "amplitude_rad", "frequency_hz", "flutter_margin"] {
            assert!(a.get(key).is_some(), "{key} in {a}");
        }
        assert!(["STABLE", "LCO", "IRREGULAR", "DIVERGENT"].contains(&a["state"].as_str().unwrap()));
        assert_eq!(a["true_airspeed_m_s"].as_f64().unwrap(), 62.83185307179586);
        assert!(a["pitch_rad"].as_f64().unwrap().is_finite());
        assert!((a["flutter_margin"].as_f64().unwrap() - 0.28).abs() < 0.01, "margin {a}");
        assert!(b["step"].as_u64().unwrap() > a["step"].as_u64().unwrap() + 300, "live: {} then {}", a["step"], b["step"]);
    }
    let _ = std::fs::remove_file(cfg);
}

#[test]
fn a_second_node_with_the_same_surfaces_on_the_domain_warns_and_runs_on() {
    let cfg = config("dup", &["mon_dup"]);
    let _first = Guard(node(&cfg, 30));
    wait_for(&["mon_dup"]);
    let second = node(&cfg, 3);
    let out = second.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the second node runs its 3 s: {err}");
    assert!(err.contains("surface mon_dup runs without local samples") && err.contains("already publishing surface `mon_dup` on ROS domain"), "{err}");
    // The first still owns the surface's samples.
    let s = snapshot();
    assert!(names_in(&s).contains(&"mon_dup".to_string()), "{s}");
    let _ = std::fs::remove_file(cfg);
}

#[test]
fn nodes_on_two_domains_with_the_same_surfaces_both_run_and_each_monitor_sees_its_own() {
    // Told apart by their airspeeds: 30 m/s on this process's domain, 62.8
    // on the next.
    let (a, b) = (domain(), domain() + 1);
    let cfg_a = config_at("dom-a", &["mon_dom"], 30.0);
    let cfg_b = config_at("dom-b", &["mon_dom"], 62.83185307179586);
    let mut first = Guard(node_on(&cfg_a, 30, a));
    let mut second = Guard(node_on(&cfg_b, 30, b));
    let airspeed_on = |domain: u32| {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let s = snapshot_with(&["--domain", &domain.to_string()]);
            if let Some(x) = s["surfaces"].as_array().unwrap().iter().find(|x| x["name"] == "mon_dom") {
                assert_eq!(s["surfaces"].as_array().unwrap().iter().filter(|x| x["name"] == "mon_dom").count(), 1, "{s}");
                return x["true_airspeed_m_s"].as_f64().unwrap();
            }
            assert!(Instant::now() < deadline, "no mon_dom on domain {domain}: {s}");
            std::thread::sleep(Duration::from_millis(200));
        }
    };
    assert_eq!(airspeed_on(a), 30.0, "domain {a} shows its own node");
    assert_eq!(airspeed_on(b), 62.83185307179586, "domain {b} shows its own node");
    // Both nodes still run (neither was refused), and --all-domains shows both.
    assert!(first.0.try_wait().unwrap().is_none() && second.0.try_wait().unwrap().is_none(), "both nodes run");
    let all = snapshot_with(&["--all-domains"]);
    let names = names_in(&all);
    for d in [a, b] {
        assert!(names.contains(&format!("{d}/mon_dom")), "{d}/mon_dom in {names:?}");
    }
    let _ = std::fs::remove_file(cfg_a);
    let _ = std::fs::remove_file(cfg_b);
}

#[test]
fn a_killed_node_leaves_nothing_in_the_way_of_the_next() {
    let cfg = config("kill", &["mon_kill"]);
    let mut first = Guard(node(&cfg, 30));
    wait_for(&["mon_kill"]);
    first.0.kill().unwrap(); // SIGKILL: no cleanup of its own
    first.0.wait().unwrap();
    let second = Guard(node(&cfg, 30));
    // The first node is dead, so a step count that moves between two
    // snapshots can only be the second node's: it started and publishes.
    let step = |s: &serde_json::Value| s["surfaces"].as_array().unwrap().iter().find(|x| x["name"] == "mon_kill").and_then(|x| x["step"].as_u64());
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut last = None;
    loop {
        let s = snapshot();
        let now = step(&s);
        if let (Some(a), Some(b)) = (last, now) {
            if b > a {
                break;
            }
        }
        last = now.or(last);
        assert!(Instant::now() < deadline, "the restarted node did not publish: {s}");
        std::thread::sleep(Duration::from_millis(200));
    }
    drop(second);
    let _ = std::fs::remove_file(cfg);
}

fn tmux(args: &[&str]) -> Output {
    Command::new("tmux").args(args).output().expect("tmux runs (launch-scripts/test.sh installs it)")
}

#[test]
fn the_terminal_ui_shows_surfaces_live_and_quits_on_q() {
    let cfg = config("tui", &["mon_tui_a", "mon_tui_b"]);
    let mut node_a = Guard(node(&cfg, 60));
    wait_for(&["mon_tui_a", "mon_tui_b"]);
    let session = format!("freeplay-test-{}", std::process::id());
    let command = format!("{} monitor --domain {}", env!("CARGO_BIN_EXE_freeplay"), domain());
    let started = tmux(&["new-session", "-d", "-s", &session, "-x", "180", "-y", "45", &command]);
    assert!(started.status.success(), "{}", String::from_utf8_lossy(&started.stderr));
    struct Session(String);
    impl Drop for Session {
        fn drop(&mut self) {
            let _ = Command::new("tmux").args(["kill-session", "-t", &self.0]).output();
        }
    }
    let _session = Session(session.clone());
    let capture = || String::from_utf8_lossy(&tmux(&["capture-pane", "-p", "-t", &session]).stdout).into_owned();
    let wait_screen = |what: &dyn Fn(&str) -> bool, label: &str| -> String {
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            let screen = capture();
            if what(&screen) {
                return screen;
            }
            assert!(Instant::now() < deadline, "{label}; the screen:\n{screen}");
            std::thread::sleep(Duration::from_millis(200));
        }
    };
    // Live: the step column moves. The first frames may not have filled the
    // row yet (no rate known), so wait for a row whose step parses.
    let step_of = |s: &str| s.lines().find(|l| l.contains("mon_tui_a") && l.contains("62.83")).and_then(|l| l.split_whitespace().rev().nth(1)?.parse::<u64>().ok());
    let screen = wait_screen(
        &|s: &str| s.contains("freeplay monitor") && s.contains("mon_tui_a") && s.contains("mon_tui_b") && s.contains("pitch") && step_of(s).is_some(),
        "the monitor shows both surfaces, with a step on the row",
    );
    assert!(["STABLE", "LCO", "IRREGULAR", "DIVERGENT"].iter().any(|st| screen.contains(st)), "{screen}");
    let first = step_of(&screen).expect("checked by the wait");
    wait_screen(&|s: &str| step_of(s).is_some_and(|k| k > first + 200), "the steps advance");
    // The node goes away: the monitor says so.
    node_a.0.kill().unwrap();
    node_a.0.wait().unwrap();
    wait_screen(&|s: &str| s.contains("mon_tui_a disappeared"), "the monitor notices the surface disappearing");
    // q quits (and tmux's session ends with the program).
    tmux(&["send-keys", "-t", &session, "q"]);
    let deadline = Instant::now() + Duration::from_secs(5);
    while tmux(&["has-session", "-t", &session]).status.success() {
        assert!(Instant::now() < deadline, "the monitor did not quit on q");
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = std::fs::remove_file(cfg);
}
