//! Prints the detector's state changes on one surface flown as the node
//! flies it (RK4 at 1 kHz) through command excitations: a tool to look at
//! what the detector makes of a rap response.
//!
//!   cargo run --release --example rap_trace -- LAW AIRSPEED_M_S SECONDS EXCITATION…

use freeplay::excitation::{CommandSchedule, Excitation};
use freeplay::step::{Input, StepDriver, StepEvent};
use freeplay::surface::{Fleet, FleetSpec, SurfaceSpec};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 {
        eprintln!("usage: rap_trace LAW AIRSPEED_M_S SECONDS [EXCITATION…]");
        std::process::exit(2);
    }
    let law = args[1].parse().expect("a stiffness law");
    let airspeed: f64 = args[2].parse().expect("an airspeed");
    let seconds: f64 = args[3].parse().expect("seconds");
    let schedule = CommandSchedule::new(args[4..].iter().map(|e| e.parse::<Excitation>().expect("an excitation")).collect());
    let spec = FleetSpec { initial_airspeed_m_s: airspeed, surfaces: vec![SurfaceSpec { stiffness: law, theta0_deg: 0.0, ..SurfaceSpec::default() }], ..FleetSpec::default() };
    let step_s = 1.0 / spec.step_rate_hz;
    let mut driver = StepDriver::new(Fleet::new(spec).expect("a fleet"));
    let mut last = None;
    let mut command = 0.0;
    for k in 0..(seconds / step_s) as u64 {
        let c = schedule.deflection_rad(k as f64 * step_s);
        if c != command {
            command = c;
            driver.apply(Input::Command { surface: 0, deflection_rad: c }, |_| {});
        }
        driver.step(|e| {
            if let StepEvent::Sample(s) = e {
                let key = (s.status.state, s.status.period);
                if last != Some(key) {
                    last = Some(key);
                    println!(
                        "t = {:7.3} s  {:<9} p{}  amplitude {:.4}°  f {:.2} Hz  growth {:+.3}/s  ζ {:+.4}  pitch {:+.4}°",
                        s.sim_time_s, s.status.state.name(), s.status.period, s.status.amplitude_rad.to_degrees(), s.status.frequency,
                        s.status.growth_rate, s.status.damping_ratio, s.pitch_rad.to_degrees()
                    );
                }
            }
        });
    }
}
