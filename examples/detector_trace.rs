//! The online detector's state changes over one offline time history, as
//! `simulate` and `detector-eval` feed it (dense output sampled on the 1 kHz
//! τ grid), with the command excitations given.
//!
//!   cargo run --release --example detector_trace -- LAW SPEED DURATION_TAU THETA0_DEG NOISE_RAD [EXCITATION…]

use std::ops::ControlFlow;

use freeplay::analysis::history::{simulate, SimulationSpec, DEFAULT_DETECTOR_STEP_TAU};
use freeplay::analysis::observe::DetectorObserver;
use freeplay::excitation::{CommandSchedule, Excitation};
use freeplay::integrate::{DenseStep, Observer};

struct Trace {
    inner: DetectorObserver,
    last: Option<(freeplay::detect::FlutterState, u32)>,
}

impl<const S: usize> Observer<S> for Trace {
    fn observe(&mut self, step: &DenseStep<S>) -> ControlFlow<()> {
        let flow = Observer::<S>::observe(&mut self.inner, step);
        let s = *self.inner.detector.status();
        if self.last != Some((s.state, s.period)) {
            self.last = Some((s.state, s.period));
            println!("τ ≈ {:9.2}  {:<9} p{}  amplitude {:.5}°  f {:.4}/τ  growth/cycle {:+.5}", step.t_end(), s.state.name(), s.period, s.amplitude_rad.to_degrees(), s.frequency, s.growth_rate / s.frequency);
        }
        flow
    }
    fn needs_inflow_states(&self) -> bool {
        false
    }
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 6 {
        eprintln!("usage: detector_trace LAW SPEED DURATION_TAU THETA0_DEG NOISE_RAD [EXCITATION…]");
        std::process::exit(2);
    }
    let mut spec = SimulationSpec::thesis(a[1].parse().unwrap(), a[2].parse().unwrap(), a[3].parse().unwrap());
    spec.theta0_rad = a[4].parse::<f64>().unwrap().to_radians();
    spec.sensor_noise_rad = a[5].parse().unwrap();
    spec.noise_seed = 7;
    spec.commands = CommandSchedule::new(a[6..].iter().map(|e| e.parse::<Excitation>().unwrap()).collect());
    let mut trace = Trace { inner: DetectorObserver::new(spec.detector, DEFAULT_DETECTOR_STEP_TAU, spec.sensor_noise_rad, 7, None), last: None };
    let r = simulate::<13, _>(&spec, &mut trace).unwrap();
    println!("class {:?}; in-run detector flag first raised at {:?}", r.classification.map(|c| c.class), r.detector.map(|d| d.flag_first_raised_tau));
}
