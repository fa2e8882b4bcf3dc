//! The flights the flag meets in flight, flown offline on the node's own
//! [`Fleet`] (the code the node steps, without DDS), and the detector scored
//! on them: `detector-eval --set ramps` and `--set turbulence` (issue 34).
//!
//! What is true of a flight is read from its pitch, never from the detector:
//!
//! - **Sustained.** A second is sustained when the pitch's half
//!   peak-to-peak was at least `floor_rad` in it and in the two before, above
//!   the flight's `onset_m_s`. A stretch of sustained seconds is one event;
//!   it starts with the first of its three seconds. It is flagged when the
//!   flag is up in it; its latency is from its start (or from the last rap
//!   before it, when that is later) to the first flag in it (0 when the flag
//!   was already up).
//! - **Stable.** Below `stable_below_m_s` the noise-free system comes to
//!   rest (the linear law below 0.95 V_f, the free play below its onset,
//!   the cubic below its nonlinear flutter speed); any rise of the flag there
//!   is a false alarm.
//! - **Free play in gusts.** Gusts can quench its orbit, and its forced
//!   response alone is large (zero stiffness inside the gap: 0.6° RMS for
//!   δ 0.5° at 35 m/s in light turbulence, below the onset), so an amplitude
//!   floor cannot tell the two apart. The same flight is flown again without
//!   turbulence; a second is sustained when it and the two before are
//!   within ±30 % of that noise-free LCO's amplitude (the orbit riding
//!   through the gusts), and an event must last 6 s (a random response
//!   passes the band for a few seconds by chance). A quenched stretch is no
//!   event, so neither a miss nor a false alarm.

use serde::Serialize;

use crate::error::Result;
use crate::excitation::turbulence::{Intensity, TurbulenceModel, TurbulenceSpec};
use crate::surface::{Fleet, FleetSpec, SurfaceSpec};

/// The step of the flights, s (the node's default 1 kHz).
const STEP_S: f64 = 1e-3;
/// Samples a second.
const PER_SECOND: usize = 1000;

/// One flight and what is known of it before it is flown.
#[derive(Debug, Clone, Serialize)]
pub struct Flight {
    pub name: String,
    /// A stiffness law as the configuration names it (`linear`, `freeplay:0.5`, `cubic:0.01,50`).
    pub law: String,
    /// Initial pitch, degrees (a release).
    pub theta0_deg: f64,
    /// Airspeed profile: piecewise-linear (time s, airspeed m/s).
    pub profile: Vec<(f64, f64)>,
    /// Stick raps: (start s, width s, degrees).
    pub raps: Vec<(f64, f64, f64)>,
    /// Dryden turbulence: (σ_w m/s, seed).
    pub turbulence: Option<(f64, u64)>,
    pub seconds: f64,
    /// Any flag below this airspeed is a false alarm.
    pub stable_below_m_s: f64,
    /// Sustained seconds count above this airspeed, at this amplitude.
    pub onset_m_s: f64,
    pub floor_rad: f64,
    /// Label by the noise-free LCO instead (the free play in gusts, see the
    /// module docs): a second is sustained when its amplitude is within
    /// ±30 % of the same flight's amplitude without turbulence, and an
    /// event must last 6 s.
    pub noise_free_band: bool,
    /// The intensity's name, for the report (`none`, `light`, …, or σ_w).
    pub intensity: String,
}

/// One flown step.
#[derive(Debug, Clone, Copy)]
pub struct FlownStep {
    pub t_s: f64,
    pub airspeed_m_s: f64,
    pub pitch_rad: f64,
    pub flag: bool,
    pub state: u8,
    pub damping_ratio: f64,
    pub frequency_hz: f64,
}

/// The airspeed of a piecewise-linear profile at `t`.
pub fn profile_at(points: &[(f64, f64)], t: f64) -> f64 {
    let i = points.iter().position(|p| p.0 > t).unwrap_or(points.len());
    if i == 0 {
        return points[0].1;
    }
    if i == points.len() {
        return points[i - 1].1;
    }
    let (a, b) = (points[i - 1], points[i]);
    a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0)
}

/// Flies one surface through the flight at 1 kHz, with the driver's 50 Hz
/// air data and the raps as command steps.
pub fn fly(f: &Flight) -> Result<Vec<FlownStep>> {
    let mut spec = FleetSpec {
        initial_airspeed_m_s: profile_at(&f.profile, 0.0),
        surfaces: vec![SurfaceSpec { name: "s".into(), stiffness: f.law.parse()?, theta0_deg: f.theta0_deg, ..SurfaceSpec::default() }],
        ..FleetSpec::default()
    };
    if let Some((sigma, seed)) = f.turbulence {
        spec.turbulence = TurbulenceSpec { enabled: true, model: TurbulenceModel::Dryden, sigma_w_m_s: sigma, seed, ..TurbulenceSpec::default() };
    }
    let mut fleet = Fleet::new(spec)?;
    let steps = (f.seconds / STEP_S).round() as u64;
    let mut out = Vec::with_capacity(steps as usize);
    let mut command = 0.0;
    for k in 0..steps {
        let t = k as f64 * STEP_S;
        if k % 20 == 0 {
            fleet.apply_air_data(profile_at(&f.profile, t), 1.225);
        }
        let c = f.raps.iter().find(|r| t >= r.0 && t < r.0 + r.1).map_or(0.0, |r| r.2.to_radians());
        if c != command {
            command = c;
            fleet.apply_command(0, c);
        }
        fleet.step(k, |s| {
            out.push(FlownStep {
                t_s: s.sim_time_s,
                airspeed_m_s: s.airspeed_m_s,
                pitch_rad: s.pitch_rad,
                flag: s.status.flag,
                state: s.status.state as u8,
                damping_ratio: s.status.damping_ratio,
                frequency_hz: s.status.frequency,
            })
        });
    }
    Ok(out)
}

/// Half peak-to-peak of the pitch over each whole second.
pub fn amplitudes_per_second(run: &[FlownStep]) -> Vec<f64> {
    run.chunks(PER_SECOND)
        .map(|c| 0.5 * (c.iter().map(|s| s.pitch_rad).fold(f64::MIN, f64::max) - c.iter().map(|s| s.pitch_rad).fold(f64::MAX, f64::min)))
        .collect()
}

/// The sustained seconds (see the module docs).
pub fn sustained_seconds(run: &[FlownStep], onset_m_s: f64, floor_rad: f64) -> Vec<bool> {
    let amps = amplitudes_per_second(run);
    (0..amps.len()).map(|i| i >= 2 && run[i * PER_SECOND].airspeed_m_s > onset_m_s && amps[i - 2..=i].iter().all(|&a| a >= floor_rad)).collect()
}

/// Share of second `i` with the flag up.
pub fn flagged_share(run: &[FlownStep], i: usize) -> f64 {
    let c = &run[i * PER_SECOND..((i + 1) * PER_SECOND).min(run.len())];
    c.iter().filter(|s| s.flag).count() as f64 / c.len().max(1) as f64
}

/// A sustained stretch and how the flag met it.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Event {
    pub start_s: f64,
    pub end_s: f64,
    pub flagged: bool,
    /// From the stretch's start, or the last rap before it, to the flag.
    pub latency_s: Option<f64>,
}

/// What the detector did on one flight.
#[derive(Debug, Clone, Serialize)]
pub struct FlightResult {
    pub flight: Flight,
    /// The first rise of the flag below `stable_below_m_s` (s), if any.
    pub false_alarm_at_s: Option<f64>,
    pub events: Vec<Event>,
    /// Pitch RMS over the flight, rad.
    pub pitch_rms_rad: f64,
    /// The published damping's median after 20 s, where one was published.
    pub damping_median_after_20_s: Option<f64>,
    /// The model's damping of the mode nearest the published frequency, for
    /// the linear law at a fixed airspeed (its eigenvalues).
    pub true_damping: Option<f64>,
}

/// The band about the noise-free LCO amplitude, and the shortest event in it.
const BAND: f64 = 0.3;
const BAND_EVENT_S: f64 = 6.0;

/// The flight's LCO amplitude without its turbulence: the median half
/// peak-to-peak of its last 10 s, flown again without gusts.
fn noise_free_amplitude(flight: &Flight) -> Option<f64> {
    let run = fly(&Flight { turbulence: None, ..flight.clone() }).ok()?;
    let mut amps = amplitudes_per_second(&run);
    let n = amps.len();
    let last = &mut amps[n.saturating_sub(10)..];
    last.sort_by(f64::total_cmp);
    last.get(last.len() / 2).copied().filter(|a| *a > 0.0)
}

/// Scores one flight.
pub fn score(flight: &Flight, run: &[FlownStep]) -> FlightResult {
    let false_alarm_at_s = run.iter().find(|s| s.flag && s.airspeed_m_s < flight.stable_below_m_s).map(|s| s.t_s);
    let sustained = match flight.noise_free_band.then(|| noise_free_amplitude(flight)).flatten() {
        Some(lco) => {
            let amps = amplitudes_per_second(run);
            let band = |a: f64| (a / lco - 1.0).abs() <= BAND;
            (0..amps.len()).map(|i| i >= 2 && amps[i - 2..=i].iter().all(|&a| band(a))).collect()
        }
        None => sustained_seconds(run, flight.onset_m_s, flight.floor_rad),
    };
    let shortest_s = if flight.noise_free_band { BAND_EVENT_S } else { 0.0 };
    let mut events = Vec::new();
    let mut i = 0;
    while i < sustained.len() {
        if !sustained[i] {
            i += 1;
            continue;
        }
        let start = i - 2;
        while i < sustained.len() && sustained[i] {
            i += 1;
        }
        let (start_s, end_s) = (start as f64, i as f64);
        let from_s = flight.raps.iter().map(|r| r.0 + r.1).filter(|&t| t > start_s && t < end_s).fold(start_s, f64::max).min(end_s);
        let window = &run[start * PER_SECOND..(i * PER_SECOND).min(run.len())];
        let first = window.iter().find(|s| s.flag).map(|s| s.t_s);
        // A stretch flagged only before its last rap counts from the stretch.
        let latency_s = first.map(|t| (t - if t >= from_s { from_s } else { start_s }).max(0.0));
        if end_s - start_s >= shortest_s {
            events.push(Event { start_s, end_s, flagged: first.is_some(), latency_s });
        }
    }
    let pitch_rms_rad = (run.iter().map(|s| s.pitch_rad * s.pitch_rad).sum::<f64>() / run.len().max(1) as f64).sqrt();
    let mut late: Vec<f64> = run.iter().filter(|s| s.t_s >= 20.0 && s.damping_ratio.is_finite()).map(|s| s.damping_ratio).collect();
    late.sort_by(f64::total_cmp);
    let damping_median_after_20_s = late.get(late.len() / 2).copied();
    let true_damping = (flight.law == "linear" && flight.profile.len() == 1).then(|| {
        let spec = FleetSpec::default();
        let modes = crate::analysis::modal::model_modes(&spec.section, 1.0, &spec.scaling, flight.profile[0].1, 1.225).ok()?;
        let mut f: Vec<f64> = run.iter().filter(|s| s.t_s >= 20.0 && s.frequency_hz > 0.0).map(|s| s.frequency_hz).collect();
        f.sort_by(f64::total_cmp);
        let f = f.get(f.len() / 2).copied().unwrap_or(modes[0].0);
        modes.iter().min_by(|a, b| (a.0 - f).abs().total_cmp(&(b.0 - f).abs())).map(|m| m.1)
    }).flatten();
    FlightResult { flight: flight.clone(), false_alarm_at_s, events, pitch_rms_rad, damping_median_after_20_s, true_damping }
}

/// The figures of one set.
#[derive(Debug, Clone, Serialize)]
pub struct FlightReport {
    pub set: &'static str,
    pub flights: usize,
    /// Flights with a stable stretch, and those whose flag rose in it.
    pub stable_flights: usize,
    pub false_alarms: usize,
    /// … of which in severe turbulence (reported apart: the issue asks for
    /// none up to moderate).
    pub false_alarms_severe: usize,
    pub events: usize,
    pub misses: usize,
    pub latency_median_s: Option<f64>,
    pub latency_max_s: Option<f64>,
    /// Linear-law flights at a fixed airspeed whose published damping
    /// (median after 20 s) is within max(0.02, 30 %) of the model's, of all
    /// such flights.
    pub damping_within: usize,
    pub damping_flights: usize,
    pub results: Vec<FlightResult>,
}

/// Flies and scores every flight (in parallel; `progress` after each).
pub fn evaluate_flights(set: &'static str, flights: &[Flight], progress: &(dyn Fn() + Sync)) -> Result<FlightReport> {
    use rayon::prelude::*;
    let results: Vec<FlightResult> = flights
        .par_iter()
        .map(|f| {
            let run = fly(f)?;
            progress();
            Ok(score(f, &run))
        })
        .collect::<Result<_>>()?;
    let stable_flights = results.iter().filter(|r| r.flight.profile.iter().any(|p| p.1 < r.flight.stable_below_m_s)).count();
    let false_alarms = results.iter().filter(|r| r.false_alarm_at_s.is_some()).count();
    let false_alarms_severe = results.iter().filter(|r| r.false_alarm_at_s.is_some() && r.flight.intensity == "severe").count();
    let events: Vec<&Event> = results.iter().flat_map(|r| &r.events).collect();
    let misses = events.iter().filter(|e| !e.flagged).count();
    let mut latencies: Vec<f64> = events.iter().filter_map(|e| e.latency_s).collect();
    latencies.sort_by(f64::total_cmp);
    let damping: Vec<(f64, f64)> = results.iter().filter_map(|r| Some((r.damping_median_after_20_s?, r.true_damping?))).collect();
    let damping_within = damping.iter().filter(|(z, t)| (z - t).abs() <= 0.02f64.max(0.3 * t)).count();
    Ok(FlightReport {
        set,
        flights: results.len(),
        stable_flights,
        false_alarms,
        false_alarms_severe,
        events: events.len(),
        misses,
        latency_median_s: latencies.get(latencies.len() / 2).copied(),
        latency_max_s: latencies.last().copied(),
        damping_within,
        damping_flights: damping.len(),
        results,
    })
}

/// The free play's LCO onset is V ≈ 1.26 (≈ 40 m/s at the default scale)
/// for any δ; every rap response below 38 m/s dies out.
pub const FREE_PLAY_STABLE_BELOW_M_S: f64 = 38.0;
pub const FREE_PLAY_ONSET_M_S: f64 = 41.0;
/// The default surface's linear flutter airspeed, m/s (docs/model.md).
pub const LINEAR_FLUTTER_M_S: f64 = 87.43;
/// The thesis cubic (C₁ 0.01, C₃ 50) first flutters at V = 1.13–1.15
/// (35.5 m/s); below 1.1 it comes to rest.
pub const CUBIC_STABLE_BELOW_M_S: f64 = 34.5;

/// Airspeed ramps (0.5–3 m/s²) with and without raps: through the free
/// play's onset (30 → 80 m/s, δ 0.3–1°) and through the linear law's flutter
/// boundary (60 → 95 m/s).
pub fn ramp_set() -> Vec<Flight> {
    let mut out = Vec::new();
    let raps = |seconds: f64, every: f64, deg: f64| -> Vec<(f64, f64, f64)> {
        (0..).map(|k| 2.0 + k as f64 * every).take_while(|&t| t < seconds - 4.0).enumerate().map(|(k, t)| (t, 0.05, if k % 2 == 0 { deg } else { -deg })).collect()
    };
    for (delta, rate) in [(0.3, 0.5), (0.3, 1.0), (0.3, 1.5), (0.5, 2.0), (1.0, 3.0), (0.5, 1.0), (1.0, 0.75)] {
        for with_raps in [true, false] {
            let ramp_s = 50.0 / rate;
            let seconds = (4.0 + ramp_s + 6.0f64).ceil();
            let every = 3.0 + 4.0 * delta;
            out.push(Flight {
                name: format!("free play δ {delta}°, 30→80 m/s at {rate} m/s², {}", if with_raps { format!("raps ±{}° every {every} s", 2.0 * delta) } else { "released from 1°".into() }),
                law: format!("freeplay:{delta}"),
                theta0_deg: 1.0,
                profile: vec![(0.0, 30.0), (4.0, 30.0), (4.0 + ramp_s, 80.0), (seconds, 80.0)],
                raps: if with_raps { raps(seconds, every, 2.0 * delta) } else { Vec::new() },
                turbulence: None,
                seconds,
                stable_below_m_s: FREE_PLAY_STABLE_BELOW_M_S,
                onset_m_s: FREE_PLAY_ONSET_M_S,
                floor_rad: (delta / 3.0f64).to_radians(),
                noise_free_band: false,
                intensity: "none".into(),
            });
        }
    }
    // The demo's own profile (launch-scripts/demo.sh): δ 0.3°, 1.5 m/s², a
    // rap of +1° every 6 s from 2 s to 38 s.
    let seconds = (4.0 + 50.0 / 1.5 + 6.0f64).ceil();
    out.push(Flight {
        name: "the demo: free play δ 0.3°, 30→80 m/s at 1.5 m/s², raps ±1° every 6 s".into(),
        law: "freeplay:0.3".into(),
        theta0_deg: 1.0,
        profile: vec![(0.0, 30.0), (4.0, 30.0), (4.0 + 50.0 / 1.5, 80.0), (seconds, 80.0)],
        raps: [2.0, 8.0, 14.0, 20.0, 26.0, 32.0, 38.0].iter().map(|&t| (t, 0.05, 1.0)).collect(),
        turbulence: None,
        seconds,
        stable_below_m_s: FREE_PLAY_STABLE_BELOW_M_S,
        onset_m_s: FREE_PLAY_ONSET_M_S,
        floor_rad: (0.3f64 / 3.0).to_radians(),
        noise_free_band: false,
        intensity: "none".into(),
    });
    for rate in [0.5, 1.0, 3.0] {
        let ramp_s = 35.0 / rate;
        let seconds = (2.0 + ramp_s + 8.0f64).ceil();
        out.push(Flight {
            name: format!("linear, 60→95 m/s at {rate} m/s², raps ±1° every 3 s"),
            law: "linear".into(),
            theta0_deg: 0.0,
            profile: vec![(0.0, 60.0), (2.0, 60.0), (2.0 + ramp_s, 95.0), (seconds, 95.0)],
            raps: raps(seconds, 3.0, 1.0),
            turbulence: None,
            seconds,
            stable_below_m_s: 0.95 * LINEAR_FLUTTER_M_S,
            onset_m_s: LINEAR_FLUTTER_M_S,
            floor_rad: 0.2f64.to_radians(),
            noise_free_band: false,
            intensity: "none".into(),
        });
    }
    out
}

/// Turbulence at light, moderate and severe intensity (and σ_w 0.3–1 m/s on
/// the free play, where its orbit survives the gusts), 60 s each, two
/// seeds: at stable airspeeds (the linear law at 0.5–0.95 V_f, the free
/// play below its onset, the cubic below its flutter) and above the free
/// play's onset, released from 1°.
pub fn turbulence_set() -> Vec<Flight> {
    let mut out = Vec::new();
    let mut seed = 0u64;
    let mut next = || {
        seed += 1;
        seed
    };
    let stable = [("linear", 0.5 * LINEAR_FLUTTER_M_S, f64::INFINITY), ("linear", 0.7 * LINEAR_FLUTTER_M_S, f64::INFINITY), ("linear", 0.95 * LINEAR_FLUTTER_M_S, f64::INFINITY), ("freeplay:0.5", 35.0, f64::INFINITY), ("cubic:0.01,50", 31.0, f64::INFINITY)];
    for (law, airspeed, below) in stable {
        for intensity in Intensity::ALL {
            for _ in 0..2 {
                let seed = next();
                out.push(Flight {
                    name: format!("{law} at {airspeed:.1} m/s, {} turbulence, seed {seed}", intensity.name()),
                    law: law.into(),
                    theta0_deg: 0.0,
                    profile: vec![(0.0, airspeed)],
                    raps: Vec::new(),
                    turbulence: Some((intensity.sigma_w_m_s(), seed)),
                    seconds: 60.0,
                    stable_below_m_s: below,
                    onset_m_s: f64::INFINITY,
                    floor_rad: f64::INFINITY,
                    noise_free_band: false,
                    intensity: intensity.name().into(),
                });
            }
        }
    }
    for (delta, airspeed) in [(0.5, 50.0), (1.0, 60.0), (0.3, 70.0)] {
        for (sigma, name) in [(0.3, "σ_w 0.3 m/s".to_string()), (1.0, "σ_w 1 m/s".to_string()), (Intensity::Light.sigma_w_m_s(), "light".to_string()), (Intensity::Moderate.sigma_w_m_s(), "moderate".to_string())] {
            let seed = next();
            out.push(Flight {
                name: format!("free play δ {delta}° at {airspeed} m/s, {name} turbulence, seed {seed}"),
                law: format!("freeplay:{delta}"),
                theta0_deg: 1.0,
                profile: vec![(0.0, airspeed)],
                raps: Vec::new(),
                turbulence: Some((sigma, seed)),
                seconds: 60.0,
                stable_below_m_s: 0.0,
                onset_m_s: FREE_PLAY_ONSET_M_S,
                floor_rad: (delta / 3.0f64).to_radians(),
                noise_free_band: true,
                intensity: name,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(t_s: f64, pitch_rad: f64, flag: bool) -> FlownStep {
        FlownStep { t_s, airspeed_m_s: 60.0, pitch_rad, flag, state: 0, damping_ratio: f64::NAN, frequency_hz: 0.0 }
    }

    #[test]
    fn an_event_is_three_sustained_seconds_and_its_latency_runs_from_its_start() {
        // 10 s: quiet for 2 s, then ±1° at 4 Hz; the flag rises at 6.5 s.
        let run: Vec<FlownStep> = (0..10_000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let x = if t >= 2.0 { 1f64.to_radians() * (8.0 * std::f64::consts::PI * t).sin() } else { 0.0 };
                step(t, x, t >= 6.5)
            })
            .collect();
        let flight = Flight {
            name: "t".into(),
            law: "linear".into(),
            theta0_deg: 0.0,
            profile: vec![(0.0, 60.0)],
            raps: vec![],
            turbulence: None,
            seconds: 10.0,
            stable_below_m_s: 0.0,
            onset_m_s: 40.0,
            floor_rad: 0.3f64.to_radians(),
            noise_free_band: false,
            intensity: "none".into(),
        };
        let r = score(&flight, &run);
        assert_eq!(r.events.len(), 1, "{:?}", r.events);
        let e = r.events[0];
        assert_eq!((e.start_s, e.end_s, e.flagged), (2.0, 10.0, true));
        assert!((e.latency_s.unwrap() - 4.5).abs() < 1e-6, "{e:?}");
        assert!(r.false_alarm_at_s.is_none());
        // The same flight held stable below 70 m/s: the flag is a false alarm.
        let r = score(&Flight { stable_below_m_s: 70.0, ..flight }, &run);
        assert_eq!(r.false_alarm_at_s, Some(6.5));
    }

    #[test]
    fn the_sets_fly_what_the_issue_names() {
        let ramps = ramp_set();
        assert!(ramps.iter().any(|f| f.raps.is_empty()) && ramps.iter().any(|f| !f.raps.is_empty()));
        assert!(ramps.iter().any(|f| f.law == "linear" && f.profile.last().unwrap().1 > LINEAR_FLUTTER_M_S));
        let turbulence = turbulence_set();
        for i in Intensity::ALL {
            assert!(turbulence.iter().any(|f| f.intensity == i.name() && f.stable_below_m_s.is_infinite()));
        }
        assert!(turbulence.iter().any(|f| f.law.starts_with("cubic")));
        for f in ramps.iter().chain(&turbulence) {
            assert!(f.law.parse::<crate::model::StiffnessLaw>().is_ok(), "{}", f.law);
        }
    }
}
