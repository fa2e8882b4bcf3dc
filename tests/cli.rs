//! The command line as a user meets it: JSON outputs, human summaries, and
//! exit code 2 with a clear message for a malformed or out-of-range flag.

use std::process::{Command, Output};

mod common;

fn freeplay(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_freeplay")).args(args).output().expect("the binary runs")
}

fn json(args: &[&str]) -> serde_json::Value {
    let out = freeplay(args);
    assert!(out.status.success(), "{args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{args:?}: not one JSON object ({e}): {}", String::from_utf8_lossy(&out.stdout)))
}

#[test]
fn flutter_json_prints_the_thesis_flutter_speed() {
    let v = json(&["flutter", "--json"]);
    let speed = v["flutter_speed"].as_f64().unwrap();
    assert!((speed - 2.782970).abs() < 1e-6, "{speed}");
    assert!(v["flutter_frequency"].as_f64().unwrap() > 0.0);
    assert!((v["divergence_speed"].as_f64().unwrap() - 24f64.sqrt()).abs() < 1e-8);
}

#[test]
fn flutter_reports_null_when_nothing_goes_unstable_below_the_limit() {
    let v = json(&["flutter", "--json", "--max-speed", "2"]);
    assert!(v["flutter_speed"].is_null() && v["divergence_speed"].is_null() && v["flutter_frequency"].is_null());
}

#[test]
fn flutter_linearises_free_play_outside_the_gap() {
    let v = json(&["flutter", "--json", "--stiffness", "freeplay:0.5"]);
    assert!((v["flutter_speed"].as_f64().unwrap() - 2.782970).abs() < 1e-6);
    assert_eq!(v["spring_slope"].as_f64().unwrap(), 1.0);
}

#[test]
fn simulate_json_has_the_documented_fields() {
    let v = json(&["simulate", "--stiffness", "cubic:0.01,50", "--speed", "1.3", "--duration", "3000", "--json"]);
    assert_eq!(v["speed"].as_f64().unwrap(), 1.3);
    assert_eq!(v["final_state"].as_array().unwrap().len(), 13);
    let steady = &v["steady"];
    let peaks = steady["pitch_peaks"].as_array().unwrap();
    assert_eq!(peaks.len(), 2, "period-1 LCO: {peaks:?}");
    let (lo, hi) = (steady["pitch_min"].as_f64().unwrap(), steady["pitch_max"].as_f64().unwrap());
    assert!((steady["amplitude"].as_f64().unwrap() - 0.5 * (hi - lo)).abs() < 1e-15);
    assert_eq!(v["method"]["method"], "dp45");
    assert_eq!(v["method"]["rtol"].as_f64().unwrap(), 1e-7);
}

#[test]
fn simulate_rk4_and_csv() {
    let dir = std::env::temp_dir().join(format!("freeplay-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("history.csv");
    let v = json(&[
        "simulate", "--speed", "2.0", "--duration", "50", "--method", "rk4", "--step", "0.01",
        "--csv", csv.to_str().unwrap(), "--csv-interval", "0.5", "--json",
    ]);
    assert_eq!(v["method"]["method"], "rk4");
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "tau,plunge,pitch_rad,plunge_rate,pitch_rate,induced_flow,gust_m_s");
    assert_eq!(lines.len(), 1 + 101, "τ = 0, 0.5, …, 50");
    let first: Vec<f64> = lines[1].split(',').map(|f| f.parse().unwrap()).collect();
    assert!((first[2] - (-3.0f64).to_radians()).abs() < 1e-15, "starts at θ(0) = −3°");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn fit_cubic_json() {
    let v = json(&["fit-cubic", "--freeplay-deg", "0.3", "--json"]);
    assert!((v["c1"].as_f64().unwrap() - 0.72186).abs() < 5e-5);
    assert!((v["c3_per_deg2"].as_f64().unwrap() - 0.02382).abs() < 5e-5);
    let per_rad = v["c3_per_deg2"].as_f64().unwrap() * (180.0 / std::f64::consts::PI).powi(2);
    assert!((v["c3_per_rad2"].as_f64().unwrap() - per_rad).abs() < 1e-9);
}

#[test]
fn malformed_or_out_of_range_flags_exit_2_with_a_reason() {
    let cases: &[(&[&str], &str)] = &[
        (&["simulate", "--speed", "1", "--stiffness", "freeplay:x"], "not a number"),
        (&["simulate", "--speed", "1", "--stiffness", "wobbly:1"], "unknown law"),
        (&["simulate", "--speed", "1", "--stiffness", "cubic:1"], "takes 2 number"),
        (&["simulate", "--speed", "1", "--mu", "-1"], "mass ratio"),
        (&["simulate", "--speed", "1", "--r", "0.1"], "x_theta"),
        (&["simulate", "--speed", "1", "--inflow-states", "0"], "inflow states"),
        (&["simulate", "--speed", "1", "--rtol", "-1"], "rtol"),
        (&["simulate", "--speed", "nan", "--duration", "10"], "speed"),
        (&["simulate"], "--speed"),
        (&["fit-cubic", "--freeplay-deg", "5"], "range"),
        (&["flutter", "--sweep-step", "0"], "sweep-step"),
    ];
    for (args, needle) in cases {
        let out = freeplay(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: expected `{needle}` in: {stderr}");
        assert!(out.stdout.is_empty(), "{args:?} printed to stdout on error");
    }
}

/// A configuration `run` refuses is refused by `run --print-config` too, and
/// both say why (a surface name that is no ROS 2 name token printed fine,
/// then `run` exited 2 with "the fleet" and no reason: issue 35).
#[test]
fn a_refused_configuration_names_its_reason_in_run_and_print_config() {
    let dir = std::env::temp_dir().join(format!("freeplay-cli-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("bad-name.toml");
    std::fs::write(&config, "[[fleet.surfaces]]\nname = \"fd$$x\"\n").unwrap();
    let config = config.to_str().unwrap();
    for args in [&["run", "--config", config, "--print-config"][..], &["run", "--config", config, "--duration", "1", "--no-record"]] {
        let out = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(args).env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST").output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains("surface name") && stderr.contains("ROS 2 name tokens"), "{args:?}: the reason in: {stderr}");
        assert!(out.stdout.is_empty(), "{args:?} printed a configuration it refuses");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn help_explains_the_stiffness_syntax() {
    let out = freeplay(&["simulate", "--help"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for needle in ["freeplay:DELTA_DEG", "bestfit:DELTA_DEG", "--theta0-deg", "--rtol"] {
        assert!(text.contains(needle), "--help lacks {needle}");
    }
}

#[test]
fn bench_quick_smoke_prints_its_figures() {
    let v = json(&["bench", "--quick", "--no-scipy", "--json"]);
    assert!(v["rhs_ns"].as_f64().unwrap() > 0.0);
    assert!(v["rk4_step_ns"].as_f64().unwrap() > 0.0);
    assert!(v["thesis_run"]["steps"].as_u64().unwrap() > 0);
}

#[test]
fn simulate_json_reports_classification_and_detector() {
    let v = json(&["simulate", "--stiffness", "cubic:0.01,50", "--speed", "1.3", "--duration", "2e4", "--sensor-noise-rad", "1e-4", "--seed", "3", "--json"]);
    assert_eq!(v["classification"]["class"], "periodic");
    assert_eq!(v["classification"]["period"], 1);
    assert!(v["classification"]["lyapunov"].as_f64().unwrap().abs() < 2e-3);
    assert_eq!(v["detector"]["state"], "LCO");
    assert_eq!(v["detector"]["flag"], true);
    assert_eq!(v["detector"]["sensor_noise_rad"].as_f64().unwrap(), 1e-4);
    assert!(v["detector"]["first_reached_tau"].as_f64().unwrap() > 0.0);
}

#[test]
fn sweep_json_and_plot() {
    let dir = std::env::temp_dir().join(format!("freeplay-sweep-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("diagram.png");
    let v = json(&[
        "sweep", "--stiffness", "cubic:0.01,50", "--speeds", "1.0:1.3:0.1", "--duration", "2e4",
        "--plot", png.to_str().unwrap(), "--json",
    ]);
    let series = v["series"].as_array().unwrap();
    assert_eq!(series.len(), 1);
    assert_eq!(series[0]["nonlinear_flutter_speed"].as_f64(), Some(1.2));
    assert_eq!(series[0]["points"].as_array().unwrap().len(), 4);
    assert!(series[0]["points"][0]["fixed_points"].as_array().unwrap().len() == 1);
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
    // Free-play series: one diagram per δ plus the onset panel.
    let v = json(&["sweep", "--freeplay-deg", "0.3,1.0", "--speeds", "1.0:2.6:0.4", "--duration", "1e4", "--until", "steady", "--json"]);
    let series = v["series"].as_array().unwrap();
    assert_eq!(series.len(), 2);
    assert_eq!(series[0]["stiffness"], "bestfit:0.3,3");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `classify`: the thesis' evidence for one airspeed, in words, JSON and a
/// plot. V = 2.0 on the cubic is the period-1 LCO of docs/model.md §8
/// (θ amplitude 0.1335); V = 1.0 is rest; exp-adams on a dead band is
/// refused with exit code 2.
#[test]
fn classify_reports_its_evidence() {
    let dir = std::env::temp_dir().join(format!("freeplay-classify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("evidence.png");
    let v = json(&["classify", "--stiffness", "cubic:0.01,50", "--speed", "2.0", "--duration", "2e4", "--plot", png.to_str().unwrap(), "--json"]);
    let c = &v["classification"];
    assert_eq!(c["class"], "periodic", "{v}");
    assert_eq!(c["period"], 1);
    assert_eq!(c["decided_by"], "fixed points");
    assert_eq!(c["poincare_points"], 1);
    assert!(c["lyapunov"].as_f64().unwrap() < 2e-3);
    assert!(c["autocorrelation_peak"].as_f64().unwrap() > 0.99);
    let peaks: Vec<f64> = v["fixed_points"].as_array().unwrap().iter().map(|p| p.as_f64().unwrap()).collect();
    assert_eq!(peaks.len(), 2);
    assert!((peaks[1] - 0.1335).abs() < 1e-3 && (peaks[0] + peaks[1]).abs() < 1e-6, "{peaks:?}");
    assert_eq!(v["detector"]["state"], "LCO");
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
    let rest = json(&["classify", "--stiffness", "cubic:0.01,50", "--speed", "1.0", "--duration", "2e4", "--json"]);
    assert_eq!(rest["classification"]["class"], "rest", "{rest}");
    let text = freeplay(&["classify", "--stiffness", "cubic:0.01,50", "--speed", "2.0", "--duration", "5e3"]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("periodic(1)") && text.contains("Poincaré") && text.contains("Lyapunov"), "{text}");
    let out = freeplay(&["classify", "--method", "exp-adams", "--stiffness", "freeplay:0.3", "--speed", "1.0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("dp45"));
    let out = freeplay(&["classify", "--speed", "1.0", "--plot", "evidence.svg"]);
    assert_eq!(out.status.code(), Some(2));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Smooth laws sweep with the exponential Adams method by default (and its
/// own tolerances); laws with switches with DP45, and asking for exp-adams
/// on one is refused with exit code 2.
#[test]
fn sweep_picks_its_integrator_by_the_law() {
    let v = json(&["sweep", "--stiffness", "cubic:0.01,50", "--speeds", "1.3:1.3:0.1", "--duration", "3e3", "--json"]);
    assert_eq!(v["method"], "exp_adams");
    assert_eq!(v["rtol"].as_f64(), Some(1e-10));
    let lco = &v["series"][0]["points"][0];
    assert_eq!(lco["classification"]["class"], "periodic", "{lco}");
    let v = json(&["sweep", "--stiffness", "freeplay:0.3", "--speeds", "1.0:1.0:0.1", "--duration", "2e3", "--json"]);
    assert_eq!(v["method"], "dp45");
    assert_eq!(v["rtol"].as_f64(), Some(1e-7));
    let out = freeplay(&["sweep", "--method", "exp-adams", "--stiffness", "freeplay:0.3", "--speeds", "1.0:1.0:0.1", "--duration", "100"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("dp45"));
}

#[test]
fn detector_eval_json_smoke() {
    let v = json(&["detector-eval", "--duration", "5000", "--speeds", "1.0:1.3:0.3", "--json"]);
    assert!(v["agreement"].as_f64().unwrap() > 0.0);
    assert_eq!(v["confusion"].as_array().unwrap().len(), 5);
    let out = freeplay(&["sweep", "--speeds", "2:1:0.1"]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn the_ros2_launch_file_is_well_formed_and_uses_real_flags() {
    // No ROS 2 here to run it: check what can be checked. XML comments may not
    // contain "--"; the command it runs must parse (`--print-config` stops
    // before any DDS), with the configuration it names by default.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("launch-scripts/freeplay.launch.xml")).unwrap();
    let mut rest = text.as_str();
    while let Some(start) = rest.find("<!--") {
        let end = rest[start + 4..].find("-->").expect("comment closed") + start + 4;
        assert!(!rest[start + 4..end].contains("--"), "`--` inside an XML comment: {}", &rest[start..end]);
        rest = &rest[end + 3..];
    }
    let cmd = text.split("cmd=\"").nth(1).and_then(|c| c.split('"').next()).expect("an executable cmd");
    let cmd = cmd
        .replace("$(var binary)", "freeplay")
        .replace("$(var config)", root.join("launch-scripts/freeplay.toml").to_str().unwrap())
        .replace("$(var record_dir)", "/tmp/unused");
    let args: Vec<String> = cmd.split_whitespace().skip(1).map(String::from).collect();
    let mut args: Vec<&str> = args.iter().map(String::as_str).collect();
    args.push("--print-config");
    let out = freeplay(&args);
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("[record]"));
}

/// `[node] wait = "spin"` steps in real time on a pinned CPU and reports the
/// work per step beside the period; an `rt_cpu` the machine lacks is a
/// configuration error (exit 2) naming the key.
#[test]
fn spin_wait_runs_and_a_missing_rt_cpu_is_refused() {
    let dir = std::env::temp_dir().join(format!("freeplay-spin-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |config: &str, summary: &std::path::Path| {
        let path = dir.join("spin.toml");
        std::fs::write(&path, config).unwrap();
        Command::new(env!("CARGO_BIN_EXE_freeplay"))
            .args(["run", "--no-record", "--duration", "1", "--config", path.to_str().unwrap(), "--summary-json", summary.to_str().unwrap()])
            .env("ROS_DOMAIN_ID", (20 + (std::process::id() + 71) % 150).to_string())
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .output()
            .unwrap()
    };
    let summary = dir.join("summary.json");
    let out = run("[node]\nlocal_samples = false\nwait = \"spin\"\n", &summary);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["steps"], 1000);
    let (busy_p50, period_p50) = (s["busy_p50_us"].as_u64().unwrap(), s["period_p50_us"].as_u64().unwrap());
    // Bounds on what the mode must do, loose enough for a loaded machine:
    // a step's work is far below its period, and the median period is the
    // step (a late wake-up is caught up, so short and long periods pair).
    assert!(busy_p50 < 1000, "one surface's step takes microseconds: {s}");
    assert!((500..=2000).contains(&period_p50), "1 kHz: {s}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("work per step"));
    let out = run("[node]\nlocal_samples = false\nwait = \"spin\"\nrt_cpu = 4096\n", &dir.join("none.json"));
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("rt_cpu = 4096"), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `[node] io_slice_us` (default 100): the node's I/O thread and the
/// middleware's threads, made after it, run with that fair-scheduler slice;
/// a spinning step loop has the kernel's default; `io_slice_us = 0` leaves
/// every thread the default. Read from /proc while the node runs (skipped
/// on a kernel without per-thread slices, whose node says so).
#[test]
fn the_io_threads_run_with_a_short_slice_and_a_spinning_loop_without() {
    let dir = std::env::temp_dir().join(format!("freeplay-slice-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // (thread name, slice in ns) of a node run with `config`, 1.5 s in.
    let threads = |tag: &str, config: &str| -> (Vec<(String, String)>, String) {
        let path = dir.join(format!("{tag}.toml"));
        std::fs::write(&path, config).unwrap();
        let mut node = Command::new(env!("CARGO_BIN_EXE_freeplay"))
            .args(["run", "--no-record", "--duration", "3", "--config", path.to_str().unwrap()])
            .env("ROS_DOMAIN_ID", (20 + (std::process::id() + 73) % 150).to_string())
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(1500));
        let mut seen = Vec::new();
        for task in std::fs::read_dir(format!("/proc/{}/task", node.id())).unwrap().flatten() {
            let read = |f: &str| std::fs::read_to_string(task.path().join(f)).unwrap_or_default();
            let slice = read("sched").lines().find(|l| l.starts_with("se.slice")).and_then(|l| l.split(':').nth(1)).map(|v| v.trim().to_string());
            seen.push((read("comm").trim().to_string(), slice.unwrap_or_default()));
        }
        let status = common::wait_bounded(&mut node, std::time::Duration::from_secs(30), "the node");
        let mut stderr = String::new();
        std::io::Read::read_to_string(node.stderr.as_mut().unwrap(), &mut stderr).unwrap();
        assert!(status.success(), "{tag}: {stderr}");
        (seen, stderr)
    };
    let (spin, stderr) = threads("spin", "[node]\nlocal_samples = false\nwait = \"spin\"\n");
    if stderr.contains("keep the kernel's default time slice") || spin.iter().all(|(_, slice)| slice.is_empty()) {
        eprintln!("skipped: no per-thread slices here ({stderr})");
        return;
    }
    let slice_of = |threads: &[(String, String)], name: &str| threads.iter().filter(|(n, _)| n.starts_with(name)).map(|(_, s)| s.clone()).collect::<Vec<_>>();
    assert_eq!(slice_of(&spin, "freeplay-rt").len(), 1, "{spin:?}");
    assert_ne!(slice_of(&spin, "freeplay-rt"), ["100000"], "the spinning loop keeps the default: {spin:?}");
    assert_eq!(slice_of(&spin, "RustDDS"), ["100000", "100000"], "the middleware's threads inherit it: {spin:?}");
    let io: Vec<_> = spin.iter().filter(|(n, _)| n == "freeplay").collect();
    assert_eq!(io, [&("freeplay".to_string(), "100000".to_string())], "the I/O thread: {spin:?}");
    let (off, _) = threads("off", "[node]\nlocal_samples = false\nwait = \"spin\"\nio_slice_us = 0\n");
    assert!(off.iter().all(|(_, slice)| slice != "100000"), "io_slice_us = 0: every thread the default: {off:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn simulate_flies_command_excitations() {
    // A rap on the dead band at rest (V = 0.95, below its LCO): the rap
    // moves the section, the response dies out, and the run is rest.
    let base = ["simulate", "--stiffness", "freeplay:0.3", "--speed", "0.95", "--theta0-deg", "0", "--duration", "2000", "--json"];
    let quiet = json(&base);
    assert_eq!(quiet["steady"]["amplitude"].as_f64().unwrap(), 0.0, "no excitation, no motion: {quiet}");
    let rap = ["--command", "pulse:1:0.05:1"];
    let rapped = json(&[&base[..], &rap].concat());
    assert_eq!(rapped["classification"]["class"], "rest", "{rapped}");
    // Over the whole run the rap shows: the pitch swung.
    let whole = json(&[&base[..], &rap, &["--transient", "0", "--no-analysis"]].concat());
    let swing = whole["steady"]["pitch_max"].as_f64().unwrap() - whole["steady"]["pitch_min"].as_f64().unwrap();
    assert!(swing > 0.1f64.to_radians(), "the rap moved the section: {whole}");
    // The rap reached the dynamics: the pitch left zero at τ ≈ 62.8.
    let stepped = json(&["simulate", "--stiffness", "linear", "--speed", "1", "--theta0-deg", "0", "--duration", "3000", "--command", "step:1:1", "--json"]);
    let theta = stepped["final_state"][1].as_f64().unwrap();
    assert!(theta > 0.5f64.to_radians(), "a 1° command step moves the rest pitch: θ = {theta}");
    // A malformed excitation is a usage error that names the syntax.
    let out = freeplay(&["simulate", "--speed", "1", "--duration", "10", "--command", "pulse:1:0:1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("pulse:T_S:WIDTH_S:DEG"), "{}", String::from_utf8_lossy(&out.stderr));
}

/// `--real-time-factor max` (issue 17 §1): no deadlines, and a simulation
/// loses nothing: with a queue far too small for the run, every state is
/// recorded (the step loop waits for the I/O thread instead of dropping),
/// the recording replays bit for bit, and its stamps start at 0.
#[test]
fn as_fast_as_possible_loses_nothing_and_replays() {
    let dir = std::env::temp_dir().join(format!("freeplay-max-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("max.toml");
    // Three surfaces, a 64-event queue: the step loop, unpaced, fills it in
    // microseconds, far faster than the I/O thread publishes and records.
    std::fs::write(&config, "[node]\nlocal_samples = false\nqueue_capacity = 64\nreal_time_factor = \"max\"\n\n[[fleet.surfaces]]\nname = \"a\"\n\n[[fleet.surfaces]]\nname = \"b\"\nstiffness = \"freeplay:1.0\"\ntheta0_deg = 1.0\n\n[[fleet.surfaces]]\nname = \"c\"\n").unwrap();
    let summary = dir.join("summary.json");
    let out = Command::new(env!("CARGO_BIN_EXE_freeplay"))
        .args(["run", "--duration", "20", "--config", config.to_str().unwrap(), "--record-dir", dir.join("rec").to_str().unwrap(), "--summary-json", summary.to_str().unwrap()])
        .env("ROS_DOMAIN_ID", (20 + (std::process::id() + 83) % 150).to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("as fast as the host allows"), "{err}");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["steps"], 20_000);
    assert_eq!(s["queue_drops"], 0, "{s}");
    assert_eq!(s["overruns"], 0, "no deadlines, no overruns: {s}");
    assert_eq!(s["recording"]["drops"], 0, "{s}");
    let file = std::fs::read_dir(dir.join("rec")).unwrap().next().unwrap().unwrap().path();
    let replay = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["replay", "--check"]).arg(&file).output().unwrap();
    let text = String::from_utf8_lossy(&replay.stdout);
    assert!(replay.status.success() && text.contains("identical") && text.contains("20000 steps of 3 surface(s)"), "{text}");
    let summary = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(["replay", "--summary"]).arg(&file).output().unwrap();
    let text = String::from_utf8_lossy(&summary.stdout);
    assert!(text.contains("real_time_factor = \"max\""), "the configuration says how it ran: {text}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `bench --stall-probe` measures the step loop's CPU; with `--all-cpus`
/// every CPU at once, its totals the sums of the CPUs' own. A probe that
/// ran sees no gap longer than its whole run.
#[test]
fn the_stall_probe_measures_one_cpu_or_all() {
    let one = json(&["bench", "--stall-probe", "0.3"]);
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get()) as u64;
    assert_eq!(one["cpu"].as_u64(), Some(cpus - 1), "the last CPU, the spinning loop's: {one}");
    assert!(one["worst_gap_us"].as_f64().unwrap() < 300_000.0, "{one}");
    let all = json(&["bench", "--stall-probe", "0.3", "--all-cpus"]);
    let per_cpu = all["per_cpu"].as_array().unwrap();
    assert_eq!(per_cpu.len() as u64, cpus, "{all}");
    assert_eq!(per_cpu.iter().map(|p| p["cpu"].as_u64().unwrap()).collect::<Vec<_>>(), (0..cpus).collect::<Vec<_>>());
    for key in ["gaps_over_100us", "gaps_over_1ms"] {
        assert_eq!(all[key].as_u64().unwrap(), per_cpu.iter().map(|p| p[key].as_u64().unwrap()).sum::<u64>(), "{key}: {all}");
    }
    let out = freeplay(&["bench", "--all-cpus"]);
    assert_eq!(out.status.code(), Some(2), "--all-cpus needs --stall-probe");
}

#[test]
fn detector_eval_flies_the_ramp_set_and_reports_it() {
    let v = json(&["detector-eval", "--set", "ramps", "--json"]);
    assert_eq!(v["set"], "ramps");
    assert!(v["flights"].as_u64().unwrap() >= 15, "{v}");
    assert!(v["results"].as_array().unwrap().iter().any(|r| r["flight"]["name"].as_str().unwrap().contains("demo")), "the demo's profile is one of the flights");
    let out = freeplay(&["detector-eval", "--set", "ramps"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("false alarms") && text.contains("latency"), "{text}");
}
