//! The online detector on analytic signals, the offline classifier on the
//! thesis' reference cases, sweeps, and the fast detector evaluation.

use std::f64::consts::PI;

use freeplay::analysis::classify::ResponseClass;
use freeplay::analysis::evaluate::{evaluate, held_out_set, labelled_set};
use freeplay::analysis::history::{simulate_dyn, SimulationSpec};
use freeplay::analysis::sweep::{nonlinear_flutter_speed, sweep, SweepInit};
use freeplay::detect::{Detector, DetectorConfig, FlutterState};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

const DT: f64 = 1e-3;

/// Runs the detector over `seconds` of `signal` at 1 kHz; returns the
/// detector and the number of state changes after `settle_s`.
fn run(signal: impl Fn(f64) -> f64, seconds: f64, settle_s: f64) -> (Detector, usize, Option<f64>) {
    let mut detector = Detector::new(DetectorConfig::default());
    let mut last = FlutterState::Stable;
    let mut changes = 0;
    let mut first_flag = None;
    let n = (seconds / DT) as usize;
    for k in 0..n {
        let t = k as f64 * DT;
        let status = *detector.update(t, signal(t));
        if status.flag && first_flag.is_none() {
            first_flag = Some(t);
        }
        if status.state != last && t > settle_s {
            changes += 1;
        }
        last = status.state;
    }
    (detector, changes, first_flag)
}

fn noise(sigma: f64, seed: u64) -> impl FnMut() -> f64 {
    let normal = Normal::new(0.0, sigma).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    move || normal.sample(&mut rng)
}

#[test]
fn sine_is_a_period_one_lco_with_its_amplitude_and_frequency() {
    let (f, a) = (2.0, 0.05);
    let (d, changes, first_flag) = run(|t| a * (2.0 * PI * f * t).sin(), 30.0, 5.0);
    let s = d.status();
    assert_eq!(s.state, FlutterState::Lco);
    assert_eq!(s.period, 1);
    assert!(s.flag);
    assert!((s.amplitude_rad - a).abs() < 0.01 * a, "amplitude {}", s.amplitude_rad);
    assert!((s.frequency - f).abs() < 0.01 * f, "frequency {}", s.frequency);
    assert!(s.growth_rate.abs() < 1e-3, "growth {}", s.growth_rate);
    assert_eq!(changes, 0, "no flapping once locked");
    assert!(first_flag.unwrap() * f <= 8.0, "flagged after {} cycles", first_flag.unwrap() * f);
}

/// Released from a pitch the orbit never returns to (the thesis' −3°
/// against a ±2.3° LCO), the trigger re-centres after one top and one
/// bottom, not after the 1 s quiet timeout: the LCO is flagged within
/// seven cycles of the release (five closed cycles of evidence, one of
/// re-centring; it took 8.3 with the timeout alone).
#[test]
fn lco_released_outside_its_orbit_is_flagged_within_seven_cycles() {
    let (f, a, release) = (1.6, 0.04, -0.052);
    // The release decays into the orbit within a cycle.
    let signal = |t: f64| a * (2.0 * PI * f * t - PI / 2.0).sin() * (1.0 - (-10.0 * t).exp()) + release * (-10.0 * t).exp();
    let (d, changes, first_flag) = run(signal, 20.0, 8.0);
    assert_eq!(d.status().state, FlutterState::Lco);
    assert_eq!(changes, 0);
    let cycles = first_flag.expect("flagged") * f;
    assert!(cycles <= 7.0, "flagged after {cycles:.1} cycles");
}

/// Two beating modes dying out together: the cycle amplitudes rise and fall
/// (never three monotone decays in a row) while the 8-cycle trend decays by
/// about 9 % a cycle. That transient is not an alert (without the trend rule
/// it read IRREGULAR from 4.6 s). Limitation: the rule's threshold widens
/// with the hysteresis at small amplitude, so below about 0.01 rad such a
/// tail can still read IRREGULAR for a while (here from 18 s, 0.007 rad).
#[test]
fn a_beating_transient_that_dies_out_raises_no_flag() {
    let signal = |t: f64| (-0.2 * t).exp() * (0.25 * (2.0 * PI * 2.0 * t).sin() + 0.2 * (2.0 * PI * 2.6 * t).sin());
    let (d, _, first_flag) = run(signal, 12.0, 0.0);
    assert_eq!(first_flag, None, "flagged at {first_flag:?}, now {:?}", d.status().state);
}

#[test]
fn lco_is_found_through_noise_and_a_static_offset() {
    let mut n = noise(1e-4, 3);
    let mut samples = Vec::new();
    for k in 0..30_000 {
        let t = k as f64 * DT;
        samples.push(0.1 + 0.02 * (2.0 * PI * 1.5 * t).sin() + n());
    }
    let mut d = Detector::new(DetectorConfig::default());
    let mut flips_late = 0;
    let mut last = FlutterState::Stable;
    for (k, v) in samples.iter().enumerate() {
        let s = *d.update(k as f64 * DT, *v);
        if k > 10_000 && s.state != last {
            flips_late += 1;
        }
        last = s.state;
    }
    assert_eq!(d.status().state, FlutterState::Lco);
    assert_eq!(d.status().period, 1);
    assert_eq!(flips_late, 0);
}

#[test]
fn rest_at_an_offset_with_noise_never_raises_the_flag() {
    let mut n = noise(1e-4, 5);
    let mut d = Detector::new(DetectorConfig::default());
    for k in 0..60_000 {
        let s = d.update(k as f64 * DT, -0.0297 + n());
        assert!(!s.flag, "flag raised at {} s", k as f64 * DT);
    }
    assert_eq!(d.status().state, FlutterState::Stable);
}

#[test]
fn period_two_orbit_is_an_lco_at_the_orbit_frequency() {
    // The thesis' period-2 orbit of the cubic section at V = 1.19. Its small
    // loop does not cross the detector's cycle centre, so the detector's
    // cycle is the whole orbit: LCO, at the orbit's frequency.
    let report = simulate_dyn(&SimulationSpec::thesis("cubic:0.01,50".parse().unwrap(), 1.19, 1e5)).unwrap();
    let (d, c) = (report.detector.unwrap(), report.classification.unwrap());
    assert_eq!((c.class, c.period), (ResponseClass::Periodic, 2));
    assert_eq!(d.state, FlutterState::Lco, "{d:?}");
    let orbit_frequency = d.frequency / d.period as f64;
    assert!((orbit_frequency - c.dominant_frequency).abs() < 0.02 * c.dominant_frequency, "{orbit_frequency} vs {}", c.dominant_frequency);
}

#[test]
fn alternating_maxima_are_period_two() {
    // A signal whose every cycle crosses the centre, with maxima alternating
    // between two heights.
    let signal = |t: f64| {
        let cycle = (t * 2.0).floor() as i64;
        let height = if cycle % 2 == 0 { 0.04 } else { 0.03 };
        height * (2.0 * PI * 2.0 * t).sin()
    };
    let (d, _, _) = run(signal, 40.0, 10.0);
    assert_eq!((d.status().state, d.status().period), (FlutterState::Lco, 2));
}

#[test]
fn decaying_oscillation_is_stable_with_its_damping() {
    let (f, sigma) = (2.0, 0.3);
    // 3 s: still above the noise floor, so the estimates are live.
    let (d, _, _) = run(|t| 0.05 * (-sigma * t).exp() * (2.0 * PI * f * t).sin(), 3.0, 0.0);
    let s = d.status();
    assert_eq!(s.state, FlutterState::Stable);
    assert!(!s.flag);
    assert!((s.growth_rate + sigma).abs() < 0.05 * sigma, "growth {}", s.growth_rate);
    let zeta = sigma / (sigma * sigma + (2.0 * PI * f).powi(2)).sqrt();
    assert!((s.damping_ratio - zeta).abs() < 0.05 * zeta, "ζ {} vs {zeta}", s.damping_ratio);
}

#[test]
fn growing_oscillation_is_divergent() {
    let sigma = 0.2;
    let (d, _, _) = run(|t| 0.005 * (sigma * t).exp() * (2.0 * PI * 2.0 * t).sin(), 12.0, 0.0);
    assert_eq!(d.status().state, FlutterState::Divergent);
    assert!((d.status().growth_rate - sigma).abs() < 0.1 * sigma);
    // Past the amplitude limit it is divergent at once.
    let mut d = Detector::new(DetectorConfig::default());
    d.update(0.0, 0.0);
    assert_eq!(d.update(DT, 0.6).state, FlutterState::Divergent);
}

#[test]
fn quasi_periodic_signal_is_irregular() {
    let signal = |t: f64| 0.03 * (2.0 * PI * 2.0 * t).sin() + 0.012 * (2.0 * PI * 2.0 * 2f64.sqrt() * t).sin();
    let (d, _, _) = run(signal, 40.0, 0.0);
    assert_eq!(d.status().state, FlutterState::Irregular);
    assert!(d.status().flag);
}

#[test]
fn non_finite_samples_are_ignored_and_counted() {
    let mut d = Detector::new(DetectorConfig::default());
    let before = *d.update(0.0, 0.01);
    let after = *d.update(DT, f64::NAN);
    assert_eq!((after.state, after.amplitude_rad, after.flag), (before.state, before.amplitude_rad, before.flag));
    d.update(2.0 * DT, f64::INFINITY);
    assert_eq!(d.samples_rejected(), 2);
}

fn classified(law: &str, v: f64, duration: f64) -> freeplay::analysis::classify::Classification {
    simulate_dyn(&SimulationSpec::thesis(law.parse().unwrap(), v, duration)).unwrap().classification.unwrap()
}

#[test]
fn classifier_reproduces_the_thesis_sequence_near_onset() {
    // docs/model.md §8: period-1 LCO at 1.17, quasi-periodic at 1.18, period-2 at 1.19.
    let c = classified("cubic:0.01,50", 1.17, 1e5);
    assert_eq!((c.class, c.period), (ResponseClass::Periodic, 1));
    let c = classified("cubic:0.01,50", 1.18, 1e5);
    assert_eq!(c.class, ResponseClass::QuasiPeriodic, "{c:?}");
    assert!(c.lyapunov.abs() < 2e-3);
    let c = classified("cubic:0.01,50", 1.19, 1e5);
    assert_eq!((c.class, c.period), (ResponseClass::Periodic, 2));
}

#[test]
fn classifier_finds_chaos_rest_and_divergence() {
    let c = classified("cubic:0.01,50", 3.1, 5e4);
    assert_eq!(c.class, ResponseClass::Chaotic);
    assert!(c.lyapunov > 0.01, "λ = {}", c.lyapunov);
    assert!(c.poincare_points > 100);
    assert_eq!(classified("cubic:0.01,50", 1.0, 3e4).class, ResponseClass::Rest);
    assert_eq!(classified("freeplay:0.3", 2.8, 2e4).class, ResponseClass::Divergent);
    let lco = classified("cubic:0.01,50", 1.5, 3e4);
    assert_eq!((lco.class, lco.period), (ResponseClass::Periodic, 1));
    // The spectrum and autocorrelation agree with a period-1 orbit.
    assert!((lco.autocorrelation_peak - 1.0).abs() < 0.05, "{}", lco.autocorrelation_peak);
    assert!((2.0 * std::f64::consts::PI / lco.autocorrelation_lag_tau - lco.dominant_frequency).abs() < 0.02 * lco.dominant_frequency);
}

#[test]
fn the_node_detector_agrees_on_reference_cases_with_noise() {
    for (law, v, state) in [
        ("cubic:0.01,50", 1.0, FlutterState::Stable),
        ("cubic:0.01,50", 1.3, FlutterState::Lco),
        ("cubic:0.01,50", 3.1, FlutterState::Irregular),
        ("freeplay:0.3", 1.9, FlutterState::Lco),
        ("freeplay:0.3", 2.8, FlutterState::Divergent),
    ] {
        let mut spec = SimulationSpec::thesis(law.parse().unwrap(), v, 2e4);
        spec.sensor_noise_rad = 1e-4;
        let d = simulate_dyn(&spec).unwrap().detector.unwrap();
        assert_eq!(d.state, state, "{law} at {v}: {d:?}");
    }
}

#[test]
fn sweep_finds_the_nonlinear_flutter_speed_and_continues_both_ways() {
    let base = SimulationSpec::thesis("cubic:0.01,50".parse().unwrap(), 1.0, 2e4);
    let speeds = [1.0, 1.1, 1.2, 1.3];
    let points = sweep(&base, base.law, &speeds, SweepInit::Fixed, &|| {}).unwrap();
    assert_eq!(points.len(), 4);
    assert_eq!(nonlinear_flutter_speed(&points), Some(1.2));
    assert_eq!(points[0].fixed_point_count, 1);
    assert_eq!(points[3].classification.as_ref().unwrap().class, ResponseClass::Periodic);
    let both = sweep(&base, base.law, &speeds, SweepInit::Continue, &|| {}).unwrap();
    assert_eq!(both.len(), 7);
    assert!(both[..4].iter().all(|p| p.direction == "up") && both[4..].iter().all(|p| p.direction == "down"));
    assert_eq!(both[4].speed, 1.2);
}

#[test]
fn until_steady_stops_early_with_the_same_verdict() {
    let mut spec = SimulationSpec::thesis("cubic:0.01,50".parse().unwrap(), 1.5, 3e5);
    spec.until_steady = true;
    let early = simulate_dyn(&spec).unwrap();
    assert!(early.tau_end < 3e4, "stopped at τ = {}", early.tau_end);
    let c = early.classification.unwrap();
    assert_eq!((c.class, c.period), (ResponseClass::Periodic, 1));
    // Stopping early trades the last digits of the fixed points for time:
    // an extremum or two may not have merged to 1e-8 yet.
    assert!(early.steady.pitch_peaks.len() <= 4, "{:?}", early.steady.pitch_peaks);
}

#[test]
fn fast_detector_evaluation_meets_the_targets() {
    // 1.9: a period-1 LCO that settles fast after the jump; 2.9: period 4.
    let cases = labelled_set(&[0.6, 1.0, 1.17, 1.3, 1.7, 1.9, 2.2, 2.9, 3.1, 3.6, 4.1]).unwrap();
    let report = evaluate(&cases, 2e4, &|| {}).unwrap();
    assert!(report.agreement >= 0.95, "agreement {:.3}: {:#?}", report.agreement,
        report.cases.iter().filter(|r| !r.agrees).collect::<Vec<_>>());
    // No rise of the flag at all on a case that comes to rest: the
    // transients after releases, raps and steps included.
    let alarms: Vec<_> = report.cases.iter().filter(|r| r.false_alarm).map(|r| (&r.case.law, r.case.speed, r.case.sensor_noise_rad, &r.case.commands)).collect();
    assert_eq!(report.false_alarms, 0, "{alarms:?}");
    assert_eq!(report.false_alarms_after_first_half, 0);
    assert!(report.stable_cases > 5);
    // The rap and step cases are in the set, each law at stable airspeeds,
    // and every one of them comes to rest.
    let raps: Vec<_> = report.cases.iter().filter(|r| !r.case.commands.is_empty()).collect();
    assert_eq!(raps.len(), report.rap_cases);
    assert!(raps.len() >= 40, "{} rap cases", raps.len());
    assert!(raps.iter().all(|r| r.class == freeplay::analysis::classify::ResponseClass::Rest), "every rap case dies out");
    // The flag within 5 cycles of the LCO settling, the period-4 orbit
    // (flagged IRREGULAR first, named later) and the V = 1.3 orbit that
    // settles with a beat included.
    let period_four = report.cases.iter().find(|r| r.case.speed == 2.9 && r.period == 4).expect("V = 2.9 is period 4");
    assert!(period_four.latency_cycles.is_some_and(|c| c <= 5.0), "{period_four:#?}");
    let beating = report.cases.iter().find(|r| r.case.speed == 1.3 && r.case.law.to_string().starts_with("cubic")).expect("V = 1.3");
    assert!(beating.latency_cycles.is_some_and(|c| c <= 5.0), "{beating:#?}");
    let worst = report.latency_cycles_max.expect("LCO cases");
    assert!(worst <= 5.0, "LCO flagged {worst:.2} cycles after settling");
}

/// The same targets on cases the defaults were not tuned on: dead bands of
/// 0.5° and 2°, another best-fit cubic, release pitches of −1.5° and +4°,
/// other raps, and three times the sensor noise the thresholds were sized
/// for (the detector raises them from the noise it measures).
#[test]
fn held_out_detector_evaluation_meets_the_targets() {
    let cases = held_out_set().unwrap();
    assert!(cases.iter().any(|c| c.sensor_noise_rad >= 3e-4) && cases.iter().any(|c| !c.commands.is_empty()));
    let report = evaluate(&cases, 2e4, &|| {}).unwrap();
    let alarms: Vec<_> = report.cases.iter().filter(|r| r.false_alarm).map(|r| (&r.case.law, r.case.speed, r.case.sensor_noise_rad, r.case.theta0_deg, &r.case.commands)).collect();
    assert_eq!(report.false_alarms, 0, "{alarms:?}");
    assert!(report.stable_cases >= 30 && report.rap_cases >= 20, "{} stable, {} rap cases", report.stable_cases, report.rap_cases);
    assert!(report.agreement >= 0.95, "agreement {:.3}: {:#?}", report.agreement, report.cases.iter().filter(|r| !r.agrees).collect::<Vec<_>>());
    let worst = report.latency_cycles_max.expect("LCO cases");
    assert!(worst <= 5.0, "LCO flagged {worst:.2} cycles after settling");
}

/// The noise the detector measures is the sensor's, not the oscillation's:
/// white noise of σ under LCOs of 0.01 to 0.2 rad at 1 kHz and 200 Hz,
/// within 10 %; and no noise reads none.
#[test]
fn the_detector_measures_the_sensor_noise_under_an_oscillation() {
    for (sigma, amplitude, rate_hz, seed) in [(1e-4f64, 0.05, 1000.0, 1), (3e-4, 0.2, 1000.0, 2), (1e-3, 0.01, 200.0, 3), (2e-4, 0.1, 200.0, 4), (0.0, 0.1, 1000.0, 5)] {
        let mut detector = Detector::new(DetectorConfig::default());
        let mut n = noise(sigma.max(1e-300), seed);
        for k in 0..20_000 {
            let t = k as f64 / rate_hz;
            detector.update(t, amplitude * (2.0 * PI * 1.7 * t).sin() + if sigma > 0.0 { n() } else { 0.0 });
        }
        let measured = detector.noise_rad();
        if sigma > 0.0 {
            assert!((measured / sigma - 1.0).abs() < 0.1, "σ {sigma} under {amplitude} rad at {rate_hz} Hz: measured {measured:e}");
        } else {
            assert!(measured < 1e-6, "a clean sine reads {measured:e}");
        }
        let (h, floor) = detector.thresholds_rad();
        assert!(h >= 5.0 * measured * 0.999 && floor >= 10.0 * measured * 0.999 && h >= 5e-4 && floor >= 1e-3);
    }
}

/// At rest, or ringing down after raps, with sensor noise up to ten times
/// what the defaults were sized for: no flag. And an LCO under that noise
/// is still flagged.
#[test]
fn noise_well_above_the_defaults_raises_no_flag_and_hides_no_lco() {
    for (sigma, seed) in [(3e-4, 11), (6e-4, 12), (1e-3, 13)] {
        let mut n = noise(sigma, seed);
        let mut d = Detector::new(DetectorConfig::default());
        for k in 0..30_000 {
            let s = d.update(k as f64 * DT, 0.012 + n());
            assert!(!s.flag, "σ {sigma}: flag at rest at {} s ({:?})", k as f64 * DT, s.state);
        }
        let raps = [(0.5, 0.03), (1.4, -0.05), (2.3, 0.04)];
        let mut d = Detector::new(DetectorConfig::default());
        let mut next = 0;
        for k in 0..8000 {
            let t = k as f64 * DT;
            if next < raps.len() && t >= raps[next].0 {
                d.excite();
                next += 1;
            }
            let s = d.update(t, rap_train(t, &raps, 0.05) + n());
            assert!(!s.flag, "σ {sigma}: flag after raps at {t:.3} s ({:?})", s.state);
        }
        let mut d = Detector::new(DetectorConfig::default());
        let mut first = None;
        for k in 0..10_000 {
            let t = k as f64 * DT;
            if d.update(t, 0.04 * (2.0 * PI * 3.0 * t).sin() + n()).flag && first.is_none() {
                first = Some(t);
            }
        }
        assert_eq!((d.status().state, d.status().period), (FlutterState::Lco, 1), "σ {sigma}");
        assert!(first.is_some_and(|t| t * 3.0 <= 8.0), "σ {sigma}: flagged at {first:?}");
    }
}

/// The damping trend extrapolates the measured decays to zero damping, and
/// says nothing (NaN) until two airspeeds apart show damping falling.
#[test]
fn damping_trend_predicts_where_the_damping_reaches_zero() {
    use freeplay::detect::{DampingTrend, Status};
    let mut trend = DampingTrend::default();
    let cycles = std::cell::Cell::new(0u64);
    let feed = |trend: &mut DampingTrend, airspeed: f64, zeta: f64, state: FlutterState| {
        cycles.set(cycles.get() + 1);
        let status = Status { state, damping_ratio: zeta, amplitude_rad: 0.01, cycles: cycles.get(), ..Status::default() };
        trend.observe(airspeed, &status);
        trend.observe(airspeed, &status); // the same cycle again: counted once
    };
    for _ in 0..5 {
        feed(&mut trend, 30.2, 0.06, FlutterState::Stable);
    }
    assert!(trend.predicted_flutter_airspeed_m_s().is_nan(), "one airspeed says nothing");
    // An LCO's cycles and a NaN damping are not decays.
    feed(&mut trend, 45.0, 0.5, FlutterState::Lco);
    feed(&mut trend, 45.0, f64::NAN, FlutterState::Stable);
    assert!(trend.predicted_flutter_airspeed_m_s().is_nan());
    for (v, zeta) in [(40.0, 0.04), (50.0, 0.02)] {
        for _ in 0..5 {
            feed(&mut trend, v + 0.2, zeta, FlutterState::Stable);
        }
    }
    let v_f = trend.predicted_flutter_airspeed_m_s();
    assert!((v_f - 60.2).abs() < 1e-9, "predicted {v_f}");
    // Damping that rises with airspeed predicts no flutter.
    let mut rising = DampingTrend::default();
    for (v, zeta) in [(30.0, 0.02), (40.0, 0.04)] {
        feed(&mut rising, v, zeta, FlutterState::Stable);
    }
    assert!(rising.predicted_flutter_airspeed_m_s().is_nan());
}

/// Responses to raps: each rap adds a lightly damped ring, 10 Hz, ζ = 0.04.
/// Raps land while the last still rings, at phases that differ, with jumps
/// of 1.5–4× (less than the five times an unannounced jump needs).
fn rap_train(t: f64, raps: &[(f64, f64)], zeta: f64) -> f64 {
    let omega = 2.0 * PI * 10.0;
    let omega_d = omega * (1.0 - zeta * zeta).sqrt();
    raps.iter().filter(|r| t >= r.0).map(|&(t0, a)| a * (-zeta * omega * (t - t0)).exp() * (omega_d * (t - t0)).sin()).sum()
}

#[test]
fn announced_raps_on_a_ringing_response_raise_no_flag() {
    let mut checked = 0;
    for (zeta, sigma, seed) in [(0.04, 0.0, 1), (0.03, 1e-4, 2), (0.06, 2e-4, 3), (0.02, 1e-4, 4)] {
        for offset in [0.0, 0.013, 0.027, 0.041, 0.066, 0.083] {
            let raps = [(0.5, 0.01), (1.3 + offset, -0.02), (2.05 + offset, 0.03), (2.6 + 2.0 * offset, -0.025), (3.9, 0.04)];
            let mut detector = Detector::new(DetectorConfig::default());
            let mut n = noise(sigma, seed);
            let mut next = 0;
            let mut max_amplitude: f64 = 0.0;
            for k in 0..8000 {
                let t = k as f64 * DT;
                if next < raps.len() && t >= raps[next].0 {
                    detector.excite();
                    next += 1;
                }
                let status = *detector.update(t, rap_train(t, &raps, zeta) + n());
                max_amplitude = max_amplitude.max(status.amplitude_rad);
                assert!(!status.flag, "ζ {zeta}, noise {sigma}, offset {offset}: flag at t = {t:.3} s ({:?})", status.state);
            }
            assert!(max_amplitude > 0.01, "the raps were seen");
            checked += 1;
        }
    }
    assert_eq!(checked, 24);
}

#[test]
fn an_excitation_inside_an_lco_never_drops_the_flag() {
    for (amplitude, sigma) in [(0.02, 0.0), (0.005, 1e-4), (0.05, 2e-4)] {
        let mut detector = Detector::new(DetectorConfig::default());
        let mut n = noise(sigma, 9);
        let mut raised = None;
        for k in 0..8000 {
            let t = k as f64 * DT;
            // Raps every 0.7 s once the flag is up: a kick to the orbit that
            // it recovers from within a cycle or two.
            let kick = raised.is_some_and(|t0: f64| ((t - t0) % 0.7) < 0.05);
            if raised.is_some_and(|t0: f64| ((t - t0) % 0.7).abs() < 0.5 * DT) {
                detector.excite();
            }
            let x = amplitude * (2.0 * PI * 10.0 * t).sin() * if kick { 1.3 } else { 1.0 } + n();
            let status = *detector.update(t, x);
            match raised {
                None if status.flag => raised = Some(t),
                Some(t0) => assert!(status.flag, "amplitude {amplitude}: the flag dropped at t = {t:.3} s (up since {t0:.3} s)"),
                None => {}
            }
        }
        assert!(raised.is_some_and(|t| t < 1.0), "amplitude {amplitude}: LCO flagged, at {raised:?}");
    }
}
