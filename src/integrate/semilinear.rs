//! RK4 for the section written as one matrix–vector product and four
//! scalar spring evaluations: what the real-time node runs.
//!
//! The model is x′ = A₀x + ℓ·m(θ − θ_c): linear but for one scalar, the
//! spring moment, which depends on θ = x₁ only. Every RK4 stage input is a
//! linear combination of x and the stage moments m₁…m₄, so one classic RK4
//! step is exactly
//!
//! ```text
//! θ₁ = x₁                          m₁ = m(θ₁ − θ_c)
//! θ₂ = a₂ᵀx + d₂₁m₁                m₂ = m(θ₂ − θ_c)
//! θ₃ = a₃ᵀx + d₃₁m₁ + d₃₂m₂        m₃ = …
//! θ₄ = a₄ᵀx + d₄₁m₁ + d₄₂m₂ + d₄₃m₃
//! x⁺ = R x + c₁m₁ + c₂m₂ + c₃m₃ + c₄m₄
//! ```
//!
//! with R = I + hA₀ + (hA₀)²/2 + (hA₀)³/6 + (hA₀)⁴/24. The coefficients are
//! found by running the stage formulas on the affine model with unit inputs
//! (one column of A₀ or one stage moment at a time), so they are the RK4
//! tableau by construction and need no symbolic algebra. The method, its
//! order and its stability region are RK4's; only the rounding differs from
//! [`super::Rk4`] (one step agrees to 1e-14 relative, tested below).
//!
//! Why: a generic RK4 step evaluates the 13-state right-hand side four times
//! along a chain of dependent stages (latency-bound, about 65 ns here); this
//! form is 169 independent multiply-adds for R x plus four short scalar
//! chains, which the CPU overlaps. The coefficients depend on V, μ and h
//! only (not on the stiffness law, the branch or θ_c), so a fleet of
//! surfaces on one section shares one table, rebuilt (about 1 µs) when the
//! air data change.
//!
//! Non-smooth laws: the step is taken on the branch in force; if a guard is
//! violated at its end, the step is thrown away and redone by the generic
//! RK4 sub-step, which locates the switching point (see [`super::rk4`]).

use nalgebra::{SMatrix, SVector};

use super::rk4::substep_generic;
use super::common::IntegrationStats;
use crate::model::Section;

/// RK4 with `substeps` sub-steps of size h per call, for one section's
/// affine part (see the module documentation). Allocation-free to apply;
/// rebuilt by [`Self::update`].
#[derive(Debug, Clone, PartialEq)]
pub struct SemiLinearRk4<const S: usize> {
    h: f64,
    substeps: u32,
    r: SMatrix<f64, S, S>,
    /// Rows aᵢ of the stage pitches θ₂, θ₃, θ₄.
    a: [SVector<f64, S>; 3],
    /// d[i][j]: weight of m_{j+1} in θ_{i+2}.
    d: [[f64; 3]; 3],
    /// Columns cᵢ: weight of mᵢ in x⁺.
    c: [SVector<f64, S>; 4],
    /// The gust w̄ held over the step: its weight in θ₂, θ₃, θ₄ and in x⁺.
    gust_stages: [f64; 3],
    gust_next: SVector<f64, S>,
}

/// The four RK4 stage inputs (θ₂…θ₄ as full states) and the step's result
/// on the affine model with given stage moments and held gust.
fn affine_rk4<const S: usize>(section: &Section<S>, x: &SVector<f64, S>, m: [f64; 4], gust: f64, h: f64) -> ([SVector<f64, S>; 3], SVector<f64, S>) {
    let f = |y: &SVector<f64, S>, m: f64| {
        let mut dy = SVector::<f64, S>::zeros();
        section.derivative_affine(y, section.induced_flow(y), m, gust, &mut dy);
        dy
    };
    let k1 = f(x, m[0]);
    let y2 = x + k1 * (0.5 * h);
    let k2 = f(&y2, m[1]);
    let y3 = x + k2 * (0.5 * h);
    let k3 = f(&y3, m[2]);
    let y4 = x + k3 * h;
    let k4 = f(&y4, m[3]);
    ([y2, y3, y4], x + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0))
}

impl<const S: usize> SemiLinearRk4<S> {
    /// Steps of `step_tau` in `substeps` equal sub-steps, at the section's
    /// current flight condition.
    pub fn new(section: &Section<S>, step_tau: f64, substeps: u32) -> Self {
        let substeps = substeps.max(1);
        let h = step_tau / substeps as f64;
        let mut table = Self {
            h,
            substeps,
            r: SMatrix::zeros(),
            a: [SVector::zeros(); 3],
            d: [[0.0; 3]; 3],
            c: [SVector::zeros(); 4],
            gust_stages: [0.0; 3],
            gust_next: SVector::zeros(),
        };
        table.update(section);
        table
    }

    /// Rebuilds the coefficients after V or μ changed (about 17 affine RK4
    /// steps; no allocation).
    pub fn update(&mut self, section: &Section<S>) {
        let h = self.h;
        for j in 0..S {
            let mut e = SVector::<f64, S>::zeros();
            e[j] = 1.0;
            let (stages, next) = affine_rk4(section, &e, [0.0; 4], 0.0, h);
            self.r.set_column(j, &next);
            #[allow(clippy::needless_range_loop)] // the index runs over several arrays of one length
            for i in 0..3 {
                self.a[i][j] = stages[i][1];
            }
        }
        for k in 0..4 {
            let mut m = [0.0; 4];
            m[k] = 1.0;
            let (stages, next) = affine_rk4(section, &SVector::zeros(), m, 0.0, h);
            self.c[k] = next;
            if k < 3 {
                #[allow(clippy::needless_range_loop)] // the index runs over several arrays of one length
                for i in 0..3 {
                    self.d[i][k] = stages[i][1];
                }
            }
        }
        let (stages, next) = affine_rk4(section, &SVector::zeros(), [0.0; 4], 1.0, h);
        self.gust_next = next;
        for (g, stage) in self.gust_stages.iter_mut().zip(&stages) {
            *g = stage[1];
        }
    }

    /// One RK4 step on the branch in force, without any guard check.
    #[inline(always)]
    pub fn step_on_branch(&self, section: &Section<S>, x: &SVector<f64, S>) -> SVector<f64, S> {
        let law = section.stiffness();
        let branch = section.branch();
        let theta_c = section.commanded_rad();
        let m = |theta: f64| law.moment_on(theta - theta_c, branch);
        let m1 = m(x[1]);
        let (a, d) = (&self.a, &self.d);
        // The gust's terms only when there is one: without, the step is
        // bit for bit the gust-free one.
        let gust = section.gust();
        let base = |i: usize| if gust == 0.0 { a[i].dot(x) } else { self.gust_stages[i].mul_add(gust, a[i].dot(x)) };
        let m2 = m(d[0][0].mul_add(m1, base(0)));
        let m3 = m(d[1][1].mul_add(m2, d[1][0].mul_add(m1, base(1))));
        let m4 = m(d[2][2].mul_add(m3, d[2][1].mul_add(m2, d[2][0].mul_add(m1, base(2)))));
        let mut next = self.r * x;
        for (c, mk) in self.c.iter().zip([m1, m2, m3, m4]) {
            next.axpy(mk, c, 1.0);
        }
        if gust != 0.0 {
            next.axpy(gust, &self.gust_next, 1.0);
        }
        next
    }

    /// Advances `x` by one step (`substeps` sub-steps of size h). A
    /// sub-step that ends with a guard violated is redone by the generic
    /// RK4 sub-step, which locates the switching point. Returns switches
    /// located.
    #[inline]
    pub fn advance(&self, section: &mut Section<S>, x: &mut SVector<f64, S>) -> u64 {
        let smooth = section.stiffness().is_smooth();
        let mut switches = 0;
        for _ in 0..self.substeps {
            let next = self.step_on_branch(section, x);
            if smooth || section.guards(&next).iter().all(|g| *g >= 0.0) {
                *x = next;
            } else {
                let mut stats = IntegrationStats::default();
                substep_generic(section, x, self.h, &mut stats);
                switches += stats.switches;
            }
        }
        switches
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::Rk4;
    use crate::model::{SectionParams, StiffnessLaw};

    fn section(law: &str, v: f64) -> Section<13> {
        Section::<13>::new(&SectionParams::default(), law.parse::<StiffnessLaw>().unwrap().compile().unwrap(), v).unwrap()
    }

    /// The matrix form is the RK4 step: one step from a generic state agrees
    /// with the generic RK4 to rounding, for a smooth nonlinear law, with a
    /// command in force.
    #[test]
    fn one_step_equals_generic_rk4() {
        for (law, v) in [("cubic:0.01,50", 1.3), ("linear", 2.5), ("cubic:1,3", 4.0)] {
            let mut s = section(law, v);
            let mut x = s.initial_state(0.05);
            for (i, xi) in x.iter_mut().enumerate() {
                *xi += 0.01 * (i as f64 + 1.0).sin();
            }
            s.set_command(0.01, &x);
            let fast = SemiLinearRk4::new(&s, 0.03, 1);
            let mut y = x;
            Rk4 { substeps: 1 }.advance(&mut s, &mut y, 0.03);
            let z = fast.step_on_branch(&s, &x);
            let err = (y - z).amax() / y.amax();
            assert!(err < 1e-14, "{law} V = {v}: relative difference {err:e}");
        }
    }

    /// Over 10⁵ steps of a limit cycle both forms stay together (the
    /// rounding differences do not grow beyond the orbit's own sensitivity).
    #[test]
    fn long_run_tracks_generic_rk4() {
        let mut s = section("cubic:0.01,50", 1.3);
        let x0 = s.initial_state((-3.0f64).to_radians());
        let fast = SemiLinearRk4::new(&s, 0.05, 1);
        let (mut y, mut z) = (x0, x0);
        let mut s2 = s.clone();
        let mut amplitude: f64 = 0.0;
        for i in 0..100_000 {
            Rk4 { substeps: 1 }.advance(&mut s, &mut y, 0.05);
            fast.advance(&mut s2, &mut z);
            if i > 90_000 {
                amplitude = amplitude.max(y[1].abs());
            }
        }
        assert!(amplitude > 0.01, "the run reached a limit cycle: |θ| ≤ {amplitude}");
        assert!((y - z).amax() < 1e-9, "difference {:e}", (y - z).amax());
    }

    /// A new flight condition rebuilds the table: same as building anew.
    #[test]
    fn update_follows_the_flight_condition() {
        let mut s = section("linear", 1.0);
        let mut table = SemiLinearRk4::new(&s, 0.02, 1);
        s.set_flight_condition(2.0, 40.0);
        table.update(&s);
        assert_eq!(table, SemiLinearRk4::new(&s, 0.02, 1));
        assert_ne!(table, SemiLinearRk4::new(&section("linear", 1.0), 0.02, 1));
    }

    /// With a gust held over the step the matrix form is still the RK4
    /// step of the affine model x′ = A₀x + ℓM + B_g w̄.
    #[test]
    fn a_held_gust_steps_like_generic_rk4() {
        for (law, v) in [("cubic:0.01,50", 1.3), ("linear", 2.5)] {
            let mut s = section(law, v);
            let mut x = s.initial_state(0.05);
            for (i, xi) in x.iter_mut().enumerate() {
                *xi += 0.01 * (i as f64 + 1.0).sin();
            }
            s.set_gust(0.03);
            let fast = SemiLinearRk4::new(&s, 0.03, 1);
            let mut y = x;
            Rk4 { substeps: 1 }.advance(&mut s, &mut y, 0.03);
            let z = fast.step_on_branch(&s, &x);
            let err = (y - z).amax() / y.amax();
            assert!(err < 1e-14, "{law} V = {v}: relative difference {err:e}");
            s.set_gust(0.0);
            let no_gust = fast.step_on_branch(&s, &x);
            assert!((no_gust - z).amax() > 1e-6, "the gust moved the step");
        }
    }

    /// Dead band: steps that cross a kink are redone with switching, so the
    /// result equals the generic RK4 with switching.
    #[test]
    fn dead_band_switches_like_generic_rk4() {
        let mut s = section("freeplay:0.5", 2.0);
        let x0 = s.initial_state(3f64.to_radians());
        s.reset_branch(&x0);
        let fast = SemiLinearRk4::new(&s, 0.02, 1);
        let (mut y, mut z) = (x0, x0);
        let mut s2 = s.clone();
        let (mut switches_generic, mut switches_fast) = (0, 0);
        for _ in 0..20_000 {
            switches_generic += Rk4 { substeps: 1 }.advance(&mut s, &mut y, 0.02);
            switches_fast += fast.advance(&mut s2, &mut z);
        }
        assert!(switches_generic > 10, "the run crossed the kinks: {switches_generic}");
        assert_eq!(switches_generic, switches_fast);
        assert!((y - z).amax() < 1e-9, "difference {:e}", (y - z).amax());
    }
}
