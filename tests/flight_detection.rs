//! The node's detector on the flights users fly (issue 34), offline on the
//! node's own `Fleet` (the code the node steps, without DDS): accel runs
//! through the free play's LCO onset with stick raps, and turbulence.
//!
//! What is true of each flight is read from the pitch itself, not from
//! the detector: an oscillation is sustained when its half peak-to-peak
//! over each of the last three seconds is at least a third of the free
//! play, above the LCO onset; a response has died out when it is below a
//! fifteenth of it. Every case flies more than the one the issue names:
//! other free plays, ramp rates, raps, intensities and seeds.

use freeplay::analysis::flights::{amplitudes_per_second, flagged_share, fly as fly_flight, sustained_seconds, FlownStep, Flight as FlightSpec, FREE_PLAY_ONSET_M_S, FREE_PLAY_STABLE_BELOW_M_S};
use freeplay::surface::FleetSpec;

/// The flight harness is the library's (`freeplay::analysis::flights`, what
/// `detector-eval --set ramps|turbulence` flies); these tests name their
/// flights by the few fields they vary.
struct Flight<'a> {
    law: &'a str,
    theta0_deg: f64,
    profile: Vec<(f64, f64)>,
    /// (start s, width s, degrees)
    raps: Vec<(f64, f64, f64)>,
    turbulence: Option<(f64, u64)>,
    seconds: f64,
}

fn fly(f: &Flight) -> Vec<FlownStep> {
    let spec = FlightSpec {
        name: String::new(),
        law: f.law.into(),
        theta0_deg: f.theta0_deg,
        profile: f.profile.clone(),
        raps: f.raps.clone(),
        turbulence: f.turbulence,
        seconds: f.seconds,
        stable_below_m_s: 0.0,
        onset_m_s: f64::INFINITY,
        floor_rad: f64::INFINITY,
        noise_free_band: false,
        intensity: String::new(),
    };
    fly_flight(&spec).unwrap()
}

fn report(name: &str, run: &[FlownStep]) {
    let amps = amplitudes_per_second(run);
    let mut line = String::new();
    for (i, a) in amps.iter().enumerate() {
        let c = &run[i * 1000..((i + 1) * 1000).min(run.len())];
        let up = c.iter().filter(|s| s.flag).count() as f64 / c.len() as f64;
        let last = c.last().unwrap();
        line += &format!("\n  {i:3}s {:5.1}m/s amp {:6.3}° flag {:3.0}% state {} ζ {:.3} f {:.2}", c[0].airspeed_m_s, a.to_degrees(), 100.0 * up, last.state, last.damping_ratio, last.frequency_hz);
    }
    eprintln!("{name}:{line}");
}

const STABLE_BELOW_M_S: f64 = FREE_PLAY_STABLE_BELOW_M_S;
const ONSET_M_S: f64 = FREE_PLAY_ONSET_M_S;

fn accel_run(delta_deg: f64, rate_m_s2: f64, rap_deg: f64, rap_every_s: f64) -> Flight<'static> {
    let law: &'static str = Box::leak(format!("freeplay:{delta_deg}").into_boxed_str());
    let ramp_s = 50.0 / rate_m_s2;
    let seconds = (4.0 + ramp_s + 6.0).ceil();
    let raps = (0..).map(|k| 2.0 + k as f64 * rap_every_s).take_while(|&t| t < seconds - 4.0).enumerate().map(|(k, t)| (t, 0.05, if k % 2 == 0 { rap_deg } else { -rap_deg })).collect();
    Flight { law, theta0_deg: 1.0, profile: vec![(0.0, 30.0), (4.0, 30.0), (4.0 + ramp_s, 80.0), (seconds, 80.0)], raps, turbulence: None, seconds }
}

/// Accel runs through the free play's LCO onset, with raps (the demo's,
/// and other free plays, ramp rates, raps and signs): no flag on the
/// decaying responses below the onset, and the sustained oscillation
/// above it flagged within 4 s of its start (an orbit growing with the
/// airspeed is an LCO) and kept flagged, but for a rap that quenches it.
#[test]
fn accel_runs_flag_the_growing_orbit_and_only_it() {
    for (delta, rate, rap, every) in [(0.3, 1.5, 1.0, 6.0), (0.3, 1.0, 1.0, 5.0), (1.0, 2.0, 2.0, 3.0), (0.5, 3.0, 1.5, 4.0), (0.5, 0.75, -1.0, 7.0)] {
        let flight = accel_run(delta, rate, rap, every);
        let run = fly(&flight);
        let name = format!("δ {delta}° at {rate} m/s², raps {rap}° every {every} s");
        let stable: Vec<_> = run.iter().filter(|s| s.airspeed_m_s < STABLE_BELOW_M_S).collect();
        assert!(stable.iter().map(|s| s.pitch_rad.abs()).fold(0.0, f64::max) > 0.3f64.to_radians(), "{name}: the raps excited the section");
        if let Some(s) = stable.iter().find(|s| s.flag) {
            report(&name, &run);
            panic!("{name}: flag up at {:.2} s, {:.1} m/s, on a decaying response", s.t_s, s.airspeed_m_s);
        }
        let sustained = sustained_seconds(&run, ONSET_M_S, (delta / 3.0f64).to_radians());
        assert!(sustained.iter().filter(|&&s| s).count() >= 10, "{name}: the LCO was flown");
        // Each stretch of sustained seconds: flagged from its 4th second on,
        // but for the second of a rap (a rap may quench the orbit).
        let mut start = None;
        for (i, &s) in sustained.iter().enumerate() {
            if !s {
                start = None;
                continue;
            }
            // The stretch began with the first of its three seconds.
            let first = *start.get_or_insert(i - 2);
            let rap_near = flight.raps.iter().any(|r| r.0 >= i as f64 - 1.0 && r.0 < i as f64 + 1.0);
            if i >= first + 4 && !rap_near && flagged_share(&run, i) < 1.0 {
                report(&name, &run);
                panic!("{name}: second {i} ({:.1} m/s) of a sustained oscillation from second {first} is not flagged throughout", run[i * 1000].airspeed_m_s);
            }
        }
    }
}

/// The true damping of the flutter mode (the less damped of the two) of
/// the linear section at an airspeed.
fn true_damping(airspeed_m_s: f64) -> f64 {
    let spec = FleetSpec::default();
    let modes = freeplay::analysis::modal::model_modes(&spec.section, 1.0, &spec.scaling, airspeed_m_s, 1.225).unwrap();
    modes[0].1.min(modes[1].1)
}

/// The forced random response of a stable section raises no flag, however
/// irregular: the linear law from 50 to 80 m/s (ζ of the flutter mode
/// about 0.07) and the free play below its onset, in light, moderate and
/// severe Dryden turbulence, three seeds each; and the damping the
/// detector publishes is the mode's.
#[test]
fn turbulence_on_a_stable_section_raises_no_flag_and_reads_its_damping() {
    let mut damped = (0, 0);
    for (law, airspeed) in [("linear", 50.0), ("linear", 60.0), ("linear", 70.0), ("linear", 80.0), ("freeplay:0.5", 35.0)] {
        for (sigma, seed) in [(2.04, 1u64), (2.04, 2), (3.08, 3), (3.08, 4), (7.19, 5), (2.04, 6)] {
            let flight = Flight { law, theta0_deg: 0.0, profile: vec![(0.0, airspeed)], raps: vec![], turbulence: Some((sigma, seed)), seconds: 40.0 };
            let run = fly(&flight);
            let name = format!("{law} at {airspeed} m/s, σ_w {sigma} m/s, seed {seed}");
            let rms = (run.iter().map(|s| s.pitch_rad * s.pitch_rad).sum::<f64>() / run.len() as f64).sqrt();
            assert!(rms > 5e-4, "{name}: the gusts moved the section ({rms} rad rms)");
            if let Some(s) = run.iter().find(|s| s.flag) {
                report(&name, &run);
                panic!("{name}: flag up at {:.2} s (state {}) on the forced response of a stable section", s.t_s, s.state);
            }
            if law == "linear" {
                let truth = true_damping(airspeed);
                // The published damping over the last 30 s, each second.
                let readings: Vec<f64> = (10..40).map(|i| run[i * 1000 + 999].damping_ratio).collect();
                let known: Vec<f64> = readings.iter().copied().filter(|z| z.is_finite()).collect();
                assert!(known.len() >= 27, "{name}: a damping published: {readings:?}");
                let mut sorted = known.clone();
                sorted.sort_by(f64::total_cmp);
                let median = sorted[sorted.len() / 2];
                eprintln!("{name}: median ζ {median:.4} against the mode's {truth:.4}");
                // Read as damped, as it is (the accuracy is not yet what an
                // analysis needs: docs/analysis.md).
                damped.0 += known.iter().filter(|z| **z > freeplay::detect::DAMPED_DAMPING).count();
                damped.1 += readings.len();
            }
        }
    }
    eprintln!("read as damped (ζ > {}): {} of {} readings", freeplay::detect::DAMPED_DAMPING, damped.0, damped.1);
    assert!(damped.0 as f64 >= 0.9 * damped.1 as f64, "read as damped in {} of {} readings", damped.0, damped.1);
}

/// The free play's LCO in turbulence is flagged, and stays flagged while it
/// holds: δ of 0.3° to 1°, 45 to 70 m/s, gusts of σ_w 0.3 to 1 m/s,
/// released from 1°. (In light turbulence and up, the gusts quench the
/// free play's orbit every few seconds and it starts again: the next test.)
#[test]
fn an_lco_in_turbulence_is_flagged() {
    for (delta, airspeed, sigma, seed) in [(1.0, 60.0, 0.7, 2u64), (0.5, 60.0, 0.3, 1), (0.3, 70.0, 0.3, 3), (1.0, 45.0, 0.5, 4), (0.5, 65.0, 1.0, 5)] {
        let law: &'static str = Box::leak(format!("freeplay:{delta}").into_boxed_str());
        let flight = Flight { law, theta0_deg: 1.0, profile: vec![(0.0, airspeed)], raps: vec![], turbulence: Some((sigma, seed)), seconds: 30.0 };
        let run = fly(&flight);
        let name = format!("δ {delta}° at {airspeed} m/s, σ_w {sigma} m/s, seed {seed}");
        let sustained = sustained_seconds(&run, ONSET_M_S, (delta / 3.0f64).to_radians());
        assert!(sustained[10..].iter().all(|&s| s), "{name}: the LCO held through the gusts");
        let first = run.iter().find(|s| s.flag).map(|s| s.t_s);
        if !first.is_some_and(|t| t <= 8.0) || (10..30).any(|i| flagged_share(&run, i) < 1.0) {
            report(&name, &run);
            panic!("{name}: first flagged at {first:?} s, and not throughout after 10 s");
        }
    }
}

/// In light and moderate turbulence the free play's orbit comes in bursts
/// (the gusts quench it, and start it again): the flag rises in the
/// bursts that last 6 s or more, and is down where the motion is the
/// forced response alone (below δ/2 for three seconds). Not yet every
/// burst: see the assertion.
#[test]
fn lco_bursts_in_turbulence_raise_the_flag_and_quiet_spells_drop_it() {
    let (mut bursts, mut flagged) = (0, 0);
    for (delta, airspeed, sigma, seed) in [(1.0f64, 60.0, 2.04, 2u64), (0.5, 50.0, 2.04, 1), (1.0, 55.0, 3.08, 7), (0.5, 60.0, 2.04, 8)] {
        let law: &'static str = Box::leak(format!("freeplay:{delta}").into_boxed_str());
        let flight = Flight { law, theta0_deg: 1.0, profile: vec![(0.0, airspeed)], raps: vec![], turbulence: Some((sigma, seed)), seconds: 60.0 };
        let run = fly(&flight);
        let name = format!("δ {delta}° at {airspeed} m/s, σ_w {sigma} m/s, seed {seed}");
        let amps = amplitudes_per_second(&run);
        let big = |i: usize| amps[i] >= 2.0 * delta.to_radians();
        let mut i = 0;
        while i < amps.len() {
            if !big(i) {
                // Three quiet seconds in a row: the flag is down in the third.
                if i >= 2 && amps[i - 2..=i].iter().all(|&a| a < 0.5 * delta.to_radians()) && flagged_share(&run, i) > 0.0 {
                    report(&name, &run);
                    panic!("{name}: flag up at second {i}, the third of a quiet spell");
                }
                i += 1;
                continue;
            }
            let start = i;
            while i < amps.len() && big(i) {
                i += 1;
            }
            if i - start >= 6 && i < amps.len() {
                bursts += 1;
                if (start..i).any(|k| flagged_share(&run, k) > 0.5) {
                    flagged += 1;
                } else {
                    eprintln!("{name}: the burst from second {start} to {i} raised no flag");
                }
            }
        }
    }
    eprintln!("{flagged} of {bursts} bursts of 6 s or more flagged");
    assert!(bursts >= 4, "{bursts} bursts of 6 s or more were flown");
    // The free play's orbit in gusts is ring-shaped in some bursts, not all
    // (a small δ's orbit is pushed about by as much as it is large): 5 of
    // the 8 here when this test was written; the rest is open work.
    assert!(flagged * 2 >= bursts, "{flagged} of {bursts} bursts flagged");
}

/// `detector-eval --set ramps` and `--set turbulence`: the sets are flown
/// and scored as the command does (the figures go to BENCHMARKS.md). What
/// holds at this commit is asserted; the targets (within 3 s on
/// ramps, 5 s in turbulence) are the benchmark's.
#[test]
fn the_flight_sets_raise_no_false_alarm_and_flag_the_sustained_oscillations() {
    use freeplay::analysis::flights::{evaluate_flights, ramp_set, turbulence_set};
    let ramps = evaluate_flights("ramps", &ramp_set(), &|| {}).unwrap();
    eprintln!("ramps: {} false alarms on {}; {} of {} flagged; latency median {:?} worst {:?}", ramps.false_alarms, ramps.stable_flights, ramps.events - ramps.misses, ramps.events, ramps.latency_median_s, ramps.latency_max_s);
    assert_eq!(ramps.false_alarms, 0, "a flag on a decaying response in a ramp");
    assert!(ramps.events >= 10, "the ramps flew sustained oscillations: {}", ramps.events);
    assert_eq!(ramps.misses, 0, "a sustained oscillation in a ramp never flagged");
    assert!(ramps.latency_max_s.unwrap() <= 4.0, "worst latency {:?} s", ramps.latency_max_s);
    let gusts = evaluate_flights("turbulence", &turbulence_set(), &|| {}).unwrap();
    eprintln!(
        "turbulence: {} false alarms ({} severe) on {}; {} of {} flagged; latency median {:?} worst {:?}; ζ within on {} of {}",
        gusts.false_alarms, gusts.false_alarms_severe, gusts.stable_flights, gusts.events - gusts.misses, gusts.events, gusts.latency_median_s, gusts.latency_max_s, gusts.damping_within, gusts.damping_flights
    );
    assert_eq!(gusts.false_alarms - gusts.false_alarms_severe, 0, "a false alarm in light or moderate turbulence");
    assert!(gusts.events >= 6, "the free play's LCO rode through some gusts: {}", gusts.events);
    assert!((gusts.events - gusts.misses) * 5 >= gusts.events * 4, "{} of {} LCOs in gusts flagged", gusts.events - gusts.misses, gusts.events);
    // Severe turbulence is reported, not asserted (the issue asks for none
    // up to moderate); the damping's accuracy is the benchmark's figure.
}
