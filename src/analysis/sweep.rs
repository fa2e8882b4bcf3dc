//! Bifurcation sweeps (thesis §4.6–4.7): steady-state fixed points,
//! classification and the detector's verdict at each airspeed, for one
//! stiffness law or for a family of free plays (the thesis' 3-D diagram),
//! and the nonlinear flutter speed of each: the first airspeed with more
//! than one distinct fixed point.

use rayon::prelude::*;
use serde::Serialize;

use crate::analysis::classify::Classification;
use crate::analysis::history::{simulate_dyn, DetectorSummary, ResponseStatistics, SimulationSpec};
use crate::excitation::turbulence::TurbulenceSpec;
use crate::error::Result;
use crate::integrate::Termination;
use crate::model::StiffnessLaw;

/// Fixed points listed per airspeed at most (the count is always given).
pub const MAX_LISTED_FIXED_POINTS: usize = 400;

/// Where each airspeed starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SweepInit {
    /// The thesis' initial condition at every airspeed (parallel).
    Fixed,
    /// From the previous airspeed's final state, sweeping up then down, to
    /// expose coexisting branches (sequential).
    Continue,
}

/// One airspeed of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepPoint {
    pub speed: f64,
    /// "up" or "down" (continue sweeps), "fixed" otherwise.
    pub direction: &'static str,
    pub fixed_points: Vec<f64>,
    pub fixed_point_count: usize,
    pub amplitude: f64,
    pub diverged: bool,
    pub tau_end: f64,
    pub classification: Option<Classification>,
    pub detector: Option<DetectorSummary>,
    /// The response's mean, RMS and window amplitudes over the steady window.
    pub response: ResponseStatistics,
}

/// One diagram.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepSeries {
    pub freeplay_deg: Option<f64>,
    pub stiffness: String,
    pub nonlinear_flutter_speed: Option<f64>,
    /// The turbulence flown (None: calm air).
    pub turbulence: Option<TurbulenceSpec>,
    pub points: Vec<SweepPoint>,
}

fn point(spec: &SimulationSpec, direction: &'static str) -> Result<(SweepPoint, Vec<f64>)> {
    let report = simulate_dyn(spec)?;
    let mut listed = report.steady.pitch_peaks.clone();
    let count = listed.len();
    if listed.len() > MAX_LISTED_FIXED_POINTS {
        let stride = listed.len() as f64 / MAX_LISTED_FIXED_POINTS as f64;
        listed = (0..MAX_LISTED_FIXED_POINTS).map(|i| listed[(i as f64 * stride) as usize]).collect();
    }
    Ok((
        SweepPoint {
            speed: spec.speed,
            direction,
            fixed_points: listed,
            fixed_point_count: count,
            amplitude: report.steady.amplitude,
            diverged: report.termination == Termination::Diverged,
            tau_end: report.tau_end,
            classification: report.classification,
            detector: report.detector,
            response: report.response,
        },
        report.final_state,
    ))
}

/// Sweeps `speeds` for `law`, every other setting from `base`.
/// `progress` is called once per airspeed done.
pub fn sweep(base: &SimulationSpec, law: StiffnessLaw, speeds: &[f64], init: SweepInit, progress: &(dyn Fn() + Sync)) -> Result<Vec<SweepPoint>> {
    let at = |v: f64| SimulationSpec { law, speed: v, ..base.clone() };
    match init {
        SweepInit::Fixed => speeds
            .par_iter()
            .map(|&v| {
                let p = point(&at(v), "fixed").map(|p| p.0);
                progress();
                p
            })
            .collect(),
        SweepInit::Continue => {
            let mut points = Vec::with_capacity(2 * speeds.len());
            let mut state: Option<Vec<f64>> = None;
            let down: Vec<f64> = speeds.iter().rev().skip(1).copied().collect();
            for (direction, list) in [("up", speeds.to_vec()), ("down", down)] {
                for v in list {
                    let mut spec = at(v);
                    spec.initial_state = state.clone();
                    let (p, final_state) = point(&spec, direction)?;
                    // A diverged run cannot seed the next one: restart from the thesis condition.
                    state = if p.diverged { None } else { Some(final_state) };
                    points.push(p);
                    progress();
                }
            }
            Ok(points)
        }
    }
}

/// The first airspeed (of an upward pass) with more than one fixed point.
pub fn nonlinear_flutter_speed(points: &[SweepPoint]) -> Option<f64> {
    points.iter().filter(|p| p.direction != "down").find(|p| p.fixed_point_count > 1 || p.diverged).map(|p| p.speed)
}
