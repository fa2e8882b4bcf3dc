//! Linear stability: eigenvalues of the system linearised with the spring
//! slope of the law, the flutter speed (first V with a complex eigenvalue in
//! the right half plane), the divergence speed (a real eigenvalue through
//! zero), and the static equilibria of the nonlinear law.

use serde::Serialize;

use crate::error::{Error, Result};
use crate::model::flutter::{bisect, oscillatory_growth};
pub use crate::model::flutter::{eigenvalues, flutter_speed, FlutterSearch};
use crate::model::{LinearModel, SectionParams, Stiffness};
/// Linear flutter and divergence of a section (non-dimensional).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlutterAnalysis {
    /// Spring slope the system was linearised with.
    pub spring_slope: f64,
    /// First V with a complex eigenvalue of positive real part.
    pub flutter_speed: Option<f64>,
    /// ω/ω_θ of that eigenvalue at the flutter speed.
    pub flutter_frequency: Option<f64>,
    /// First V at which a real eigenvalue crosses zero (static divergence).
    pub divergence_speed: Option<f64>,
    pub search: FlutterSearch,
}
fn jacobian_determinant(params: &SectionParams, v: f64, slope: f64) -> Result<f64> {
    Ok(LinearModel::modal(params, v)?.jacobian(slope).determinant())
}
/// Sweeps V for the first flutter and divergence speeds, then refines each by
/// bisection. Divergence is found from sign changes of det J(V): complex
/// pairs contribute |λ|² > 0, so only a real eigenvalue through zero flips it.
pub fn flutter_analysis(params: &SectionParams, slope: f64, search: &FlutterSearch) -> Result<FlutterAnalysis> {
    params.validate()?;
    if !(search.step > 0.0 && search.max_speed > search.step && search.tolerance > 0.0) {
        return Err(Error::InvalidParameter {
            name: "search",
            value: search.step,
            reason: "need 0 < step < max_speed and a positive tolerance",
        });
    }
    let flutter_at = |v: f64| -> Result<bool> { Ok(oscillatory_growth(params, v, slope)?.0 > 0.0) };
    let det0 = jacobian_determinant(params, search.step, slope)?;
    let diverged_at = |v: f64| -> Result<bool> { Ok(jacobian_determinant(params, v, slope)?.signum() != det0.signum()) };

    let refine = |lo: f64, hi: f64, unstable: &dyn Fn(f64) -> Result<bool>| bisect(lo, hi, search.tolerance, unstable);

    let mut flutter_speed = None;
    let mut divergence_speed = None;
    let steps = (search.max_speed / search.step).round() as usize;
    let mut previous = search.step;
    for i in 2..=steps {
        let v = i as f64 * search.step;
        if flutter_speed.is_none() && flutter_at(v)? {
            flutter_speed = Some(refine(previous, v, &flutter_at)?);
        }
        if divergence_speed.is_none() && diverged_at(v)? {
            divergence_speed = Some(refine(previous, v, &diverged_at)?);
        }
        if flutter_speed.is_some() && divergence_speed.is_some() {
            break;
        }
        previous = v;
    }
    let flutter_frequency = match flutter_speed {
        Some(v) => Some(oscillatory_growth(params, v, slope)?.1),
        None => None,
    };
    Ok(FlutterAnalysis { spring_slope: slope, flutter_speed, flutter_frequency, divergence_speed, search: *search })
}

/// Static equilibria of the nonlinear section at reduced velocity `v` with
/// command θ_c: at rest the inflow vanishes and the structural rows reduce
/// to μr² M(θ − θ_c) = V²(1 + 2a) θ and h̄ = −2V²θ/(μσ²). Returns the pitch
/// of every root in |θ| ≤ 90°, found by a scan in 1e-4 rad and refinement.
pub fn static_equilibria(params: &SectionParams, stiffness: &Stiffness, v: f64, commanded_rad: f64) -> Vec<f64> {
    let k_aero = v * v * (1.0 + 2.0 * params.a);
    let mu_r2 = params.mu * params.r2();
    let residual = |theta: f64| mu_r2 * stiffness.moment(theta - commanded_rad, 0.0) - k_aero * theta;
    let limit = std::f64::consts::FRAC_PI_2;
    let grid = 1e-4;
    let n = (2.0 * limit / grid) as i64;
    let mut roots: Vec<f64> = Vec::new();
    let mut prev_theta = -limit;
    let mut prev = residual(prev_theta);
    for i in 1..=n {
        let theta = -limit + i as f64 * grid;
        let now = residual(theta);
        if now == 0.0 {
            roots.push(theta);
        } else if prev != 0.0 && (prev < 0.0) != (now < 0.0) {
            roots.push(crate::integrate::dense::illinois(residual, prev_theta, theta, prev, now));
        }
        prev_theta = theta;
        prev = now;
    }
    roots.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    roots
}
