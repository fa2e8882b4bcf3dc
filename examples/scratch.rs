use freeplay::analysis::*;
use freeplay::analysis::history::simulate_dyn;
use freeplay::model::*;
fn main() {
    let p = SectionParams::default();
    let t = std::time::Instant::now();
    let f = flutter_analysis(&p, 1.0, &FlutterSearch::default()).unwrap();
    println!("{:?} in {:?}", f, t.elapsed());
    let f = flutter_analysis(&p, 0.01, &FlutterSearch::default()).unwrap();
    println!("cubic lin {:?}", f);
    for (law, v, dur) in [("cubic:0.01,50", 1.14, 3e4), ("cubic:0.01,50", 1.3, 3e5), ("freeplay:0.3", 1.9, 2e4), ("freeplay:0.3", 2.75, 2e4), ("freeplay:0.3", 1.0, 2e4)] {
        let spec = SimulationSpec::thesis(law.parse().unwrap(), v, dur);
        let t = std::time::Instant::now();
        let r = simulate_dyn(&spec).unwrap();
        println!("{law} V={v}: {:?} steady pk={:?}.. n={} amp={} stats={:?} in {:?}", r.termination, &r.steady.pitch_peaks[..r.steady.pitch_peaks.len().min(4)], r.steady.pitch_peaks.len(), r.steady.amplitude, r.stats, t.elapsed());
    }
}
