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

/// The linear flutter speed V_f(μ) over a range of mass ratios (the node's
/// densities), for one spring slope: exact at the reference μ, and within
/// 1e-7 relative everywhere in the range (docs/model.md §6).
///
/// Why a table, computed once at start: the step must not run an
/// eigen-analysis (it allocates and takes milliseconds), and a density
/// change takes effect at a step boundary. The table is adaptive: nodes in
/// log μ, each an exact flutter speed (bisection to 1e-10, continued from
/// its neighbour, so it follows the mode that flutters first at the
/// reference μ), interval halved until the cubic interpolation of ln V_f
/// in ln μ agrees with the exact value at the interval's middle to 1e-7.
/// The reference μ is a node, so there the value is the exact one.
#[derive(Debug, Clone, PartialEq)]
pub struct FlutterCurve {
    log_mu: Vec<f64>,
    /// ln V_f at each node (+∞: no flutter below [`FlutterCurve::MAX_SPEED`]).
    log_speed: Vec<f64>,
    reference_mu: f64,
    reference_speed: f64,
}

impl FlutterCurve {
    /// Past this reduced velocity a flutter speed is taken as none.
    pub const MAX_SPEED: f64 = 100.0;
    /// Relative agreement of the interpolation with exact values.
    pub const TOLERANCE: f64 = 1e-7;

    /// The curve of `params` (μ = the reference) with `slope`, over
    /// [`mu_lo`, `mu_hi`] (which should hold the reference μ).
    pub fn new(params: &SectionParams, slope: f64, mu_lo: f64, mu_hi: f64) -> Result<Self> {
        params.validate()?;
        let reference_mu = params.mu;
        let at = |mu: f64| SectionParams { mu, ..*params };
        let search = FlutterSearch { max_speed: 10.0, step: 1e-2, tolerance: 1e-10 };
        let reference_speed = match flutter_speed(params, slope, &search)? {
            Some(v) => v,
            None => flutter_speed(params, slope, &FlutterSearch { max_speed: Self::MAX_SPEED, step: 0.1, tolerance: 1e-10 })?.unwrap_or(f64::INFINITY),
        };
        let (lo, hi) = (mu_lo.min(reference_mu).ln(), mu_hi.max(reference_mu).ln());
        // Initial nodes: every 0.25 in ln μ (about 28 % in μ), and the reference.
        let count = ((hi - lo) / 0.25).ceil().max(1.0) as usize;
        let mut grid: Vec<f64> = (0..=count).map(|i| lo + (hi - lo) * i as f64 / count as f64).collect();
        grid.push(reference_mu.ln());
        grid.sort_by(f64::total_cmp);
        grid.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
        let reference_index = grid.iter().position(|m| (*m - reference_mu.ln()).abs() < 1e-12).expect("the reference is a node");
        grid[reference_index] = reference_mu.ln();
        let mut speed = vec![f64::NAN; grid.len()];
        speed[reference_index] = reference_speed;
        // Continue outward from the reference, each node from its neighbour.
        for i in (reference_index + 1)..grid.len() {
            speed[i] = continued_speed(&at(grid[i].exp()), slope, speed[i - 1])?;
        }
        for i in (0..reference_index).rev() {
            speed[i] = continued_speed(&at(grid[i].exp()), slope, speed[i + 1])?;
        }
        let mut curve = Self { log_mu: grid, log_speed: speed.iter().map(|v| v.ln()).collect(), reference_mu, reference_speed };
        // Refine: halve each interval whose middle the interpolation misses.
        for _ in 0..12 {
            let mut inserted = Vec::new();
            for i in 0..curve.log_mu.len() - 1 {
                let mid = 0.5 * (curve.log_mu[i] + curve.log_mu[i + 1]);
                let guess = curve.at(mid.exp());
                let near = if guess.is_finite() { guess } else { curve.log_speed[i].exp() };
                let exact = continued_speed(&at(mid.exp()), slope, near)?;
                let agree = if exact.is_finite() && guess.is_finite() { ((guess - exact) / exact).abs() <= Self::TOLERANCE } else { exact == guess };
                if !agree {
                    inserted.push((mid, exact));
                }
            }
            if inserted.is_empty() {
                break;
            }
            for (m, v) in inserted {
                let k = curve.log_mu.partition_point(|x| *x < m);
                curve.log_mu.insert(k, m);
                curve.log_speed.insert(k, v.ln());
            }
        }
        Ok(curve)
    }

    /// The reference μ and its exact flutter speed.
    pub fn reference(&self) -> (f64, f64) {
        (self.reference_mu, self.reference_speed)
    }

    /// Nodes in the table.
    pub fn nodes(&self) -> usize {
        self.log_mu.len()
    }

    /// V_f at mass ratio `mu` (clamped to the range); +∞ where the section
    /// does not flutter below [`Self::MAX_SPEED`]. Allocation-free.
    pub fn at(&self, mu: f64) -> f64 {
        if mu == self.reference_mu {
            return self.reference_speed;
        }
        let n = self.log_mu.len();
        if n == 1 {
            return self.reference_speed;
        }
        let x = mu.ln().clamp(self.log_mu[0], self.log_mu[n - 1]);
        let i = self.log_mu.partition_point(|m| *m < x).clamp(1, n - 1);
        // The four nodes around [i − 1, i] (three or two at an edge).
        let first = i.saturating_sub(2).min(n.saturating_sub(4));
        let last = (first + 4).min(n);
        let nodes = first..last;
        if self.log_speed[nodes.clone()].iter().any(|v| !v.is_finite()) {
            // Next to a node without flutter: the nearer node's value.
            let near = if x - self.log_mu[i - 1] < self.log_mu[i] - x { i - 1 } else { i };
            return self.log_speed[near].exp();
        }
        // Lagrange through the nodes, in (ln μ, ln V_f).
        let mut value = 0.0;
        for j in nodes.clone() {
            let mut w = 1.0;
            for k in nodes.clone() {
                if k != j {
                    w *= (x - self.log_mu[k]) / (self.log_mu[j] - self.log_mu[k]);
                }
            }
            value += w * self.log_speed[j];
        }
        value.exp()
    }
}

/// The flutter speed near `near` (a neighbour's): a bracket around it,
/// widened until stable below and unstable above, then bisection to 1e-10.
fn continued_speed(params: &SectionParams, slope: f64, near: f64) -> Result<f64> {
    let unstable = |v: f64| -> Result<bool> { Ok(oscillatory_growth(params, v, slope)?.0 > 0.0) };
    if !near.is_finite() {
        // No flutter at the neighbour: look again, coarsely, over the whole range.
        let search = FlutterSearch { max_speed: FlutterCurve::MAX_SPEED, step: 0.1, tolerance: 1e-10 };
        return Ok(flutter_speed(params, slope, &search)?.unwrap_or(f64::INFINITY));
    }
    let mut width = 0.02;
    loop {
        let lo = near * (1.0 - width);
        let hi = (near * (1.0 + width)).min(FlutterCurve::MAX_SPEED);
        let (lo_unstable, hi_unstable) = (unstable(lo)?, unstable(hi)?);
        if !lo_unstable && hi_unstable {
            return bisect(lo, hi, 1e-10, &unstable);
        }
        if width >= 0.9 || (!hi_unstable && hi >= FlutterCurve::MAX_SPEED) {
            let search = FlutterSearch { max_speed: FlutterCurve::MAX_SPEED, step: 0.05, tolerance: 1e-10 };
            return Ok(flutter_speed(params, slope, &search)?.unwrap_or(f64::INFINITY));
        }
        width = (width * 3.0).min(0.9);
    }
}
