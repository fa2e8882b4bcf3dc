//! Assembly of x′ = A₀(V) x + ℓ(V) M(θ − θ_c) (docs/model.md §3).
//!
//! [`StructuralRows`] is the 2×2 algebra both realisations share: the
//! structural equations solved for [h̄″, θ″]. [`LinearModel`] assembles the
//! dense system in the thesis' λ̄ coordinates for eigen-analysis (any N,
//! allocates). [`Section`] is the fast, allocation-free right-hand side in
//! block-modal inflow coordinates, with the state size `S = N + 4` fixed at
//! compile time (the `dispatch_state_size!` macro picks it from N).

use std::sync::Arc;

use nalgebra::{DMatrix, DVector, SVector};

use crate::error::{Error, Result};
use crate::model::inflow::{ModalBasis, PetersInflow};
use crate::model::params::SectionParams;
use crate::model::stiffness::{Branch, Stiffness, GUARD_COUNT};

/// Number of structural states ahead of the inflow states: h̄, θ, h̄′, θ′.
pub const STRUCTURAL_STATES: usize = 4;

/// The structural rows solved for the accelerations:
/// [h̄″, θ″] = `state`·[h̄, θ, h̄′, θ′] + `lambda0`·λ̄₀ + `spring`·M(θ − θ_c).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StructuralRows {
    pub state: [[f64; 4]; 2],
    pub lambda0: [f64; 2],
    pub spring: [f64; 2],
}

impl StructuralRows {
    /// M*⁻¹ applied to K̃*, B*, P* and the spring column, for reduced velocity
    /// `v` and the constants in `params` (μ included, so a density change is
    /// a new `params.mu`). Allocation-free.
    pub fn new(params: &SectionParams, v: f64) -> Self {
        let a = params.a;
        let mu = params.mu;
        let x_theta = params.x_theta();
        let r2 = params.r2();
        let sigma = params.sigma;
        // M* (thesis eq. 3.56, apparent mass included).
        let m11 = mu + 1.0;
        let m12 = mu * x_theta - a;
        let m22 = mu * r2 + 0.125 + a * a;
        let det = m11 * m22 - m12 * m12;
        let inv = [[m22 / det, -m12 / det], [-m12 / det, m11 / det]];
        let apply = |col: [f64; 2]| -> [f64; 2] {
            [inv[0][0] * col[0] + inv[0][1] * col[1], inv[1][0] * col[0] + inv[1][1] * col[1]]
        };
        // Columns of the right-hand side: h̄, θ (K̃*), h̄′, θ′ (B*), λ̄₀, spring.
        let k_h = apply([-mu * sigma * sigma, 0.0]);
        let k_theta = apply([-2.0 * v * v, v * v * (1.0 + 2.0 * a)]);
        let b_h = apply([-2.0 * v, (1.0 + 2.0 * a) * v]);
        let b_theta = apply([(2.0 * a - 2.0) * v, (a - 2.0 * a * a) * v]);
        // P*·λ₀/U with λ₀/U = λ̄₀/V: the circulatory lift term 2V·λ̄₀ and its moment.
        let lambda0 = apply([2.0 * v, -(1.0 + 2.0 * a) * v]);
        let spring = apply([0.0, -mu * r2]);
        Self {
            state: [[k_h[0], k_theta[0], b_h[0], b_theta[0]], [k_h[1], k_theta[1], b_h[1], b_theta[1]]],
            lambda0,
            spring,
        }
    }
}

/// The linear part and the spring column in thesis coordinates
/// x = [h̄, θ, h̄′, θ′, λ̄₁ … λ̄_N].
#[derive(Debug, Clone)]
pub struct LinearModel {
    /// A₀(V): the linear system with the pitch spring removed.
    pub a0: DMatrix<f64>,
    /// ℓ(V): the column a unit spring moment produces.
    pub ell: DVector<f64>,
}

impl LinearModel {
    /// Assembles A₀(V) and ℓ(V) for reduced velocity `v`.
    pub fn new(params: &SectionParams, v: f64) -> Result<Self> {
        params.validate()?;
        let inflow = PetersInflow::new(params.inflow_states)?;
        let a_inv = inflow.a_inverse()?;
        // λ̄₀ = ½ Σ bₖ λ̄ₖ; λ̄′ = [A]⁻¹({c} q − V λ̄).
        let weights: Vec<f64> = inflow.b.iter().map(|b| 0.5 * b).collect();
        let input: Vec<f64> = (&a_inv * &inflow.c).iter().copied().collect();
        Ok(Self::assemble(params, v, &weights, &input, |i, k| a_inv[(i, k)]))
    }

    /// A₀(V) and ℓ(V) in the block-modal inflow coordinates of [`Section`]
    /// (same eigenvalues). This is what the eigen-analysis uses: in thesis
    /// coordinates the |bₙ| (1.5·10⁸ at N = 16) cost so many digits that the
    /// flutter speed drifts from N ≈ 13 on; here it stays within 1e-4 of a
    /// 60-digit computation up to N = 14 (tests/model_reference.rs).
    pub fn modal(params: &SectionParams, v: f64) -> Result<Self> {
        params.validate()?;
        // The basis depends on N alone and costs an eigen-decomposition and
        // SVDs; sweeps call this thousands of times, so keep one per N and
        // thread (deterministic: the same computation, done once).
        thread_local! {
            static BASES: std::cell::RefCell<Vec<(usize, std::rc::Rc<ModalBasis>)>> = const { std::cell::RefCell::new(Vec::new()) };
        }
        let n = params.inflow_states;
        let basis = match BASES.with(|b| b.borrow().iter().find(|(k, _)| *k == n).map(|(_, basis)| basis.clone())) {
            Some(basis) => basis,
            None => {
                let basis = std::rc::Rc::new(ModalBasis::new(&PetersInflow::new(n)?)?);
                BASES.with(|b| b.borrow_mut().push((n, basis.clone())));
                basis
            }
        };
        let block = basis.block_matrix();
        Ok(Self::assemble(params, v, &basis.lambda0_weight, &basis.input, |i, k| block[(i, k)]))
    }

    /// The assembly both realisations share: λ̄₀ = `weights`·z and
    /// z′ = `input`·q − V·`block`·z, with q = h̄″ + Vθ′ + (½ − a)θ″.
    fn assemble(params: &SectionParams, v: f64, weights: &[f64], input: &[f64], block: impl Fn(usize, usize) -> f64) -> Self {
        let n = params.inflow_states;
        let size = n + STRUCTURAL_STATES;
        let rows = StructuralRows::new(params, v);
        let half_minus_a = 0.5 - params.a;
        let mut a0 = DMatrix::<f64>::zeros(size, size);
        a0[(0, 2)] = 1.0;
        a0[(1, 3)] = 1.0;
        for r in 0..2 {
            for c in 0..4 {
                a0[(2 + r, c)] = rows.state[r][c];
            }
            for k in 0..n {
                a0[(2 + r, 4 + k)] = rows.lambda0[r] * weights[k];
            }
        }
        let mut q_row = DVector::<f64>::zeros(size);
        for c in 0..size {
            q_row[c] = a0[(2, c)] + half_minus_a * a0[(3, c)];
        }
        q_row[3] += v;
        for i in 0..n {
            for c in 0..size {
                a0[(4 + i, c)] = input[i] * q_row[c];
            }
            for k in 0..n {
                a0[(4 + i, 4 + k)] -= v * block(i, k);
            }
        }
        let mut ell = DVector::<f64>::zeros(size);
        ell[2] = rows.spring[0];
        ell[3] = rows.spring[1];
        let q_spring = rows.spring[0] + half_minus_a * rows.spring[1];
        for i in 0..n {
            ell[4 + i] = input[i] * q_spring;
        }
        Self { a0, ell }
    }

    /// The Jacobian A₀ + s·ℓ e_θᵀ of the system linearised with spring slope `s`.
    pub fn jacobian(&self, slope: f64) -> DMatrix<f64> {
        let mut j = self.a0.clone();
        for r in 0..j.nrows() {
            j[(r, 1)] += slope * self.ell[r];
        }
        j
    }
}

/// A state of the fast model: [h̄, θ, h̄′, θ′, z₁ … z_N] (z modal inflow).
pub type State<const S: usize> = SVector<f64, S>;

/// One section in the fast realisation, at one flight condition, with its
/// stiffness law, the branch in force and the commanded deflection θ_c.
/// Changing airspeed, density or command is allocation-free.
#[derive(Debug, Clone)]
pub struct Section<const S: usize> {
    params: SectionParams,
    basis: Arc<ModalBasis>,
    reduced_velocity: f64,
    rows: StructuralRows,
    half_minus_a: f64,
    // q = h̄″ + Vθ′ + (½ − a)θ″ as its own row ([h̄, θ, h̄′, θ′], λ̄₀, spring),
    // so the inflow forcing need not wait for the two accelerations.
    q_state: [f64; 4],
    q_lambda0: f64,
    q_spring: f64,
    // Modal inflow coefficients (entries 4.. used), already times −V.
    mode_diag: SVector<f64, S>,
    mode_upper: SVector<f64, S>,
    mode_lower: SVector<f64, S>,
    mode_input: SVector<f64, S>,
    lambda0_weight: SVector<f64, S>,
    // d/dτ λ̄₀ = wᵀz′ = `lambda0_rate_state`·z + `lambda0_rate_q`·q (wᵀ(−VΛ) and wᵀg).
    lambda0_rate_state: SVector<f64, S>,
    lambda0_rate_q: f64,
    stiffness: Stiffness,
    branch: Branch,
    commanded_rad: f64,
    // The gust (model::gust): w̄ in force over the current step, its input
    // column B_g, G = wᵀg (λ̄₀ = wᵀẑ − G w̄) and wᵀ of B_g (its share of dλ̄₀/dτ).
    gust: f64,
    gust_column: SVector<f64, S>,
    gust_lambda0: f64,
    gust_lambda0_rate: f64,
}

impl<const S: usize> Section<S> {
    /// Builds the section; `S` must equal `params.inflow_states + 4`.
    pub fn new(params: &SectionParams, stiffness: Stiffness, reduced_velocity: f64) -> Result<Self> {
        params.validate()?;
        if S != params.inflow_states + STRUCTURAL_STATES {
            return Err(Error::Numerical {
                what: format!("state size {S} does not match N = {} inflow states", params.inflow_states),
            });
        }
        let inflow = PetersInflow::new(params.inflow_states)?;
        let basis = Arc::new(ModalBasis::new(&inflow)?);
        Ok(Self::with_basis(params, basis, stiffness, reduced_velocity))
    }

    /// Builds the section from an already decomposed basis (cheap; sweeps and
    /// fleets share one basis per N).
    pub fn with_basis(params: &SectionParams, basis: Arc<ModalBasis>, stiffness: Stiffness, reduced_velocity: f64) -> Self {
        let mut section = Self {
            params: *params,
            basis,
            reduced_velocity: 0.0,
            rows: StructuralRows::new(params, 0.0),
            half_minus_a: 0.5 - params.a,
            q_state: [0.0; 4],
            q_lambda0: 0.0,
            q_spring: 0.0,
            mode_diag: SVector::zeros(),
            mode_upper: SVector::zeros(),
            mode_lower: SVector::zeros(),
            mode_input: SVector::zeros(),
            lambda0_weight: SVector::zeros(),
            lambda0_rate_state: SVector::zeros(),
            lambda0_rate_q: 0.0,
            stiffness,
            branch: Branch::default(),
            commanded_rad: 0.0,
            gust: 0.0,
            gust_column: SVector::zeros(),
            gust_lambda0: 0.0,
            gust_lambda0_rate: 0.0,
        };
        for j in 0..(S - STRUCTURAL_STATES) {
            section.mode_input[4 + j] = section.basis.input[j];
            section.lambda0_weight[4 + j] = section.basis.lambda0_weight[j];
        }
        section.set_flight_condition(reduced_velocity, params.mu);
        section
    }

    /// Sets V and μ (μ follows density: docs/model.md §6). Allocation-free.
    pub fn set_flight_condition(&mut self, reduced_velocity: f64, mu: f64) {
        self.reduced_velocity = reduced_velocity;
        self.params.mu = mu;
        self.rows = StructuralRows::new(&self.params, reduced_velocity);
        let (r, hma) = (&self.rows, self.half_minus_a);
        for c in 0..4 {
            self.q_state[c] = r.state[0][c] + hma * r.state[1][c];
        }
        self.q_state[3] += reduced_velocity;
        self.q_lambda0 = r.lambda0[0] + hma * r.lambda0[1];
        self.q_spring = r.spring[0] + hma * r.spring[1];
        let n = S - STRUCTURAL_STATES;
        for j in 0..n {
            self.mode_diag[4 + j] = -reduced_velocity * self.basis.diag[j];
            self.mode_upper[4 + j] = -reduced_velocity * self.basis.upper[j];
            self.mode_lower[4 + j] = -reduced_velocity * self.basis.lower[j];
        }
        // Column k of wᵀ(−VΛ): Λ has entries at (k,k), (k−1,k) = upper[k−1], (k+1,k) = lower[k+1].
        let w = &self.basis.lambda0_weight;
        let mut rate_q = 0.0;
        for k in 0..n {
            let mut column = w[k] * self.basis.diag[k];
            if k > 0 {
                column += w[k - 1] * self.basis.upper[k - 1];
            }
            if k + 1 < n {
                column += w[k + 1] * self.basis.lower[k + 1];
            }
            self.lambda0_rate_state[4 + k] = -reduced_velocity * column;
            rate_q += w[k] * self.basis.input[k];
        }
        self.lambda0_rate_q = rate_q;
        self.gust_lambda0 = gust_column(&self.rows, self.q_lambda0, &self.basis, reduced_velocity, self.gust_column.as_mut_slice());
        self.gust_lambda0_rate = inflow_dot(&self.lambda0_weight, &self.gust_column);
    }

    /// Sets the gust w̄ = w_g/(bω_θ) in force (held over the coming step;
    /// positive in the sense of h). The inflow state is ẑ = z + g w̄, so a
    /// jump of w̄ leaves the state as it is (model::gust).
    #[inline]
    pub fn set_gust(&mut self, gust: f64) {
        self.gust = gust;
    }

    /// The gust w̄ in force.
    pub fn gust(&self) -> f64 {
        self.gust
    }

    /// The gust's input column B_g (x′ = A₀x + ℓM + B_g w̄).
    pub fn gust_column(&self) -> &SVector<f64, S> {
        &self.gust_column
    }

    /// λ̄₀ as the aerodynamics define it (wᵀẑ − G w̄): the induced flow a
    /// state reports. Equal to [`Self::induced_flow`] without a gust.
    #[inline]
    pub fn physical_induced_flow(&self, x: &State<S>) -> f64 {
        let tracked = self.induced_flow(x);
        if self.gust == 0.0 {
            tracked
        } else {
            tracked - self.gust_lambda0 * self.gust
        }
    }

    /// Sets the commanded deflection θ_c; the branch is re-chosen for `x`.
    pub fn set_command(&mut self, commanded_rad: f64, x: &State<S>) {
        self.commanded_rad = commanded_rad;
        self.reset_branch(x);
    }

    /// Replaces the stiffness law (a run-time change); the branch is
    /// re-chosen for `x`.
    pub fn set_stiffness(&mut self, stiffness: Stiffness, x: &State<S>) {
        self.stiffness = stiffness;
        self.reset_branch(x);
    }

    /// Chooses the stiffness branch from the state alone (start of a run, or
    /// after an input jump).
    pub fn reset_branch(&mut self, x: &State<S>) {
        self.branch = self.stiffness.branch_at(x[1] - self.commanded_rad, x[3], self.branch);
    }

    /// The section constants (μ as currently set).
    pub fn params(&self) -> &SectionParams {
        &self.params
    }
    /// The modal basis (for coordinate conversions).
    pub fn basis(&self) -> &Arc<ModalBasis> {
        &self.basis
    }
    /// The reduced velocity V in force.
    pub fn reduced_velocity(&self) -> f64 {
        self.reduced_velocity
    }
    /// The compiled stiffness law.
    pub fn stiffness(&self) -> &Stiffness {
        &self.stiffness
    }
    /// The branch of the stiffness law in force.
    pub fn branch(&self) -> Branch {
        self.branch
    }
    /// The commanded deflection θ_c.
    pub fn commanded_rad(&self) -> f64 {
        self.commanded_rad
    }

    /// λ̄₀, the non-dimensional induced flow (λ₀ / (b ω_θ)).
    ///
    /// Three interleaved partial sums: a single running sum is a chain of
    /// dependent adds that costs more than the multiplies (latency, not
    /// throughput, bounds this function).
    #[inline(always)]
    pub fn induced_flow(&self, x: &State<S>) -> f64 {
        inflow_dot(&self.lambda0_weight, x)
    }

    /// The spring moment M(θ − θ_c) on the current branch.
    #[inline(always)]
    pub fn spring_moment(&self, x: &State<S>) -> f64 {
        self.stiffness.moment_on(x[1] - self.commanded_rad, self.branch)
    }

    /// x′ = f(x) on the current branch. About 3N + 16 multiply-adds.
    /// Always inlined: the RK stages then keep the state in registers.
    #[inline(always)]
    pub fn derivative(&self, x: &State<S>, dx: &mut State<S>) {
        self.derivative_given_induced_flow(x, self.induced_flow(x), dx);
    }

    /// x′ given λ̄₀ = [`Self::induced_flow`]`(x)` computed by the caller;
    /// returns dλ̄₀/dτ (see `OdeSystem::tracked` for why).
    #[inline(always)]
    pub fn derivative_given_induced_flow(&self, x: &State<S>, lambda0: f64, dx: &mut State<S>) -> f64 {
        self.derivative_given_moment(x, lambda0, self.spring_moment(x), dx)
    }

    /// x′ = A₀x + ℓ·m with the spring moment `m` given rather than taken
    /// from the law: the affine part of the model, which integrators that
    /// treat the linear part as a matrix probe column by column. Returns
    /// dλ̄₀/dτ like [`Self::derivative_given_induced_flow`].
    #[inline(always)]
    pub fn derivative_given_moment(&self, x: &State<S>, lambda0: f64, m: f64, dx: &mut State<S>) -> f64 {
        self.derivative_affine(x, lambda0, m, self.gust, dx)
    }

    /// x′ = A₀x + ℓ·m + B_g·w̄ with the moment and the gust given (the
    /// semi-linear RK4 probes each column with unit inputs). With w̄ = 0 the
    /// gust terms are skipped, so the result is bit for bit the gust-free one.
    #[inline(always)]
    pub fn derivative_affine(&self, x: &State<S>, lambda0: f64, m: f64, gust: f64, dx: &mut State<S>) -> f64 {
        let rate_base = inflow_dot(&self.lambda0_rate_state, x);
        let r = &self.rows;
        // Fused multiply-adds ordered so that the values that arrive last
        // (λ̄₀ and M, which depend on the previous RK stage through long
        // chains) enter in the final two FMAs: this function is bound by
        // latency, since each stage waits for the one before.
        let h_base = r.state[0][0].mul_add(x[0], r.state[0][1] * x[1]) + r.state[0][2].mul_add(x[2], r.state[0][3] * x[3]);
        let theta_base = r.state[1][0].mul_add(x[0], r.state[1][1] * x[1]) + r.state[1][2].mul_add(x[2], r.state[1][3] * x[3]);
        let qs = &self.q_state;
        let q_base = qs[0].mul_add(x[0], qs[1] * x[1]) + qs[2].mul_add(x[2], qs[3] * x[3]);
        let h_acc = r.spring[0].mul_add(m, r.lambda0[0].mul_add(lambda0, h_base));
        let theta_acc = r.spring[1].mul_add(m, r.lambda0[1].mul_add(lambda0, theta_base));
        let q = self.q_spring.mul_add(m, self.q_lambda0.mul_add(lambda0, q_base));
        dx[0] = x[2];
        dx[1] = x[3];
        dx[2] = h_acc;
        dx[3] = theta_acc;
        // Block-diagonal modal inflow: each row couples to at most one
        // neighbour (the other half of a complex pair); the first and last
        // rows have no neighbour on their outer side, so their coefficient there is zero.
        let first = STRUCTURAL_STATES;
        let upper_first = self.mode_upper[first] * x[(first + 1).min(S - 1)];
        dx[first] = self.mode_input[first].mul_add(q, self.mode_diag[first].mul_add(x[first], upper_first));
        for j in (first + 1)..(S - 1) {
            let coupled = self.mode_upper[j].mul_add(x[j + 1], self.mode_lower[j] * x[j - 1]);
            dx[j] = self.mode_input[j].mul_add(q, self.mode_diag[j].mul_add(x[j], coupled));
        }
        if S - 1 > first {
            let lower_last = self.mode_lower[S - 1] * x[S - 2];
            dx[S - 1] = self.mode_input[S - 1].mul_add(q, self.mode_diag[S - 1].mul_add(x[S - 1], lower_last));
        }
        let rate = self.lambda0_rate_q.mul_add(q, rate_base);
        if gust == 0.0 {
            return rate;
        }
        for i in 2..S {
            dx[i] = self.gust_column[i].mul_add(gust, dx[i]);
        }
        self.gust_lambda0_rate.mul_add(gust, rate)
    }

    /// Guard values of the stiffness law at `x` (all ≥ 0 while the branch holds).
    #[inline]
    pub fn guards(&self, x: &State<S>) -> [f64; GUARD_COUNT] {
        self.stiffness.guards(x[1] - self.commanded_rad, x[3], self.branch)
    }

    /// Moves to the branch beyond guard `guard`, crossed at state `x`.
    pub fn cross(&mut self, guard: usize, x: &State<S>) {
        self.branch = self.stiffness.cross(self.branch, guard, x[1] - self.commanded_rad);
    }

    /// The fast state for thesis coordinates [h̄, θ, h̄′, θ′, λ̄…].
    pub fn state_from_thesis(&self, thesis: &[f64]) -> State<S> {
        let mut x = State::<S>::zeros();
        for i in 0..STRUCTURAL_STATES.min(thesis.len()) {
            x[i] = thesis[i];
        }
        let n = S - STRUCTURAL_STATES;
        if thesis.len() == S {
            let lambda = DVector::from_fn(n, |i, _| thesis[STRUCTURAL_STATES + i]);
            let z = &self.basis.from_thesis * lambda;
            for i in 0..n {
                x[STRUCTURAL_STATES + i] = z[i];
            }
        }
        x
    }

    /// Thesis coordinates [h̄, θ, h̄′, θ′, λ̄…] of a fast state.
    pub fn state_to_thesis(&self, x: &State<S>) -> Vec<f64> {
        let n = S - STRUCTURAL_STATES;
        let z = DVector::from_fn(n, |i, _| x[STRUCTURAL_STATES + i]);
        let lambda = &self.basis.to_thesis * z;
        (0..STRUCTURAL_STATES).map(|i| x[i]).chain(lambda.iter().copied()).collect()
    }

    /// The thesis' initial condition: rest but for the pitch.
    pub fn initial_state(&self, theta0_rad: f64) -> State<S> {
        let mut x = State::<S>::zeros();
        x[1] = theta0_rad;
        x
    }
}

/// Writes B_g (the gust's input column, `crate::model::gust`) in the section's coordinates [h̄, θ, h̄′, θ′, ẑ…] into `out`
/// (N + 4 long) and returns G = wᵀg. Allocation-free.
///
/// `rows` are the structural rows at V; `q_lambda0` is the weight of λ̄₀ in
/// q = h̄″ + Vθ′ + (½ − a)θ″ (rows.lambda0[0] + (½ − a)·rows.lambda0[1]).
pub(crate) fn gust_column(rows: &StructuralRows, q_lambda0: f64, basis: &ModalBasis, reduced_velocity: f64, out: &mut [f64]) -> f64 {
    let n = basis.states;
    let g = &basis.input;
    let w = &basis.lambda0_weight;
    let mut big_g = 0.0;
    for k in 0..n {
        big_g += w[k] * g[k];
    }
    // What the lift sees of the gust: λ̄₀ + w̄ = wᵀẑ + (1 − G) w̄.
    let effective = 1.0 - big_g;
    out.fill(0.0);
    out[2] = rows.lambda0[0] * effective;
    out[3] = rows.lambda0[1] * effective;
    let q = q_lambda0 * effective;
    for j in 0..n {
        // (Λg)_j: Λ has (j,j) = diag, (j,j+1) = upper, (j,j−1) = lower.
        let mut lambda_g = basis.diag[j] * g[j];
        if j + 1 < n {
            lambda_g += basis.upper[j] * g[j + 1];
        }
        if j > 0 {
            lambda_g += basis.lower[j] * g[j - 1];
        }
        out[STRUCTURAL_STATES + j] = g[j] * q + reduced_velocity * lambda_g;
    }
    big_g
}

/// wᵀx over the inflow entries (4..S) in three interleaved partial sums: a
/// single running sum is a chain of dependent adds that costs more than the
/// multiplies (latency, not throughput, bounds the right-hand side).
#[inline(always)]
fn inflow_dot<const S: usize>(w: &State<S>, x: &State<S>) -> f64 {
    let mut partial = [0.0; 3];
    let mut j = STRUCTURAL_STATES;
    while j + 3 <= S {
        partial[0] = w[j].mul_add(x[j], partial[0]);
        partial[1] = w[j + 1].mul_add(x[j + 1], partial[1]);
        partial[2] = w[j + 2].mul_add(x[j + 2], partial[2]);
        j += 3;
    }
    while j < S {
        partial[0] = w[j].mul_add(x[j], partial[0]);
        j += 1;
    }
    (partial[0] + partial[1]) + partial[2]
}

/// Calls a function generic over the state size `S` with `S = N + 4` chosen
/// at run time from N (1 ≤ N ≤ 16): `dispatch_state_size!(n, my_fn(args…))`
/// expands to a match calling `my_fn::<S>(args…)`. Unsupported N evaluate
/// the `else` expression.
#[macro_export]
macro_rules! dispatch_state_size {
    ($n:expr, $f:ident ( $($arg:expr),* $(,)? ), else $fallback:expr) => {
        match $n {
            1 => $f::<5>($($arg),*), 2 => $f::<6>($($arg),*), 3 => $f::<7>($($arg),*),
            4 => $f::<8>($($arg),*), 5 => $f::<9>($($arg),*), 6 => $f::<10>($($arg),*),
            7 => $f::<11>($($arg),*), 8 => $f::<12>($($arg),*), 9 => $f::<13>($($arg),*),
            10 => $f::<14>($($arg),*), 11 => $f::<15>($($arg),*), 12 => $f::<16>($($arg),*),
            13 => $f::<17>($($arg),*), 14 => $f::<18>($($arg),*), 15 => $f::<19>($($arg),*),
            16 => $f::<20>($($arg),*),
            _ => $fallback,
        }
    };
}
