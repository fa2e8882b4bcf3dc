//! The probability-of-flutter model (thesis §4.9): its distribution checks,
//! the integral against large Monte Carlo runs, monotonicity, `--hours-to`,
//! and the project's own V_nf(δ) against the thesis line.

use std::process::Command;

use freeplay::analysis::risk::{model_vnf, wilson_interval, RiskModel, RiskParams, VnfLaw};
use freeplay::model::SectionParams;

fn thesis_model() -> RiskModel {
    RiskModel::new(RiskParams::default(), VnfLaw::thesis()).unwrap()
}

#[test]
fn distribution_checks_match_the_thesis() {
    let model = thesis_model();
    assert!((model.amplitude_cdf(0.034) - 0.80).abs() < 0.005, "P(Y ≤ 0.034°) = {}", model.amplitude_cdf(0.034));
    assert!((model.amplitude_sf(1.0) - 0.000678).abs() < 5e-6, "P(Y > 1°) = {}", model.amplitude_sf(1.0));
    assert!((model.growth_factor(5000.0) - 1.0).abs() < 1e-15);
    assert_eq!(model.growth_factor(0.0), 0.0);
}

#[test]
fn integral_agrees_with_large_monte_carlo() {
    let model = thesis_model();
    for hours in [3000.0, 5000.0, 8000.0] {
        let p = model.probability(hours);
        let mc = model.monte_carlo(hours, 4_000_000, 7);
        assert!(mc.resolved);
        assert!(mc.ci95[0] <= p && p <= mc.ci95[1], "{hours} h: integral {p}, Monte Carlo {} {:?}", mc.estimate, mc.ci95);
    }
}

#[test]
fn probability_grows_with_flight_hours() {
    let model = thesis_model();
    let mut previous = model.probability(0.0);
    assert_eq!(previous, 0.0, "no free play just after maintenance");
    for i in 1..=60 {
        let p = model.probability(i as f64 * 200.0);
        assert!(p >= previous, "P fell from {previous} to {p} at {} h", i * 200);
        previous = p;
    }
    assert!(previous > 0.01);
}

#[test]
fn hours_to_inverts_the_probability() {
    let model = thesis_model();
    for target in [1e-6, 1e-4, 1e-3] {
        let hours = model.hours_to(target, 1e5).unwrap();
        let p = model.probability(hours);
        assert!((p - target).abs() < 1e-3 * target, "{target}: P({hours} h) = {p}");
    }
    assert_eq!(model.hours_to(0.999999, 100.0), None);
}

#[test]
fn small_monte_carlo_says_when_it_cannot_resolve() {
    let model = thesis_model();
    let p = model.probability(2000.0);
    assert!(p > 1e-6 && p < 1e-4, "{p}");
    let mc = model.monte_carlo(2000.0, 10_000, 2020);
    assert!(!mc.resolved, "10⁴ samples cannot resolve {p}");
    assert!(mc.ci95[1] >= p);
    // Same seed, same answer.
    assert_eq!(mc, model.monte_carlo(2000.0, 10_000, 2020));
}

#[test]
fn wilson_interval_with_no_events() {
    let [lo, hi] = wilson_interval(0, 10_000);
    assert_eq!(lo, 0.0);
    let z2 = 1.959963984540054f64.powi(2);
    assert!((hi - z2 / (10_000.0 + z2)).abs() < 1e-12);
}

#[test]
fn model_vnf_follows_the_thesis_line() {
    let grid: Vec<f64> = (0..=20).map(|i| i as f64 * 0.05).collect();
    let VnfLaw::Table { freeplay_deg, speed } = model_vnf(&SectionParams::default(), &grid, 3.0).unwrap() else { panic!("a table") };
    for (d, v) in freeplay_deg.iter().zip(&speed) {
        let line = 2.7829 - 1.5983 * d;
        assert!((v - line).abs() < 0.05, "δ = {d}°: model {v}, thesis line {line}");
    }
    // And the risk it implies is of the same order as the thesis line's.
    let from_model = RiskModel::new(RiskParams::default(), VnfLaw::Table { freeplay_deg, speed }).unwrap().probability(5000.0);
    let from_line = thesis_model().probability(5000.0);
    assert!(from_model / from_line > 0.5 && from_model / from_line < 2.0, "{from_model} vs {from_line}");
}

#[test]
fn risk_cli_json_and_errors() {
    let bin = env!("CARGO_BIN_EXE_freeplay");
    let out = Command::new(bin).args(["risk", "--hours", "1000,5000", "--hours-to", "1e-4", "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["vnf"], "thesis");
    let points = v["points"].as_array().unwrap();
    assert_eq!(points.len(), 2);
    assert_eq!(points[0]["monte_carlo"]["samples"], 10_000);
    assert_eq!(points[0]["monte_carlo"]["seed"], 2020);
    assert!(points[0]["probability"].as_f64().unwrap() < points[1]["probability"].as_f64().unwrap());
    assert!((v["checks"]["p_freeplay_le_mean"].as_f64().unwrap() - 0.80).abs() < 0.005);
    assert!(v["hours_to"]["hours"].as_f64().unwrap() > 1000.0);
    let dir = std::env::temp_dir().join(format!("freeplay-risk-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("risk.png");
    let out = Command::new(bin).args(["risk", "--samples", "0", "--plot", png.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    std::fs::remove_dir_all(&dir).unwrap();
    for bad in [&["risk", "--hours-to", "2"][..], &["risk", "--hours", "-5"], &["risk", "--gamma-shape", "0"]] {
        let out = Command::new(bin).args(bad).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{bad:?}: {}", String::from_utf8_lossy(&out.stderr));
    }
}

#[test]
fn model_vnf_is_cached_per_model() {
    let bin = env!("CARGO_BIN_EXE_freeplay");
    let cache = std::env::temp_dir().join(format!("freeplay-cache-{}", std::process::id()));
    let run = |mu: &str| {
        let out = Command::new(bin)
            .args(["risk", "--vnf", "model", "--vnf-max-deg", "0.2", "--samples", "0", "--hours", "5000", "--mu", mu, "--json"])
            .env("XDG_CACHE_HOME", &cache)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let first = run("50");
    let files = || std::fs::read_dir(cache.join("freeplay")).unwrap().count();
    assert_eq!(files(), 1);
    assert_eq!(run("50")["vnf_law"], first["vnf_law"], "the cached law is the computed one");
    assert_eq!(files(), 1, "same model, same entry");
    assert_ne!(run("60")["vnf_law"], first["vnf_law"]);
    assert_eq!(files(), 2, "another model, another entry");
    std::fs::remove_dir_all(&cache).unwrap();
}
