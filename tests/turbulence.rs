//! Turbulence through the model (issue 33), checked against what freeplay
//! did not write:
//! - the gust's transfer function and the simulated response spectrum
//!   against an independent NumPy/SciPy model written from the equations
//!   (tests/interop/gust_reference.py), for the Dryden and the von Kármán
//!   spectra;
//! - a recording made before the gust existed, replayed by this build: zero
//!   gust changes nothing, bit for bit (but the flutter airspeed this issue
//!   corrected on purpose);
//! - seeds: the same seed, the same numbers; another seed, others.

use std::path::{Path, PathBuf};
use std::process::Command;

use freeplay::excitation::turbulence::TurbulenceSpec;
use freeplay::surface::{Change, Fleet, FleetSpec, Sample, SurfaceSpec, TurbulenceField, TurbulenceOverride};

mod common;
use common::python;

fn freeplay(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(args).output().expect("freeplay runs");
    assert!(out.status.success(), "freeplay {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    out
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("freeplay-turbulence-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The reference script's figures for one spectrum at 60 m/s on the linear
/// law: 2400 s of turbulence sampled at 250 Hz.
fn against_the_reference(dir: &Path, model: &str, seed: &str) -> serde_json::Value {
    let response = dir.join("response.json");
    let out = freeplay(&["gust-response", "--stiffness", "linear", "--airspeed-m-s", "60", "--frequencies-hz", "0:25:0.25", "--json"]);
    std::fs::write(&response, &out.stdout).unwrap();
    let csv = dir.join(format!("{model}.csv"));
    // V = 60 / (b ω_θ); 2400 s = 150800 τ; samples every 4 ms.
    let v = (60.0 / (0.5 * 20.0 * std::f64::consts::PI)).to_string();
    freeplay(&[
        "simulate", "--stiffness", "linear", "--speed", &v, "--duration", "150800", "--turbulence", &format!("{model}:1.69"), "--seed", seed,
        "--no-analysis", "--csv", csv.to_str().unwrap(), "--csv-interval", "0.25132741228718347",
    ]);
    let report = dir.join(format!("{model}.json"));
    let status = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/interop/gust_reference.py"))
        .args(["--model", model, "--freeplay-response"])
        .arg(&response)
        .arg("--csv")
        .arg(&csv)
        .args(["--airspeed-m-s", "60", "--sigma-w", "1.69", "--scale-length", "533.4", "--out"])
        .arg(&report)
        .status()
        .expect("the reference model runs");
    assert!(status.success(), "gust_reference.py failed");
    serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap()
}

#[test]
fn the_gust_response_matches_an_independent_model() {
    let dir = temp("reference");
    for (model, seed) in [("dryden", "3"), ("vonkarman", "11")] {
        let r = against_the_reference(&dir, model, seed);
        eprintln!("{model}: {r}");
        // A steady gust: the static aeroelastic answer, from the formula, the
        // independent model and freeplay alike.
        let formula = r["static_formula_rad_per_m_s"].as_f64().unwrap();
        for key in ["static_model_rad_per_m_s", "static_freeplay_rad_per_m_s"] {
            let v = r[key].as_f64().unwrap();
            assert!(((v - formula) / formula).abs() < 1e-9, "{key} {v} against the formula {formula}");
        }
        // The frequency response (untransformed model against freeplay's).
        let diff = r["response_max_relative_difference_2_20_hz"].as_f64().unwrap();
        assert!(diff < 1e-6, "{model}: |H| differs by {diff} of itself over 2–20 Hz");
        // The simulated pitch spectrum against |H|²·Φ_w, within 5 % in each
        // third of 2–20 Hz and in the median over it.
        for band in r["spectrum_bands"].as_array().unwrap() {
            let ratio = band["ratio"].as_f64().unwrap();
            assert!((ratio - 1.0).abs() < 0.05, "{model}: simulated over predicted {ratio} at {}–{} Hz", band["from_hz"], band["to_hz"]);
        }
        let median = r["spectrum_median_ratio_2_20_hz"].as_f64().unwrap();
        assert!((median - 1.0).abs() < 0.05, "{model}: median ratio {median}");
        // The gust itself has the standard's spectrum (von Kármán's exact
        // one: the rational fit is within 1.5 %).
        let gust = r["gust_spectrum_median_ratio"].as_f64().unwrap();
        assert!((gust - 1.0).abs() < 0.05, "{model}: the gust's spectrum over the standard's: {gust}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `simulate --turbulence` prints the same numbers for the same seed, other
/// numbers for another seed.
#[test]
fn a_seed_fixes_the_numbers_and_another_seed_changes_them() {
    let run = |seed: &str| {
        let out = freeplay(&["simulate", "--stiffness", "freeplay:0.3", "--speed", "1.6", "--duration", "4000", "--turbulence", "vonkarman:moderate", "--seed", seed, "--json"]);
        let mut v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v.as_object_mut().unwrap().remove("elapsed_s");
        v
    };
    let (a, b, c) = (run("7"), run("7"), run("8"));
    assert_eq!(a, b, "the same seed, the same run");
    assert_ne!(a["final_state"], c["final_state"], "another seed, another run");
    assert_ne!(a["response"]["pitch_rms_rad"], c["response"]["pitch_rms_rad"]);
    assert!(a["response"]["gust_rms_m_s"].as_f64().unwrap() > 1.0, "moderate turbulence flew: {}", a["response"]);
}

/// A recording made before the gust existed (tests/data, the committed
/// freeplay-ramp of 064d35f) replays on this build bit for bit, every field
/// of every state compared. Left out: the flutter airspeed and margin that
/// a later build corrected on purpose (87.28 → 87.43 m/s), and the
/// detector's outputs, which issue 34 changed on purpose (an accel run's
/// growing orbit is flagged sooner).
#[test]
fn zero_gust_changes_nothing_in_a_recording_made_before_the_gust() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/pre-turbulence-freeplay-ramp.mcap");
    let fixture = fixture.to_str().unwrap();
    let ignore = ["--ignore-field", "linear_flutter_airspeed_m_s", "--ignore-field", "flutter_margin"];
    let out = freeplay(&[&["replay", "--check", "--json", "--ignore-field", "detector"][..], &ignore, &[fixture]].concat());
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["identical"], true, "{report}");
    // Every state of the 19 s run (one a step).
    assert!(report["messages_compared"].as_u64().unwrap() >= 19_000, "{report}");
    // The detector's outputs are what differs beside those two.
    let with_detector = Command::new(env!("CARGO_BIN_EXE_freeplay")).args([&["replay", "--check", "--json"][..], &ignore, &[fixture]].concat()).output().unwrap();
    assert_eq!(with_detector.status.code(), Some(1));
    let report: serde_json::Value = serde_json::from_slice(&with_detector.stdout).unwrap();
    let topic = report["first_mismatch"]["topic"].as_str().unwrap();
    assert!(topic.ends_with("/flutter_status") || topic.ends_with("/lco_flag"), "{report}");
}

fn run(fleet: &mut Fleet, steps: std::ops::Range<u64>) -> Vec<Sample> {
    let mut out = Vec::new();
    for k in steps {
        fleet.step(k, |s| out.push(*s));
    }
    out
}

fn bits(samples: &[Sample]) -> Vec<[u64; 6]> {
    samples.iter().map(|s| [s.pitch_rad, s.plunge_m, s.pitch_rate_rad_s, s.induced_flow_m_s, s.gust_velocity_m_s, s.status.amplitude_rad].map(f64::to_bits)).collect()
}

/// In the core: turbulence on at σ_w = 0, or a measured gust of exactly 0,
/// steps bit for bit as no turbulence at all; on, it moves the section, the
/// same way for the same seed, and the surfaces that share the fleet's seed
/// fly the same air while one with its own seed flies other air.
#[test]
fn the_fleet_flies_its_turbulence_deterministically() {
    let calm = || FleetSpec { initial_airspeed_m_s: 50.0, ..FleetSpec::default() };
    let reference = bits(&run(&mut Fleet::new(calm()).unwrap(), 0..3000));
    let silent = FleetSpec { turbulence: TurbulenceSpec { enabled: true, sigma_w_m_s: 0.0, ..TurbulenceSpec::default() }, ..calm() };
    assert_eq!(bits(&run(&mut Fleet::new(silent).unwrap(), 0..3000)), reference, "σ_w = 0 changes nothing");
    let mut measured = Fleet::new(calm()).unwrap();
    measured.apply_gust(0.0);
    assert_eq!(bits(&run(&mut measured, 0..3000)), reference, "a measured gust of 0 changes nothing");

    let mut spec = FleetSpec { turbulence: TurbulenceSpec { enabled: true, sigma_w_m_s: 2.0, seed: 5, ..TurbulenceSpec::default() }, ..calm() };
    spec.surfaces.push(SurfaceSpec { name: "twin".into(), ..SurfaceSpec::default() });
    spec.surfaces.push(SurfaceSpec { name: "elsewhere".into(), turbulence: Some(TurbulenceOverride { seed: Some(6), ..Default::default() }), ..SurfaceSpec::default() });
    let samples = run(&mut Fleet::new(spec.clone()).unwrap(), 0..3000);
    let of = |i: usize| samples.iter().filter(|s| s.surface == i).copied().collect::<Vec<_>>();
    assert_ne!(bits(&of(0)), reference, "the gust moved the section");
    assert_eq!(bits(&of(0)), bits(&of(1)), "one atmosphere: the twin flies the same air");
    assert_ne!(bits(&of(0)), bits(&of(2)), "its own seed, other air");
    assert_eq!(bits(&samples), bits(&run(&mut Fleet::new(spec.clone()).unwrap(), 0..3000)), "the same run again");

    // A run-time change of σ_w (what the parameter does) is a function of
    // the step it takes effect at, like any input.
    let changed = |at: u64| {
        let mut fleet = Fleet::new(spec.clone()).unwrap();
        let mut out = run(&mut fleet, 0..at);
        fleet.apply_change(&Change::Turbulence { surface: Some(0), field: TurbulenceField::SigmaW, value: 6.0 });
        out.extend(run(&mut fleet, at..3000));
        out
    };
    let (a, b) = (changed(1000), changed(1000));
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(bits(&a[..3000]), bits(&samples[..3000]), "nothing changes before the change");
    assert_ne!(bits(&a), bits(&samples), "the change took effect");
    // Off clears the gust from the next step on.
    let mut fleet = Fleet::new(spec.clone()).unwrap();
    run(&mut fleet, 0..500);
    fleet.apply_change(&Change::Turbulence { surface: None, field: TurbulenceField::Enabled, value: 0.0 });
    assert!(run(&mut fleet, 500..600).iter().all(|s| s.gust_velocity_m_s == 0.0));
}
