//! A vertical gust through the section (docs/model.md §9). Pure algebra of
//! the state space; the gust itself comes from outside (turbulence,
//! `crate::excitation::turbulence`, or a measured input).
//!
//! A gust w_g, positive in the sense of h (down), non-dimensional
//! w̄ = w_g/(bω_θ), is a downwash: the circulatory lift's bracket
//! h̄′ + Vθ + (½ − a)θ′ − λ̄₀ gains −w̄, and the apparent-mass terms do not
//! see it. Peters' inflow is driven by the rate of the same downwash:
//! z′ = −VΛz + g(q − w̄′) in the block-modal coordinates. Rather than carry
//! w̄′ (a held gust has none but at its jumps), the section's inflow state
//! is ẑ = z + g w̄, which removes it:
//!
//! ```text
//! ẑ′ = −VΛẑ + g q + VΛg w̄,        λ̄₀ = wᵀẑ − G w̄,   G = wᵀg (= ½ at N → ∞: Wagner's φ(0))
//! ```
//!
//! so the whole system is x′ = A₀x + ℓM + B_g w̄. The lift sees λ̄₀ + w̄ =
//! wᵀẑ + (1 − G)w̄: a sharp-edged gust lifts at once with its apparent
//! half (Küssner's ψ(0) = ½ of the finite-state model), then through the
//! inflow. Pitch and plunge are untouched by the change of variable; with
//! w̄ = 0, ẑ = z and every right-hand side is bit for bit the gust-free one.

use crate::model::inflow::ModalBasis;
use crate::model::system::{gust_column, StructuralRows, STRUCTURAL_STATES};

/// B_g of the linear model in the coordinates of
/// [`crate::model::LinearModel::modal`] (the same basis), for
/// eigen-analyses and frequency responses. Allocates.
pub fn modal_gust_input(params: &crate::model::SectionParams, reduced_velocity: f64) -> crate::error::Result<nalgebra::DVector<f64>> {
    params.validate()?;
    let basis = ModalBasis::new(&crate::model::PetersInflow::new(params.inflow_states)?)?;
    let rows = StructuralRows::new(params, reduced_velocity);
    let q_lambda0 = rows.lambda0[0] + (0.5 - params.a) * rows.lambda0[1];
    let mut column = nalgebra::DVector::<f64>::zeros(params.inflow_states + STRUCTURAL_STATES);
    gust_column(&rows, q_lambda0, &basis, reduced_velocity, column.as_mut_slice());
    Ok(column)
}

/// The frequency response of the linear section (spring slope `slope`) to
/// the gust: (pitch per unit w̄, plunge h̄ per unit w̄) at reduced frequency
/// `omega` (per unit τ), H(iω) = eᵀ(iωI − J)⁻¹B_g. Allocates.
pub fn gust_frequency_response(params: &crate::model::SectionParams, reduced_velocity: f64, slope: f64, omega: f64) -> crate::error::Result<(nalgebra::Complex<f64>, nalgebra::Complex<f64>)> {
    use nalgebra::{Complex, DMatrix, DVector};
    let j = crate::model::LinearModel::modal(params, reduced_velocity)?.jacobian(slope);
    let b = modal_gust_input(params, reduced_velocity)?;
    let n = j.nrows();
    let m = DMatrix::from_fn(n, n, |r, c| if r == c { Complex::new(0.0, omega) } else { Complex::new(0.0, 0.0) } - Complex::new(j[(r, c)], 0.0));
    let rhs = DVector::from_fn(n, |r, _| Complex::new(b[r], 0.0));
    let x = m.lu().solve(&rhs).ok_or_else(|| crate::error::Error::Numerical { what: format!("the gust response is singular at ω = {omega}") })?;
    Ok((x[1], x[0]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{LinearModel, SectionParams, Section, StiffnessLaw};
    use nalgebra::{Complex, DMatrix, DVector};

    /// The change of variable leaves pitch alone: the transformed form's
    /// transfer function to θ equals the untransformed C(sI − A)⁻¹(b₁ + s b₂),
    /// where b₁ feeds λ̄₀ + w̄ to the lift and b₂ = −g is the w̄′ forcing.
    #[test]
    fn the_transformed_gust_input_has_the_untransformed_transfer_function() {
        let params = SectionParams::default();
        for v in [0.8, 2.0, 2.6] {
            let model = LinearModel::modal(&params, v).unwrap();
            let a = model.jacobian(1.0);
            let n = a.nrows();
            let basis = ModalBasis::new(&crate::model::PetersInflow::new(9).unwrap()).unwrap();
            let rows = StructuralRows::new(&params, v);
            let q_lambda0 = rows.lambda0[0] + (0.5 - params.a) * rows.lambda0[1];
            let mut b1 = DVector::<f64>::zeros(n);
            b1[2] = rows.lambda0[0];
            b1[3] = rows.lambda0[1];
            let mut b2 = DVector::<f64>::zeros(n);
            for j in 0..9 {
                b1[4 + j] = basis.input[j] * q_lambda0;
                b2[4 + j] = -basis.input[j];
            }
            let bg = modal_gust_input(&params, v).unwrap();
            for s in [Complex::new(0.0, 0.3), Complex::new(0.05, 1.2), Complex::new(-0.2, 4.0), Complex::new(0.0, 0.0)] {
                let m = DMatrix::from_fn(n, n, |r, c| if r == c { s } else { Complex::new(0.0, 0.0) } - Complex::new(a[(r, c)], 0.0));
                let lu = m.lu();
                let t = lu.solve(&DVector::from_fn(n, |r, _| Complex::new(bg[r], 0.0))).unwrap();
                let u = lu.solve(&DVector::from_fn(n, |r, _| Complex::new(b1[r], 0.0) + s * b2[r])).unwrap();
                for out in [0, 1] {
                    let err = (t[out] - u[out]).norm() / u[out].norm().max(1e-12);
                    assert!(err < 1e-9, "V = {v}, s = {s}, output {out}: {} against {}", t[out], u[out]);
                }
            }
        }
    }

    /// A steady gust's static answer (docs/model.md §9):
    /// θ = −(w̄/V)·q/(1 − q), q = (V/V_d)², V_d = √(μ r² / (1 + 2a)).
    #[test]
    fn a_steady_gust_gives_the_static_aeroelastic_answer() {
        let params = SectionParams::default();
        let v_d = (params.mu * params.r2() / (1.0 + 2.0 * params.a)).sqrt();
        for v in [1.0, 2.0, 3.5] {
            let (theta, _) = gust_frequency_response(&params, v, 1.0, 0.0).unwrap();
            let q = (v / v_d).powi(2);
            let expected = -(1.0 / v) * q / (1.0 - q);
            assert!((theta.re - expected).abs() < 1e-9 * expected.abs(), "V = {v}: {} against {expected}", theta.re);
        }
    }

    /// The section's right-hand side with the gust is A₀x + ℓM + B_g w̄, and
    /// with w̄ = 0 it is bit for bit the gust-free one.
    #[test]
    fn the_section_adds_the_gust_column_and_nothing_without_a_gust() {
        let params = SectionParams::default();
        let law = StiffnessLaw::FreePlay { delta_deg: 0.3 }.compile().unwrap();
        let mut s = Section::<13>::new(&params, law, 1.7).unwrap();
        let mut x = s.initial_state(0.02);
        for (i, xi) in x.iter_mut().enumerate() {
            *xi += 1e-3 * (i as f64).cos();
        }
        let (mut a, mut b) = (x * 0.0, x * 0.0);
        s.derivative(&x, &mut a);
        s.set_gust(0.0);
        s.derivative(&x, &mut b);
        assert!(a.iter().zip(b.iter()).all(|(p, q)| p.to_bits() == q.to_bits()));
        s.set_gust(0.01);
        s.derivative(&x, &mut b);
        let expected = a + s.gust_column() * 0.01;
        assert!((b - expected).amax() < 1e-15, "{:e}", (b - expected).amax());
        assert_eq!(s.gust_column()[0], 0.0);
        assert_eq!(s.gust_column()[1], 0.0);
        let bg = modal_gust_input(&params, 1.7).unwrap();
        assert!((0..13).all(|i| (bg[i] - s.gust_column()[i]).abs() <= 1e-14 * bg.amax()));
    }
}
