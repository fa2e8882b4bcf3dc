//! Exponential Adams–Bashforth–Moulton (PECE) for the section with a smooth
//! stiffness law: the linear part integrated exactly, the one nonlinear
//! scalar by polynomial interpolation. What sweeps run by default.
//!
//! The model is x′ = A₀x + ℓ·m(θ − θ_c), linear but for the spring moment
//! m, a scalar function of one state. Over a step of size h, variation of
//! constants gives exactly
//!
//! ```text
//! x(tₙ + h) = e^{hA₀} xₙ + h ∫₀¹ e^{(1−σ)hA₀} ℓ m(tₙ + σh) dσ.
//! ```
//!
//! Replacing m by the polynomial through its last K values (Adams–Bashforth,
//! predictor) and then through those and the predicted m at tₙ₊₁
//! (Adams–Moulton, corrector) gives a K + 1-order method whose weights are
//! the vectors Vⱼ = h ∫₀¹ e^{(1−σ)hA₀} ℓ Lⱼ(σ) dσ (Lⱼ the Lagrange basis),
//! computed once per (V, μ, h) from one augmented matrix exponential each.
//! A step is then
//!
//! ```text
//! θ*   = φ₁ᵀxₙ + Σⱼ βⱼ mₙ₋ⱼ          (predicted pitch; βⱼ = (V^AB_j)₁)
//! xₙ₊₁ = Φ xₙ + V^AM₀ m(θ*) + Σⱼ V^AMⱼ mₙ₊₁₋ⱼ
//! mₙ₊₁ = m(θₙ₊₁)
//! ```
//!
//! one 13 × 13 matrix–vector product, K + 1 vector updates and two spring
//! evaluations.
//!
//! Why: every adaptive Runge–Kutta step of the full section is held by
//! stability to about 0.23 at V = 1.3 and less as V grows, because the fast
//! inflow modes (−3.3 ± 12.8i at V = 1.3, N = 9, proportional to V) must be
//! inside its stability region; measured, DP45 takes the same 129.5k steps
//! over τ = 3·10⁴ at RelTol 1e-7 as at 1e-9. Here those modes are exact, so
//! the step is set by how fast m(θ(t)) varies, i.e. by the oscillation
//! itself. (A Lawson-form DP45 on the inflow modes was tried: its error
//! estimate carries the fast modes' rotation, so it took smaller steps than
//! plain DP45; exponential quadrature of the slow scalar avoids that.)
//!
//! Fixed step (the weights depend on h and the step history), so accuracy is
//! chosen by h, not a tolerance: tests/ and the benchmark compare it with
//! DP45 at RelTol 1e-11. Start-up: the first K − 1 steps are RK4 in matrix
//! form with 64 sub-steps each (local error far below the method's).
//! Dense output: a quintic Hermite on h̄ and θ from their values, rates and
//! accelerations at both ends (sixth order; the rates h̄′, θ′ are its
//! derivative, so peaks of θ and zeros of θ′ agree), cubic Hermite on the
//! inflow states. Smooth laws only: a kink inside the interpolation window
//! would cost the method its order, so piecewise laws keep
//! [`super::dopri5`].

use nalgebra::{DMatrix, SMatrix, SVector};

use super::dense::{DenseStep, Observer};
use super::semilinear::SemiLinearRk4;
use super::{is_bounded, keep_going, Integration, IntegrationStats, Termination};
use crate::error::{Error, Result};
use crate::model::{Section, STRUCTURAL_STATES};

/// Steps of history (the predictor's order; the corrector's is K + 1).
pub const HISTORY: usize = 5;
const K: usize = HISTORY;

/// Polynomial coefficients (ascending powers of σ) of the Lagrange basis
/// polynomial of node `j` over `nodes`.
fn lagrange(nodes: &[f64], j: usize) -> Vec<f64> {
    let mut poly = vec![1.0];
    for (i, &node) in nodes.iter().enumerate() {
        if i == j {
            continue;
        }
        let scale = 1.0 / (nodes[j] - node);
        let mut next = vec![0.0; poly.len() + 1];
        for (k, c) in poly.iter().enumerate() {
            next[k + 1] += c * scale;
            next[k] -= c * node * scale;
        }
        poly = next;
    }
    poly
}

/// h ∫₀¹ e^{(1−σ)hA} ℓ p(σ) dσ for the polynomial `p`, and e^{hA}: the
/// top-right column and top-left block of the exponential of
/// [[hA, hℓbᵀ], [0, J]], where J shifts the chain yᵢ = σⁱ/i! (yᵢ′ = yᵢ₋₁)
/// and bᵢ = pᵢ·i!.
fn weight<const S: usize>(a: &SMatrix<f64, S, S>, ell: &SVector<f64, S>, h: f64, p: &[f64]) -> (SVector<f64, S>, SMatrix<f64, S, S>) {
    let d = p.len();
    let mut aug = DMatrix::<f64>::zeros(S + d, S + d);
    let mut factorial = 1.0;
    for i in 0..d {
        if i > 0 {
            factorial *= i as f64;
            aug[(S + i, S + i - 1)] = 1.0;
        }
        for r in 0..S {
            aug[(r, S + i)] = h * ell[r] * p[i] * factorial;
        }
    }
    for r in 0..S {
        for c in 0..S {
            aug[(r, c)] = h * a[(r, c)];
        }
    }
    let e = aug.exp();
    (SVector::from_fn(|r, _| e[(r, S)]), SMatrix::from_fn(|r, c| e[(r, c)]))
}

/// The weights of one step size at one flight condition.
#[derive(Debug, Clone)]
pub struct ExpAdams<const S: usize> {
    h: f64,
    /// e^{hA₀}.
    phi: SMatrix<f64, S, S>,
    /// Its pitch row.
    phi_pitch: SVector<f64, S>,
    /// Pitch entries of the predictor weights, for mₙ, mₙ₋₁, ….
    beta: [f64; K],
    /// Corrector weights for mₙ₊₁, mₙ, …, mₙ₊₁₋K.
    corrector: [SVector<f64, S>; K + 1],
    /// A₀ and ℓ, for the accelerations and the inflow rates of the dense output.
    a0: SMatrix<f64, S, S>,
    ell: SVector<f64, S>,
}

impl<const S: usize> ExpAdams<S> {
    /// Weights for steps of `h` at the section's flight condition. Allocates
    /// (set-up only).
    pub fn new(section: &Section<S>, h: f64) -> Self {
        let mut a0 = SMatrix::<f64, S, S>::zeros();
        for j in 0..S {
            let mut e = SVector::<f64, S>::zeros();
            e[j] = 1.0;
            let mut column = SVector::<f64, S>::zeros();
            section.derivative_given_moment(&e, section.induced_flow(&e), 0.0, &mut column);
            a0.set_column(j, &column);
        }
        let mut ell = SVector::<f64, S>::zeros();
        section.derivative_given_moment(&SVector::zeros(), 0.0, 1.0, &mut ell);
        // Nodes in units of h from tₙ: predictor 0, −1, …, −(K−1); corrector 1, 0, …, −(K−1).
        let predictor_nodes: Vec<f64> = (0..K).map(|j| -(j as f64)).collect();
        let corrector_nodes: Vec<f64> = (0..=K).map(|j| 1.0 - j as f64).collect();
        let mut beta = [0.0; K];
        let mut phi = SMatrix::zeros();
        for (j, b) in beta.iter_mut().enumerate() {
            let (v, e) = weight(&a0, &ell, h, &lagrange(&predictor_nodes, j));
            *b = v[1];
            phi = e;
        }
        let mut corrector = [SVector::zeros(); K + 1];
        for (j, c) in corrector.iter_mut().enumerate() {
            *c = weight(&a0, &ell, h, &lagrange(&corrector_nodes, j)).0;
        }
        Self { h, phi, phi_pitch: phi.row(1).transpose(), beta, corrector, a0, ell }
    }

    /// The step size these weights are for.
    pub fn step(&self) -> f64 {
        self.h
    }

    /// One PECE step from `x` with spring-moment history `m` (mₙ first);
    /// returns xₙ₊₁ and mₙ₊₁ = `moment`(θₙ₊₁).
    #[inline(always)]
    fn advance(&self, x: &SVector<f64, S>, m: &[f64; K], moment: impl Fn(f64) -> f64) -> (SVector<f64, S>, f64) {
        let mut theta = self.phi_pitch.dot(x);
        for j in 0..K {
            theta = self.beta[j].mul_add(m[j], theta);
        }
        let mut next = self.phi * x;
        next.axpy(moment(theta), &self.corrector[0], 1.0);
        for j in 0..K {
            next.axpy(m[j], &self.corrector[j + 1], 1.0);
        }
        let m_next = moment(next[1]);
        (next, m_next)
    }

    /// The accelerations h̄″, θ″ at (x, m).
    #[inline(always)]
    fn accelerations(&self, x: &SVector<f64, S>, m: f64) -> [f64; 2] {
        [self.a0.row(2).transpose().dot(x) + self.ell[2] * m, self.a0.row(3).transpose().dot(x) + self.ell[3] * m]
    }

    /// The dense output of a step from (x0, m0) to (x1, m1), given the
    /// accelerations at both ends.
    #[inline(always)]
    fn dense(&self, t0: f64, x0: &SVector<f64, S>, acc0: [f64; 2], m0: f64, x1: &SVector<f64, S>, acc1: [f64; 2], m1: f64, full: bool) -> DenseStep<S> {
        let h = self.h;
        let inv_h = 1.0 / h;
        let mut step = DenseStep { t0, h, s_end: 1.0, x0: *x0, q: [SVector::zeros(); 5], full };
        for p in 0..2 {
            let v = p + 2;
            // Quintic Hermite in s on the position p (see the module documentation).
            let (d1, d2) = (h * x0[v], h * h * acc0[p]);
            let big_p = x1[p] - x0[p] - d1 - 0.5 * d2;
            let big_d = h * x1[v] - d1 - d2;
            let big_q = h * h * acc1[p] - d2;
            let c3 = (10.0 * big_p - 4.0 * big_d + 0.5 * big_q) * inv_h;
            let c4 = (-15.0 * big_p + 7.0 * big_d - big_q) * inv_h;
            let c5 = (6.0 * big_p - 3.0 * big_d + 0.5 * big_q) * inv_h;
            step.q[0][p] = x0[v];
            step.q[1][p] = 0.5 * h * acc0[p];
            step.q[2][p] = c3;
            step.q[3][p] = c4;
            step.q[4][p] = c5;
            // Its derivative for the rate.
            step.q[0][v] = acc0[p];
            step.q[1][v] = 3.0 * c3 * inv_h;
            step.q[2][v] = 4.0 * c4 * inv_h;
            step.q[3][v] = 5.0 * c5 * inv_h;
        }
        if full {
            let f0 = self.a0 * x0 + self.ell * m0;
            let f1 = self.a0 * x1 + self.ell * m1;
            for i in STRUCTURAL_STATES..S {
                let slope = (x1[i] - x0[i]) / h;
                step.q[0][i] = f0[i];
                step.q[1][i] = 3.0 * slope - 2.0 * f0[i] - f1[i];
                step.q[2][i] = f0[i] + f1[i] - 2.0 * slope;
            }
        }
        step
    }
}

/// Integrates the section from (`tau0`, `x`) to `tau_end` in equal steps of
/// at most `step` (shortened so that they end exactly at `tau_end`), handing
/// every step to `obs`. On return `x` holds the final state. Refuses laws
/// that switch.
pub fn integrate_exp_adams<const S: usize, Obs: Observer<S>>(
    section: &Section<S>,
    x: &mut SVector<f64, S>,
    tau0: f64,
    tau_end: f64,
    step: f64,
    blowup_limit: f64,
    obs: &mut Obs,
) -> Result<Integration> {
    if !(step.is_finite() && step > 0.0) {
        return Err(Error::InvalidIntegratorOption { name: "step", value: step, reason: "must be positive" });
    }
    if !section.stiffness().is_smooth() {
        return Err(Error::InvalidIntegratorOption {
            name: "method",
            value: step,
            reason: "exp-adams integrates smooth stiffness laws only (use dp45 or rk4 for laws with switches)",
        });
    }
    let mut stats = IntegrationStats::default();
    let span = tau_end - tau0;
    if !(span > 0.0) {
        return Ok(Integration { tau: tau0, termination: Termination::Reached, stats });
    }
    let steps = (span / step).ceil().max(1.0) as u64;
    let h = span / steps as f64;
    let method = ExpAdams::new(section, h);
    let law = section.stiffness();
    let (branch, theta_c) = (section.branch(), section.commanded_rad());
    let moment = |theta: f64| law.moment_on(theta - theta_c, branch);
    let full = obs.needs_inflow_states();
    let start_up = SemiLinearRk4::new(section, h, 64);
    let mut rk_section = section.clone();
    // Spring moments at tₙ, tₙ₋₁, … (the predictor's history).
    let mut m = [0.0; K];
    m[0] = moment(x[1]);
    let mut acc = method.accelerations(x, m[0]);
    let mut tau = tau0;
    for i in 0..steps {
        let t_next = if i + 1 == steps { tau_end } else { tau0 + (i + 1) as f64 * h };
        let (x_next, m_next) = if (i as usize) < K - 1 {
            let mut y = *x;
            start_up.advance(&mut rk_section, &mut y);
            stats.derivative_evaluations += 4 * 64;
            (y, moment(y[1]))
        } else {
            stats.derivative_evaluations += 2;
            method.advance(x, &m, moment)
        };
        let acc_next = method.accelerations(&x_next, m_next);
        let dense = method.dense(tau, x, acc, m[0], &x_next, acc_next, m_next, full);
        acc = acc_next;
        m.copy_within(0..K - 1, 1);
        m[0] = m_next;
        *x = x_next;
        tau = t_next;
        stats.accepted_steps += 1;
        let go_on = keep_going(obs, &dense);
        if !x.iter().all(|v| v.is_finite()) || !is_bounded(x, blowup_limit) {
            return Ok(Integration { tau, termination: Termination::Diverged, stats });
        }
        if !go_on {
            return Ok(Integration { tau, termination: Termination::Stopped, stats });
        }
    }
    Ok(Integration { tau, termination: Termination::Reached, stats })
}
