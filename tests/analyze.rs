//! `freeplay analyze` on measured-looking data: freeplay's own linear-law
//! surface flown through test points below flutter, stick raps at each,
//! sensor noise on the signals. The identified modes are checked against the
//! model's eigenvalues and the predicted flutter airspeed against the
//! model's linear flutter airspeed.

use std::fmt::Write as _;
use std::process::Command;

use freeplay::analysis::modal::model_modes;
use freeplay::config::Config;
use freeplay::step::{Input, StepDriver, StepEvent};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

const CONFIG: &str = "[fleet]\ninitial_airspeed_m_s = 40.0\n[[fleet.surfaces]]\nname = \"wing\"\nstiffness = \"linear\"\ntheta0_deg = 0.0\n";

/// Flies the test points (m/s, as shares of the linear V_f), `hold_s` each
/// with raps of ±1° at `raps` (time into the hold, width) each, 5 m/s²
/// between points, and returns a CSV with noisy pitch and plunge (and the
/// commanded deflection, the excitation, when `with_excitation`).
fn fly(shares: &[f64], hold_s: f64, raps: &[(f64, f64)], pitch_noise_rad: f64, plunge_noise_m: f64, seed: u64, with_excitation: bool) -> (String, f64, Config) {
    let config = Config::from_toml(CONFIG).unwrap();
    let fleet = config.validate().unwrap();
    let rho = config.fleet.scaling.reference_density_kg_m3;
    let vf = fleet.surfaces()[0].linear_flutter_airspeed_m_s(rho);
    let mut driver = StepDriver::new(fleet);
    let dt = config.step_s();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let pitch_noise = Normal::new(0.0, pitch_noise_rad).unwrap();
    let plunge_noise = Normal::new(0.0, plunge_noise_m).unwrap();
    let mut csv = String::from(if with_excitation { "time_s,airspeed_m_s,pitch_rad,plunge_m,commanded_deflection_rad\n" } else { "time_s,airspeed_m_s,pitch_rad,plunge_m\n" });
    let mut schedule: Vec<(f64, f64, f64)> = Vec::new(); // raps: (start time, width, deflection)
    let mut t = 0.0;
    let mut u_prev = shares[0] * vf;
    let mut segments = Vec::new(); // airspeed: (t0, t1, u0, u1), holds and ramps
    for &s in shares {
        let u = s * vf;
        if (u - u_prev).abs() > 0.0 {
            let ramp = (u - u_prev).abs() / 5.0;
            segments.push((t, t + ramp, u_prev, u));
            t += ramp;
        }
        segments.push((t, t + hold_s, u, u));
        for &(r, width) in raps {
            schedule.push((t + r, width, 1f64.to_radians() * if schedule.len() % 2 == 0 { 1.0 } else { -1.0 }));
        }
        t += hold_s;
        u_prev = u;
    }
    let steps = (t / dt) as u64;
    let mut command = 0.0;
    for k in 0..steps {
        let time = k as f64 * dt;
        let seg = segments.iter().find(|s| time < s.1).unwrap_or(segments.last().unwrap());
        let u = seg.2 + (seg.3 - seg.2) * ((time - seg.0) / (seg.1 - seg.0)).clamp(0.0, 1.0);
        if k % 10 == 0 {
            driver.apply(Input::AirData { airspeed_m_s: u, density_kg_m3: rho }, |_| {});
        }
        let rap = schedule.iter().find(|(at, width, _)| time >= *at && time < at + width).map_or(0.0, |r| r.2);
        if rap != command {
            command = rap;
            driver.apply(Input::Command { surface: 0, deflection_rad: command }, |_| {});
        }
        driver.step(|e| {
            if let StepEvent::Sample(s) = e {
                let _ = write!(csv, "{:.4},{:.4},{:.6e},{:.6e}", s.sim_time_s, s.airspeed_m_s, s.pitch_rad + pitch_noise.sample(&mut rng), s.plunge_m + plunge_noise.sample(&mut rng));
                let _ = if with_excitation { writeln!(csv, ",{:.6e}", s.command_rad) } else { writeln!(csv) };
            }
        });
    }
    (csv, vf, config)
}

fn analyze(csv: &str, name: &str) -> serde_json::Value {
    let dir = std::env::temp_dir().join(format!("freeplay-analyze-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("points.csv");
    std::fs::write(&path, csv).unwrap();
    if std::env::var_os("FP_KEEP").is_some() {
        std::fs::write(format!("/tmp/points-{name}.csv"), csv).unwrap();
    }
    let out = Command::new(env!("CARGO_BIN_EXE_freeplay"))
        .args(["analyze", path.to_str().unwrap(), "--signal", "pitch_rad", "--signal", "plunge_m", "--json", "--plot"])
        .arg(dir.join("vg.png"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(std::fs::metadata(dir.join("vg.png")).unwrap().len() > 10_000, "the V–g plot is written");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    v
}

/// Checks every test point's two structural modes against the model's and
/// the prediction against V_f; returns the prediction's error.
fn check(v: &serde_json::Value, vf: f64, config: &Config, shares: &[f64], tolerance: f64) -> f64 {
    let points = v["test_points"].as_array().unwrap();
    assert_eq!(points.len(), shares.len(), "one test point per hold: {v:#}");
    let spec = &config.fleet;
    for (p, share) in points.iter().zip(shares) {
        let u = p["airspeed_m_s"].as_f64().unwrap();
        assert!((u - share * vf).abs() < 0.5, "test point at {u} m/s, flown at {}", share * vf);
        let model = model_modes(&spec.section, 1.0, &spec.scaling, u, spec.scaling.reference_density_kg_m3).unwrap();
        let modes = p["modes"].as_array().unwrap();
        eprintln!("{u:.1} m/s: model {model:.4?}; identified {:?}", modes.iter().map(|m| (m["frequency_hz"].as_f64().unwrap(), m["damping_ratio"].as_f64().unwrap(), m["damping_ratio_sd"].as_f64().unwrap())).collect::<Vec<_>>());
        for (f_model, z_model) in model {
            let nearest = modes
                .iter()
                .min_by(|a, b| (a["frequency_hz"].as_f64().unwrap() - f_model).abs().total_cmp(&(b["frequency_hz"].as_f64().unwrap() - f_model).abs()))
                .unwrap_or_else(|| panic!("no mode at {u} m/s: {p:#}"));
            let f = nearest["frequency_hz"].as_f64().unwrap();
            let z = nearest["damping_ratio"].as_f64().unwrap();
            assert!((f - f_model).abs() <= 0.03 * f_model, "{u:.1} m/s: frequency {f:.3} Hz, model {f_model:.3} Hz");
            assert!((z - z_model).abs() <= 0.01f64.max(0.15 * z_model), "{u:.1} m/s: damping {z:.4}, model {z_model:.4}");
        }
    }
    let p = &v["flutter_prediction"];
    eprintln!("predictions {} (V_f {vf:.2})", v["predictions"]);
    let predicted = p["airspeed_m_s"].as_f64().unwrap_or_else(|| panic!("no prediction: {v:#}"));
    let error = (predicted - vf).abs() / vf;
    assert!(error <= tolerance, "predicted {predicted:.2} m/s ({}) vs the model's linear V_f {vf:.2} m/s: {:.1} %", p["method"], 100.0 * error);
    let interval = p["interval_m_s"].as_array().unwrap();
    assert!(interval[0].as_f64().unwrap() <= predicted && predicted <= interval[1].as_f64().unwrap(), "{p}");
    error
}

#[test]
fn four_test_points_below_flutter_predict_the_linear_flutter_airspeed() {
    let shares = [0.6, 0.7, 0.8, 0.9];
    let (csv, vf, config) = fly(&shares, 8.0, &[(2.0, 0.05), (5.0, 0.05)], 2e-4, 2e-4, 1, false);
    let v = analyze(&csv, "a");
    let error = check(&v, vf, &config, &shares, 0.05);
    eprintln!("predicted within {:.2} % of V_f = {vf:.2} m/s", 100.0 * error);
}

#[test]
fn other_points_and_more_noise_still_predict_within_five_percent() {
    // Three uneven points, other rap times, noise twice as large.
    let shares = [0.55, 0.72, 0.86];
    let (csv, vf, config) = fly(&shares, 8.0, &[(1.5, 0.05), (4.5, 0.05)], 4e-4, 4e-4, 7, false);
    let v = analyze(&csv, "b");
    check(&v, vf, &config, &shares, 0.05);
}

#[test]
fn raps_of_any_width_give_free_decays_where_the_excitation_is_measured() {
    // Raps as a live driver delivers them under load: some long (a stalled
    // driver holds the stick), some short, some close together. The forced
    // response while the stick is held is not a free decay; with the
    // commanded deflection in the CSV, analyze waits for it to end.
    for (case, (shares, raps, noise, seed)) in [
        (vec![0.6, 0.7, 0.8, 0.9], vec![(1.0, 0.4), (4.0, 0.02)], 2e-4, 3),
        (vec![0.58, 0.74, 0.87], vec![(1.5, 0.25), (3.0, 0.6), (5.5, 0.05)], 5e-4, 11),
    ]
    .into_iter()
    .enumerate()
    {
        let (csv, vf, config) = fly(&shares, 8.0, &raps, noise, noise, seed, true);
        let v = analyze(&csv, &format!("w{case}"));
        assert_eq!(v["excitation"], "commanded_deflection_rad", "the excitation column is found by its name");
        let points = v["test_points"].as_array().unwrap();
        assert!(points.iter().all(|p| p["decays"].as_u64().unwrap() as usize == raps.len()), "one decay per rap: {v:#}");
        check(&v, vf, &config, &shares, 0.05);
    }
}


fn python() -> std::path::PathBuf {
    match std::env::var_os("FREEPLAY_PYTHON") {
        Some(p) => p.into(),
        None => std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python"),
    }
}

fn freeplay(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_freeplay")).args(args).output().unwrap()
}

/// A log written by the PyPI MCAP writer (Float64 airspeed and command, no
/// freeplay metadata) is flown by `resim`, the result replays bit for bit,
/// and `analyze` finds the model's modes and flutter airspeed in it.
#[test]
fn resim_flies_a_foreign_log_and_analyze_reads_the_result() {
    let dir = std::env::temp_dir().join(format!("freeplay-resim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("rig.mcap");
    let out = Command::new(python())
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/interop/foreign_log.py"))
        .args([log.to_str().unwrap(), "--points", "50,60,68,77", "--hold", "6", "--bad"])
        .output()
        .expect("python runs (launch-scripts/test.sh makes .venv, or set FREEPLAY_PYTHON)");
    assert!(out.status.success(), "foreign_log.py: {}", String::from_utf8_lossy(&out.stderr));
    let log_s = log.to_str().unwrap();
    let foreign = freeplay(&["replay", "--check", log_s]);
    assert!(!foreign.status.success() && String::from_utf8_lossy(&foreign.stderr).contains("not a freeplay recording"), "the log carries no freeplay metadata");

    let config = dir.join("linear.toml");
    std::fs::write(&config, CONFIG.replace("name = \"wing\"", "name = \"stabilator\"")).unwrap();
    let recording = dir.join("resim.mcap");
    let r = freeplay(&["resim", log_s, "--config", config.to_str().unwrap(), "--airspeed-topic", "/adc/tas", "--command-topic", "stabilator=/fcs/stab_cmd", "--out", recording.to_str().unwrap(), "--json"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!((summary["refused_airspeed"].as_u64(), summary["refused_command"].as_u64()), (Some(1), Some(1)), "the NaN airspeed and the 45° command are refused: {summary}");
    assert!(summary["inputs"].as_u64().unwrap() > 1000);

    let check = freeplay(&["replay", "--check", recording.to_str().unwrap()]);
    assert!(check.status.success() && String::from_utf8_lossy(&check.stdout).contains("identical"), "{}{}", String::from_utf8_lossy(&check.stdout), String::from_utf8_lossy(&check.stderr));

    let a = freeplay(&["analyze", recording.to_str().unwrap(), "--json"]);
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    let v: serde_json::Value = serde_json::from_slice(&a.stdout).unwrap();
    let points = v["test_points"].as_array().unwrap();
    assert_eq!(points.len(), 4, "{v:#}");
    for (p, flown) in points.iter().zip([50.0, 60.0, 68.0, 77.0]) {
        assert!((p["airspeed_m_s"].as_f64().unwrap() - flown).abs() < 0.5);
        for model in p["model_modes"].as_array().unwrap() {
            let (f_model, z_model) = (model["frequency_hz"].as_f64().unwrap(), model["damping_ratio"].as_f64().unwrap());
            let found = p["modes"].as_array().unwrap().iter().any(|m| {
                (m["frequency_hz"].as_f64().unwrap() / f_model - 1.0).abs() < 0.005 && (m["damping_ratio"].as_f64().unwrap() - z_model).abs() < 0.002
            });
            assert!(found, "{flown} m/s: no mode at the model's {f_model:.3} Hz, ζ {z_model:.4}: {p:#}");
        }
    }
    let vf = v["model_linear_flutter_airspeed_m_s"].as_f64().unwrap();
    let predicted = v["flutter_prediction"]["airspeed_m_s"].as_f64().unwrap();
    assert!((predicted / vf - 1.0).abs() < 0.05, "predicted {predicted:.1} m/s, model V_f {vf:.1} m/s");
    let _ = std::fs::remove_dir_all(&dir);
}
