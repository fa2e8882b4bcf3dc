//! One time history (thesis §4.4): integrate from the thesis' initial
//! condition and summarise the steady state by its fixed points, the pitch
//! extrema (θ′ = 0) located on the dense output, merged when within 1e-8 as
//! the thesis does.

use std::ops::ControlFlow;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::integrate::{
    integrate_dopri5, integrate_rk4, DenseStep, Dopri5Options, Integration, IntegrationStats, NoObserver, Observer,
    Termination, Tolerances,
};
use crate::model::{SectionParams, Section, StiffnessLaw};

/// Peaks closer than this are the same fixed point (thesis §4.5.1).
pub const FIXED_POINT_TOLERANCE: f64 = 1e-8;

/// Which integrator, with its explicit settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "method", rename_all = "snake_case")]
pub enum Method {
    /// Adaptive Dormand–Prince 5(4).
    Dp45 { rtol: f64, atol: f64, max_step: f64 },
    /// Fixed-step RK4 with step `step` (τ units).
    Rk4 { step: f64 },
}

impl Default for Method {
    fn default() -> Self {
        let t = Tolerances::default();
        Method::Dp45 { rtol: t.rtol, atol: t.atol, max_step: f64::INFINITY }
    }
}

/// What to simulate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimulationSpec {
    pub params: SectionParams,
    pub law: StiffnessLaw,
    /// Reduced velocity V.
    pub speed: f64,
    /// Initial pitch (the rest of the state starts at zero).
    pub theta0_rad: f64,
    /// End of the run, τ.
    pub duration_tau: f64,
    /// Start of the steady-state window; `None` = the last half.
    pub transient_tau: Option<f64>,
    pub method: Method,
    /// |x| beyond which the run counts as divergent.
    pub blowup_limit: f64,
}

impl SimulationSpec {
    /// The thesis baseline at speed `v` for `duration_tau`.
    pub fn thesis(law: StiffnessLaw, speed: f64, duration_tau: f64) -> Self {
        Self {
            params: SectionParams::default(),
            law,
            speed,
            theta0_rad: (-3.0f64).to_radians(),
            duration_tau,
            transient_tau: None,
            method: Method::default(),
            blowup_limit: 1e3,
        }
    }

    /// Start of the steady window.
    pub fn steady_from_tau(&self) -> f64 {
        self.transient_tau.unwrap_or(0.5 * self.duration_tau)
    }

    fn validate(&self) -> Result<()> {
        self.params.validate()?;
        if !(self.speed.is_finite() && self.speed >= 0.0) {
            return Err(Error::InvalidParameter { name: "speed", value: self.speed, reason: "must be finite and >= 0" });
        }
        if !(self.duration_tau.is_finite() && self.duration_tau > 0.0) {
            return Err(Error::InvalidParameter { name: "duration", value: self.duration_tau, reason: "must be positive" });
        }
        if !self.theta0_rad.is_finite() {
            return Err(Error::InvalidParameter { name: "theta0", value: self.theta0_rad, reason: "must be finite" });
        }
        let from = self.steady_from_tau();
        if !(from >= 0.0 && from < self.duration_tau) {
            return Err(Error::InvalidParameter {
                name: "transient",
                value: from,
                reason: "the steady window must start inside the run",
            });
        }
        Ok(())
    }
}

/// The steady-state summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SteadyState {
    /// Window [from, to] in τ.
    pub window_tau: [f64; 2],
    pub pitch_min: f64,
    pub pitch_max: f64,
    /// Distinct pitch extrema (fixed points), ascending; the final pitch when
    /// the window holds no extremum.
    pub pitch_peaks: Vec<f64>,
    /// Pitch extrema seen in the window.
    pub extrema_count: usize,
    /// Half the peak-to-peak pitch.
    pub amplitude: f64,
}

/// The result of one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimulationReport {
    pub speed: f64,
    pub tau_end: f64,
    pub termination: Termination,
    /// Final state in thesis coordinates [h̄, θ, h̄′, θ′, λ̄₁ … λ̄_N].
    pub final_state: Vec<f64>,
    pub steady: SteadyState,
    pub stats: IntegrationStats,
}

/// Collects pitch extrema and the pitch range in the steady window.
#[derive(Debug, Clone)]
pub struct ExtremaObserver {
    from_tau: f64,
    /// (τ, θ, +1 for a maximum / −1 for a minimum).
    pub extrema: Vec<(f64, f64, i8)>,
    pub pitch_min: f64,
    pub pitch_max: f64,
}

impl ExtremaObserver {
    pub fn new(from_tau: f64) -> Self {
        Self { from_tau, extrema: Vec::new(), pitch_min: f64::INFINITY, pitch_max: f64::NEG_INFINITY }
    }

    /// Distinct extremum values: sorted, then chained while neighbours are
    /// within `tolerance`; each cluster is represented by its mean.
    pub fn distinct(values: impl IntoIterator<Item = f64>, tolerance: f64) -> Vec<f64> {
        let mut v: Vec<f64> = values.into_iter().collect();
        v.sort_by(f64::total_cmp);
        let mut out = Vec::new();
        let mut cluster: Vec<f64> = Vec::new();
        for x in v {
            if let Some(&last) = cluster.last() {
                if x - last >= tolerance {
                    out.push(cluster.iter().sum::<f64>() / cluster.len() as f64);
                    cluster.clear();
                }
            }
            cluster.push(x);
        }
        if !cluster.is_empty() {
            out.push(cluster.iter().sum::<f64>() / cluster.len() as f64);
        }
        out
    }
}

impl<const S: usize> Observer<S> for ExtremaObserver {
    fn observe(&mut self, step: &DenseStep<S>) -> ControlFlow<()> {
        if step.t_end() < self.from_tau {
            return ControlFlow::Continue(());
        }
        let from = self.from_tau;
        let mut note = |theta: f64| {
            self.pitch_min = self.pitch_min.min(theta);
            self.pitch_max = self.pitch_max.max(theta);
        };
        if step.t0 >= from {
            note(step.x0[1]);
        }
        note(step.component_at(1, step.s_end));
        let mut found: [(f64, f64, i8); 8] = [(0.0, 0.0, 0); 8];
        let mut count = 0;
        step.crossings(3, 0.0, |s, direction| {
            if count < found.len() {
                // θ′ falling through zero is a maximum of θ.
                found[count] = (step.time_at(s), step.component_at(1, s), if direction < 0.0 { 1 } else { -1 });
                count += 1;
            }
        });
        for &(tau, theta, kind) in &found[..count] {
            if tau >= from {
                note(theta);
                self.extrema.push((tau, theta, kind));
            }
        }
        ControlFlow::Continue(())
    }
    fn needs_inflow_states(&self) -> bool {
        false
    }
}

/// Runs one time history and summarises its steady state; `extra` sees
/// every step as well (CSV output, classifiers).
pub fn simulate<const S: usize, Extra: Observer<S>>(spec: &SimulationSpec, extra: &mut Extra) -> Result<SimulationReport> {
    spec.validate()?;
    let stiffness = spec.law.compile()?;
    let mut section = Section::<S>::new(&spec.params, stiffness, spec.speed)?;
    let mut x = section.initial_state(spec.theta0_rad);
    section.reset_branch(&x);
    let from = spec.steady_from_tau();
    let mut extrema = ExtremaObserver::new(from);
    let integration: Integration = {
        let mut both = (&mut extrema, &mut *extra);
        match spec.method {
            Method::Dp45 { rtol, atol, max_step } => {
                let mut options = Dopri5Options::new(Tolerances { rtol, atol });
                options.max_step = max_step;
                options.blowup_limit = spec.blowup_limit;
                integrate_dopri5(&mut section, &mut x, 0.0, spec.duration_tau, &options, &mut both)?
            }
            Method::Rk4 { step } => {
                integrate_rk4(&mut section, &mut x, 0.0, spec.duration_tau, step, spec.blowup_limit, &mut both)?
            }
        }
    };
    let final_state = section.state_to_thesis(&x);
    let mut peaks = ExtremaObserver::distinct(extrema.extrema.iter().map(|e| e.1), FIXED_POINT_TOLERANCE);
    if peaks.is_empty() {
        peaks.push(x[1]);
    }
    let (pitch_min, pitch_max) = if extrema.pitch_min.is_finite() { (extrema.pitch_min, extrema.pitch_max) } else { (x[1], x[1]) };
    Ok(SimulationReport {
        speed: spec.speed,
        tau_end: integration.tau,
        termination: integration.termination,
        final_state,
        steady: SteadyState {
            window_tau: [from, integration.tau],
            pitch_min,
            pitch_max,
            pitch_peaks: peaks,
            extrema_count: extrema.extrema.len(),
            amplitude: 0.5 * (pitch_max - pitch_min),
        },
        stats: integration.stats,
    })
}

/// `simulate` with no extra observer, dispatched on N at run time.
pub fn simulate_dyn(spec: &SimulationSpec) -> Result<SimulationReport> {
    fn run<const S: usize>(spec: &SimulationSpec) -> Result<SimulationReport> {
        simulate::<S, _>(spec, &mut NoObserver)
    }
    crate::dispatch_state_size!(spec.params.inflow_states, run(spec), else Err(Error::UnsupportedInflowStates {
        requested: spec.params.inflow_states,
        max: crate::model::MAX_INFLOW_STATES,
    }))
}
