//! The reference results of docs/model.md §8 and the thesis reference numbers
//! (copied to tests/data/thesis.json), plus analytic and independent checks
//! of the inflow model, the realisation and the integrators.

use std::ops::ControlFlow;

use freeplay::analysis::history::{simulate, simulate_dyn, Method, SimulationSpec};
use freeplay::analysis::{eigenvalues, flutter_analysis, static_equilibria, FlutterSearch};
use freeplay::integrate::{integrate_dopri5, DenseStep, Dopri5Options, NoObserver, Observer, Rk4, Tolerances};
use freeplay::model::{
    best_fit_cubic, LinearModel, ModalBasis, PetersInflow, Section, SectionParams, Stiffness, StiffnessLaw,
};
use nalgebra::{DMatrix, SVector};

fn thesis() -> serde_json::Value {
    serde_json::from_str(include_str!("data/thesis.json")).expect("thesis.json parses")
}

fn law(spec: &str) -> StiffnessLaw {
    spec.parse().expect("valid law")
}

#[test]
fn linear_flutter_speed_matches_thesis() {
    let reference = thesis()["linear_flutter_speed"].as_f64().unwrap();
    let result = flutter_analysis(&SectionParams::default(), 1.0, &FlutterSearch::default()).unwrap();
    let v_f = result.flutter_speed.expect("the thesis section flutters");
    assert!((v_f - reference).abs() <= 1e-6, "V_f = {v_f}, thesis {reference}");
    // The flutter eigenvalue sits on the imaginary axis at V_f.
    let ev = eigenvalues(&SectionParams::default(), v_f, 1.0).unwrap();
    assert!(ev[0].re.abs() < 1e-7, "largest real part at V_f: {}", ev[0].re);
    assert!((ev[0].im.abs() - result.flutter_frequency.unwrap()).abs() < 1e-6);
}

#[test]
fn divergence_speed_is_the_static_one() {
    // At rest the inflow vanishes, so divergence is where μr²·s = V²(1 + 2a):
    // V_d = sqrt(μ r² s / (1 + 2a)), for the linear spring and for the cubic's C₁.
    let p = SectionParams::default();
    for slope in [1.0, 0.01] {
        let expected = (p.mu * p.r2() * slope / (1.0 + 2.0 * p.a)).sqrt();
        let got = flutter_analysis(&p, slope, &FlutterSearch::default()).unwrap().divergence_speed.unwrap();
        assert!((got - expected).abs() < 1e-8, "slope {slope}: {got} vs {expected}");
    }
}

#[test]
fn still_air_modes_include_apparent_mass_and_inflow_eigenvalues_vanish() {
    let ev = eigenvalues(&SectionParams::default(), 1e-7, 1.0).unwrap();
    let mut structural: Vec<f64> = ev.iter().filter(|z| z.norm() > 1e-3).map(|z| z.im.abs()).collect();
    structural.sort_by(f64::total_cmp);
    structural.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    assert_eq!(structural.len(), 2, "two structural frequencies, got {structural:?}");
    assert!((structural[0] - 0.38441).abs() < 1e-5, "{structural:?}");
    assert!((structural[1] - 1.25258).abs() < 1e-5, "{structural:?}");
    let inflow = ev.iter().filter(|z| z.norm() <= 1e-3).count();
    assert_eq!(inflow, 9, "the nine inflow eigenvalues go to zero with V");
}

#[test]
fn peters_matrices_match_a_hand_calculation_for_two_states() {
    // N = 2 from the definitions: b = [2, −1], c = [2, 1], d = [½, 0],
    // D = [[0, −½], [¼, 0]], so A = D + d bᵀ + c dᵀ + ½ c bᵀ = [[4, −2], [7/4, −½]].
    let p = PetersInflow::new(2).unwrap();
    assert_eq!(p.b.as_slice(), &[2.0, -1.0]);
    assert_eq!(p.c.as_slice(), &[2.0, 1.0]);
    let expected = DMatrix::from_row_slice(2, 2, &[4.0, -2.0, 1.75, -0.5]);
    assert!((p.a_matrix - expected).norm() < 1e-15);
}

#[test]
fn peters_b_coefficients_sum_to_one_for_every_n() {
    for n in 1..=16 {
        let p = PetersInflow::new(n).unwrap();
        let sum: f64 = p.b.iter().sum();
        assert!((sum - 1.0).abs() < 1e-9 * p.b.amax(), "N = {n}: Σb = {sum}");
    }
    let nine = PetersInflow::new(9).unwrap();
    assert_eq!(nine.b.amax(), 84084.0);
    assert!(PetersInflow::new(0).is_err());
    assert!(PetersInflow::new(17).is_err());
}

#[test]
fn finite_state_lift_deficiency_approximates_theodorsen() {
    // Theodorsen's C(k) = H₁⁽²⁾(k) / (H₁⁽²⁾(k) + i H₀⁽²⁾(k)), tabulated with
    // SciPy 1.17: `hankel2(1,k)/(hankel2(1,k)+1j*hankel2(0,k))`.
    let theodorsen = [
        (0.05, 0.9090089975, -0.1306443897),
        (0.1, 0.8319241050, -0.1723022287),
        (0.2, 0.7275799213, -0.1886242121),
        (0.5, 0.5979360643, -0.1507095032),
        (1.0, 0.5394348711, -0.1002729029),
    ];
    let peters = PetersInflow::new(9).unwrap();
    for (k, re, im) in theodorsen {
        let c = peters.lift_deficiency(k);
        let err = ((c.re - re).powi(2) + (c.im - im).powi(2)).sqrt();
        // N = 9 is within 0.5 % of C(k) from k = 0.2 up, within 1.3 % at k = 0.05
        // (finite-state models are least accurate at low reduced frequency).
        let tolerance = if k < 0.2 { 0.013 } else { 0.005 };
        assert!(err < tolerance, "k = {k}: Peters {c}, Theodorsen {re}{im:+}i (|Δ| = {err})");
    }
    // Quasi-steady limit: C(0) = 1 exactly (Σb = 1 means no deficiency at k = 0).
    assert!((peters.lift_deficiency(0.0).re - 1.0).abs() < 1e-12);
}

#[test]
fn modal_basis_diagonalises_the_inflow_and_is_well_conditioned() {
    let inflow = PetersInflow::new(9).unwrap();
    let basis = ModalBasis::new(&inflow).unwrap();
    let a_inv = inflow.a_inverse().unwrap();
    let rebuilt = &basis.to_thesis * basis.block_matrix() * &basis.from_thesis;
    assert!((rebuilt - &a_inv).norm() < 1e-9 * a_inv.norm());
    // λ̄₀ weights of order one, where the thesis coordinates have |b| up to 8.4e4.
    let largest = basis.lambda0_weight.iter().fold(0.0f64, |m, w| m.max(w.abs()));
    assert!(largest < 100.0, "largest λ̄₀ weight {largest}");
}

/// The modal right-hand side is a similarity transform of the thesis one:
/// same eigenvalues at every speed (docs/model.md §2's condition for using it).
#[test]
fn modal_realisation_has_the_thesis_eigenvalues() {
    let params = SectionParams::default();
    for v in [0.3, 1.17, 2.782970, 4.2] {
        let section = Section::<13>::new(&params, Stiffness::Linear, v).unwrap();
        // The derivative is linear in x for the linear law: its columns are J e_i.
        let jacobian = DMatrix::from_fn(13, 13, |i, j| {
            let mut e = SVector::<f64, 13>::zeros();
            e[j] = 1.0;
            let mut dx = SVector::<f64, 13>::zeros();
            section.derivative(&e, &mut dx);
            dx[i]
        });
        let mut modal: Vec<_> = jacobian.complex_eigenvalues().iter().copied().collect();
        let mut thesis_ev: Vec<_> = LinearModel::new(&params, v).unwrap().jacobian(1.0).complex_eigenvalues().iter().copied().collect();
        let key = |z: &nalgebra::Complex<f64>| (z.re * 1e6).round() as i64 * 1_000_000_000 + (z.im * 1e6).round() as i64;
        modal.sort_by_key(key);
        thesis_ev.sort_by_key(key);
        for (a, b) in modal.iter().zip(&thesis_ev) {
            assert!((a - b).norm() < 1e-8 * (1.0 + b.norm()), "V = {v}: {a} vs {b}");
        }
    }
}

#[test]
fn best_fit_cubics_reproduce_table_4_3() {
    for row in thesis()["best_fit_cubic_table_4_3"].as_array().unwrap() {
        let delta = row["freeplay_deg"].as_f64().unwrap();
        let (c1, c3) = best_fit_cubic(delta, 3.0).unwrap();
        let (t1, t3) = (row["c1"].as_f64().unwrap(), row["c3_per_deg2"].as_f64().unwrap());
        assert!((c1 - t1).abs() <= 5e-5, "δ = {delta}: C1 {c1} vs {t1}");
        assert!((c3 - t3).abs() <= 5e-5, "δ = {delta}: C3 {c3} vs {t3}");
    }
    // `bestfit:` converts C3 to per rad².
    let Stiffness::Cubic { c1, c3 } = law("bestfit:0.3").compile().unwrap() else { panic!("bestfit is a cubic") };
    let (d1, d3) = best_fit_cubic(0.3, 3.0).unwrap();
    assert_eq!(c1, d1);
    assert!((c3 - d3 * (180.0 / std::f64::consts::PI).powi(2)).abs() < 1e-9);
}

#[test]
fn cubic_rest_pitch_at_1_14_is_the_static_equilibrium() {
    let reference = thesis()["cubic_user_defined"]["rest_pitch_at_V1.14_rad"].as_f64().unwrap();
    let params = SectionParams::default();
    let cubic = law("cubic:0.01,50").compile().unwrap();
    let roots = static_equilibria(&params, &cubic, 1.14, 0.0);
    assert_eq!(roots.len(), 3, "0 and ±θ*: {roots:?}");
    assert!((roots[0] - reference).abs() < 5e-6, "rest pitch {} vs {reference}", roots[0]);
    // That rest is linearly stable at 1.14: the local slope C₁ + 3C₃θ*² flutters only later.
    let slope = 0.01 + 3.0 * 50.0 * roots[0] * roots[0];
    let local = flutter_analysis(&params, slope, &FlutterSearch::default()).unwrap();
    assert!(local.flutter_speed.unwrap() > 1.14);
    // And the integrator settles on it. From the thesis' θ(0) = −3° our RelTol
    // 1e-7 run (and SciPy's) reaches the coexisting chaotic attractor at 1.14
    // (onset 1.13, the thesis' loose-tolerance value), so start inside the
    // rest's basin: at the equilibrium, disturbed by 1e-3 rad.
    // rest's basin: the full equilibrium (plunge h̄* = −2V²θ*/(μσ²), inflow
    // zero), its pitch disturbed by 1e-4 rad.
    let mut section = Section::<13>::new(&params, cubic, 1.14).unwrap();
    let mut x = section.initial_state(roots[0] + 1e-4);
    x[0] = -2.0 * 1.14f64.powi(2) * roots[0] / (params.mu * params.sigma.powi(2));
    section.reset_branch(&x);
    let options = Dopri5Options::new(Tolerances::default());
    integrate_dopri5(&mut section, &mut x, 0.0, 2e4, &options, &mut NoObserver).unwrap();
    assert!((x[1] - reference).abs() < 5e-6, "settled at {}", x[1]);
    assert!(x[3].abs() < 1e-9, "at rest: pitch rate {}", x[3]);
}

#[test]
fn cubic_below_onset_rests_on_the_equilibrium_from_the_thesis_start() {
    // V = 1.12 from θ(0) = −3°: rest, and exactly on a static equilibrium.
    let spec = SimulationSpec::thesis(law("cubic:0.01,50"), 1.12, 6e4);
    let report = simulate_dyn(&spec).unwrap();
    let roots = static_equilibria(&SectionParams::default(), &law("cubic:0.01,50").compile().unwrap(), 1.12, 0.0);
    let pitch = report.final_state[1];
    let nearest = roots.iter().map(|r| (r - pitch).abs()).fold(f64::INFINITY, f64::min);
    assert!(nearest < 1e-8, "final pitch {pitch}, equilibria {roots:?}");
    assert!(pitch.abs() > 0.02, "rest at a non-zero pitch");
    assert_eq!(report.steady.pitch_peaks.len(), 1);
}

#[test]
fn cubic_period_one_lco_at_1_3() {
    let report = simulate_dyn(&SimulationSpec::thesis(law("cubic:0.01,50"), 1.3, 3e4)).unwrap();
    assert_eq!(report.steady.pitch_peaks.len(), 2, "max and min: {:?}", report.steady.pitch_peaks);
    let [lo, hi] = [report.steady.pitch_peaks[0], report.steady.pitch_peaks[1]];
    assert!((lo + hi).abs() < 1e-6, "symmetric LCO: {lo} {hi}");
    assert!(report.steady.amplitude > 0.05 && report.steady.amplitude < 0.1);
}

/// Records pitch on a fixed τ grid from the dense output.
struct PitchSamples {
    every: f64,
    next: f64,
    values: Vec<f64>,
}

impl<const S: usize> Observer<S> for PitchSamples {
    fn observe(&mut self, step: &DenseStep<S>) -> ControlFlow<()> {
        while self.next <= step.t_end() {
            self.values.push(step.component_at(1, ((self.next - step.t0) / step.h).min(step.s_end)));
            self.next += self.every;
        }
        ControlFlow::Continue(())
    }
}

fn pitch_history(spec: &SimulationSpec, every: f64) -> Vec<f64> {
    let mut samples = PitchSamples { every, next: 0.0, values: Vec::new() };
    simulate::<13, _>(spec, &mut samples).unwrap();
    samples.values
}

#[test]
fn dead_band_response_is_homogeneous_in_the_free_play() {
    // M(kx; kδ) = k M(x; δ): doubling δ and θ(0) doubles the whole response.
    let tight = Method::Dp45 { rtol: 1e-11, atol: 1e-13, max_step: f64::INFINITY };
    let mut small = SimulationSpec::thesis(law("freeplay:0.3"), 1.9, 300.0);
    small.method = tight;
    let mut large = small.clone();
    large.law = law("freeplay:0.6");
    large.theta0_rad = 2.0 * small.theta0_rad;
    large.method = Method::Dp45 { rtol: 1e-11, atol: 2e-13, max_step: f64::INFINITY };
    let a = pitch_history(&small, 1.0);
    let b = pitch_history(&large, 1.0);
    assert_eq!(a.len(), b.len());
    let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!((2.0 * x - y).abs() <= 1e-6 * 2.0 * scale, "τ = {i}: 2·{x} vs {y}");
    }
}

#[test]
fn dead_band_switches_are_located_on_the_gap_edges() {
    struct EdgeCheck {
        delta: f64,
        cuts: usize,
        worst: f64,
    }
    impl<const S: usize> Observer<S> for EdgeCheck {
        fn observe(&mut self, step: &DenseStep<S>) -> ControlFlow<()> {
            if step.s_end < 1.0 {
                self.cuts += 1;
                let theta = step.component_at(1, step.s_end);
                self.worst = self.worst.max((theta.abs() - self.delta).abs());
            }
            ControlFlow::Continue(())
        }
    }
    let spec = SimulationSpec::thesis(law("freeplay:0.3"), 1.9, 2000.0);
    let mut check = EdgeCheck { delta: 0.3f64.to_radians(), cuts: 0, worst: 0.0 };
    let report = simulate::<13, _>(&spec, &mut check).unwrap();
    assert!(check.cuts > 100, "the LCO crosses the gap every half cycle ({} cuts)", check.cuts);
    assert_eq!(check.cuts as u64, report.stats.switches);
    assert!(check.worst < 1e-12, "a switch {} rad off the gap edge", check.worst);
}

#[test]
fn dead_band_reference_behaviour() {
    // docs/model.md §8, δ = 0.3°: rest at V = 1, period-1 LCO at 1.9, about ±20° at 2.75.
    let rest = simulate_dyn(&SimulationSpec::thesis(law("freeplay:0.3"), 1.0, 2e4)).unwrap();
    assert_eq!(rest.steady.pitch_peaks.len(), 1);
    assert!(rest.steady.amplitude < 1e-9);
    let lco = simulate_dyn(&SimulationSpec::thesis(law("freeplay:0.3"), 1.9, 2e4)).unwrap();
    assert_eq!(lco.steady.pitch_peaks.len(), 2, "{:?}", lco.steady.pitch_peaks);
    let big = simulate_dyn(&SimulationSpec::thesis(law("freeplay:0.3"), 2.75, 2e4)).unwrap();
    let amplitude_deg = big.steady.amplitude.to_degrees();
    assert!((amplitude_deg - 20.0).abs() < 2.0, "amplitude {amplitude_deg}°");
    let grows = simulate_dyn(&SimulationSpec::thesis(law("freeplay:0.3"), 2.8, 2e4)).unwrap();
    assert_eq!(grows.termination, freeplay::integrate::Termination::Diverged);
}

#[test]
fn rk4_and_dp45_agree_on_a_smooth_case() {
    let params = SectionParams::default();
    let cubic = law("cubic:0.01,50").compile().unwrap();
    let mut a = Section::<13>::new(&params, cubic, 1.3).unwrap();
    let mut b = a.clone();
    let x0 = a.initial_state((-3.0f64).to_radians());
    let (mut xa, mut xb) = (x0, x0);
    let options = Dopri5Options::new(Tolerances { rtol: 1e-12, atol: 1e-14 });
    integrate_dopri5(&mut a, &mut xa, 0.0, 200.0, &options, &mut NoObserver).unwrap();
    let rk4 = Rk4 { substeps: 1 };
    for _ in 0..20_000 {
        rk4.advance(&mut b, &mut xb, 0.01);
    }
    let diff = (xa - xb).amax();
    assert!(diff < 1e-7, "max |Δx| = {diff}");
}

#[test]
fn rk4_converges_at_fourth_order() {
    let params = SectionParams::default();
    let mut reference = Section::<13>::new(&params, Stiffness::Linear, 2.0).unwrap();
    let x0 = reference.initial_state(0.05);
    let mut exact = x0;
    let options = Dopri5Options::new(Tolerances { rtol: 1e-13, atol: 1e-15 });
    integrate_dopri5(&mut reference, &mut exact, 0.0, 10.0, &options, &mut NoObserver).unwrap();
    let error_with = |h: f64| {
        let mut s = reference.clone();
        let mut x = x0;
        let n = (10.0 / h).round() as usize;
        for _ in 0..n {
            Rk4 { substeps: 1 }.advance(&mut s, &mut x, h);
        }
        (x - exact).amax()
    };
    let ratio = error_with(0.04) / error_with(0.02);
    assert!(ratio > 12.0 && ratio < 20.0, "halving h divides the error by {ratio} (16 expected)");
}

#[test]
fn hysteresis_and_preload_laws_run_and_switch() {
    for spec in ["hysteresis:0.3,0.1,0.05", "preload:0.1,0.2,0.5,0.1", "smooth:0.3,2000"] {
        let report = simulate_dyn(&SimulationSpec::thesis(law(spec), 1.9, 3000.0)).unwrap();
        assert!(report.final_state.iter().all(|v| v.is_finite()), "{spec}");
        if spec.starts_with("smooth") {
            assert_eq!(report.stats.switches, 0);
        } else {
            assert!(report.stats.switches > 10, "{spec}: {} switches", report.stats.switches);
        }
    }
}

#[test]
fn invalid_parameters_are_refused_with_the_name() {
    let bad_r = SectionParams { r: 0.2, ..SectionParams::default() };
    let err = bad_r.validate().unwrap_err().to_string();
    assert!(err.contains("r") && err.contains("x_theta"), "{err}");
    assert!(SectionParams { mu: 0.0, ..SectionParams::default() }.validate().is_err());
    assert!(SectionParams { inflow_states: 0, ..SectionParams::default() }.validate().is_err());
    assert!(SectionParams { sigma: f64::NAN, ..SectionParams::default() }.validate().is_err());
}

#[test]
fn flutter_speed_for_other_inflow_sizes_matches_extended_precision() {
    // V_f for N inflow states computed with mpmath at 60 digits, in thesis
    // coordinates, from docs/model.md's equations (bisection on the largest real
    // part of the eigenvalues). Peters' model is not monotone in N; at N = 16
    // it is unstable below V = 2.5 even in exact arithmetic.
    let exact = [(9, 2.782969874329865, 1e-6), (10, 2.7961069461889565, 1e-6), (12, 2.817797350231558, 1e-5), (14, 2.646661655046046, 2e-4)];
    for (n, v_exact, tolerance) in exact {
        let params = SectionParams { inflow_states: n, ..SectionParams::default() };
        let v = flutter_analysis(&params, 1.0, &FlutterSearch::default()).unwrap().flutter_speed.unwrap();
        assert!((v - v_exact).abs() < tolerance, "N = {n}: V_f = {v}, 60-digit value {v_exact}");
    }
    // Every supported size runs a time history (the state-size dispatch).
    for n in 1..=16 {
        let mut spec = SimulationSpec::thesis(law("cubic:0.01,50"), 1.0, 50.0);
        spec.params = SectionParams { inflow_states: n, ..SectionParams::default() };
        assert_eq!(simulate_dyn(&spec).unwrap().final_state.len(), n + 4);
    }
}

#[test]
fn modal_and_thesis_linear_models_share_eigenvalues() {
    let params = SectionParams::default();
    for v in [0.5, 2.0, 3.5] {
        let a = LinearModel::new(&params, v).unwrap().jacobian(1.0);
        let b = LinearModel::modal(&params, v).unwrap().jacobian(1.0);
        let (mut ea, mut eb): (Vec<_>, Vec<_>) = (a.complex_eigenvalues().iter().copied().collect(), b.complex_eigenvalues().iter().copied().collect());
        for e in [&mut ea, &mut eb] {
            e.sort_by(|p, q| p.re.total_cmp(&q.re).then(p.im.total_cmp(&q.im)));
        }
        for (x, y) in ea.iter().zip(&eb) {
            assert!((x - y).norm() < 1e-8, "V = {v}: {x} vs {y}");
        }
    }
}
