//! The linear flutter speed of a section: eigenvalues of the system
//! linearised with a spring slope, and the first airspeed with a complex
//! eigenvalue in the right half plane. In the model (not in `analysis`)
//! because the surfaces' V_f(μ) table needs it and the core must not reach
//! up into the offline analyses; `analysis::linear` builds divergence and
//! the full report on it.

use nalgebra::Complex;
use serde::Serialize;

use crate::error::Result;
use crate::model::{LinearModel, SectionParams};

/// Eigenvalues (d/dτ) of the system linearised with spring slope `slope`,
/// sorted by real part, largest first. Computed in the block-modal
/// coordinates ([`LinearModel::modal`]), which keep their digits at large N.
pub fn eigenvalues(params: &SectionParams, reduced_velocity: f64, slope: f64) -> Result<Vec<Complex<f64>>> {
    let model = LinearModel::modal(params, reduced_velocity)?;
    let mut ev: Vec<Complex<f64>> = model.jacobian(slope).complex_eigenvalues().iter().copied().collect();
    ev.sort_by(|p, q| q.re.total_cmp(&p.re).then(q.im.total_cmp(&p.im)));
    Ok(ev)
}

/// How the flutter and divergence speeds are searched for: a sweep in `step`
/// from `step` to `max_speed`, then bisection down to `tolerance` (the thesis
/// swept in 1e-3 and refined to 1e-6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FlutterSearch {
    pub max_speed: f64,
    pub step: f64,
    pub tolerance: f64,
}

impl Default for FlutterSearch {
    fn default() -> Self {
        Self { max_speed: 10.0, step: 1e-3, tolerance: 1e-10 }
    }
}
pub(crate) fn oscillatory_growth(params: &SectionParams, v: f64, slope: f64) -> Result<(f64, f64)> {
    // Largest real part among complex eigenvalues, and that eigenvalue's frequency.
    let ev = eigenvalues(params, v, slope)?;
    let scale = ev.iter().map(|z| z.norm()).fold(1.0, f64::max);
    let mut best = (f64::NEG_INFINITY, 0.0);
    for z in ev {
        if z.im.abs() > 1e-9 * scale && z.re > best.0 {
            best = (z.re, z.im.abs());
        }
    }
    Ok(best)
}
/// Bisection of [lo, hi] (stable at lo, unstable at hi) down to `tolerance`.
pub(crate) fn bisect(mut lo: f64, mut hi: f64, tolerance: f64, unstable: &dyn Fn(f64) -> Result<bool>) -> Result<f64> {
    while hi - lo > tolerance {
        let mid = 0.5 * (lo + hi);
        if unstable(mid)? {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Ok(0.5 * (lo + hi))
}
/// Only the flutter speed (no divergence search, stops at the first
/// crossing): what the node's V_f(μ) table needs, at a fraction of the cost of
/// [`flutter_analysis`], which sweeps det J all the way to `max_speed`.
pub fn flutter_speed(params: &SectionParams, slope: f64, search: &FlutterSearch) -> Result<Option<f64>> {
    params.validate()?;
    let unstable = |v: f64| -> Result<bool> { Ok(oscillatory_growth(params, v, slope)?.0 > 0.0) };
    let steps = (search.max_speed / search.step).round() as usize;
    let mut previous = search.step;
    for i in 2..=steps {
        let v = i as f64 * search.step;
        if unstable(v)? {
            return bisect(previous, v, search.tolerance, &unstable).map(Some);
        }
        previous = v;
    }
    Ok(None)
}
