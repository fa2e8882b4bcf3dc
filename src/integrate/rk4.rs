//! Classic fixed-step RK4 with sub-steps: what the real-time node runs.
//!
//! At 1 kHz one real-time step is Δτ ≈ 0.063 and the largest eigenvalue
//! modulus reaches about 43 at V = 4.2 (|hλ| ≈ 2.7, the edge of RK4's
//! stability region), so the node splits each step into sub-steps.
//!
//! Non-smooth laws: after each sub-step the guards are checked at its end; on
//! a crossing, its time is located on the cubic Hermite interpolant, the
//! sub-step is redone up to that time on the old branch, the branch switches,
//! and the rest of the sub-step is taken on the new branch. A crossing that
//! enters and leaves a gap within one sub-step is only seen by the offline
//! driver (which samples the interpolant); at 1 kHz with sub-steps such an
//! excursion is shorter than 1e-4 s.

use nalgebra::SVector;

use super::dense::{first_guard_crossing, DenseStep, NoObserver, Observer};
use super::common::{is_bounded, keep_going, Integration, IntegrationStats, OdeSystem, Termination};
use crate::error::{Error, Result};

/// Most switches handled inside one sub-step before the rest is taken as is.
const MAX_SWITCHES_PER_SUBSTEP: u32 = 8;

/// Fixed-step RK4 with `substeps` equal sub-steps per call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rk4 {
    pub substeps: u32,
}

/// One RK4 step of size `h` from `x` given k₁ = f(x), the tracked scalar
/// `l1` at x and its rate `r1` (see `OdeSystem::tracked`). Allocation-free.
#[inline(always)]
fn rk4_from<const S: usize, Sys: OdeSystem<S>>(
    sys: &Sys,
    x: &SVector<f64, S>,
    k1: &SVector<f64, S>,
    l1: f64,
    r1: f64,
    h: f64,
) -> SVector<f64, S> {
    let mut k2 = SVector::<f64, S>::zeros();
    let mut k3 = SVector::<f64, S>::zeros();
    let mut k4 = SVector::<f64, S>::zeros();
    let half = 0.5 * h;
    let r2 = sys.derivative_tracked(&(x + k1 * half), r1.mul_add(half, l1), &mut k2);
    let r3 = sys.derivative_tracked(&(x + k2 * half), r2.mul_add(half, l1), &mut k3);
    sys.derivative_tracked(&(x + k3 * h), r3.mul_add(h, l1), &mut k4);
    x + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0)
}

/// One sub-step of size `h` with switching; hands its segments to `obs` when
/// `dense` is set. Returns whether the observer wants to go on.
fn substep<const S: usize, Sys: OdeSystem<S>, Obs: Observer<S>>(
    sys: &mut Sys,
    x: &mut SVector<f64, S>,
    tau: f64,
    h: f64,
    obs: &mut Obs,
    dense: bool,
    stats: &mut IntegrationStats,
) -> bool {
    let smooth = sys.is_smooth();
    let mut tau = tau;
    let mut remaining = h;
    let mut switches = 0;
    let mut go_on = true;
    loop {
        let mut k1 = SVector::<f64, S>::zeros();
        let l1 = sys.tracked(x);
        let r1 = sys.derivative_tracked(x, l1, &mut k1);
        let x1 = rk4_from(sys, x, &k1, l1, r1, remaining);
        stats.derivative_evaluations += 4;
        let check = !smooth && switches < MAX_SWITCHES_PER_SUBSTEP;
        let violated = check && sys.guards(&x1).iter().any(|g| *g < 0.0);
        if !violated && !dense {
            *x = x1;
            return go_on;
        }
        let mut f1 = SVector::<f64, S>::zeros();
        sys.derivative(&x1, &mut f1);
        stats.derivative_evaluations += 1;
        let mut step = DenseStep::hermite(tau, remaining, x, &k1, &x1, &f1);
        if check {
            if let Some((s, guard)) = first_guard_crossing(&step, |y| sys.guards(y)) {
                let part = s * remaining;
                let x_cross = if part > 0.0 { rk4_from(sys, x, &k1, l1, r1, part) } else { *x };
                stats.derivative_evaluations += 3;
                step.s_end = s;
                if dense {
                    go_on &= keep_going(obs, &step);
                }
                *x = x_cross;
                sys.cross(guard, x);
                stats.switches += 1;
                switches += 1;
                tau += part;
                remaining -= part;
                continue;
            }
        }
        if dense {
            go_on &= keep_going(obs, &step);
        }
        *x = x1;
        return go_on;
    }
}

/// One sub-step of size `h` with switching and no output (the fallback of
/// [`super::semilinear::SemiLinearRk4`] when a step crosses a kink).
pub(crate) fn substep_generic<const S: usize, Sys: OdeSystem<S>>(sys: &mut Sys, x: &mut SVector<f64, S>, h: f64, stats: &mut IntegrationStats) {
    substep(sys, x, 0.0, h, &mut NoObserver, false, stats);
}

impl Rk4 {
    /// Advances `x` by `h_tau` in `self.substeps` sub-steps, without output.
    /// Allocation-free: this is the real-time path. Returns switches located.
    #[inline]
    pub fn advance<const S: usize, Sys: OdeSystem<S>>(&self, sys: &mut Sys, x: &mut SVector<f64, S>, h_tau: f64) -> u64 {
        let n = self.substeps.max(1);
        let h = h_tau / n as f64;
        let mut stats = IntegrationStats::default();
        for i in 0..n {
            substep(sys, x, i as f64 * h, h, &mut NoObserver, false, &mut stats);
        }
        stats.switches
    }
}

/// Integrates with fixed step `h` from (`tau0`, `x`) to `tau_end` (the last
/// step shortened to land on it), handing cubic-Hermite dense steps to `obs`.
pub fn integrate_rk4<const S: usize, Sys: OdeSystem<S>, Obs: Observer<S>>(
    sys: &mut Sys,
    x: &mut SVector<f64, S>,
    tau0: f64,
    tau_end: f64,
    h: f64,
    blowup_limit: f64,
    obs: &mut Obs,
) -> Result<Integration> {
    if !(h.is_finite() && h > 0.0) {
        return Err(Error::InvalidIntegratorOption { name: "step", value: h, reason: "must be positive" });
    }
    let mut stats = IntegrationStats::default();
    let steps = ((tau_end - tau0) / h).ceil().max(0.0) as u64;
    let mut tau = tau0;
    for i in 0..steps {
        let t_next = if i + 1 == steps { tau_end } else { tau0 + (i + 1) as f64 * h };
        let go_on = substep(sys, x, tau, t_next - tau, obs, true, &mut stats);
        stats.accepted_steps += 1;
        tau = t_next;
        if !x.iter().all(|v| v.is_finite()) || !is_bounded(x, blowup_limit) {
            return Ok(Integration { tau, termination: Termination::Diverged, stats });
        }
        if !go_on {
            return Ok(Integration { tau, termination: Termination::Stopped, stats });
        }
    }
    Ok(Integration { tau, termination: Termination::Reached, stats })
}
