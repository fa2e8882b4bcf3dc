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
//! K = 7 (order 8). Measured against K = 5…8 at tolerances 1e-10: K = 5 and 6
//! take more steps; K = 8 takes about 7 % fewer but has 2–3× the error.
//!
//! Step size: Milne's device. The predicted and corrected h̄ and θ differ
//! by about the predictor's local error; the corrector's is
//! |C*/(C − C*)| times that (C, C* the error constants of the K-step
//! Adams–Bashforth and Adams–Moulton formulas, [`MILNE`]), measured in
//! SciPy's RMS norm against atol + rtol·max(|x|, |x_new|). Steps are taken on a grid of four per
//! octave (the weights depend on h, so each grid step's are built once per
//! run); a step over the tolerance is redone one or more grid
//! steps shorter, and the step grows one grid step after two steps whose
//! error allows it (measured: fewer steps in all than waiting longer, or
//! than a finer grid). Changing h re-samples the history at the new spacing
//! from the dense output of the last steps (sixth order, below the
//! method's eighth; the accuracy figures in the tests and README are with
//! it).
//! At rest the step grows to `max_step`: the linear part is exact, so no
//! stability limit holds it back. Start-up (and the last, partial step):
//! RK4 in matrix form with 64 sub-steps (local error far below the
//! method's).
//! Dense output: a quintic Hermite on h̄ and θ from their values, rates and
//! accelerations at both ends (sixth order; the rates h̄′, θ′ are its
//! derivative, so peaks of θ and zeros of θ′ agree), cubic Hermite on the
//! inflow states. Smooth laws only: a kink inside the interpolation window
//! would cost the method its order, so piecewise laws keep
//! [`super::dopri5`].

use nalgebra::{DMatrix, SMatrix, SVector};

use super::dense::{DenseStep, Observer};
use super::semilinear::SemiLinearRk4;
use super::dopri5::Dopri5Options;
use super::common::{is_bounded, keep_going, Integration, IntegrationStats, Termination, Tolerances};
use crate::error::{Error, Result};
use crate::model::{Section, Stiffness, STRUCTURAL_STATES};

/// Default tolerances. This method's error is what its tolerance asks,
/// while DP45 at the thesis' RelTol 1e-7 is held by stability to steps far
/// shorter than that asks; at 1e-10 this method matches or beats it
/// (module documentation, README).
pub const DEFAULT_TOLERANCES: Tolerances = Tolerances { rtol: 1e-10, atol: 1e-10 };

/// Steps of history (the predictor's order; the corrector's is K + 1).
pub const HISTORY: usize = 7;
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

/// The quintic Hermite on one step in s ∈ [0, 1], from a position, its rate
/// and acceleration at both ends (`h` the step): p(s) = p₀ + d₁s + ½d₂s² +
/// c₃s³ + c₄s⁴ + c₅s⁵ with d₁ = h·v₀, d₂ = h²·a₀. Returns [d₁, d₂, c₃, c₄, c₅].
#[inline(always)]
fn quintic_hermite(h: f64, (p0, v0, a0): (f64, f64, f64), (p1, v1, a1): (f64, f64, f64)) -> [f64; 5] {
    let (d1, d2) = (h * v0, h * h * a0);
    let big_p = p1 - p0 - d1 - 0.5 * d2;
    let big_d = h * v1 - d1 - d2;
    let big_q = h * h * a1 - d2;
    [
        d1,
        d2,
        10.0 * big_p - 4.0 * big_d + 0.5 * big_q,
        -15.0 * big_p + 7.0 * big_d - big_q,
        6.0 * big_p - 3.0 * big_d + 0.5 * big_q,
    ]
}

/// The linear part A₀, ℓ at one flight condition (probed from the section).
#[derive(Debug, Clone)]
struct LinearPart<const S: usize> {
    a0: SMatrix<f64, S, S>,
    ell: SVector<f64, S>,
}

impl<const S: usize> LinearPart<S> {
    fn new(section: &Section<S>) -> Self {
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
        Self { a0, ell }
    }

    /// The accelerations h̄″, θ″ at (x, m).
    #[inline(always)]
    fn accelerations(&self, x: &SVector<f64, S>, m: f64) -> [f64; 2] {
        [self.a0.row(2).transpose().dot(x) + self.ell[2] * m, self.a0.row(3).transpose().dot(x) + self.ell[3] * m]
    }

    /// The dense output of a step of size `h` from (x0, m0) to (x1, m1),
    /// given the accelerations at both ends, written into `step`, whose other
    /// entries stay zero (zeroing 65 of them a step showed in profiles).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn dense(&self, step: &mut DenseStep<S>, t0: f64, h: f64, x0: &SVector<f64, S>, acc0: [f64; 2], m0: f64, x1: &SVector<f64, S>, acc1: [f64; 2], m1: f64) {
        let inv_h = 1.0 / h;
        let full = step.full;
        (step.t0, step.h, step.x0) = (t0, h, *x0);
        for p in 0..2 {
            let v = p + 2;
            let [_, _, c3, c4, c5] = quintic_hermite(h, (x0[p], x0[v], acc0[p]), (x1[p], x1[v], acc1[p])).map(|c| c * inv_h);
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
    }
}

/// Lanes of the padded vectors a step works on: the S states, then h̄″ and
/// θ″ (lanes S and S + 1), rounded up to whole AVX2 registers.
///
/// Why padded, by hand: a step is latency-bound (each depends on the last),
/// and nalgebra's product of a 13 × 13 matrix by a vector is one chain of
/// 13 unfused multiply–adds per lane, followed by 8 more for the corrector.
/// Columns of W lanes, fused multiply–adds and two independent chains
/// (Φxₙ, and the known part of the corrector sum) halve that, and the two
/// spare lanes give the accelerations the dense output needs for free.
const fn lanes_for(s: usize) -> usize {
    if s + 2 <= 16 {
        16
    } else {
        24
    }
}

/// `acc` += `column` · `scale`, lane by lane (vectorised by LLVM).
#[inline(always)]
fn fma_lanes<const W: usize>(acc: &mut [f64; W], column: &[f64; W], scale: f64) {
    for (a, c) in acc.iter_mut().zip(column) {
        *a = c.mul_add(scale, *a);
    }
}

/// The weights of one step size at one flight condition.
#[derive(Debug, Clone)]
struct Weights<const S: usize, const W: usize> {
    /// Columns of e^{hA₀}; lanes S, S + 1 hold rows 2, 3 of A₀e^{hA₀}.
    phi: [[f64; W]; S],
    /// Plunge and pitch entries of the predictor weights, for mₙ, mₙ₋₁, ….
    beta: [[f64; K]; 2],
    /// Corrector weights for mₙ₊₁, mₙ, …, mₙ₊₁₋K; lanes S, S + 1 hold
    /// rows 2, 3 of A₀ times them.
    corrector: [[f64; W]; K + 1],
}

/// One PECE step's results.
struct Advanced<const S: usize> {
    x: SVector<f64, S>,
    /// m(θₙ₊₁).
    m: f64,
    /// The predicted h̄, θ.
    predicted: [f64; 2],
    /// h̄″, θ″ at the new point.
    acc: [f64; 2],
}

impl<const S: usize, const W: usize> Weights<S, W> {
    fn new(linear: &LinearPart<S>, h: f64) -> Box<Self> {
        assert!(S + 2 <= W, "the padded lanes hold the state and two accelerations");
        // Nodes in units of h from tₙ: predictor 0, −1, …, −(K−1); corrector 1, 0, …, −(K−1).
        let predictor_nodes: Vec<f64> = (0..K).map(|j| -(j as f64)).collect();
        let corrector_nodes: Vec<f64> = (0..=K).map(|j| 1.0 - j as f64).collect();
        let mut beta = [[0.0; K]; 2];
        let mut phi = SMatrix::<f64, S, S>::zeros();
        #[allow(clippy::needless_range_loop)] // the index runs over several arrays of one length
        for j in 0..K {
            let (v, e) = weight(&linear.a0, &linear.ell, h, &lagrange(&predictor_nodes, j));
            beta[0][j] = v[0];
            beta[1][j] = v[1];
            phi = e;
        }
        // A vector with the accelerations its A₀-image gives in lanes S, S + 1.
        let padded = |v: &SVector<f64, S>| -> [f64; W] {
            let mut out = [0.0; W];
            out[..S].copy_from_slice(v.as_slice());
            out[S] = linear.a0.row(2).transpose().dot(v);
            out[S + 1] = linear.a0.row(3).transpose().dot(v);
            out
        };
        let phi_columns = std::array::from_fn(|j| padded(&phi.column(j).into_owned()));
        let corrector = std::array::from_fn(|j| padded(&weight(&linear.a0, &linear.ell, h, &lagrange(&corrector_nodes, j)).0));
        Box::new(Self { phi: phi_columns, beta, corrector })
    }

    /// One PECE step from `x` with spring-moment history `m` (mₙ first).
    #[inline(always)]
    fn advance(&self, x: &SVector<f64, S>, m: &[f64; K], ell_acc: [f64; 2], moment: impl Fn(f64) -> f64) -> Advanced<S> {
        // Φxₙ in two chains, and the corrector's known terms in a third: the
        // moments are known before xₙ is, so only Φxₙ is on the critical path.
        // (Four chains measured slower: with W = 16 they take all sixteen
        // AVX2 registers and spill.)
        let (mut even, mut odd, mut known) = ([0.0; W], [0.0; W], [0.0; W]);
        for j in (0..S).step_by(2) {
            fma_lanes(&mut even, &self.phi[j], x[j]);
            if j + 1 < S {
                fma_lanes(&mut odd, &self.phi[j + 1], x[j + 1]);
            }
        }
        for j in (0..K).rev() {
            fma_lanes(&mut known, &self.corrector[j + 1], m[j]);
        }
        let mut beta_m = [0.0; 2];
        for j in (0..K).rev() {
            beta_m[0] = self.beta[0][j].mul_add(m[j], beta_m[0]);
            beta_m[1] = self.beta[1][j].mul_add(m[j], beta_m[1]);
        }
        let mut next = [0.0; W];
        for i in 0..W {
            next[i] = even[i] + odd[i];
        }
        let predicted = [next[0] + beta_m[0], next[1] + beta_m[1]];
        for i in 0..W {
            next[i] += known[i];
        }
        fma_lanes(&mut next, &self.corrector[0], moment(predicted[1]));
        let m_next = moment(next[1]);
        let acc = [ell_acc[0].mul_add(m_next, next[S]), ell_acc[1].mul_add(m_next, next[S + 1])];
        Advanced { x: SVector::from_fn(|i, _| next[i]), m: m_next, predicted, acc }
    }
}

/// Milne's factor: corrector error ≈ this × (corrected − predicted).
const MILNE: f64 = {
    // Error constants of the K-step Adams–Bashforth (order K) and the
    // K-step Adams–Moulton (order K + 1) formulas, K = 4…8.
    let (ab, am) = match K {
        4 => (251.0 / 720.0, 27.0 / 1440.0),
        5 => (95.0 / 288.0, 863.0 / 60480.0),
        6 => (19087.0 / 60480.0, 275.0 / 24192.0),
        7 => (5257.0 / 17280.0, 33953.0 / 3628800.0),
        _ => (1070017.0 / 3628800.0, 8183.0 / 1036800.0),
    };
    am / (ab + am)
};
const _: () = assert!(K >= 4 && K <= 8, "MILNE has error constants for K = 4…8 only");
/// The local error estimate scales as h^(K+1).
const ORDER: i32 = K as i32 + 1;
/// Grid steps per octave.
const GRID_PER_OCTAVE: f64 = 4.0;
/// Ratio of neighbouring grid steps, 2^(1/4).
const GRID_RATIO: f64 = 1.189_207_115_002_721;
/// Grid index range: h from 2^−20 to 2^6.
const GRID_MIN: i32 = -80;
const GRID_MAX: i32 = 24;
/// Most grid steps a rejection goes down at once (a factor 1/8).
const MAX_DOWN: usize = 12;
/// Steps in a row whose error allows growth before the step grows.
const GROW_AFTER: usize = 2;
/// Steps kept for re-sampling the history (covers (K − 1)·2h).
const RING: usize = 16;

fn grid_step(k: i32) -> f64 {
    (f64::from(k) / GRID_PER_OCTAVE).exp2()
}

/// The largest grid index with step ≤ `h`.
fn grid_below(h: f64) -> i32 {
    let h = h.clamp(grid_step(GRID_MIN - 1), grid_step(GRID_MAX + 1));
    let k = (GRID_PER_OCTAVE * h.log2()).floor() as i32;
    // Guard the rounding of log2 at exact grid values.
    if grid_step(k + 1) <= h {
        k + 1
    } else if grid_step(k) > h {
        k - 1
    } else {
        k
    }
}

/// θ over one accepted step: θ₀ + h·s·(q₀ + q₁s + … + q₄s⁴), the dense
/// output's quintic Hermite (copied, so re-sampling evaluates it instead of
/// rebuilding it).
#[derive(Debug, Clone, Copy, Default)]
struct PitchSegment {
    t0: f64,
    h: f64,
    theta0: f64,
    q: [f64; 5],
}

impl PitchSegment {
    #[inline(always)]
    fn of<const S: usize>(step: &DenseStep<S>) -> Self {
        Self { t0: step.t0, h: step.h, theta0: step.x0[1], q: step.q.map(|q| q[1]) }
    }
}

/// The last [`RING`] steps' pitch, for re-sampling the history (sixth order).
#[derive(Debug)]
struct PitchHistory {
    segments: [PitchSegment; RING],
    len: usize,
    next: usize,
}

impl PitchHistory {
    #[inline(always)]
    fn push(&mut self, segment: PitchSegment) {
        self.segments[self.next] = segment;
        self.next = (self.next + 1) & (RING - 1);
        self.len = (self.len + 1).min(RING);
    }
    /// θ at each of `times` (decreasing, none past the newest step's end),
    /// if the kept steps reach back to them all.
    fn at_each<const N: usize>(&self, times: &[f64; N]) -> Option<[f64; N]> {
        let segment = |i: usize| &self.segments[(self.next + RING - 1 - i) & (RING - 1)];
        let mut out = [0.0; N];
        let mut i = 0;
        for (slot, &t) in out.iter_mut().zip(times) {
            while i < self.len && t < segment(i).t0 {
                i += 1;
            }
            if i >= self.len {
                return None;
            }
            let g = segment(i);
            let s = (t - g.t0) / g.h;
            let poly = (((g.q[4] * s + g.q[3]) * s + g.q[2]) * s + g.q[1]) * s + g.q[0];
            *slot = g.theta0 + g.h * s * poly;
        }
        Some(out)
    }
}

/// Integrates the section from (`tau0`, `x`) to `tau_end` with error
/// control (see the module documentation), handing every step to `obs`. On
/// return `x` holds the final state. Refuses laws that switch. The options
/// are DP45's (tolerances, step cap, first step, budget, blow-up limit).
pub fn integrate_exp_adams<const S: usize, Obs: Observer<S>>(
    section: &Section<S>,
    x: &mut SVector<f64, S>,
    tau0: f64,
    tau_end: f64,
    options: &Dopri5Options,
    obs: &mut Obs,
) -> Result<Integration> {
    options.validate()?;
    if !section.stiffness().is_smooth() {
        return Err(Error::InvalidIntegratorOption {
            name: "method",
            value: f64::NAN,
            reason: "exp-adams integrates smooth stiffness laws only (use dp45 or rk4 for laws with switches)",
        });
    }
    if !(tau_end > tau0) {
        return Ok(Integration { tau: tau0, termination: Termination::Reached, stats: IntegrationStats::default() });
    }
    // The spring law monomorphised into the loop (it runs twice a step),
    // and the lane count chosen for S.
    let (branch, theta_c) = (section.branch(), section.commanded_rad());
    macro_rules! run_with {
        ($moment:expr) => {
            if lanes_for(S) == 16 {
                run::<S, 16, Obs, _>(section, x, tau0, tau_end, options, obs, $moment)
            } else {
                run::<S, 24, Obs, _>(section, x, tau0, tau_end, options, obs, $moment)
            }
        };
    }
    match *section.stiffness() {
        Stiffness::Cubic { c1, c3 } => run_with!(move |theta: f64| {
            let u = theta - theta_c;
            (c3 * u).mul_add(u * u, c1 * u)
        }),
        Stiffness::Linear => run_with!(move |theta: f64| theta - theta_c),
        law => run_with!(move |theta: f64| law.moment_on(theta - theta_c, branch)),
    }
}

fn run<const S: usize, const W: usize, Obs: Observer<S>, M: Fn(f64) -> f64 + Copy>(
    section: &Section<S>,
    x: &mut SVector<f64, S>,
    tau0: f64,
    tau_end: f64,
    options: &Dopri5Options,
    obs: &mut Obs,
    moment: M,
) -> Result<Integration> {
    let tol = options.tolerances;
    let mut stats = IntegrationStats::default();
    let span = tau_end - tau0;
    let linear = LinearPart::new(section);
    let ell_acc = [linear.ell[2], linear.ell[3]];
    let full = obs.needs_inflow_states();
    let mut dense = DenseStep { t0: tau0, h: 1.0, s_end: 1.0, x0: *x, q: [SVector::zeros(); 5], full };
    let mut tables: Vec<Option<Box<Weights<S, W>>>> = vec![None; (GRID_MAX - GRID_MIN + 1) as usize];
    let k_max = grid_below(options.max_step).min(GRID_MAX);
    // Start where DP45 would (its first-step rule), on the grid.
    let first = options.first_step.filter(|h| *h > 0.0).unwrap_or_else(|| {
        let mut f0 = SVector::<f64, S>::zeros();
        section.derivative(x, &mut f0);
        super::dopri5::initial_step(section, x, &f0, &tol, span)
    });
    let mut k = grid_below(first.min(span / (K as f64 + 1.0))).clamp(GRID_MIN, k_max);
    let mut h = grid_step(k);
    let mut rk_section = section.clone();
    let mut history = PitchHistory { segments: [PitchSegment::default(); RING], len: 0, next: 0 };
    // Spring moments at tₙ, tₙ₋₁, … at spacing h (the predictor's history).
    let mut m = [0.0; K];
    m[0] = moment(x[1]);
    let mut acc = linear.accelerations(x, m[0]);
    let mut tau = tau0;
    // Steps at the current h with an error that allowed growth.
    let mut steady_steps = 0usize;
    let mut start_up_left = K - 1;
    // A step may grow when its error² is below this (error · ratio^(K+1) < 0.9).
    let grow_below = (0.9 / GRID_RATIO).powi(2 * ORDER);
    let shrink_to: [f64; MAX_DOWN] = std::array::from_fn(|d| (0.9 * GRID_RATIO.powi(d as i32)).powi(2 * ORDER));
    let steps: Vec<f64> = (GRID_MIN..=GRID_MAX + 1).map(grid_step).collect();
    let grid = |k: i32| steps[(k - GRID_MIN) as usize];

    // One accepted step: observers, history, bookkeeping. Returns whether to go on.
    macro_rules! accept {
        ($h:expr, $x_next:expr, $m_next:expr, $acc_next:expr, $t_next:expr) => {{
            let (x_next, m_next, acc_next) = ($x_next, $m_next, $acc_next);
            linear.dense(&mut dense, tau, $h, x, acc, m[0], &x_next, acc_next, m_next);
            history.push(PitchSegment::of(&dense));
            m.copy_within(0..K - 1, 1);
            m[0] = m_next;
            acc = acc_next;
            *x = x_next;
            tau = $t_next;
            stats.accepted_steps += 1;
            let go_on = keep_going(obs, &dense);
            if !x.iter().all(|v| v.is_finite()) || !is_bounded(x, options.blowup_limit) {
                return Ok(Integration { tau, termination: Termination::Diverged, stats });
            }
            if !go_on {
                return Ok(Integration { tau, termination: Termination::Stopped, stats });
            }
        }};
    }

    while tau < tau_end {
        if stats.accepted_steps + stats.rejected_steps >= options.max_steps {
            return Err(Error::TooManySteps { max_steps: options.max_steps, tau });
        }
        let remaining = tau_end - tau;
        if start_up_left > 0 || remaining <= h {
            // Start-up, or the last step (shorter than h): RK4 in matrix form.
            let step = remaining.min(h);
            let rk4 = SemiLinearRk4::new(section, step, 64);
            let mut y = *x;
            rk4.advance(&mut rk_section, &mut y);
            stats.derivative_evaluations += 4 * 64;
            let t_next = if step == remaining { tau_end } else { tau + step };
            start_up_left = start_up_left.saturating_sub(1);
            let m_y = moment(y[1]);
            accept!(step, y, m_y, linear.accelerations(&y, m_y), t_next);
            continue;
        }
        let slot = (k - GRID_MIN) as usize;
        let weights = tables[slot].get_or_insert_with(|| Weights::new(&linear, h));
        let Advanced { x: x_next, m: m_next, predicted, acc: acc_next } = weights.advance(x, &m, ell_acc, moment);
        stats.derivative_evaluations += 2;
        // error² = ½ Σᵢ (MILNE·dᵢ / scaleᵢ)², compared without dividing
        // (the division and square root sat on every step's critical path).
        let scale = [0, 1].map(|i| tol.atol + tol.rtol * x[i].abs().max(x_next[i].abs()));
        let d = [0, 1].map(|i| MILNE * (x_next[i] - predicted[i]));
        let (s2, d2) = ([scale[0] * scale[0], scale[1] * scale[1]], [d[0] * d[0], d[1] * d[1]]);
        let numerator = 0.5 * d2[0].mul_add(s2[1], d2[1] * s2[0]);
        let denominator = s2[0] * s2[1];
        if !(numerator <= denominator) {
            // Redo from τ shorter, by the fewest grid steps d whose error
            // would pass with the usual safety factor (at least one):
            // error ≤ (0.9·ratio^d)^(K+1), compared squared.
            stats.rejected_steps += 1;
            let down = (1..MAX_DOWN).find(|&d| numerator <= denominator * shrink_to[d]).unwrap_or(MAX_DOWN) as i32;
            let k_new = k - down;
            if k_new < GRID_MIN {
                return Err(Error::StepSizeUnderflow { tau, step: grid_step(k_new) });
            }
            if !resample(&history, &mut m, tau, grid(k_new), &moment) {
                // Not enough kept steps to re-sample from: start again at the new step.
                start_up_left = K - 1;
            }
            k = k_new;
            h = grid(k);
            steady_steps = 0;
            continue;
        }
        accept!(h, x_next, m_next, acc_next, tau + h);
        // Grow one grid step once GROW_AFTER steps in a row allowed it.
        steady_steps = if numerator < grow_below * denominator { steady_steps + 1 } else { 0 };
        if steady_steps >= GROW_AFTER && k < k_max && tau + grid(k + 1) < tau_end {
            if resample(&history, &mut m, tau, grid(k + 1), &moment) {
                k += 1;
                h = grid(k);
            }
            steady_steps = 0;
        }
    }
    Ok(Integration { tau, termination: Termination::Reached, stats })
}

/// Re-samples the moment history at spacing `h` back from `tau` from the
/// kept step ends; false (history untouched) if they do not reach.
fn resample(history: &PitchHistory, m: &mut [f64; K], tau: f64, h: f64, moment: &impl Fn(f64) -> f64) -> bool {
    let times: [f64; K - 1] = std::array::from_fn(|j| tau - (j + 1) as f64 * h);
    match history.at_each(&times) {
        Some(thetas) => {
            for (slot, theta) in m[1..].iter_mut().zip(thetas) {
                *slot = moment(theta);
            }
            true
        }
        None => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::{integrate_dopri5, NoObserver, Tolerances};
    use crate::model::{SectionParams, StiffnessLaw};

    fn section(law: &str, v: f64) -> Section<13> {
        Section::<13>::new(&SectionParams::default(), law.parse::<StiffnessLaw>().unwrap().compile().unwrap(), v).unwrap()
    }

    fn options(tol: f64) -> Dopri5Options {
        Dopri5Options::new(Tolerances { rtol: tol, atol: tol })
    }

    /// The Lagrange basis interpolates: Lⱼ(nodeᵢ) = δᵢⱼ.
    #[test]
    fn lagrange_basis_is_cardinal() {
        let nodes = [1.0, 0.0, -1.0, -2.0, -3.0];
        for j in 0..nodes.len() {
            let p = lagrange(&nodes, j);
            for (i, &t) in nodes.iter().enumerate() {
                let value: f64 = p.iter().rev().fold(0.0, |acc, c| acc * t + c);
                assert!((value - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12, "L{j}({t}) = {value}");
            }
        }
    }

    /// A linear spring makes the whole model linear, x(τ) = e^{τ(A₀ + ℓe_θᵀ)} x₀:
    /// the method (whose only approximation is the interpolated moment)
    /// meets that over 200 τ of a decaying oscillation.
    #[test]
    fn linear_law_meets_the_matrix_exponential() {
        let s = section("linear", 1.5);
        let x0 = s.initial_state(0.05);
        let mut x = x0;
        integrate_exp_adams(&s, &mut x, 0.0, 200.0, &options(1e-11), &mut NoObserver).unwrap();
        let linear = LinearPart::new(&s);
        let mut jac = linear.a0;
        for r in 0..13 {
            jac[(r, 1)] += linear.ell[r];
        }
        // e^{200J} as e^{J} applied 200 times (one exponential of a large
        // argument loses digits in its squarings).
        let one = DMatrix::from_fn(13, 13, |r, c| jac[(r, c)]).exp();
        let mut exact = DMatrix::from_fn(13, 1, |r, _| x0[r]);
        for _ in 0..200 {
            exact = &one * exact;
        }
        let err = (0..4).map(|i| (x[i] - exact[i]).abs()).fold(0.0, f64::max);
        // The local errors (≈ 1e-11 a step) add up over about 1300 steps.
        assert!(x[1].abs() > 1e-6 && err < 1e-8, "max structural error {err:e}, |θ(200)| = {}", x[1].abs());
    }

    /// The cubic LCO of the thesis (V = 1.3): against DP45 at RelTol 1e-12,
    /// the final pitch after τ = 2000 comes closer as the tolerance is
    /// tightened by 100 (the error control works), and at 1e-10 it is closer
    /// than DP45 at the thesis' 1e-7.
    #[test]
    fn cubic_lco_converges_to_a_tight_dp45() {
        let mut s = section("cubic:0.01,50", 1.3);
        let x0 = s.initial_state((-3.0f64).to_radians());
        let mut reference = x0;
        let tight = Dopri5Options::new(Tolerances { rtol: 1e-12, atol: 1e-14 });
        integrate_dopri5(&mut s, &mut reference, 0.0, 2000.0, &tight, &mut NoObserver).unwrap();
        let mut loose_dp45 = x0;
        integrate_dopri5(&mut s, &mut loose_dp45, 0.0, 2000.0, &Dopri5Options::new(Tolerances::default()), &mut NoObserver).unwrap();
        let mut errors = Vec::new();
        for tol in [1e-8, 1e-10] {
            let mut x = x0;
            let run = integrate_exp_adams(&s, &mut x, 0.0, 2000.0, &options(tol), &mut NoObserver).unwrap();
            assert_eq!(run.tau, 2000.0);
            errors.push((x[1] - reference[1]).abs());
        }
        // Final states of an LCO differ mostly in phase, which grows with τ.
        let dp45_error = (loose_dp45[1] - reference[1]).abs();
        assert!(errors[1] < errors[0] / 10.0 && errors[1] < dp45_error, "errors {errors:?}, dp45 at 1e-7: {dp45_error:e}");
    }

    /// At rest nothing holds the step back: it grows to the cap.
    #[test]
    fn steps_grow_at_rest() {
        let s = section("cubic:0.01,50", 0.8);
        let mut x = s.initial_state(0.02);
        let mut opts = options(1e-10);
        opts.max_step = 8.0;
        let run = integrate_exp_adams(&s, &mut x, 0.0, 2e4, &opts, &mut NoObserver).unwrap();
        assert!(run.stats.accepted_steps < 2e4 as u64 / 2, "{} steps over τ = 2e4", run.stats.accepted_steps);
    }

    /// The dense output is continuous across steps and its rate is the
    /// derivative of its position.
    #[test]
    fn dense_output_is_consistent() {
        struct Check {
            last: Option<(f64, [f64; 4])>,
            worst_jump: f64,
            worst_rate: f64,
        }
        impl Observer<13> for Check {
            fn observe(&mut self, step: &DenseStep<13>) -> std::ops::ControlFlow<()> {
                if let Some((t, end)) = self.last {
                    assert!((t - step.t0).abs() < 1e-9);
                    #[allow(clippy::needless_range_loop)] // the index runs over several arrays of one length
                    for i in 0..4 {
                        self.worst_jump = self.worst_jump.max((end[i] - step.component_at(i, 0.0)).abs());
                    }
                }
                let s = 0.37;
                let d = 1e-6;
                let numeric = (step.component_at(1, s + d) - step.component_at(1, s - d)) / (2.0 * d * step.h);
                self.worst_rate = self.worst_rate.max((numeric - step.component_at(3, s)).abs());
                self.last = Some((step.t_end(), [0, 1, 2, 3].map(|i| step.component_at(i, 1.0))));
                std::ops::ControlFlow::Continue(())
            }
            fn needs_inflow_states(&self) -> bool {
                false
            }
        }
        let s = section("cubic:0.01,50", 1.3);
        let mut x = s.initial_state(-0.05);
        let mut check = Check { last: None, worst_jump: 0.0, worst_rate: 0.0 };
        integrate_exp_adams(&s, &mut x, 0.0, 500.0, &options(1e-10), &mut check).unwrap();
        assert!(check.worst_jump < 1e-12, "jump {:e}", check.worst_jump);
        assert!(check.worst_rate < 1e-7, "rate mismatch {:e}", check.worst_rate);
    }

    /// Laws with switches are refused with a message naming the way out.
    #[test]
    fn refuses_a_dead_band() {
        let s = section("freeplay:0.5", 1.3);
        let mut x = s.initial_state(0.05);
        let err = integrate_exp_adams(&s, &mut x, 0.0, 10.0, &options(1e-10), &mut NoObserver).unwrap_err();
        assert!(err.to_string().contains("dp45"), "{err}");
    }
}
