//! `freeplay watch --random-forcing` on a measured signal in turbulence
//! (issue 34): the pitch of the linear-law section in Dryden turbulence,
//! from an independent NumPy/SciPy model (tests/interop/turbulence_signal.py),
//! at 200 Hz with sensor noise, fed to the `MeasuredSignal` that `watch`
//! runs. The forced random response of the stable section raises no flag
//! (airspeeds 50–80 m/s, light to moderate gusts, several seeds); an LCO
//! riding on it is flagged; and without the option the cycle tests alone
//! do raise false alarms on the same signals (what the issue reported).

use std::path::{Path, PathBuf};
use std::process::Command;

use freeplay::detect::measured::MeasuredSignal;
use freeplay::detect::DetectorConfig;

mod common;
use common::python;

fn signal(dir: &Path, airspeed_m_s: f64, sigma_w: f64, seed: u64, lco_rad: f64, seconds: f64) -> Vec<(f64, f64)> {
    let out = dir.join(format!("signal-{airspeed_m_s}-{sigma_w}-{seed}-{lco_rad}.csv"));
    let status = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/interop/turbulence_signal.py"))
        .args(["--airspeed-m-s", &airspeed_m_s.to_string(), "--sigma-w", &sigma_w.to_string(), "--seconds", &seconds.to_string(), "--seed", &seed.to_string()])
        .args(["--lco-amplitude-rad", &lco_rad.to_string(), "--lco-hz", "4.5", "--out"])
        .arg(&out)
        .status()
        .expect("the independent model runs");
    assert!(status.success(), "turbulence_signal.py failed");
    std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let (t, x) = l.split_once(',').unwrap();
            (t.parse().unwrap(), x.parse().unwrap())
        })
        .collect()
}

/// (first time the flag rose, share of samples after 10 s with it up).
fn watch(samples: &[(f64, f64)], random_forcing: bool) -> (Option<f64>, f64) {
    let mut s = MeasuredSignal::new(DetectorConfig::default(), 1.0);
    s.set_randomly_forced(random_forcing);
    let (mut first, mut up, mut late) = (None, 0usize, 0usize);
    for &(t, x) in samples {
        let status = *s.push((t * 1e9) as i64, x).expect("a good sample");
        if status.flag && first.is_none() {
            first = Some(t);
        }
        if t >= 10.0 {
            late += 1;
            up += status.flag as usize;
        }
    }
    (first, up as f64 / late as f64)
}

fn temp() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("freeplay-watch-turbulence-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn the_forced_response_of_a_stable_section_raises_no_flag_and_an_lco_on_it_does() {
    let dir = temp();
    let mut alarms_without = 0;
    let cases = [(50.0, 1.7, 1u64), (60.0, 1.7, 2), (60.0, 3.1, 3), (70.0, 1.7, 4), (80.0, 1.7, 5), (80.0, 3.1, 6)];
    for (airspeed, sigma, seed) in cases {
        let samples = signal(&dir, airspeed, sigma, seed, 0.0, 60.0);
        let rms = (samples.iter().map(|s| s.1 * s.1).sum::<f64>() / samples.len() as f64).sqrt();
        assert!(rms > 1e-3, "the gusts moved the section: {rms} rad rms");
        let (first, _) = watch(&samples, true);
        assert!(first.is_none(), "{airspeed} m/s, σ_w {sigma}, seed {seed}: flag up at {first:?} s on a stable section's forced response");
        alarms_without += watch(&samples, false).0.is_some() as usize;
        // An LCO of three times the forced response's RMS riding on it.
        let with_lco = signal(&dir, airspeed, sigma, seed, 3.0 * rms, 40.0);
        let (first, share) = watch(&with_lco, true);
        assert!(first.is_some_and(|t| t <= 10.0) && share >= 0.95, "{airspeed} m/s, σ_w {sigma}, seed {seed}: LCO first flagged at {first:?} s, up {:.0} % after 10 s", 100.0 * share);
    }
    eprintln!("without --random-forcing, {alarms_without} of {} stable signals raised a flag", cases.len());
    assert!(alarms_without >= cases.len() / 2, "the cycle tests alone raise false alarms here (the issue's report): {alarms_without}");
    let _ = std::fs::remove_dir_all(&dir);
}
