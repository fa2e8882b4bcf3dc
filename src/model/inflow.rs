//! Peters finite-state induced flow (thesis eq. 3.31–3.35, docs/model.md §2), and a
//! block-modal realisation of it that the fast right-hand side uses.
//!
//! Why a second realisation: in the λ states of the thesis, λ₀ = ½ Σ bₙ λₙ is a
//! sum of terms up to 8.4·10⁴ in size with alternating signs (N = 9), which
//! costs digits, and `[A]⁻¹` is a dense N×N matrix, which costs time. In the
//! eigenvector basis of `[A]⁻¹` (real 2×2 blocks for its complex pairs, each
//! mode scaled to unit input gain) the inflow dynamics are block diagonal and
//! λ₀ is a short sum of terms of order one. It is the similarity transform
//! docs/model.md §2 allows; `tests` check that it has the same eigenvalues.

use nalgebra::{Complex, DMatrix, DVector};

use crate::error::{Error, Result};
use crate::model::params::MAX_INFLOW_STATES;

/// The matrices of Peters' model for N states, exactly as the thesis writes them.
#[derive(Debug, Clone)]
pub struct PetersInflow {
    /// Number of states N.
    pub states: usize,
    /// {b}: λ₀ = ½ Σ bₙ λₙ.
    pub b: DVector<f64>,
    /// {c}: cₙ = 2/n.
    pub c: DVector<f64>,
    /// {d}: d₁ = ½, else 0.
    pub d: DVector<f64>,
    /// [D]: ±1/(2n) next to the diagonal.
    pub d_matrix: DMatrix<f64>,
    /// [A] = [D] + {d}{b}ᵀ + {c}{d}ᵀ + ½{c}{b}ᵀ.
    pub a_matrix: DMatrix<f64>,
}

fn factorial(n: usize) -> f64 {
    (1..=n).map(|k| k as f64).product()
}

impl PetersInflow {
    /// Builds the matrices for N states, 1 ≤ N ≤ 16.
    pub fn new(states: usize) -> Result<Self> {
        if !(1..=MAX_INFLOW_STATES).contains(&states) {
            return Err(Error::UnsupportedInflowStates { requested: states, max: MAX_INFLOW_STATES });
        }
        let n_total = states;
        let b = DVector::from_fn(n_total, |i, _| {
            let n = i + 1;
            let sign = if (n - 1) % 2 == 0 { 1.0 } else { -1.0 };
            if n < n_total {
                sign * factorial(n_total + n - 1) / (factorial(n_total - n - 1) * factorial(n).powi(2))
            } else {
                sign
            }
        });
        let c = DVector::from_fn(n_total, |i, _| 2.0 / (i + 1) as f64);
        let d = DVector::from_fn(n_total, |i, _| if i == 0 { 0.5 } else { 0.0 });
        let d_matrix = DMatrix::from_fn(n_total, n_total, |i, j| {
            let n = (i + 1) as f64;
            if i == j + 1 {
                1.0 / (2.0 * n)
            } else if j == i + 1 {
                -1.0 / (2.0 * n)
            } else {
                0.0
            }
        });
        let a_matrix = &d_matrix + &d * b.transpose() + &c * d.transpose() + 0.5 * &c * b.transpose();
        Ok(Self { states, b, c, d, d_matrix, a_matrix })
    }

    /// [A]⁻¹.
    pub fn a_inverse(&self) -> Result<DMatrix<f64>> {
        self.a_matrix
            .clone()
            .try_inverse()
            .ok_or_else(|| Error::Numerical { what: format!("Peters [A] is singular for N = {}", self.states) })
    }

    /// Theodorsen-like lift deficiency of the finite-state model at reduced
    /// frequency k = ωb/U: for harmonic motion the effective downwash is
    /// C(k)·w with C(k) = 1 − (ik/2) bᵀ (ik[A] + I)⁻¹ c.
    pub fn lift_deficiency(&self, k: f64) -> Complex<f64> {
        let n = self.states;
        let ik = Complex::new(0.0, k);
        let m = DMatrix::from_fn(n, n, |i, j| {
            ik * self.a_matrix[(i, j)] + if i == j { Complex::new(1.0, 0.0) } else { Complex::new(0.0, 0.0) }
        });
        let rhs = DVector::from_fn(n, |i, _| Complex::new(self.c[i], 0.0));
        let Some(sol) = m.lu().solve(&rhs) else {
            return Complex::new(f64::NAN, f64::NAN);
        };
        let bt_sol: Complex<f64> = (0..n).map(|i| sol[i] * self.b[i]).sum();
        Complex::new(1.0, 0.0) - ik * 0.5 * bt_sol
    }
}

/// The block-modal realisation: λ̄ = R z, and
/// z′ = −V Λ z + g q,  λ̄₀ = wᵀ z,
/// with Λ = R⁻¹[A]⁻¹R block diagonal (1×1 for real eigenvalues, 2×2
/// `[[α, β], [−β, α]]` for a pair α ± iβ), g = R⁻¹[A]⁻¹{c}, w = ½ Rᵀ{b}, and
/// q = h̄″ + Vθ′ + (½ − a)θ″ the forcing of the inflow equations.
#[derive(Debug, Clone)]
pub struct ModalBasis {
    /// Number of inflow states N.
    pub states: usize,
    /// Λ's diagonal (α or the real eigenvalue).
    pub diag: Vec<f64>,
    /// Λ[j][j+1] (β on the first row of a pair, else 0).
    pub upper: Vec<f64>,
    /// Λ[j][j−1] (−β on the second row of a pair, else 0).
    pub lower: Vec<f64>,
    /// Input gains g.
    pub input: Vec<f64>,
    /// λ̄₀ weights w.
    pub lambda0_weight: Vec<f64>,
    /// R: modal to thesis coordinates.
    pub to_thesis: DMatrix<f64>,
    /// R⁻¹: thesis to modal coordinates.
    pub from_thesis: DMatrix<f64>,
}

impl ModalBasis {
    /// Decomposes [A]⁻¹ for N states. Deterministic: eigenvalues are sorted
    /// by real then imaginary part, so the same N always gives the same basis.
    pub fn new(inflow: &PetersInflow) -> Result<Self> {
        let n = inflow.states;
        let a_inv = inflow.a_inverse()?;
        let mut eigenvalues: Vec<Complex<f64>> = a_inv.clone().complex_eigenvalues().iter().copied().collect();
        eigenvalues.sort_by(|p, q| p.re.total_cmp(&q.re).then(p.im.total_cmp(&q.im)));
        let scale = eigenvalues.iter().map(|z| z.norm()).fold(0.0, f64::max).max(1.0);
        let is_real = |z: &Complex<f64>| z.im.abs() <= 1e-12 * scale;

        let mut r = DMatrix::<f64>::zeros(n, n);
        let mut diag = vec![0.0; n];
        let mut upper = vec![0.0; n];
        let mut lower = vec![0.0; n];
        let mut col = 0;
        let mut i = 0;
        while i < n {
            let lambda = eigenvalues[i];
            if is_real(&lambda) {
                let v = null_vector(&a_inv, Complex::new(lambda.re, 0.0))?;
                // Choose the sign of the real vector by its largest entry, for determinism.
                let (mut best, mut sign) = (0.0, 1.0);
                for k in 0..n {
                    if v[k].norm() > best {
                        best = v[k].norm();
                        sign = if v[k].re >= 0.0 { 1.0 } else { -1.0 };
                    }
                }
                for k in 0..n {
                    r[(k, col)] = sign * v[k].re;
                }
                diag[col] = lambda.re;
                col += 1;
                i += 1;
            } else {
                // A conjugate pair occupies i and i+1 (sorted by imaginary part
                // within equal real part: −β first). Use the +β member.
                let beta = lambda.im.abs();
                let alpha = lambda.re;
                let v = null_vector(&a_inv, Complex::new(alpha, beta))?;
                for k in 0..n {
                    r[(k, col)] = v[k].re;
                    r[(k, col + 1)] = v[k].im;
                }
                diag[col] = alpha;
                diag[col + 1] = alpha;
                upper[col] = beta;
                lower[col + 1] = -beta;
                col += 2;
                i += 2;
            }
        }
        if col != n {
            return Err(Error::Numerical { what: "unpaired complex eigenvalue of Peters [A]^-1".into() });
        }
        // Scale every mode (both columns of a pair together) to unit input gain.
        let r_inv = r
            .clone()
            .try_inverse()
            .ok_or_else(|| Error::Numerical { what: "eigenvector matrix of [A]^-1 is singular".into() })?;
        let g = &r_inv * &a_inv * &inflow.c;
        let mut j = 0;
        while j < n {
            let pair = upper[j] != 0.0;
            let gain = if pair { g[j].hypot(g[j + 1]) } else { g[j].abs() };
            if gain > 0.0 {
                for k in 0..n {
                    r[(k, j)] *= gain;
                    if pair {
                        r[(k, j + 1)] *= gain;
                    }
                }
            }
            j += if pair { 2 } else { 1 };
        }
        let r_inv = r
            .clone()
            .try_inverse()
            .ok_or_else(|| Error::Numerical { what: "scaled eigenvector matrix is singular".into() })?;
        let input = (&r_inv * &a_inv * &inflow.c).iter().copied().collect();
        let lambda0_weight = (0.5 * r.transpose() * &inflow.b).iter().copied().collect();
        Ok(Self { states: n, diag, upper, lower, input, lambda0_weight, to_thesis: r, from_thesis: r_inv })
    }

    /// Λ as a dense matrix (for checks).
    pub fn block_matrix(&self) -> DMatrix<f64> {
        let n = self.states;
        DMatrix::from_fn(n, n, |i, j| {
            if i == j {
                self.diag[i]
            } else if j == i + 1 {
                self.upper[i]
            } else if i == j + 1 {
                self.lower[i]
            } else {
                0.0
            }
        })
    }
}

/// A unit vector spanning the null space of (M − λI): the right singular
/// vector of its smallest singular value (nalgebra has no general
/// eigenvector routine; an SVD is the robust way to get one).
fn null_vector(m: &DMatrix<f64>, lambda: Complex<f64>) -> Result<DVector<Complex<f64>>> {
    let n = m.nrows();
    let shifted = DMatrix::from_fn(n, n, |i, j| {
        Complex::new(m[(i, j)], 0.0) - if i == j { lambda } else { Complex::new(0.0, 0.0) }
    });
    let svd = shifted.svd(false, true);
    let v_t = svd
        .v_t
        .ok_or_else(|| Error::Numerical { what: "SVD returned no right singular vectors".into() })?;
    let (smallest, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|p, q| p.1.total_cmp(q.1))
        .ok_or_else(|| Error::Numerical { what: "empty SVD".into() })?;
    let mut v = DVector::from_fn(n, |k, _| v_t[(smallest, k)].conj());
    // Fix the arbitrary complex phase: make the largest entry real and positive.
    let (mut big, mut phase) = (0.0, Complex::new(1.0, 0.0));
    for k in 0..n {
        if v[k].norm() > big {
            big = v[k].norm();
            phase = v[k].conj() / v[k].norm();
        }
    }
    v *= phase;
    Ok(v)
}
