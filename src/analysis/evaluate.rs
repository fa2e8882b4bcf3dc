//! Scores the online detector against the offline classifier over a
//! labelled set of time histories: agreement per class (a confusion
//! matrix), detection latency in cycles after the response settles, and
//! false alarms on stable cases, with and without sensor noise.

use serde::Serialize;

use crate::analysis::classify::ResponseClass;
use crate::analysis::history::{simulate, SimulationSpec};
use crate::analysis::observe::{ExtremaObserver, FIXED_POINT_TOLERANCE};
use crate::detect::FlutterState;
use crate::excitation::{CommandSchedule, Excitation};
use crate::error::{Error, Result};
use crate::model::{best_fit_cubic, SectionParams, StiffnessLaw};
use rayon::prelude::*;

/// One labelled case.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Case {
    pub law: StiffnessLaw,
    pub speed: f64,
    pub sensor_noise_rad: f64,
    /// Release pitch, degrees (the thesis' −3°; 0 for the rap cases, which
    /// start at rest).
    pub theta0_deg: f64,
    /// Command excitations (seconds at the default physical scale).
    pub commands: Vec<Excitation>,
}

/// The excitations of the rap cases: two stick raps (1° for 50 ms, as the
/// demo's flight-test profile), a 1° command step, and a train of raps of
/// both signs and several sizes each while the last still rings (the
/// responses take seconds to die out; a rap on a ringing response is where
/// a jump then a decay can pass for an irregular envelope).
pub fn rap_excitations() -> Vec<Vec<Excitation>> {
    let parse = |list: &[&str]| list.iter().map(|e| e.parse().expect("valid")).collect::<Vec<Excitation>>();
    vec![
        parse(&["pulse:1:0.05:1", "pulse:6:0.05:-1"]),
        parse(&["step:1:1"]),
        parse(&["pulse:1:0.05:1", "pulse:1.55:0.05:-1", "pulse:2.3:0.08:2", "pulse:3.05:0.05:-1.5", "pulse:3.5:0.03:0.7", "pulse:4.4:0.05:-2"]),
    ]
}

/// The labelled set: the cubic C₁ = 0.01, C₃ = 50 over `cubic_speeds`,
/// the ten best-fit cubics of Table 4.3 below and above their onset, and the
/// 0.3° dead band; each without and with 1e-4 rad of sensor noise.
pub fn labelled_set(cubic_speeds: &[f64]) -> Result<Vec<Case>> {
    let cubic: StiffnessLaw = "cubic:0.01,50".parse()?;
    let mut laws_speeds: Vec<(StiffnessLaw, f64)> = cubic_speeds.iter().map(|&v| (cubic, v)).collect();
    let params = SectionParams::default();
    for delta in [0.034, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.75, 1.0] {
        let (c1, _) = best_fit_cubic(delta, 3.0)?;
        let onset = crate::analysis::flutter_analysis(&params, c1, &Default::default())?
            .flutter_speed
            .ok_or_else(|| Error::Numerical { what: format!("no onset for bestfit:{delta}") })?;
        let law = StiffnessLaw::BestFit { delta_deg: delta, range_deg: 3.0 };
        laws_speeds.push((law, onset - 0.25));
        laws_speeds.push((law, (onset + 0.25).min(params_linear_flutter() - 0.02)));
    }
    let dead_band = StiffnessLaw::FreePlay { delta_deg: 0.3 };
    for v in [1.0, 1.5, 1.9, 2.3, 2.75] {
        laws_speeds.push((dead_band, v));
    }
    // Raps at stable airspeeds, for each law: the cubic below its onset
    // (1.13), best-fit cubics a quarter below theirs, dead bands below
    // the LCO (which begins at V ≈ 1.26 whatever δ: the law is
    // homogeneous), and the linear law below V_f.
    let mut rap_laws: Vec<(StiffnessLaw, f64)> = vec![(cubic, 0.8), (cubic, 1.05), (StiffnessLaw::Linear, 2.0), (StiffnessLaw::Linear, 2.6)];
    for delta in [0.1, 0.3, 1.0] {
        rap_laws.push((StiffnessLaw::FreePlay { delta_deg: delta }, 0.95));
        rap_laws.push((StiffnessLaw::FreePlay { delta_deg: delta }, 1.15));
    }
    for (law, speed) in laws_speeds.iter().filter(|(l, _)| matches!(l, StiffnessLaw::BestFit { delta_deg, .. } if [0.1, 0.5].contains(delta_deg))).step_by(2) {
        rap_laws.push((*law, *speed));
    }
    Ok(assemble(&[0.0, 1e-4], &[-3.0], &laws_speeds, &rap_excitations(), &rap_laws))
}

/// Every combination, per sensor noise: each (law, speed) released from each
/// pitch, then each excitation at each stable (law, speed), from rest.
fn assemble(noises: &[f64], releases_deg: &[f64], laws_speeds: &[(StiffnessLaw, f64)], excitations: &[Vec<Excitation>], rap_laws: &[(StiffnessLaw, f64)]) -> Vec<Case> {
    let mut cases = Vec::new();
    for &noise in noises {
        for &theta0_deg in releases_deg {
            cases.extend(laws_speeds.iter().map(|&(law, speed)| Case { law, speed, sensor_noise_rad: noise, theta0_deg, commands: Vec::new() }));
        }
        for commands in excitations {
            cases.extend(rap_laws.iter().map(|&(law, speed)| Case { law, speed, sensor_noise_rad: noise, theta0_deg: 0.0, commands: commands.clone() }));
        }
    }
    cases
}

/// A held-out set: cases the detector was not tuned on, to show that its
/// figures are not the labelled set's alone. Other cubic airspeeds, dead
/// bands of 0.5° and 2°, a best-fit cubic not in Table 4.3's list, release
/// pitches of −1.5° and +4°, three times the sensor noise the defaults are
/// sized for (3e-4 rad), and other raps (a doublet, a 3° tap, a long 2°
/// pulse, a −0.5° step) at stable airspeeds of each law.
pub fn held_out_set() -> Result<Vec<Case>> {
    let cubic: StiffnessLaw = "cubic:0.01,50".parse()?;
    let params = SectionParams::default();
    let mut laws_speeds: Vec<(StiffnessLaw, f64)> = [0.75, 1.25, 1.45, 2.05, 2.45, 3.35, 3.95].iter().map(|&v| (cubic, v)).collect();
    for delta in [0.5, 2.0] {
        for v in [1.1, 1.4, 2.0, 2.5] {
            laws_speeds.push((StiffnessLaw::FreePlay { delta_deg: delta }, v));
        }
    }
    let (c1, _) = best_fit_cubic(0.15, 3.0)?;
    let onset = crate::analysis::flutter_analysis(&params, c1, &Default::default())?
        .flutter_speed
        .ok_or_else(|| Error::Numerical { what: "no onset for bestfit:0.15".into() })?;
    for dv in [-0.15, 0.15, 0.4] {
        laws_speeds.push((StiffnessLaw::BestFit { delta_deg: 0.15, range_deg: 3.0 }, onset + dv));
    }
    let parse = |list: &[&str]| list.iter().map(|e| e.parse().expect("valid")).collect::<Vec<Excitation>>();
    let raps = [
        parse(&["pulse:0.5:0.05:1.5", "pulse:0.55:0.05:-1.5"]),
        parse(&["pulse:2:0.02:3"]),
        parse(&["pulse:1:0.3:2", "step:4:-0.5"]),
    ];
    let rap_laws = [
        (cubic, 0.95),
        (StiffnessLaw::Linear, 2.3),
        (StiffnessLaw::FreePlay { delta_deg: 0.5 }, 1.05),
        (StiffnessLaw::FreePlay { delta_deg: 2.0 }, 0.9),
        (StiffnessLaw::BestFit { delta_deg: 0.15, range_deg: 3.0 }, onset - 0.3),
    ];
    Ok(assemble(&[0.0, 3e-4], &[-1.5, 4.0], &laws_speeds, &raps, &rap_laws))
}

fn params_linear_flutter() -> f64 {
    2.78297
}

/// The outcome of one case.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseResult {
    pub case: Case,
    pub class: ResponseClass,
    pub period: usize,
    pub detector_state: FlutterState,
    pub detector_period: u32,
    pub agrees: bool,
    /// On a case the classifier calls rest: the flag rose at any time,
    /// the transient after a release, a rap or a step included. From a
    /// flight-test crew's side every such rise is a false alarm.
    pub false_alarm: bool,
    /// The former, narrower figure, for comparison: the flag raised after
    /// the run's first half or still up at the end.
    pub false_alarm_after_first_half: bool,
    /// A false alarm that rose in the first half only (what the old figure
    /// left out).
    pub transient_flag: bool,
    /// τ after which every extremum stays within 1 % of the amplitude (the
    /// detector's own steadiness tolerance) of a
    /// steady fixed point (periodic cases).
    pub settled_tau: Option<f64>,
    /// Cycles from settling until the flag went up for good (0 if before).
    pub latency_cycles: Option<f64>,
    /// Cycles from settling until the detector first reached LCO (0 if before).
    pub lco_state_latency_cycles: Option<f64>,
    pub state_changes: u64,
}

/// The report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    pub duration_tau: f64,
    pub cases: Vec<CaseResult>,
    /// confusion[class][detector state]: classes rest, periodic, quasi_periodic,
    /// chaotic, divergent; states STABLE, LCO, IRREGULAR, DIVERGENT.
    pub confusion: [[usize; 4]; 5],
    pub agreement: f64,
    /// Rest cases whose flag rose at any time.
    pub false_alarms: usize,
    /// The former figure: rest cases whose flag rose in the second half or
    /// stayed up.
    pub false_alarms_after_first_half: usize,
    pub transient_flags: usize,
    /// Cases with command excitations (raps, steps), and their false alarms.
    pub rap_cases: usize,
    pub rap_false_alarms: usize,
    pub stable_cases: usize,
    pub latency_cycles_max: Option<f64>,
    pub latency_cycles_median: Option<f64>,
    pub lco_state_latency_cycles_median: Option<f64>,
    pub lco_state_latency_cycles_max: Option<f64>,
}

fn class_index(c: ResponseClass) -> usize {
    match c {
        ResponseClass::Rest => 0,
        ResponseClass::Periodic => 1,
        ResponseClass::QuasiPeriodic => 2,
        ResponseClass::Chaotic => 3,
        ResponseClass::Divergent => 4,
    }
}

/// Runs every case for `duration_tau` (in parallel) and scores them.
pub fn evaluate(cases: &[Case], duration_tau: f64, progress: &(dyn Fn() + Sync)) -> Result<EvalReport> {
    let results: Vec<CaseResult> = cases
        .par_iter()
        .map(|case| {
            let mut spec = SimulationSpec::thesis(case.law, case.speed, duration_tau);
            spec.sensor_noise_rad = case.sensor_noise_rad;
            spec.theta0_rad = case.theta0_deg.to_radians();
            spec.commands = CommandSchedule::new(case.commands.clone());
            spec.noise_seed = 7;
            let mut all = ExtremaObserver::new(0.0);
            let report = simulate::<13, _>(&spec, &mut all)?;
            progress();
            let class = report.classification.as_ref().expect("analyse is on");
            let detector = report.detector.as_ref().expect("analyse is on");
            let agrees = detector.state == class.class.expected_state()
                && (class.class != ResponseClass::Periodic || detector.period as usize == class.period || detector.period == 1 && class.period == 0);
            let rest = class.class == ResponseClass::Rest;
            let raised_late = detector.flag || detector.flag_last_raised_tau.is_some_and(|t| t >= 0.5 * duration_tau);
            let false_alarm = rest && detector.flag_first_raised_tau.is_some();
            let false_alarm_after_first_half = rest && raised_late;
            let transient_flag = false_alarm && !raised_late;
            let (settled_tau, latency_cycles, lco_state_latency_cycles) = if class.class == ResponseClass::Periodic {
                let steady = ExtremaObserver::distinct(
                    all.extrema.iter().filter(|e| e.0 >= report.steady.window_tau[0]).map(|e| e.1),
                    FIXED_POINT_TOLERANCE,
                );
                let band = 0.01 * report.steady.amplitude;
                let settled = all
                    .extrema
                    .iter()
                    .filter(|e| !steady.iter().any(|f| (f - e.1).abs() <= band))
                    .map(|e| e.0)
                    .fold(0.0, f64::max);
                let cycles_per_tau = class.dominant_frequency / (2.0 * std::f64::consts::PI);
                let flag_latency = (detector.flag)
                    .then(|| ((detector.flag_last_raised_tau.unwrap_or(0.0) - settled) * cycles_per_tau).max(0.0));
                let state_latency = (detector.state == FlutterState::Lco)
                    .then(|| ((detector.first_reached_tau - settled) * cycles_per_tau).max(0.0));
                (Some(settled), flag_latency, state_latency)
            } else {
                (None, None, None)
            };
            Ok(CaseResult {
                case: case.clone(),
                class: class.class,
                period: class.period,
                detector_state: detector.state,
                detector_period: detector.period,
                agrees,
                false_alarm,
                false_alarm_after_first_half,
                transient_flag,
                settled_tau,
                latency_cycles,
                lco_state_latency_cycles,
                state_changes: detector.state_changes,
            })
        })
        .collect::<Result<_>>()?;
    let mut confusion = [[0usize; 4]; 5];
    for r in &results {
        confusion[class_index(r.class)][r.detector_state as usize] += 1;
    }
    let agreement = results.iter().filter(|r| r.agrees).count() as f64 / results.len().max(1) as f64;
    let mut latencies: Vec<f64> = results.iter().filter_map(|r| r.latency_cycles).collect();
    latencies.sort_by(f64::total_cmp);
    let mut state_latencies: Vec<f64> = results.iter().filter_map(|r| r.lco_state_latency_cycles).collect();
    state_latencies.sort_by(f64::total_cmp);
    Ok(EvalReport {
        duration_tau,
        false_alarms: results.iter().filter(|r| r.false_alarm).count(),
        false_alarms_after_first_half: results.iter().filter(|r| r.false_alarm_after_first_half).count(),
        transient_flags: results.iter().filter(|r| r.transient_flag).count(),
        rap_cases: results.iter().filter(|r| !r.case.commands.is_empty()).count(),
        rap_false_alarms: results.iter().filter(|r| r.false_alarm && !r.case.commands.is_empty()).count(),
        stable_cases: results.iter().filter(|r| r.class == ResponseClass::Rest).count(),
        latency_cycles_max: latencies.last().copied(),
        latency_cycles_median: latencies.get(latencies.len() / 2).copied(),
        lco_state_latency_cycles_median: state_latencies.get(state_latencies.len() / 2).copied(),
        lco_state_latency_cycles_max: state_latencies.last().copied(),
        cases: results,
        confusion,
        agreement,
    })
}
