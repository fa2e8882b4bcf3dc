//! Scores the online detector against the offline classifier over a
//! labelled set of time histories: agreement per class (a confusion
//! matrix), detection latency in cycles after the response settles, and
//! false alarms on stable cases, with and without sensor noise.

use serde::Serialize;

use crate::analysis::classify::ResponseClass;
use crate::analysis::history::{simulate, SimulationSpec};
use crate::analysis::observe::{ExtremaObserver, FIXED_POINT_TOLERANCE};
use crate::detect::FlutterState;
use crate::error::{Error, Result};
use crate::model::{best_fit_cubic, SectionParams, StiffnessLaw};
use rayon::prelude::*;

/// One labelled case.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Case {
    pub law: StiffnessLaw,
    pub speed: f64,
    pub sensor_noise_rad: f64,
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
    Ok([0.0, 1e-4]
        .iter()
        .flat_map(|&noise| laws_speeds.iter().map(move |&(law, speed)| Case { law, speed, sensor_noise_rad: noise }))
        .collect())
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
    /// On a case the classifier calls rest: the flag raised after the
    /// transient (the run's first half) or still up at the end.
    pub false_alarm: bool,
    /// On a case the classifier calls rest: the flag raised during the
    /// transient only (the response was then oscillating; reported, not an error).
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
    pub false_alarms: usize,
    pub transient_flags: usize,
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
            let false_alarm = rest && raised_late;
            let transient_flag = rest && !raised_late && detector.flag_first_raised_tau.is_some();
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
        transient_flags: results.iter().filter(|r| r.transient_flag).count(),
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
