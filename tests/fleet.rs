//! The pure core the node runs: input validation, inputs at the next step,
//! the divergence policy, configuration parsing.

use freeplay::detect::FlutterState;
use freeplay::config::Config;
use freeplay::surface::{Fleet, FleetSpec, InputError, Sample, SurfaceSpec};

fn steps(fleet: &mut Fleet, range: std::ops::Range<u64>) -> Vec<Sample> {
    let mut out = Vec::new();
    for k in range {
        fleet.step(k, |s| out.push(*s));
    }
    out
}

#[test]
fn bad_inputs_are_refused_with_their_cause() {
    let fleet = Fleet::new(FleetSpec::default()).unwrap();
    let v = fleet.validator();
    assert!(matches!(v.validate_air_data(f64::NAN, 0.0), Err(InputError::AirspeedNotFinite(_))));
    assert!(matches!(v.validate_air_data(f64::INFINITY, 0.0), Err(InputError::AirspeedNotFinite(_))));
    assert!(matches!(v.validate_air_data(-1.0, 0.0), Err(InputError::AirspeedNegative(_))));
    assert!(matches!(v.validate_air_data(1e4, 0.0), Err(InputError::AirspeedTooHigh { .. })));
    assert!(matches!(v.validate_air_data(50.0, -1.0), Err(InputError::DensityOutOfRange { .. })));
    assert!(matches!(v.validate_air_data(50.0, 100.0), Err(InputError::DensityOutOfRange { .. })));
    assert!(matches!(v.validate_command(f64::NAN), Err(InputError::DeflectionNotFinite(_))));
    assert!(matches!(v.validate_command(1.0), Err(InputError::DeflectionOutOfRange { .. })));
    // 0 or NaN density means the configured one.
    assert_eq!(v.validate_air_data(50.0, 0.0).unwrap(), (50.0, 1.225));
    assert_eq!(v.validate_air_data(50.0, f64::NAN).unwrap(), (50.0, 1.225));
    assert_eq!(v.validate_air_data(50.0, 0.9).unwrap(), (50.0, 0.9));
    // The default limit is 3 × the linear flutter airspeed (about 87 m/s).
    assert!((fleet.max_airspeed_m_s() / 3.0 - 87.4).abs() < 1.0);
}

#[test]
fn inputs_take_effect_at_the_next_step() {
    let mut fleet = Fleet::new(FleetSpec::default()).unwrap();
    let before = steps(&mut fleet, 0..10);
    assert!(before.iter().all(|s| s.airspeed_m_s == 30.0));
    fleet.apply_air_data(60.0, 1.225);
    fleet.apply_command(0, 0.01);
    let after = steps(&mut fleet, 10..12);
    assert_eq!((after[0].step, after[0].airspeed_m_s, after[0].command_rad), (10, 60.0, 0.01));
    // The sample at step 10 is the state at its start: the new input has not acted yet.
    let mut control = Fleet::new(FleetSpec::default()).unwrap();
    let c = steps(&mut control, 0..12);
    assert_eq!(after[0].pitch_rad, c[10].pitch_rad);
    assert_ne!(after[1].pitch_rad, c[11].pitch_rad);
    assert_eq!(after[0].sim_time_s, 10.0 * 1e-3);
}

#[test]
fn same_inputs_same_outputs_bit_for_bit() {
    let run = || {
        let mut fleet = Fleet::new(FleetSpec::default()).unwrap();
        let mut out = steps(&mut fleet, 0..500);
        fleet.apply_air_data(80.0, 1.1);
        out.extend(steps(&mut fleet, 500..1500));
        out.iter().map(|s| (s.pitch_rad.to_bits(), s.plunge_m.to_bits(), s.status.state)).collect::<Vec<_>>()
    };
    assert_eq!(run(), run());
}

#[test]
fn a_diverging_surface_is_reset_and_reported_never_nan() {
    let mut fleet = Fleet::new(FleetSpec::default()).unwrap();
    fleet.apply_air_data(95.0, 1.225); // above the linear flutter airspeed: the dead band grows without bound
    let out = steps(&mut fleet, 0..20_000);
    assert!(out.iter().all(|s| s.pitch_rad.is_finite() && s.plunge_m.is_finite() && s.induced_flow_m_s.is_finite()));
    let last = out.last().unwrap();
    assert!(last.resets >= 1, "reset at least once");
    assert!(out.iter().all(|s| s.pitch_rad.abs() <= 1.0 + 0.2));
    assert!(out.iter().any(|s| s.status.state == FlutterState::Divergent && s.status.flag));
    assert!(last.flutter_margin < 0.0);
}

#[test]
fn surfaces_are_independent_and_named() {
    let spec = FleetSpec {
        surfaces: vec![
            SurfaceSpec { name: "left".into(), stiffness: "freeplay:0.3".parse().unwrap(), ..Default::default() },
            SurfaceSpec { name: "right".into(), stiffness: "freeplay:1.0".parse().unwrap(), ..Default::default() },
        ],
        ..Default::default()
    };
    let mut fleet = Fleet::new(spec.clone()).unwrap();
    fleet.apply_command(1, 0.02);
    let out = steps(&mut fleet, 0..2000);
    let (left, right): (Vec<&Sample>, Vec<&Sample>) = out.iter().partition(|s| s.surface == 0);
    assert_eq!(left.len(), 2000);
    assert!(left.iter().all(|s| s.command_rad == 0.0) && right.iter().all(|s| s.command_rad == 0.02));
    assert_ne!(left[1999].pitch_rad, right[1999].pitch_rad);
    let duplicate = FleetSpec { surfaces: vec![spec.surfaces[0].clone(), spec.surfaces[0].clone()], ..Default::default() };
    assert!(Fleet::new(duplicate).is_err());
    let bad_name = FleetSpec { surfaces: vec![SurfaceSpec { name: "bad name".into(), ..Default::default() }], ..Default::default() };
    assert!(Fleet::new(bad_name).is_err());
}

#[test]
fn the_example_configuration_parses_and_unknown_keys_are_refused() {
    let text = include_str!("../launch-scripts/freeplay.toml");
    let config = Config::from_toml(text).unwrap();
    assert_eq!(config.fleet.surfaces.len(), 2);
    assert_eq!(config.fleet.surfaces[1].name, "rudder");
    Fleet::new(config.fleet.clone()).unwrap();
    let defaults = Config::from_toml("").unwrap();
    assert_eq!(defaults, Config::default());
    let err = Config::from_toml("[node]\nnmae = \"typo\"\n").unwrap_err().to_string();
    assert!(err.contains("nmae"), "{err}");
    // A printed configuration reads back to the same thing.
    let round: Config = Config::from_toml(&toml::to_string(&config).unwrap()).unwrap();
    assert_eq!(round, config);
}

/// The node's linear flutter airspeed is `freeplay flutter`'s V_f × bω_θ:
/// to 1e-6 at the reference density, and to 1e-4 at densities across the
/// limits (each checked against its own full search, not the node's table),
/// through a density change at a step boundary as well.
#[test]
fn the_linear_flutter_airspeed_is_exact_across_the_densities() {
    use freeplay::analysis::{flutter_analysis, FlutterSearch};
    let started = std::time::Instant::now();
    let spec = FleetSpec::default();
    let mut fleet = Fleet::new(spec.clone()).unwrap();
    eprintln!("fleet built in {:.2} s", started.elapsed().as_secs_f64());
    let scaling = spec.scaling;
    let search = FlutterSearch::default();
    let exact = |rho: f64| {
        let params = freeplay::model::SectionParams { mu: scaling.mass_ratio(spec.section.mu, rho), ..spec.section };
        flutter_analysis(&params, 1.0, &FlutterSearch { max_speed: 60.0, ..search }).unwrap().flutter_speed.map(|v| scaling.airspeed_m_s(v))
    };
    let reference = exact(scaling.reference_density_kg_m3).unwrap();
    let node = fleet.surfaces()[0].linear_flutter_airspeed_m_s(scaling.reference_density_kg_m3);
    assert!(((node - reference) / reference).abs() < 1e-6, "at the reference density: node {node}, flutter {reference}");
    assert!((reference - 87.43).abs() < 0.01, "V_f = 2.7829699 at b = 0.5 m, f = 10 Hz is 87.43 m/s, got {reference}");
    let sample = steps(&mut fleet, 0..1)[0];
    assert_eq!(sample.linear_flutter_airspeed_m_s, node, "the sample carries it");
    // Densities across the limits [0.01, 3], log-spaced and between nodes.
    let (lo, hi) = (spec.limits.min_density_kg_m3, spec.limits.max_density_kg_m3);
    let mut worst: f64 = 0.0;
    for i in 0..=24 {
        let rho = lo * (hi / lo).powf((i as f64 + 0.37) / 25.0).min(hi / lo);
        let Some(truth) = exact(rho) else { continue };
        let got = fleet.surfaces()[0].linear_flutter_airspeed_m_s(rho);
        worst = worst.max(((got - truth) / truth).abs());
        assert!(((got - truth) / truth).abs() < 1e-4, "ρ = {rho}: node {got}, flutter {truth}");
    }
    eprintln!("worst relative error across the densities: {worst:e}");
    fleet.apply_air_data(60.0, 0.5);
    let after = steps(&mut fleet, 1..2)[0];
    let truth = exact(0.5).unwrap();
    assert!(((after.linear_flutter_airspeed_m_s - truth) / truth).abs() < 1e-4, "after a density change: {} against {truth}", after.linear_flutter_airspeed_m_s);
    assert!((after.flutter_margin - (1.0 - 60.0 / after.linear_flutter_airspeed_m_s)).abs() < 1e-15);
}
