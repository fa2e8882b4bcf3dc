//! Adaptive Dormand–Prince 5(4) with dense output and switching-point location.
//!
//! Error control: the embedded 4th-order estimate err = h Σ Eᵢkᵢ is measured
//! in the RMS norm of errᵢ / (atol + rtol·max(|yᵢ|, |y_newᵢ|)) (as SciPy's
//! `RK45` and Hairer's DOPRI5); a step is accepted when that norm is ≤ 1, and
//! the solution advances with the 5th-order result (local extrapolation).
//!
//! Step size: Hairer's PI controller (DOPRI5, Gustafsson's β = 0.04):
//! h_new = h · clamp(0.9 · err^(−0.17) · err_prev^(0.04), 0.2, 10), no growth
//! right after a rejection. Why not SciPy's plain I controller: these runs are
//! limited by the stability of the fast inflow modes, where an I controller
//! oscillates and rejects about one step in five (measured: 276k of 1.56M at
//! V = 1.3); the PI controller damps that oscillation. Same tolerances, same
//! error norm, same answer (the benchmark prints SciPy's beside ours).
//!
//! Switching: each accepted step is checked for a guard crossing on its
//! dense output; if one is found the step is cut there, the state is set to
//! the interpolant at the crossing, the system moves to its next branch and
//! the FSAL derivative is re-evaluated.

use nalgebra::SVector;

use super::dense::{first_guard_crossing, DenseStep, Observer};
use super::common::{is_bounded, keep_going, Integration, IntegrationStats, OdeSystem, Termination, Tolerances};
use crate::error::{Error, Result};
use crate::model::STRUCTURAL_STATES;

// The system is autonomous, so the nodes c = [0, 1/5, 3/10, 4/5, 8/9, 1] are not needed.
const A: [[f64; 5]; 6] = [
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0],
    [19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0, 0.0],
    [9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0],
];
const B: [f64; 6] = [35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0];
const E: [f64; 7] = [
    -71.0 / 57600.0,
    0.0,
    71.0 / 16695.0,
    -71.0 / 1920.0,
    17253.0 / 339200.0,
    -22.0 / 525.0,
    1.0 / 40.0,
];
/// Dense-output coefficients (Shampine), as in SciPy's `RK45.P`.
const P: [[f64; 4]; 7] = [
    [1.0, -8048581381.0 / 2820520608.0, 8663915743.0 / 2820520608.0, -12715105075.0 / 11282082432.0],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 131558114200.0 / 32700410799.0, -68118460800.0 / 10900136933.0, 87487479700.0 / 32700410799.0],
    [0.0, -1754552775.0 / 470086768.0, 14199869525.0 / 1410260304.0, -10690763975.0 / 1880347072.0],
    [0.0, 127303824393.0 / 49829197408.0, -318862633887.0 / 49829197408.0, 701980252875.0 / 199316789632.0],
    [0.0, -282668133.0 / 205662961.0, 2019193451.0 / 616988883.0, -1453857185.0 / 822651844.0],
    [0.0, 40617522.0 / 29380423.0, -110615467.0 / 29380423.0, 69997945.0 / 29380423.0],
];
const SAFETY: f64 = 0.9;
const MIN_FACTOR: f64 = 0.2;
const MAX_FACTOR: f64 = 10.0;
/// Gustafsson's PI gain on the previous error (Hairer's DOPRI5 default).
const BETA: f64 = 0.04;
/// Exponent on the current error: −(1/5 − 0.75 β).
const ERROR_EXPONENT: f64 = -(0.2 - 0.75 * BETA);
/// Floor of the remembered error (Hairer's 1e-4).
const MIN_PREVIOUS_ERROR: f64 = 1e-4;

/// The controller's powers go through one `ln` and one `exp` per step (the
/// previous error is kept as its logarithm): libm's `pow` twice a step showed
/// up at 12 % of a run.
#[inline]
fn step_factor(ln_error: f64, ln_previous_error: f64) -> f64 {
    SAFETY * (ERROR_EXPONENT * ln_error + BETA * ln_previous_error).exp()
}

/// Options of the adaptive integrator. Tolerances have no hidden default
/// here: callers pass them (the CLI's default is the thesis baseline).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dopri5Options {
    pub tolerances: Tolerances,
    /// Largest step allowed (τ units).
    pub max_step: f64,
    /// First step; `None` selects it as SciPy does.
    pub first_step: Option<f64>,
    /// Step budget (accepted + rejected).
    pub max_steps: u64,
    /// |x| above this ends the run as [`Termination::Diverged`].
    pub blowup_limit: f64,
}

impl Dopri5Options {
    /// Options with the given tolerances and generous limits.
    pub fn new(tolerances: Tolerances) -> Self {
        Self { tolerances, max_step: f64::INFINITY, first_step: None, max_steps: 2_000_000_000, blowup_limit: 1e6 }
    }

    /// Rejects tolerances double precision cannot meet and a step cap that is not positive.
    pub fn validate(&self) -> Result<()> {
        self.tolerances.validate()?;
        if !(self.max_step > 0.0) {
            return Err(Error::InvalidIntegratorOption { name: "max_step", value: self.max_step, reason: "must be positive" });
        }
        Ok(())
    }
}

fn rms_norm<const S: usize>(v: &SVector<f64, S>, scale: &SVector<f64, S>) -> f64 {
    let mut sum = 0.0;
    for i in 0..S {
        let r = v[i] / scale[i];
        sum += r * r;
    }
    (sum / S as f64).sqrt()
}

pub(super) fn initial_step<const S: usize, Sys: OdeSystem<S>>(
    sys: &Sys,
    x0: &SVector<f64, S>,
    f0: &SVector<f64, S>,
    tol: &Tolerances,
    span: f64,
) -> f64 {
    let scale = x0.map(|v| tol.atol + v.abs() * tol.rtol);
    let d0 = rms_norm(x0, &scale);
    let d1 = rms_norm(f0, &scale);
    let h0 = if d0 < 1e-5 || d1 < 1e-5 { 1e-6 } else { 0.01 * d0 / d1 };
    let h0 = h0.min(span);
    let x1 = x0 + f0 * h0;
    let mut f1 = SVector::<f64, S>::zeros();
    sys.derivative(&x1, &mut f1);
    let d2 = rms_norm(&(f1 - f0), &scale) / h0;
    let h1 = if d1 <= 1e-15 && d2 <= 1e-15 { (h0 * 1e-3).max(1e-6) } else { (0.01 / d1.max(d2)).powf(1.0 / 5.0) };
    (100.0 * h0).min(h1).min(span)
}

/// Integrates `sys` from (`tau0`, `x`) to `tau_end`, handing every accepted
/// step to `obs`. On return `x` holds the final state.
pub fn integrate_dopri5<const S: usize, Sys: OdeSystem<S>, Obs: Observer<S>>(
    sys: &mut Sys,
    x: &mut SVector<f64, S>,
    tau0: f64,
    tau_end: f64,
    options: &Dopri5Options,
    obs: &mut Obs,
) -> Result<Integration> {
    options.validate()?;
    let tol = options.tolerances;
    let smooth = sys.is_smooth();
    let mut stats = IntegrationStats::default();
    let mut t = tau0;
    let mut k = [SVector::<f64, S>::zeros(); 7];
    // Rates of the tracked scalar at each stage (see `OdeSystem::tracked`).
    let mut rates = [0.0f64; 7];
    rates[0] = sys.derivative_tracked(x, sys.tracked(x), &mut k[0]);
    stats.derivative_evaluations += 1;
    let span = tau_end - tau0;
    if span <= 0.0 {
        return Ok(Integration { tau: t, termination: Termination::Reached, stats });
    }
    let mut h_abs = match options.first_step {
        Some(h) if h > 0.0 => h,
        _ => {
            stats.derivative_evaluations += 1;
            initial_step(sys, x, &k[0], &tol, span)
        }
    };
    let mut zero_length_switches = 0u32;
    let mut ln_previous_error = MIN_PREVIOUS_ERROR.ln();
    while t < tau_end {
        let min_step = 10.0 * f64::EPSILON * t.abs().max(1.0);
        let mut rejected_this_step = false;
        let (x_new, h) = loop {
            if stats.accepted_steps + stats.rejected_steps >= options.max_steps {
                return Err(Error::TooManySteps { max_steps: options.max_steps, tau: t });
            }
            if h_abs < min_step {
                return Err(Error::StepSizeUnderflow { tau: t, step: h_abs });
            }
            let mut h = h_abs.min(options.max_step);
            if t + h > tau_end {
                h = tau_end - t;
            }
            // Stages 2..6 and the 5th-order solution.
            let tracked0 = sys.tracked(x);
            for s in 1..6 {
                let mut y = *x;
                let mut tracked = tracked0;
                for j in 0..s {
                    if A[s][j] != 0.0 {
                        y.axpy(h * A[s][j], &k[j], 1.0);
                        tracked = (h * A[s][j]).mul_add(rates[j], tracked);
                    }
                }
                rates[s] = sys.derivative_tracked(&y, tracked, &mut k[s]);
            }
            let mut y_new = *x;
            let mut tracked_new = tracked0;
            for s in 0..6 {
                if B[s] != 0.0 {
                    y_new.axpy(h * B[s], &k[s], 1.0);
                    tracked_new = (h * B[s]).mul_add(rates[s], tracked_new);
                }
            }
            rates[6] = sys.derivative_tracked(&y_new, tracked_new, &mut k[6]);
            stats.derivative_evaluations += 6;
            let mut err = SVector::<f64, S>::zeros();
            for s in 0..7 {
                if E[s] != 0.0 {
                    err.axpy(h * E[s], &k[s], 1.0);
                }
            }
            let mut scale = SVector::<f64, S>::zeros();
            for i in 0..S {
                scale[i] = tol.atol + tol.rtol * x[i].abs().max(y_new[i].abs());
            }
            let error_norm = rms_norm(&err, &scale);
            let ln_error = error_norm.ln();
            if error_norm < 1.0 && error_norm.is_finite() {
                let mut factor = if error_norm == 0.0 {
                    MAX_FACTOR
                } else {
                    step_factor(ln_error, ln_previous_error).clamp(MIN_FACTOR, MAX_FACTOR)
                };
                if rejected_this_step {
                    factor = factor.min(1.0);
                }
                ln_previous_error = ln_error.max(MIN_PREVIOUS_ERROR.ln());
                h_abs = h * factor;
                break (y_new, h);
            }
            stats.rejected_steps += 1;
            rejected_this_step = true;
            let shrink = if error_norm.is_finite() {
                step_factor(ln_error, 0.0).clamp(MIN_FACTOR, 1.0)
            } else {
                MIN_FACTOR
            };
            h_abs = h * shrink;
        };
        stats.accepted_steps += 1;
        // Guards may read any component, so non-smooth systems get it all.
        let full = !smooth || obs.needs_inflow_states();
        let mut step = DenseStep { t0: t, h, s_end: 1.0, x0: *x, q: [SVector::zeros(); 5], full };
        let components = if full { S } else { STRUCTURAL_STATES };
        #[allow(clippy::needless_range_loop)] // the index runs over several arrays of one length
        for j in 0..4 {
            let qj = &mut step.q[j];
            for s in 0..7 {
                if P[s][j] != 0.0 {
                    for i in 0..components {
                        qj[i] = P[s][j].mul_add(k[s][i], qj[i]);
                    }
                }
            }
        }
        let crossing = if smooth || zero_length_switches > 4 {
            None
        } else {
            first_guard_crossing(&step, |y| sys.guards(y))
        };
        match crossing {
            Some((s_cross, guard)) => {
                step.s_end = s_cross;
                *x = step.state_at(s_cross);
                t += s_cross * h;
                sys.cross(guard, x);
                stats.switches += 1;
                zero_length_switches = if s_cross == 0.0 { zero_length_switches + 1 } else { 0 };
                rates[0] = sys.derivative_tracked(x, sys.tracked(x), &mut k[0]);
                stats.derivative_evaluations += 1;
                // Resume with the step that was working before the cut.
                h_abs = h_abs.max(h);
            }
            None => {
                zero_length_switches = 0;
                *x = x_new;
                t = if h == tau_end - step.t0 { tau_end } else { t + h };
                k[0] = k[6];
                rates[0] = rates[6];
            }
        }
        let go_on = keep_going(obs, &step);
        if !x.iter().all(|v| v.is_finite()) || !is_bounded(x, options.blowup_limit) {
            return Ok(Integration { tau: t, termination: Termination::Diverged, stats });
        }
        if !go_on {
            return Ok(Integration { tau: t, termination: Termination::Stopped, stats });
        }
    }
    Ok(Integration { tau: t, termination: Termination::Reached, stats })
}
