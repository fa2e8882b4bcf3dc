//! One time history (thesis §4.4): integrate from the thesis' initial
//! condition and summarise the steady state by its fixed points, the pitch
//! extrema (θ′ = 0) located on the dense output, merged when within 1e-8 as
//! the thesis does.

use serde::Serialize;

use crate::analysis::classify::{classify, largest_lyapunov, Classification, ClassifierObserver, LYAPUNOV_SPAN_TAU};
// The observers and their constants live in `observe` (so that `classify`
// needs nothing of this file); re-exported for the callers of history.
pub use crate::analysis::observe::{DetectorObserver, DetectorSummary, ExtremaObserver, Percentiles, ResponseObserver, ResponseStatistics, FIXED_POINT_TOLERANCE, RATE_NOISE_FLOOR};
use crate::excitation::turbulence::{Gust, GustFilter, TurbulenceSpec};
use crate::detect::DetectorConfig;
use crate::excitation::CommandSchedule;
use crate::error::{Error, Result};
use crate::integrate::{
    integrate_dopri5, integrate_exp_adams, integrate_rk4, Dopri5Options, Integration, IntegrationStats, NoObserver, Observer,
    Termination, Tolerances,
};
use crate::model::{SectionParams, Section, StiffnessLaw};


/// Which integrator, with its explicit settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "method", rename_all = "snake_case")]
pub enum Method {
    /// Adaptive Dormand–Prince 5(4).
    Dp45 { rtol: f64, atol: f64, max_step: f64 },
    /// Fixed-step RK4 with step `step` (τ units).
    Rk4 { step: f64 },
    /// Exponential Adams–Bashforth–Moulton with error control (smooth laws
    /// only): [`crate::integrate::expadams`].
    ExpAdams { rtol: f64, atol: f64, max_step: f64 },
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
    /// A whole initial state in thesis coordinates [h̄, θ, h̄′, θ′, λ̄…]
    /// (overrides `theta0_rad`; sweeps that continue from the previous speed).
    pub initial_state: Option<Vec<f64>>,
    /// End of the run, τ.
    pub duration_tau: f64,
    /// Start of the steady-state window; `None` = the last half.
    pub transient_tau: Option<f64>,
    pub method: Method,
    /// |x| beyond which the run counts as divergent.
    pub blowup_limit: f64,
    /// Run the offline classifier and the online detector.
    pub analyse: bool,
    /// The online detector's thresholds.
    pub detector: DetectorConfig,
    /// Detector sampling interval in τ (0.0628 = 1 kHz for the default section).
    pub detector_step_tau: f64,
    /// Gaussian noise σ added to the pitch the detector sees (not the dynamics).
    pub sensor_noise_rad: f64,
    /// Seed of that noise.
    pub noise_seed: u64,
    /// Stop once the detector's verdict has held for `steady_hold_tau`
    /// (capped at `duration_tau`); the steady window is then the part of the
    /// run's second half after the last change.
    pub until_steady: bool,
    pub steady_hold_tau: f64,
    /// Command excitations (steps, raps, chirps), in seconds at the scale
    /// `tau_per_s` (ω_θ of the physical section: τ = ω_θ t).
    pub commands: CommandSchedule,
    pub tau_per_s: f64,
    /// Turbulence (a vertical gust) to fly, with its seed. The run is then
    /// integrated the node's way: the gust held over each detector sample
    /// (1 ms at the default section), fixed-step RK4 with two sub-steps
    /// per sample ([`Method`] does not apply).
    pub turbulence: Option<TurbulenceSpec>,
    /// b ω_θ of the physical section, m/s: U = V b ω_θ, w̄ = w_g/(b ω_θ).
    pub velocity_scale_m_s: f64,
    /// Window of the response statistics (half the pitch range per window), τ.
    pub response_window_tau: f64,
}

/// Detector sampling interval: 1 ms at the default section (ω_θ = 20π rad/s).
pub const DEFAULT_DETECTOR_STEP_TAU: f64 = 0.02 * std::f64::consts::PI;

impl SimulationSpec {
    /// The thesis baseline at speed `v` for `duration_tau`.
    pub fn thesis(law: StiffnessLaw, speed: f64, duration_tau: f64) -> Self {
        Self {
            params: SectionParams::default(),
            law,
            speed,
            theta0_rad: (-3.0f64).to_radians(),
            initial_state: None,
            duration_tau,
            transient_tau: None,
            method: Method::default(),
            blowup_limit: 1e3,
            analyse: true,
            detector: DetectorConfig::default(),
            detector_step_tau: DEFAULT_DETECTOR_STEP_TAU,
            sensor_noise_rad: 0.0,
            noise_seed: 1,
            until_steady: false,
            steady_hold_tau: 4000.0,
            commands: CommandSchedule::default(),
            tau_per_s: crate::model::PhysicalScaling::default().omega_theta_rad_s(),
            turbulence: None,
            velocity_scale_m_s: crate::model::PhysicalScaling::default().velocity_scale_m_s(),
            response_window_tau: 0.5 * crate::model::PhysicalScaling::default().omega_theta_rad_s(),
        }
    }

    /// Sub-steps of RK4 per gust sample in a turbulent run (the node's).
    pub const TURBULENCE_SUBSTEPS: u32 = 2;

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
        if !(self.sensor_noise_rad.is_finite() && self.sensor_noise_rad >= 0.0) {
            return Err(Error::InvalidParameter { name: "sensor_noise_rad", value: self.sensor_noise_rad, reason: "must be >= 0" });
        }
        if !(self.detector_step_tau.is_finite() && self.detector_step_tau > 0.0) {
            return Err(Error::InvalidParameter { name: "detector_step_tau", value: self.detector_step_tau, reason: "must be positive" });
        }
        if !(self.tau_per_s.is_finite() && self.tau_per_s > 0.0) {
            return Err(Error::InvalidParameter { name: "tau_per_s", value: self.tau_per_s, reason: "must be positive" });
        }
        if let Some(t) = &self.turbulence {
            t.validate().map_err(|e| Error::InvalidParameter { name: "turbulence", value: t.sigma_w_m_s, reason: match e {
                crate::excitation::turbulence::TurbulenceError::OutOfRange { reason, .. } | crate::excitation::turbulence::TurbulenceError::Syntax { reason, .. } => reason,
            } })?;
        }
        if !(self.velocity_scale_m_s.is_finite() && self.velocity_scale_m_s > 0.0) {
            return Err(Error::InvalidParameter { name: "velocity_scale_m_s", value: self.velocity_scale_m_s, reason: "must be positive" });
        }
        if !(self.response_window_tau.is_finite() && self.response_window_tau > 0.0) {
            return Err(Error::InvalidParameter { name: "response_window", value: self.response_window_tau, reason: "must be positive" });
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
    pub classification: Option<Classification>,
    pub detector: Option<DetectorSummary>,
    /// The steady window's response statistics (every run; the gust's RMS
    /// is zero without turbulence).
    pub response: ResponseStatistics,
}


/// Runs one time history and summarises its steady state; `extra` sees
/// every step as well (CSV output, classifiers).
pub fn simulate<const S: usize, Extra: Observer<S>>(spec: &SimulationSpec, extra: &mut Extra) -> Result<SimulationReport> {
    spec.validate()?;
    let stiffness = spec.law.compile()?;
    let mut section = Section::<S>::new(&spec.params, stiffness, spec.speed)?;
    let mut x = match &spec.initial_state {
        Some(thesis) if thesis.len() == S => section.state_from_thesis(thesis),
        Some(thesis) => {
            return Err(Error::InvalidParameter { name: "initial_state", value: thesis.len() as f64, reason: "needs N + 4 values" })
        }
        None => section.initial_state(spec.theta0_rad),
    };
    section.reset_branch(&x);
    let record_from = if spec.until_steady { 0.0 } else { spec.steady_from_tau() };
    let mut extrema = ExtremaObserver::new(record_from);
    let mut classifier = ClassifierObserver::new(record_from, 0.25);
    let mut response = ResponseObserver::new(spec.steady_from_tau(), spec.detector_step_tau, spec.response_window_tau);
    let mut detector = DetectorObserver::new(
        spec.detector,
        spec.detector_step_tau,
        spec.sensor_noise_rad,
        spec.noise_seed,
        spec.until_steady.then_some(spec.steady_hold_tau),
    );
    // The adaptive methods' options.
    let adaptive = |rtol: f64, atol: f64, max_step: f64| Dopri5Options {
        max_step,
        blowup_limit: spec.blowup_limit,
        ..Dopri5Options::new(Tolerances { rtol, atol })
    };
    // The run in segments between command changes (a rap's edges, a
    // chirp's samples): each starts with the command in force over it, and
    // the observers see one continuous run.
    // Under turbulence, a segment per gust sample; the gust is held over it.
    let mut turbulence = spec.turbulence.map(|t| {
        let step_s = spec.detector_step_tau / spec.tau_per_s;
        (GustFilter::new(t.model, t.scale_length_m, step_s, spec.speed * spec.velocity_scale_m_s), Gust::new(TurbulenceSpec { enabled: true, ..t }))
    });
    let mut bounds = vec![0.0];
    if turbulence.is_none() && !spec.commands.is_empty() {
        let sample_s = spec.detector_step_tau / spec.tau_per_s;
        bounds.extend(spec.commands.change_times_s(spec.duration_tau / spec.tau_per_s, sample_s).into_iter().map(|t| t * spec.tau_per_s));
    }
    bounds.push(spec.duration_tau);
    let turbulent = turbulence.is_some();
    let segments = if turbulent { (spec.duration_tau / spec.detector_step_tau).ceil() as usize } else { bounds.len() - 1 };
    let segment = |k: usize| match turbulent {
        true => (k as f64 * spec.detector_step_tau, ((k + 1) as f64 * spec.detector_step_tau).min(spec.duration_tau)),
        false => (bounds[k], bounds[k + 1]),
    };
    let mut integration = Integration { tau: 0.0, termination: Termination::Reached, stats: Default::default() };
    let mut command_rad = 0.0;
    for k in 0..segments {
        let (a, b) = segment(k);
        if b <= a {
            continue;
        }
        let mut gust_m_s = 0.0;
        if let Some((filter, gust)) = &turbulence {
            gust_m_s = gust.velocity_m_s(filter);
            section.set_gust(gust_m_s / spec.velocity_scale_m_s);
        }
        if !spec.commands.is_empty() {
            // The middle of the segment: no rounding at an edge picks the
            // neighbour's value.
            let deflection_rad = spec.commands.deflection_rad(0.5 * (a + b) / spec.tau_per_s);
            if deflection_rad != command_rad {
                // As the node does at a command change (Surface::apply_command).
                detector.excite();
                command_rad = deflection_rad;
            }
            section.set_command(deflection_rad, &x);
        }
        let mut analysers = (&mut classifier, &mut detector);
        let mut all = (((&mut extrema, &mut response), &mut *extra), if spec.analyse { Some(&mut analysers) } else { None });
        let part = if let Some((filter, gust)) = &mut turbulence {
            all.gust(gust_m_s);
            let h = (b - a) / SimulationSpec::TURBULENCE_SUBSTEPS as f64;
            let part = integrate_rk4(&mut section, &mut x, a, b, h, spec.blowup_limit, &mut all)?;
            gust.advance(filter, k as u64);
            part
        } else {
            match spec.method {
                Method::Dp45 { rtol, atol, max_step } => integrate_dopri5(&mut section, &mut x, a, b, &adaptive(rtol, atol, max_step), &mut all)?,
                Method::Rk4 { step } => integrate_rk4(&mut section, &mut x, a, b, step, spec.blowup_limit, &mut all)?,
                Method::ExpAdams { rtol, atol, max_step } => integrate_exp_adams(&section, &mut x, a, b, &adaptive(rtol, atol, max_step), &mut all)?,
            }
        };
        let st = &mut integration.stats;
        st.accepted_steps += part.stats.accepted_steps;
        st.rejected_steps += part.stats.rejected_steps;
        st.derivative_evaluations += part.stats.derivative_evaluations;
        st.switches += part.stats.switches;
        integration.tau = part.tau;
        integration.termination = part.termination;
        if part.termination != Termination::Reached {
            break;
        }
    }
    let tau_end = integration.tau;
    let from = if spec.until_steady { detector.last_change_tau.max(0.5 * tau_end) } else { spec.steady_from_tau() };
    let window: Vec<f64> = extrema.extrema.iter().filter(|e| e.0 >= from).map(|e| e.1).collect();
    let mut peaks = ExtremaObserver::distinct(window.iter().copied(), FIXED_POINT_TOLERANCE);
    if peaks.is_empty() {
        peaks.push(x[1]);
    }
    let (pitch_min, pitch_max) = window.iter().fold((x[1], x[1]), |(lo, hi), v| (lo.min(*v), hi.max(*v)));
    let amplitude = 0.5 * (pitch_max - pitch_min);
    let diverged = integration.termination == Termination::Diverged;
    let (classification, detector_summary) = if spec.analyse {
        classifier.poincare.retain(|p| p.0 >= from);
        let needs_lyapunov = !diverged && peaks.len() > 1;
        let lyapunov = if needs_lyapunov { largest_lyapunov(&section, &x, LYAPUNOV_SPAN_TAU) } else { f64::NAN };
        let c = classify(&window, &classifier, diverged, amplitude, lyapunov);
        (Some(c), Some(detector.summary(spec.sensor_noise_rad)))
    } else {
        (None, None)
    };
    let final_state = section.state_to_thesis(&x);
    Ok(SimulationReport {
        speed: spec.speed,
        tau_end,
        termination: integration.termination,
        final_state,
        steady: SteadyState {
            window_tau: [from, tau_end],
            pitch_min,
            pitch_max,
            pitch_peaks: peaks,
            extrema_count: window.len(),
            amplitude,
        },
        stats: integration.stats,
        classification,
        detector: detector_summary,
        response: response.statistics(),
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
