//! `freeplay analyze` on flight-test points flown in turbulence alone, no
//! raps (issue 34, item 4): the linear-law section in Dryden turbulence from
//! an independent NumPy/SciPy model (tests/interop/turbulence_test_points.py),
//! pitch and plunge at 200 Hz with sensor noise, six points at 0.6–0.9 of its
//! flutter airspeed, several seeds. The modes come from the response's
//! correlations (output-only), against the model's eigenvalues; the
//! uncertainty is honest (errors / σ of order one) and shrinks with the
//! record; a prediction, when made, is within 10 % and its interval holds
//! the truth; short points never give a confident wrong one.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::python;

const AIRSPEEDS: &str = "53,58,63,68,73,78";

/// Flies the points with the independent model and runs `analyze` on them:
/// (analyze's JSON, the truth's JSON).
fn fly_and_analyze(dir: &Path, seconds: f64, seed: u64) -> (serde_json::Value, serde_json::Value) {
    let csv = dir.join(format!("points-{seconds}-{seed}.csv"));
    let truth = dir.join(format!("truth-{seconds}-{seed}.json"));
    let status = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/interop/turbulence_test_points.py"))
        .args(["--airspeeds-m-s", AIRSPEEDS, "--seconds", &seconds.to_string(), "--sigma-w", "1.7", "--seed", &seed.to_string(), "--out"])
        .arg(&csv)
        .arg("--truth")
        .arg(&truth)
        .status()
        .expect("the independent model runs (launch-scripts/test.sh makes .venv, or set FREEPLAY_PYTHON)");
    assert!(status.success(), "turbulence_test_points.py failed");
    let plot = dir.join(format!("vg-{seconds}-{seed}.png"));
    let out = Command::new(env!("CARGO_BIN_EXE_freeplay"))
        .arg("analyze")
        .arg(&csv)
        .args(["--signal", "pitch_rad", "--signal", "plunge_m", "--json", "--plot"])
        .arg(&plot)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(std::fs::metadata(&plot).unwrap().len() > 10_000, "the V–g plot is written");
    (serde_json::from_slice(&out.stdout).unwrap(), serde_json::from_str(&std::fs::read_to_string(&truth).unwrap()).unwrap())
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("freeplay-analyze-turbulence-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The identified mode nearest the truth's flutter mode (the lower one, the
/// one that loses its damping) at each point: (truth f, truth ζ, f, ζ, σζ).
fn flutter_modes(analysis: &serde_json::Value, truth: &serde_json::Value) -> Vec<(f64, f64, f64, f64, f64)> {
    let points = analysis["test_points"].as_array().unwrap();
    let truths = truth["points"].as_array().unwrap();
    assert_eq!(points.len(), truths.len(), "one test point per airspeed: {analysis:#}");
    points
        .iter()
        .zip(truths)
        .map(|(p, t)| {
            assert_eq!(p["method"], "response correlation", "no raps: the modes come from the correlations: {p}");
            assert_eq!(p["decays"], 0, "a burst of random response is not a free decay: {p}");
            let (tf, tz) = (f(&t["modes"][0]["frequency_hz"]), f(&t["modes"][0]["damping_ratio"]));
            let m = p["modes"]
                .as_array()
                .unwrap()
                .iter()
                .min_by(|a, b| (f(&a["frequency_hz"]) - tf).abs().total_cmp(&(f(&b["frequency_hz"]) - tf).abs()))
                .unwrap_or_else(|| panic!("no mode at {}: {p:#}", p["airspeed_m_s"]));
            (tf, tz, f(&m["frequency_hz"]), f(&m["damping_ratio"]), f(&m["damping_ratio_sd"]))
        })
        .collect()
}

#[test]
fn turbulence_only_points_give_the_flutter_mode_and_an_honest_prediction() {
    let dir = temp("long");
    let (mut within, mut total, mut z2, mut predicted) = (0, 0, 0.0, 0);
    for seed in 1..=4 {
        let (analysis, truth) = fly_and_analyze(&dir, 120.0, seed);
        let vf = f(&truth["flutter_airspeed_m_s"]);
        for (tf, tz, mf, mz, sz) in flutter_modes(&analysis, &truth) {
            eprintln!("seed {seed}: truth {tf:.3} Hz ζ {tz:.4}; found {mf:.3} Hz ζ {mz:.4} ± {sz:.4}");
            assert!((mf / tf - 1.0).abs() <= 0.03, "seed {seed}: frequency {mf:.3} Hz against {tf:.3} Hz");
            total += 1;
            within += ((mz - tz).abs() <= 0.01f64.max(0.3 * tz)) as usize;
            z2 += ((mz - tz) / sz).powi(2);
        }
        let p = &analysis["flutter_prediction"];
        eprintln!("seed {seed}: prediction {p} (truth {vf:.2} m/s)");
        if !p.is_null() {
            predicted += 1;
            let v = f(&p["airspeed_m_s"]);
            assert!((v / vf - 1.0).abs() <= 0.10, "seed {seed}: predicted {v:.1} m/s, truth {vf:.1} m/s");
            let lower = f(&p["interval_m_s"][0]);
            let upper = p["interval_m_s"][1].as_f64().unwrap_or(f64::INFINITY);
            assert!(lower <= vf && vf <= upper, "seed {seed}: the interval {lower:.1}–{upper:.1} m/s misses {vf:.1} m/s");
        }
    }
    let rms = (z2 / total as f64).sqrt();
    eprintln!("damping within max(0.01, 30 %) at {within} of {total} points; error/σ RMS {rms:.2}; {predicted} of 4 seeds predicted");
    // The damping of 120 s of random response is known to about
    // 1/√(π ζ f T) ≈ 9 % at best (docs/analysis.md): 30 % is 3σ of the
    // ideal estimator, and this one is 1.3× it. So "every point" is not a
    // property any estimator has on every seed; 90 % of points is.
    assert!(within as f64 >= 0.9 * total as f64, "damping within max(0.01, 30 %) at only {within} of {total} points");
    assert!((0.5..2.0).contains(&rms), "the damping's σ is not honest: error/σ RMS {rms:.2}");
    assert!(predicted >= 2, "only {predicted} of 4 seeds gave a prediction");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_uncertainty_shrinks_with_the_record_and_short_points_are_never_confidently_wrong() {
    let dir = temp("short");
    let sigma = |seconds: f64, seed: u64| -> (f64, serde_json::Value, f64) {
        let (analysis, truth) = fly_and_analyze(&dir, seconds, seed);
        let modes = flutter_modes(&analysis, &truth);
        let mean = modes.iter().map(|m| m.4).sum::<f64>() / modes.len() as f64;
        (mean, analysis["flutter_prediction"].clone(), f(&truth["flutter_airspeed_m_s"]))
    };
    let (long, _, _) = sigma(120.0, 5);
    for (seconds, seed) in [(30.0, 5), (30.0, 6), (20.0, 7), (20.0, 8)] {
        let (short, prediction, vf) = sigma(seconds, seed);
        eprintln!("seed {seed}: mean σζ of the flutter mode {short:.4} at {seconds} s, {long:.4} at 120 s (seed 5); prediction {prediction}");
        assert!(short > 1.5 * long, "σζ {short:.4} from {seconds} s points is not larger than {long:.4} from 120 s");
        if !prediction.is_null() {
            let lower = f(&prediction["interval_m_s"][0]);
            let upper = prediction["interval_m_s"][1].as_f64().unwrap_or(f64::INFINITY);
            assert!(lower <= vf && vf <= upper, "{seconds} s points: the interval {lower:.1}–{upper:.1} m/s misses {vf:.1} m/s");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
