use freeplay::analysis::history::*;
fn main() {
    let mut spec = SimulationSpec::thesis("bestfit:0.4".parse().unwrap(), 2.3804955865442747, 1500.0);
    spec.detector_step_tau = 0.0628;
    let r = simulate_dyn(&spec).unwrap();
    println!("{:?}", r.detector);
    println!("amp {} peaks {:?}", r.steady.amplitude, r.steady.pitch_peaks);
}
