use freeplay::integrate::Rk4;
use freeplay::model::*;
use std::hint::black_box;
fn main() {
    let p = SectionParams::default();
    let mut s = Section::<13>::new(&p, "cubic:0.01,50".parse::<StiffnessLaw>().unwrap().compile().unwrap(), 1.3).unwrap();
    let mut y = s.initial_state(-0.05);
    let rk = Rk4 { substeps: 1 };
    let t = std::time::Instant::now();
    for _ in 0..20_000_000u64 { rk.advance(&mut s, black_box(&mut y), 0.01); }
    println!("{:?} ns/step {}", y[1], t.elapsed().as_nanos() as f64 / 2e7);
}
