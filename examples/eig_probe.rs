use freeplay::analysis::linear::eigenvalues;
use freeplay::model::SectionParams;
fn main() {
    let p = SectionParams { a: -1.0/3.0, e: -0.1, sigma: 0.4, r: 0.4, mu: 50.0, inflow_states: 9 };
    for v in [0.3, 1.0, 1.5, 2.0, 2.2, 2.4, 2.5, 2.6, 2.7, 2.78] {
        let ev = eigenvalues(&p, v, 1.0).unwrap();
        let w = 20.0 * std::f64::consts::PI;
        let s: Vec<String> = ev.iter().filter(|z| z.im > 1e-6).map(|z| format!("f={:.3}Hz z={:.4}", z.im*w/(2.0*std::f64::consts::PI), -z.re/z.norm())).collect();
        println!("V={v} {}", s.join("  "));
    }
}
