//! Recording and replay (issue 4): every committed recording replays bit for
//! bit; a tampered one fails naming the topic, step and field; a foreign file
//! is refused with exit code 2; a node killed with SIGKILL leaves a file the
//! independent Python reader (PyPI `mcap` + `mcap-ros2-support`) and
//! `replay --check` read up to about the last second.
//! Bounded in time; every process is ended by PID.

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use byteorder::LittleEndian;
use freeplay::msgs::{AeroelasticState, FlutterStatus};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn python() -> PathBuf {
    std::env::var_os("FREEPLAY_PYTHON").map(PathBuf::from).unwrap_or_else(|| root().join(".venv/bin/python"))
}

/// The test Python, after checking it imports `modules` (e.g. "cyclonedds, mcap_ros2").
fn python_with(modules: &str) -> PathBuf {
    let py = python();
    assert!(
        Command::new(&py).args(["-c", &format!("import {modules}")]).output().is_ok_and(|o| o.status.success()),
        "needs {} able to import {modules} (run launch-scripts/test.sh, or set FREEPLAY_PYTHON)",
        py.display()
    );
    py
}

fn freeplay(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_freeplay")).args(args).output().expect("freeplay runs")
}

fn json(output: &Output) -> serde_json::Value {
    serde_json::from_slice(&output.stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&output.stdout)))
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("freeplay-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn committed() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(root().join("recordings"))
        .expect("recordings/ exists")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    files
}

#[test]
fn every_committed_recording_replays_bit_for_bit() {
    let files = committed();
    let names: Vec<String> = files.iter().map(|f| f.file_stem().unwrap().to_string_lossy().into_owned()).collect();
    for expected in ["linear-flutter", "cubic-v1.3", "cubic-v1.0", "freeplay-ramp", "two-surfaces"] {
        assert!(names.iter().any(|n| n == expected), "recordings/{expected}.mcap is committed (have {names:?})");
    }
    for file in &files {
        let out = freeplay(&["replay", "--check", "--json", file.to_str().unwrap()]);
        let report = json(&out);
        assert!(out.status.success(), "{}: {report}", file.display());
        assert_eq!(report["identical"], true);
        assert!(report["truncated"].is_null(), "{}: committed files are complete", file.display());
        assert!(report["messages_compared"].as_u64().unwrap() > 10_000, "{}: {report}", file.display());
        assert!(report["steps"].as_u64().unwrap() >= 14_000);
    }
    // The committed ones stay small (a demo's own recordings may sit beside them, git-ignored).
    for expected in ["linear-flutter", "cubic-v1.3", "cubic-v1.0", "freeplay-ramp", "two-surfaces"] {
        let size = std::fs::metadata(root().join(format!("recordings/{expected}.mcap"))).unwrap().len();
        assert!(size < 5_000_000, "{expected}: {size} bytes is more than a few MB");
    }
}

#[test]
fn committed_recordings_show_what_they_are_named_for() {
    // The classifications the recordings were made to show, read back through
    // the same replay path (the last flutter status of each surface).
    let last_status = |name: &str, surface: &str| -> (u8, bool, u32) {
        let bytes = std::fs::read(root().join(format!("recordings/{name}.mcap"))).unwrap();
        let mut last = None;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            if m.channel.topic == format!("/{surface}/flutter_status") {
                let (s, _): (FlutterStatus, usize) = cdr_encoding::from_bytes::<FlutterStatus, LittleEndian>(&m.data[4..]).unwrap();
                last = Some((s.state, s.flag, s.period));
            }
        }
        last.unwrap()
    };
    assert_eq!(last_status("cubic-v1.3", "stabilator"), (1, true, 1), "period-1 LCO at V = 1.3");
    assert_eq!(last_status("cubic-v1.0", "stabilator").0, 0, "rest at V = 1.0");
    assert!(last_status("freeplay-ramp", "stabilator").1, "the flag is up at V = 2.6");
}

/// Copies `from` to `to` through the mcap crate, letting `edit` change any
/// message payload (topic, payload) → new payload.
fn rewrite(from: &Path, to: &Path, mut edit: impl FnMut(&str, &[u8]) -> Option<Vec<u8>>) {
    let bytes = std::fs::read(from).unwrap();
    let mut writer = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(mcap::Compression::Zstd))
        .create(std::io::BufWriter::new(std::fs::File::create(to).unwrap()))
        .unwrap();
    for record in mcap::read::LinearReader::new(&bytes).unwrap() {
        if let mcap::records::Record::Metadata(m) = record.unwrap() {
            writer.write_metadata(&m).unwrap();
        }
    }
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let mut m = m.unwrap();
        if let Some(new) = edit(&m.channel.topic, &m.data) {
            if new.is_empty() {
                continue; // deleted
            }
            m.data = Cow::Owned(new);
        }
        writer.write(&m).unwrap();
    }
    writer.finish().unwrap();
}

fn reencode<T: serde::Serialize>(message: &T) -> Vec<u8> {
    let mut out = vec![0, 1, 0, 0];
    out.extend(cdr_encoding::to_vec::<T, LittleEndian>(message).unwrap());
    out
}

#[test]
fn a_tampered_recording_fails_naming_topic_step_and_field() {
    let dir = temp_dir("tamper");
    let source = root().join("recordings/cubic-v1.3.mcap");

    // An untouched copy through the same rewriter still passes (the rewrite
    // itself changes nothing that matters).
    let copy = dir.join("copy.mcap");
    rewrite(&source, &copy, |_, _| None);
    assert!(freeplay(&["replay", "--check", copy.to_str().unwrap()]).status.success());

    // One pitch, one ulp off, at step 4321.
    let state = dir.join("state.mcap");
    rewrite(&source, &state, |topic, data| {
        if topic != "/stabilator/state" {
            return None;
        }
        let (mut s, _): (AeroelasticState, usize) = cdr_encoding::from_bytes::<AeroelasticState, LittleEndian>(&data[4..]).unwrap();
        (s.step == 4321).then(|| {
            s.pitch_rad = f64::from_bits(s.pitch_rad.to_bits() + 1);
            reencode(&s)
        })
    });
    let out = freeplay(&["replay", "--check", "--json", state.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1), "a difference exits 1");
    let m = &json(&out)["first_mismatch"];
    assert_eq!(m["topic"], "/stabilator/state");
    assert_eq!(m["step"], 4321);
    assert_eq!(m["field"], "pitch_rad");
    let human = freeplay(&["replay", "--check", state.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&human.stdout);
    assert!(text.contains("/stabilator/state step 4321, field pitch_rad"), "{text}");

    // A flutter status whose amplitude was changed.
    let status = dir.join("status.mcap");
    let mut target = None;
    rewrite(&source, &status, |topic, data| {
        if topic != "/stabilator/flutter_status" {
            return None;
        }
        let (mut s, _): (FlutterStatus, usize) = cdr_encoding::from_bytes::<FlutterStatus, LittleEndian>(&data[4..]).unwrap();
        (s.step > 6000 && target.is_none()).then(|| {
            target = Some(s.step);
            s.amplitude_rad *= 1.001;
            reencode(&s)
        })
    });
    let m = json(&freeplay(&["replay", "--check", "--json", status.to_str().unwrap()]))["first_mismatch"].clone();
    assert_eq!(m["topic"], "/stabilator/flutter_status");
    assert_eq!(m["step"].as_u64(), target);
    assert_eq!(m["field"], "amplitude_rad");

    // A state whose step field was changed.
    let restepped = dir.join("restepped.mcap");
    rewrite(&source, &restepped, |topic, data| {
        let (mut s, _): (AeroelasticState, usize) = cdr_encoding::from_bytes::<AeroelasticState, LittleEndian>(data.get(4..)?).ok().filter(|_| topic == "/stabilator/state")?;
        (s.step == 777).then(|| {
            s.step += 1;
            reencode(&s)
        })
    });
    let m = json(&freeplay(&["replay", "--check", "--json", restepped.to_str().unwrap()]))["first_mismatch"].clone();
    assert_eq!((m["topic"].as_str(), m["step"].as_u64(), m["field"].as_str()), (Some("/stabilator/state"), Some(777), Some("step")));

    // A state deleted: named as missing.
    let gap = dir.join("gap.mcap");
    rewrite(&source, &gap, |topic, data| {
        let (s, _): (AeroelasticState, usize) = cdr_encoding::from_bytes::<AeroelasticState, LittleEndian>(data.get(4..)?).ok().filter(|_| topic == "/stabilator/state")?;
        (s.step == 9000).then(Vec::new)
    });
    let m = json(&freeplay(&["replay", "--check", "--json", gap.to_str().unwrap()]))["first_mismatch"].clone();
    assert_eq!((m["topic"].as_str(), m["step"].as_u64(), m["field"].as_str()), (Some("/stabilator/state"), Some(9000), Some("message")));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn foreign_and_unreadable_files_exit_2_with_the_reason() {
    let dir = temp_dir("foreign");
    let text = dir.join("notes.mcap");
    std::fs::write(&text, "not an mcap file").unwrap();
    let out = freeplay(&["replay", "--check", text.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no MCAP magic"));

    // A valid MCAP without freeplay's metadata.
    let plain = dir.join("plain.mcap");
    let mut w = mcap::WriteOptions::new().profile("ros2").create(std::io::BufWriter::new(std::fs::File::create(&plain).unwrap())).unwrap();
    w.finish().unwrap();
    drop(w);
    let out = freeplay(&["replay", "--check", plain.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a freeplay recording"), "{}", String::from_utf8_lossy(&out.stderr));

    let missing = dir.join("missing.mcap");
    let out = freeplay(&["replay", "--check", missing.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn summary_lists_channels_surfaces_and_configuration() {
    let file = root().join("recordings/two-surfaces.mcap");
    let s = json(&freeplay(&["replay", "--summary", "--json", file.to_str().unwrap()]));
    assert_eq!(s["surfaces"], serde_json::json!(["left", "right"]));
    let topics: Vec<&str> = s["channels"].as_array().unwrap().iter().map(|c| c["topic"].as_str().unwrap()).collect();
    for t in ["/left/state", "/right/state", "/left/flutter_status", "/right/lco_flag", "/diagnostics", "/freeplay/input_events", "/left/command", "/air_data/airspeed"] {
        assert!(topics.contains(&t), "{t} in {topics:?}");
    }
    assert!(s["duration_s"].as_f64().unwrap() > 13.0);
    // Recorded 10 times faster than real time (make-recordings.sh): the
    // duration is the run's simulated time, the host's is the log's span.
    assert_eq!(s["time"], "simulated");
    assert!(s["log_duration_s"].as_f64().unwrap() < 0.5 * s["duration_s"].as_f64().unwrap(), "{s}");
    assert!(s["metadata"]["config"].as_str().unwrap().contains("name = \"right\""));
    let human = freeplay(&["replay", "--summary", file.to_str().unwrap()]);
    assert!(human.status.success());
    assert!(String::from_utf8_lossy(&human.stdout).contains("/right/state"));
}

/// Ends a child by PID on drop.
struct Guard(Child);
impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The default node recording into `dir`, on a domain of this test process
/// (`salt` keeps the tests' domains apart).
fn recording_node(dir: &Path, salt: u32) -> Guard {
    let node = Command::new(env!("CARGO_BIN_EXE_freeplay"))
        .args(["run", "--record-dir"])
        .arg(dir)
        .env("ROS_DOMAIN_ID", (20 + (std::process::id() + salt) % 150).to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    Guard(node)
}

/// The recording a node is writing in `dir`, once there is one.
fn recording_in(dir: &Path) -> Option<PathBuf> {
    std::fs::read_dir(dir).unwrap().flatten().map(|e| e.path()).find(|p| p.extension().is_some_and(|e| e == "mcap"))
}

/// Counts steps, not seconds: waits (at most 120 s, for a loaded machine)
/// until the recording in `dir`, read as a crash would leave it, holds
/// `steps` steps; returns how many it holds.
fn wait_for_steps(dir: &Path, steps: u64) -> u64 {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        assert!(Instant::now() < deadline, "the node did not record {steps} steps in 120 s");
        std::thread::sleep(Duration::from_millis(200));
        let Some(file) = recording_in(dir) else { continue };
        let out = freeplay(&["replay", "--summary", "--json", file.to_str().unwrap()]);
        let seen = serde_json::from_slice::<serde_json::Value>(&out.stdout).ok().and_then(|s| s["steps"].as_u64()).unwrap_or(0);
        if seen >= steps {
            return seen;
        }
    }
}

#[test]
fn sigkill_loses_at_most_about_the_last_second() {
    let py = python_with("mcap_ros2");
    let dir = temp_dir("sigkill");
    let mut node = recording_node(&dir, 77);
    let seen_steps = wait_for_steps(&dir, 3000);
    let killed_ns = SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_nanos() as u64;
    node.0.kill().unwrap(); // SIGKILL
    node.0.wait().unwrap();
    let files: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "mcap")).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let file = &files[0];

    let report_path = dir.join("recover.json");
    let started = Instant::now();
    let status = Command::new(&py)
        .arg(root().join("tests/interop/mcap_reader.py"))
        .args(["recover", file.to_str().unwrap(), "--out", report_path.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(status.success() && started.elapsed() < Duration::from_secs(60));
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report_path).unwrap()).unwrap();
    let states = report["states"].as_array().unwrap();
    assert!(states.len() as u64 >= seen_steps, "recovered {} states, {seen_steps} were readable before the kill", states.len());
    let last = states.iter().map(|s| s["publish_time"].as_u64().unwrap()).max().unwrap();
    let lost_s = (killed_ns - last) as f64 * 1e-9;
    assert!(lost_s < 1.5, "the last recovered state is {lost_s:.3} s before the kill");
    let steps: Vec<u64> = states.iter().map(|s| s["step"].as_u64().unwrap()).collect();
    assert!(steps.windows(2).all(|w| w[1] == w[0] + 1), "no gap before the cut");

    // replay --check reads it up to the cut, and says so.
    let out = freeplay(&["replay", "--check", "--json", file.to_str().unwrap()]);
    let check = json(&out);
    assert!(out.status.success(), "{check}");
    assert!(check["truncated"].as_str().unwrap().contains("without its footer"));
    assert!(check["steps"].as_u64().unwrap() as usize >= states.len() - 1);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn replay_publish_plays_the_recorded_states_over_dds() {
    let py = python_with("cyclonedds");
    let dir = temp_dir("publish");
    let domain = (20 + (std::process::id() + 31) % 150).to_string();
    let loopback = r#"<General><Interfaces><NetworkInterface name="lo"/></Interfaces><AllowMulticast>false</AllowMulticast></General>"#;
    let report = dir.join("peer.json");
    let peer = Command::new(&py)
        .arg(root().join("tests/interop/cyclone_peer.py"))
        .args(["--domain", &domain, "--listen", "120", "--until-quiet", "3", "--out", report.to_str().unwrap()])
        .env("CYCLONEDDS_URI", loopback)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut peer = Guard(peer);
    std::thread::sleep(Duration::from_millis(500));
    let file = root().join("recordings/cubic-v1.3.mcap");
    let started = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_freeplay"))
        .args(["replay", "--publish", "--rate", "5", "--json", file.to_str().unwrap()])
        .env("ROS_DOMAIN_ID", &domain)
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .output()
        .unwrap();
    let wall = started.elapsed().as_secs_f64();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // 15 s at 5× cannot take less than 3 s if the recorded spacing is kept
    // (the upper bound only catches a hang; this is not a timing benchmark).
    assert!((2.9..30.0).contains(&wall), "15 s at 5× took {wall:.1} s");
    let played = json(&out);
    assert!(played["published"].as_u64().unwrap() > 15_000);
    let deadline = Instant::now() + Duration::from_secs(150);
    while peer.0.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "the peer did not finish");
        std::thread::sleep(Duration::from_millis(50));
    }
    let got: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let states = got["states"].as_array().unwrap();
    assert!(states.len() > 10_000, "{} states arrived", states.len());
    // Bit for bit what the recording holds.
    let bytes = std::fs::read(&file).unwrap();
    let mut pitch = std::collections::HashMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/stabilator/state" {
            let (s, _): (AeroelasticState, usize) = cdr_encoding::from_bytes::<AeroelasticState, LittleEndian>(&m.data[4..]).unwrap();
            pitch.insert(s.step, s.pitch_rad.to_bits());
        }
    }
    for s in states {
        assert_eq!(Some(&s["pitch"].as_f64().unwrap().to_bits()), pitch.get(&s["step"].as_u64().unwrap()));
    }
    assert!(!got["statuses"].as_array().unwrap().is_empty(), "flutter status played too");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `freeplay run --config CONFIG --duration SECONDS` on loopback in a
/// domain of its own (`salt`), which must succeed.
fn run_to_end(config: &Path, seconds: &str, salt: u32) {
    let out = Command::new(env!("CARGO_BIN_EXE_freeplay"))
        .args(["run", "--duration", seconds, "--config", config.to_str().unwrap()])
        .env("ROS_DOMAIN_ID", (20 + (std::process::id() + salt) % 150).to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn rotated_parts_replay_together_and_not_alone() {
    let dir = temp_dir("rotate");
    let config = dir.join("rotate.toml");
    // No iceoryx2 samples: the SIGKILL test runs a node with the same surface name in parallel.
    std::fs::write(&config, format!("[node]\nlocal_samples = false\n[record]\ndir = {:?}\nmax_file_s = 1.2\n", dir.join("rec").to_str().unwrap())).unwrap();
    run_to_end(&config, "4", 53);
    let mut parts: Vec<String> = std::fs::read_dir(dir.join("rec")).unwrap().map(|e| e.unwrap().path().to_string_lossy().into_owned()).collect();
    parts.sort();
    assert!(parts.len() >= 3, "rotation every 1.2 s of a 4 s run: {parts:?}");
    let mut args = vec!["replay", "--check", "--json", "--parts"];
    args.extend(parts.iter().rev().map(String::as_str)); // any order
    let out = freeplay(&args);
    let report = json(&out);
    assert!(out.status.success(), "{report}");
    assert_eq!(report["steps"], 4000);
    // A later part alone cannot be replayed: it starts mid-run.
    let later: Vec<&String> = parts.iter().filter(|p| {
        let s = json(&freeplay(&["replay", "--summary", "--json", p.as_str()]));
        s["metadata"]["part"] != "0"
    }).collect();
    let out = freeplay(&["replay", "--check", later[0]]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("give every part from 0 on"), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// On the host's clock a state's stamp is the time of the step it stamps:
/// the recorder logs each state microseconds after its step, so log time
/// minus stamp is small and never much below zero. (The stamps used to
/// count from before the step loop's set-up, some 5–10 ms behind.) Three
/// runs, for the surface counts and wait modes that set up differently.
#[test]
fn host_time_stamps_are_the_time_of_their_step() {
    for (n, (surfaces, wait)) in [(1, "sleep"), (3, "sleep"), (1, "spin")].into_iter().enumerate() {
        let dir = temp_dir(&format!("stamps{n}"));
        let config = dir.join("stamps.toml");
        let mut toml = format!("[node]\nlocal_samples = {}\nwait = \"{wait}\"\n[record]\ndir = {:?}\n", n == 0, dir.join("rec").to_str().unwrap());
        for i in 0..surfaces {
            toml.push_str(&format!("[[fleet.surfaces]]\nname = \"stamps{i}\"\n"));
        }
        std::fs::write(&config, toml).unwrap();
        run_to_end(&config, "1.5", 61 + n as u32);
        let file = recording_in(&dir.join("rec")).unwrap();
        let bytes = std::fs::read(&file).unwrap();
        let mut lag_us: Vec<f64> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(Result::unwrap)
            .filter(|m| m.channel.topic.ends_with("/state"))
            .map(|m| (m.log_time as f64 - m.publish_time as f64) / 1e3)
            .collect();
        lag_us.sort_by(f64::total_cmp);
        assert_eq!(lag_us.len(), 1500 * surfaces, "every state recorded");
        let median = lag_us[lag_us.len() / 2];
        assert!((0.0..2_000.0).contains(&median), "{surfaces} surface(s), {wait}: log time − stamp median {median:.0} µs");
        assert!(lag_us[0] > -500.0, "{surfaces} surface(s), {wait}: a stamp {:.0} µs after its state was logged", -lag_us[0]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

/// `[record] bag_directory = true` (issue 17 §6): a rotated run is a
/// rosbag2 bag directory (`<bag>/<bag>_<n>.mcap` and a version-5
/// metadata.yaml), which `rosbags` (PyPI, an independent rosbag2 reader)
/// opens: every topic with its type, QoS and count, every message, the
/// states decoded with the freeplay_msgs types. Each part carries the
/// `rosbag2` record rosbag2's MCAP plugin reads, naming that part and its
/// count. `replay --check` takes the directory as the run.
#[test]
fn a_bag_directory_is_read_by_an_independent_rosbag2_reader_and_replays() {
    let py = python_with("rosbags, mcap, ruamel.yaml");
    let dir = temp_dir("bag");
    let config = dir.join("bag.toml");
    std::fs::write(&config, format!("[node]\nlocal_samples = false\nreal_time_factor = 2.0\n[record]\ndir = {:?}\nmax_file_s = 0.4\nbag_directory = true\n", dir.join("rec").to_str().unwrap())).unwrap();
    run_to_end(&config, "5", 59);
    let bags: Vec<PathBuf> = std::fs::read_dir(dir.join("rec")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(bags.len(), 1, "one bag directory: {bags:?}");
    let bag = &bags[0];
    assert!(bag.is_dir() && bag.join("metadata.yaml").is_file(), "{bag:?}");
    let name = bag.file_name().unwrap().to_string_lossy().into_owned();
    let parts = freeplay::record::rosbag2::bag_parts(bag).unwrap();
    assert!(parts.len() >= 3, "rotation every 0.4 s of wall time (at the 0.5 s flushes) in a 2.5 s run: {parts:?}");
    for (n, p) in parts.iter().enumerate() {
        assert_eq!(p.file_name().unwrap().to_string_lossy(), format!("{name}_{n}.mcap"), "rosbag2's naming");
    }

    let report_path = dir.join("rosbags.json");
    let status = Command::new(&py)
        .arg(root().join("tests/interop/rosbag2_reader.py"))
        .arg(bag)
        .args(["--msgs", root().join("msgs/msg").to_str().unwrap(), "--out", report_path.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(status.success(), "rosbags reads the bag");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report_path).unwrap()).unwrap();
    assert_eq!(report["version"], 5, "the layout Humble reads");
    assert_eq!(report["files"].as_array().unwrap().len(), parts.len(), "every part listed");
    let connections = report["connections"].as_object().unwrap();
    for (topic, ty) in [
        ("/stabilator/state", "freeplay_msgs/msg/AeroelasticState"),
        ("/stabilator/flutter_status", "freeplay_msgs/msg/FlutterStatus"),
        ("/stabilator/lco_flag", "std_msgs/msg/Bool"),
        ("/air_data/airspeed", "freeplay_msgs/msg/Airspeed"),
        ("/freeplay/input_events", "freeplay_msgs/msg/InputEvent"),
        ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
    ] {
        assert_eq!(connections[topic]["type"], ty, "{topic}");
        assert_eq!(connections[topic]["qos_profiles"], 1, "{topic}: its offered QoS, parsed");
        assert_eq!(connections[topic]["count"], report["read"][topic].as_u64().unwrap_or(0), "{topic}: metadata.yaml's count is what the files hold");
    }
    assert_eq!(connections["/stabilator/state"]["count"], 5000, "every state");
    // rosbag2's enums: reliability 1 reliable, 2 best effort; durability 1 transient local.
    assert_eq!(connections["/stabilator/state"]["reliability"], 2, "states: best effort");
    assert_eq!((connections["/stabilator/flutter_status"]["reliability"].as_u64(), connections["/stabilator/flutter_status"]["durability"].as_u64()), (Some(1), Some(1)), "flutter status: reliable, transient local");
    let steps: Vec<u64> = report["steps"].as_array().unwrap().iter().map(|s| s.as_u64().unwrap()).collect();
    assert_eq!(steps, (0..5000).collect::<Vec<_>>(), "the states decode, in order, across the parts");
    assert_eq!(report["pitch_finite"], true);
    let total: u64 = report["read"].as_object().unwrap().values().map(|v| v.as_u64().unwrap()).sum();
    assert_eq!(report["message_count"].as_u64().unwrap(), total);
    for (file, record) in report["records"].as_object().unwrap() {
        assert_eq!(record["count"], 1, "{file}: one rosbag2 record");
        assert_eq!(record["relative_file_paths"], serde_json::json!([file]), "{file}");
        assert_eq!(record["message_count"], record["summary_message_count"], "{file}: the record counts the file's messages");
    }

    let out = freeplay(&["replay", "--check", "--json", bag.to_str().unwrap()]);
    let check = json(&out);
    assert!(out.status.success(), "{check}");
    assert_eq!(check["steps"], 5000);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Replays a copy of `file` with bit `bit` of byte `at` flipped.
fn check_flipped(file: &Path, dir: &Path, at: usize, bit: u8) -> Output {
    let mut bytes = std::fs::read(file).unwrap();
    bytes[at] ^= 1 << bit;
    let flipped = dir.join(format!("flipped-{at}-{bit}.mcap"));
    std::fs::write(&flipped, &bytes).unwrap();
    let out = freeplay(&["replay", "--check", flipped.to_str().unwrap()]);
    std::fs::remove_file(&flipped).unwrap();
    out
}

#[test]
fn a_flipped_bit_anywhere_in_a_chunk_is_corruption_never_a_difference() {
    use rand::{Rng, SeedableRng};
    let dir = temp_dir("bitflip");
    // Seeded, but a different place for each recording and each run of the
    // seed list; 6 flips a recording, plus the issue's own example kind (a
    // bit deep inside a chunk's compressed records).
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0xb17f11b);
    for file in committed() {
        let bytes = std::fs::read(&file).unwrap();
        let chunks = freeplay::record::replay::integrity::chunks(&bytes);
        assert!(chunks.len() >= 3, "{}: {} chunks", file.display(), chunks.len());
        for _ in 0..6 {
            let chunk = &chunks[rng.gen_range(0..chunks.len())];
            let at = rng.gen_range(chunk.start..chunk.end);
            let bit = rng.gen_range(0..8u8);
            let out = check_flipped(&file, &dir, at, bit);
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{}: bit {bit} of byte {at} (chunk at {}): {stderr}{}", file.display(), chunk.start, String::from_utf8_lossy(&out.stdout));
            assert!(stderr.contains("corrupt"), "{stderr}");
            // Named by the record and its offset: the chunk itself, or (for
            // its header fields outside the chunk CRC) the data section.
            assert!(stderr.contains(&format!("chunk at byte {}: ", chunk.start)) || stderr.contains("data end at byte"), "{stderr}");
        }
    }
    // A file cut short (a crash) still checks up to its last complete chunk
    // and says so; a flip in a chunk before the cut is still corruption.
    let file = root().join("recordings/two-surfaces.mcap");
    let bytes = std::fs::read(&file).unwrap();
    let chunks = freeplay::record::replay::integrity::chunks(&bytes);
    let cut_at = chunks[chunks.len() / 2].start + 100;
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..cut_at]).unwrap();
    let out = freeplay(&["replay", "--check", "--json", cut.to_str().unwrap()]);
    let report = json(&out);
    assert!(out.status.success(), "{report}");
    assert!(report["truncated"].as_str().unwrap().contains("without its footer"), "{report}");
    let first = &chunks[1];
    let out = check_flipped(&cut, &dir, first.start + (first.end - first.start) / 2, 5);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains(&format!("chunk at byte {}: ", first.start)), "{}", String::from_utf8_lossy(&out.stderr));

    // A flip in the recorded configuration (the metadata record, outside
    // any chunk) would otherwise replay a different fleet: exit 2 as well.
    let file = root().join("recordings/cubic-v1.3.mcap");
    let bytes = std::fs::read(&file).unwrap();
    let at = bytes.windows(10).position(|w| w == b"stabilator").expect("the configuration names the surface");
    let out = check_flipped(&file, &dir, at + 2, 1);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn junit_report_names_each_recording_and_each_failure() {
    let dir = temp_dir("junit");
    let good = root().join("recordings/cubic-v1.0.mcap");
    let bytes = std::fs::read(&good).unwrap();
    let chunk = freeplay::record::replay::integrity::chunks(&bytes)[2].clone();
    let mut bad = bytes.clone();
    bad[chunk.end - 5] ^= 0x04;
    let corrupt = dir.join("corrupt.mcap");
    std::fs::write(&corrupt, &bad).unwrap();
    let report = dir.join("report.xml");
    let out = freeplay(&["replay", "--check", "--junit", report.to_str().unwrap(), good.to_str().unwrap(), corrupt.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "the corrupt file decides the exit code");
    assert!(String::from_utf8_lossy(&out.stdout).contains("cubic-v1.0.mcap: identical"), "the good file is still checked");
    let xml = std::fs::read_to_string(&report).unwrap();
    assert!(xml.starts_with("<?xml"), "{xml}");
    assert!(xml.contains("tests=\"2\" failures=\"1\""), "{xml}");
    assert!(xml.contains("cubic-v1.0.mcap\" time="), "{xml}");
    assert!(xml.contains(&format!("chunk at byte {}: CRC mismatch", chunk.start)) || xml.contains(&format!("chunk at byte {}: damaged", chunk.start)), "{xml}");
    // Well formed for an independent XML parser.
    let py = python();
    let parsed = Command::new(&py)
        .args(["-c", "import sys, xml.etree.ElementTree as E; r = E.parse(sys.argv[1]).getroot(); print(sum(1 for _ in r.iter('testcase')), sum(1 for _ in r.iter('failure')))", report.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&parsed.stdout).trim(), "2 1", "{}", String::from_utf8_lossy(&parsed.stderr));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_second_sigint_exits_at_once_leaving_a_readable_recording() {
    let dir = temp_dir("second-sigint");
    let mut node = recording_node(&dir, 113);
    // Until the recording holds a second of steps (a chunk or two).
    wait_for_steps(&dir, 1000);
    // Two signals a millisecond apart (two pending SIGINTs merge into one):
    // the second lands while the first's orderly stop (joining threads,
    // writing the summary and index) is under way.
    let pid = node.0.id() as i32;
    // SAFETY: signalling our own child.
    unsafe { libc::kill(pid, libc::SIGINT) };
    std::thread::sleep(Duration::from_millis(1));
    // SAFETY: as above.
    unsafe { libc::kill(pid, libc::SIGINT) };
    let started = Instant::now();
    let status = loop {
        if let Some(status) = node.0.try_wait().unwrap() {
            break status;
        }
        assert!(started.elapsed() < Duration::from_secs(10), "the node did not exit after two SIGINTs");
        std::thread::sleep(Duration::from_millis(5));
    };
    // 130 (128 + SIGINT) when the second signal cut the stop short; 0 if
    // the first had already finished it.
    assert!(matches!(status.code(), Some(130) | Some(0)), "{status:?}");
    let file = recording_in(&dir).unwrap();
    let out = freeplay(&["replay", "--check", "--json", file.to_str().unwrap()]);
    let report = json(&out);
    assert!(out.status.success(), "readable and identical up to where it ends: {report}");
    assert!(report["steps"].as_u64().unwrap() >= 1000, "{report}");
    println!("second SIGINT: exit {:?}, {} steps checked, truncated: {}", status.code(), report["steps"], report["truncated"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Runs freeplay with `args` where `small` is a tmpfs of `size` in a private
/// mount namespace (`unshare`), DDS on loopback in `domain`; what it leaves
/// in `small` is copied to `out_dir` before the namespace goes. Returns the
/// output and its stderr; a tmpfs that cannot be mounted fails the test.
fn freeplay_on_a_small_tmpfs(size: &str, small: &Path, out_dir: &Path, domain: &str, args: &[&str]) -> (std::process::Output, String) {
    let script = format!(r#"mount -t tmpfs -o size={size} freeplay-test "$1" || exit 99; shift; out=$1; shift; "$@"; rc=$?; cp -a "$SMALL/." "$out/"; exit $rc"#);
    let out = Command::new("unshare")
        .args(["--mount", "sh", "-c", &script, "sh"])
        .arg(small)
        .arg(out_dir)
        .arg(env!("CARGO_BIN_EXE_freeplay"))
        .args(args)
        .env("SMALL", small)
        .env("ROS_DOMAIN_ID", domain)
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .stdout(Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_ne!(out.status.code(), Some(99), "cannot mount a tmpfs in a private mount namespace (needs root or user namespaces): {stderr}");
    (out, stderr)
}

/// A disk too full for the recorder's reserve refuses the start, says why,
/// and leaves nothing behind: no reserve, no empty part (issue 35). A
/// 256 KiB tmpfs in a private mount namespace, for both file layouts.
#[test]
fn a_start_refused_for_disk_space_leaves_no_files_behind() {
    let dir = temp_dir("disk-too-full");
    for (layout, bag) in [("file", false), ("bag", true)] {
        let (small, out_dir) = (dir.join(format!("small-{layout}")), dir.join(format!("out-{layout}")));
        std::fs::create_dir_all(&small).unwrap();
        std::fs::create_dir_all(&out_dir).unwrap();
        let config = dir.join(format!("{layout}.toml"));
        std::fs::write(&config, format!("[node]\nlocal_samples = false\n[record]\nbag_directory = {bag}\n")).unwrap();
        let domain = (20 + (std::process::id() + 139) % 150).to_string();
        let (out, stderr) = freeplay_on_a_small_tmpfs("256k", &small, &out_dir, &domain, &["run", "--duration", "2", "--config", config.to_str().unwrap(), "--record-dir", small.to_str().unwrap()]);
        assert_ne!(out.status.code(), Some(0), "{layout}: a start with no room for the reserve is refused: {stderr}");
        assert!(stderr.contains("No space left on device") && stderr.contains(".reserve"), "{layout}: the reason: {stderr}");
        let left: Vec<String> = std::fs::read_dir(&out_dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        assert!(left.is_empty(), "{layout}: files left behind: {left:?}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The disk fills under a recording node: a 1.5 MiB tmpfs in a private
/// mount namespace (`unshare`; the files are copied out before it goes).
#[test]
fn a_full_disk_stops_the_recorder_loudly_seals_the_file_and_the_node_steps_on() {
    let py = python_with("cyclonedds, mcap_ros2");
    let dir = temp_dir("disk-full");
    let (small, out_dir) = (dir.join("small"), dir.join("out"));
    std::fs::create_dir_all(&small).unwrap();
    std::fs::create_dir_all(&out_dir).unwrap();
    let config = dir.join("four.toml");
    let mut toml = String::from("[node]\nlocal_samples = false\nstatus_rate_hz = 5.0\ndiagnostics_rate_hz = 4.0\n");
    for (i, freeplay_deg) in [0.3, 0.5, 1.0, 2.0].iter().enumerate() {
        toml.push_str(&format!("[[fleet.surfaces]]\nname = \"disk{i}\"\nstiffness = \"freeplay:{freeplay_deg}\"\ntheta0_deg = 1.0\n"));
    }
    std::fs::write(&config, toml).unwrap();
    let domain = (20 + (std::process::id() + 137) % 150).to_string();
    let loopback = r#"<General><Interfaces><NetworkInterface name="lo"/></Interfaces><AllowMulticast>false</AllowMulticast></General>"#;
    let report = dir.join("peer.json");
    let mut peer = Guard(
        Command::new(&py)
            .arg(root().join("tests/interop/cyclone_peer.py"))
            .args(["--domain", &domain, "--surface", "disk0", "--listen", "90", "--until-quiet", "2", "--out", report.to_str().unwrap()])
            .env("CYCLONEDDS_URI", loopback)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let summary = dir.join("summary.json");
    // The node's recording fills the 512 KiB its 1 MiB reserve leaves in
    // about two seconds (four surfaces at 1 kHz); it runs for eight.
    let (out, stderr) = freeplay_on_a_small_tmpfs(
        "1536k",
        &small,
        &out_dir,
        &domain,
        &["run", "--duration", "8", "--config", config.to_str().unwrap(), "--record-dir", small.to_str().unwrap(), "--summary-json", summary.to_str().unwrap()],
    );
    // Non-zero at the end, having stepped the whole run.
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("freeplay: error: the recorder stopped: the disk is full"), "{stderr}");
    assert!(stderr.contains("No space left on device"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(summary["steps"], 8000, "{summary}");
    assert!(summary["recording"]["stopped"].as_str().unwrap().starts_with("the disk is full"), "{summary}");
    assert!(summary["recording"]["drops"].as_u64().unwrap() > 0, "{summary}");

    // /diagnostics: recording, then ERROR with the reason from the moment
    // it stops to the end, while the steps go on.
    let deadline = Instant::now() + Duration::from_secs(100);
    while peer.0.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "the peer did not finish");
        std::thread::sleep(Duration::from_millis(50));
    }
    let got: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let disk0: Vec<&serde_json::Value> = got["diagnostics"].as_array().unwrap().iter().filter(|d| d["name"].as_str().unwrap().ends_with(": disk0")).collect();
    let first_stop = disk0.iter().position(|d| d["values"]["recorder"].as_str().unwrap().starts_with("stopped")).expect("a diagnostics message saying the recorder stopped");
    assert!(first_stop > 0 && disk0[..first_stop].iter().all(|d| d["values"]["recorder"] == "recording"), "{disk0:?}");
    let after = &disk0[first_stop..];
    assert!(after.len() >= 8, "diagnostics at 4 Hz for the ~6 s after the stop: {}", after.len());
    for d in after {
        assert_eq!(d["level"], 2, "ERROR: {d}");
        assert!(d["values"]["recorder"].as_str().unwrap().contains("No space left on device"), "{d}");
    }
    let steps = |d: &serde_json::Value| d["values"]["steps"].as_str().unwrap().parse::<u64>().unwrap();
    assert!(steps(after.last().unwrap()) > steps(after[0]) + 3000, "the node steps on after the stop");

    // The file: sealed, so a complete MCAP that every reader opens, and
    // replay says why it ends. The reserve is gone.
    let names: Vec<String> = std::fs::read_dir(&out_dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert!(!names.iter().any(|n| n.ends_with(".reserve")), "{names:?}");
    let files: Vec<PathBuf> = names.iter().filter(|n| n.ends_with(".mcap")).map(|n| out_dir.join(n)).collect();
    assert_eq!(files.len(), 1, "{names:?}");
    let bytes = std::fs::read(&files[0]).unwrap();
    assert_eq!(&bytes[bytes.len() - 8..], mcap::MAGIC, "ends with the magic");
    let out = freeplay(&["replay", "--check", "--json", files[0].to_str().unwrap()]);
    let check = json(&out);
    assert!(out.status.success(), "identical up to the stop: {check}");
    let truncated = check["truncated"].as_str().unwrap();
    assert!(truncated.contains("where the recorder stopped (the disk is full"), "{truncated}");
    let recorded_steps = check["steps"].as_u64().unwrap();
    assert!((500..7000).contains(&recorded_steps), "{recorded_steps} steps recorded before the disk filled");
    // An independent reader: the seeking reader of PyPI's mcap.
    let decoded = dir.join("decoded.json");
    let status = Command::new(&py).arg(root().join("tests/interop/mcap_reader.py")).args(["decode", files[0].to_str().unwrap(), "--out", decoded.to_str().unwrap()]).status().unwrap();
    assert!(status.success());
    let decoded: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&decoded).unwrap()).unwrap();
    let reason = decoded["metadata"]["freeplay.recorder_stopped"]["reason"].as_str().unwrap_or_else(|| panic!("{}", decoded["metadata"]));
    assert!(reason.starts_with("the disk is full"), "{reason}");
    let states = decoded["states"].as_array().unwrap().len() as u64;
    assert!(states >= recorded_steps, "python decoded {states} states, replay checked {recorded_steps} steps");
    println!("disk full: {recorded_steps} steps recorded of 8000, then {} diagnostics at ERROR; {states} states decoded by the python reader", after.len());
    std::fs::remove_dir_all(&dir).unwrap();
}
