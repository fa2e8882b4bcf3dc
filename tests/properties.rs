//! Property tests of invariants of the model.

use freeplay::model::{Branch, Section, SectionParams, Stiffness, StiffnessLaw, LinearModel};
use nalgebra::{DVector, SVector};
use proptest::prelude::*;

proptest! {
    #[test]
    fn dead_band_is_homogeneous(x in -0.5f64..0.5, delta_deg in 0.0f64..2.0, k in 0.1f64..10.0) {
        let law = |d: f64| Stiffness::DeadBand { delta: d.to_radians() };
        let lhs = law(k * delta_deg).moment(k * x, 0.0);
        let rhs = k * law(delta_deg).moment(x, 0.0);
        prop_assert!((lhs - rhs).abs() <= 1e-12 * (1.0 + rhs.abs()));
    }

    #[test]
    fn symmetric_laws_are_odd(x in -0.5f64..0.5, delta_deg in 0.0f64..2.0, c3 in 0.0f64..100.0) {
        for law in [
            Stiffness::DeadBand { delta: delta_deg.to_radians() },
            Stiffness::Smooth { delta: delta_deg.to_radians(), eps: 500.0 },
            Stiffness::Cubic { c1: 0.3, c3 },
        ] {
            prop_assert!((law.moment(-x, 0.0) + law.moment(x, 0.0)).abs() <= 1e-12);
        }
    }

    #[test]
    fn the_chosen_branch_satisfies_its_guards(x in -0.1f64..0.1, rate in -1.0f64..1.0) {
        for law in [
            Stiffness::DeadBand { delta: 0.005 },
            Stiffness::Preload { m0: 0.001, alpha_f: 0.002, delta: 0.005, mf: 0.1 },
            Stiffness::Hysteresis { delta: 0.005, alpha_f: 0.002, m0: 0.001 },
        ] {
            let branch = law.branch_at(x, rate, Branch::default());
            for g in law.guards(x, rate, branch) {
                prop_assert!(g >= 0.0, "{law:?} at x = {x}, rate {rate}: guard {g}");
            }
        }
    }

    #[test]
    fn piecewise_laws_are_continuous_across_kinks(delta_deg in 0.01f64..2.0) {
        let delta = delta_deg.to_radians();
        for law in [Stiffness::DeadBand { delta }, Stiffness::Preload { m0: 0.001, alpha_f: 0.002, delta, mf: 0.3 }] {
            let kinks = match law { Stiffness::Preload { alpha_f, .. } => [alpha_f, alpha_f + delta], _ => [-delta, delta] };
            for k in kinks {
                let below = law.moment(k - 1e-12, 0.0);
                let above = law.moment(k + 1e-12, 0.0);
                prop_assert!((below - above).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn stiffness_specs_round_trip_exactly(d in 0.0f64..5.0, c in -10.0f64..100.0) {
        for law in [
            StiffnessLaw::FreePlay { delta_deg: d },
            StiffnessLaw::Cubic { c1: c, c3_per_rad2: d * 17.0 },
            StiffnessLaw::Hysteresis { delta_deg: d, offset_deg: c / 50.0, preload_deg: d / 3.0 },
            StiffnessLaw::BestFit { delta_deg: d, range_deg: d + 3.0 },
        ] {
            let back: StiffnessLaw = law.to_string().parse().unwrap();
            prop_assert_eq!(back, law);
        }
    }

    /// The fast right-hand side equals the thesis-coordinate one under the
    /// modal change of variables, at any state and speed (cubic law).
    #[test]
    fn modal_and_thesis_right_hand_sides_agree(
        v in 0.05f64..4.2,
        seed in proptest::collection::vec(-0.1f64..0.1, 13),
    ) {
        let params = SectionParams::default();
        let (c1, c3) = (0.01, 50.0);
        let section = Section::<13>::new(&params, Stiffness::Cubic { c1, c3 }, v).unwrap();
        let thesis = DVector::from_vec(seed.clone());
        let model = LinearModel::new(&params, v).unwrap();
        let theta = thesis[1];
        let expected = &model.a0 * &thesis + &model.ell * (c1 * theta + c3 * theta.powi(3));
        let x = section.state_from_thesis(thesis.as_slice());
        let mut dx = SVector::<f64, 13>::zeros();
        section.derivative(&x, &mut dx);
        let back = section.state_to_thesis(&dx);
        for i in 0..13 {
            prop_assert!((back[i] - expected[i]).abs() <= 1e-9 * (1.0 + expected.amax()), "row {i}: {} vs {}", back[i], expected[i]);
        }
    }
}
