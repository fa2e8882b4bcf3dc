//! Probability of flutter as free play grows between maintenance checks
//! (thesis §4.9, docs/model.md §7).
//!
//! Cruise speed X is triangular on [0.7, 0.85]·V_D with mode 0.8·V_D, where
//! V_D = V_f / 1.15. Free play after t flight hours is Y(t) = A·g(t) degrees,
//! with g(t) = (e^{t/T} − 1)/(e − 1) (T = 5000 h, so Y = A at t = T) and A
//! gamma-distributed (k = 0.136, θ = 0.25°). The section flutters when
//! X > V_nf(Y). X and Y are independent, and maintenance resets the free
//! play to zero.
//!
//! For a V_nf that decreases with δ, P(flutter) = ∫ f_X(x)·P(A > δ*(x)/g(t)) dx
//! with δ*(x) = V_nf⁻¹(x). That is a smooth one-dimensional integral of the
//! gamma survival function, done by Gauss–Legendre on pieces split at the
//! triangle's mode and at the breakpoints of a tabulated V_nf. It is accurate
//! where Monte Carlo with 10⁴ samples sees no event at all.

use gauss_quad::GaussLegendre;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::Distribution;
use rayon::prelude::*;
use serde::Serialize;
use statrs::distribution::{Continuous, ContinuousCDF, Gamma, Triangular};

use crate::error::{Error, Result};

/// The probabilistic model's parameters; the default is the thesis case.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RiskParams {
    /// Linear flutter speed V_f (non-dimensional).
    pub linear_flutter_speed: f64,
    /// V_D = V_f / `dive_margin` (1.15 in the thesis).
    pub dive_margin: f64,
    /// Triangular cruise speed [min, mode, max] as fractions of V_D.
    pub cruise_fractions: [f64; 3],
    /// Gamma shape k of the free-play amplitude A.
    pub gamma_shape: f64,
    /// Gamma scale θ of A, degrees.
    pub gamma_scale_deg: f64,
    /// Growth time constant T of Y(t), flight hours (= the maintenance interval).
    pub growth_hours: f64,
}

impl Default for RiskParams {
    fn default() -> Self {
        Self {
            linear_flutter_speed: 2.782970,
            dive_margin: 1.15,
            cruise_fractions: [0.7, 0.8, 0.85],
            gamma_shape: 0.136,
            gamma_scale_deg: 0.25,
            growth_hours: 5000.0,
        }
    }
}

/// The nonlinear flutter speed as a function of free play (degrees).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum VnfLaw {
    /// V_nf(δ) = intercept + slope·δ (the thesis' fit: 2.7829 − 1.5983 δ).
    Line { intercept: f64, slope_per_deg: f64, valid_deg: [f64; 2] },
    /// Piecewise linear through (δ, V) points, δ ascending; extrapolated
    /// linearly beyond the table.
    Table { freeplay_deg: Vec<f64>, speed: Vec<f64> },
}

impl VnfLaw {
    /// The thesis line, fitted on its best-fit cubics for 0 ≤ δ ≤ 1°.
    pub fn thesis() -> Self {
        VnfLaw::Line { intercept: 2.7829, slope_per_deg: -1.5983, valid_deg: [0.0, 1.0] }
    }

    /// The δ range over which the law was fitted or computed.
    pub fn valid_deg(&self) -> [f64; 2] {
        match self {
            VnfLaw::Line { valid_deg, .. } => *valid_deg,
            VnfLaw::Table { freeplay_deg, .. } => [freeplay_deg[0], freeplay_deg[freeplay_deg.len() - 1]],
        }
    }

    /// V_nf(δ).
    pub fn speed(&self, delta_deg: f64) -> f64 {
        match self {
            VnfLaw::Line { intercept, slope_per_deg, .. } => intercept + slope_per_deg * delta_deg,
            VnfLaw::Table { freeplay_deg: d, speed: v } => {
                let n = d.len();
                let i = match d.iter().position(|&x| x > delta_deg) {
                    Some(0) => 0,
                    Some(i) => i - 1,
                    None => n - 2,
                };
                v[i] + (v[i + 1] - v[i]) * (delta_deg - d[i]) / (d[i + 1] - d[i])
            }
        }
    }

    /// δ*(V): the free play at which V_nf equals `v` (0 if v exceeds V_nf(0),
    /// +∞ if the law never falls to v).
    pub fn inverse(&self, v: f64) -> f64 {
        match self {
            VnfLaw::Line { intercept, slope_per_deg, .. } => ((v - intercept) / slope_per_deg).max(0.0),
            VnfLaw::Table { freeplay_deg: d, speed: s } => {
                if v >= s[0] {
                    return 0.0;
                }
                for i in 0..d.len() - 1 {
                    if v >= s[i + 1] {
                        return d[i] + (d[i + 1] - d[i]) * (v - s[i]) / (s[i + 1] - s[i]);
                    }
                }
                let n = d.len();
                let slope = (s[n - 1] - s[n - 2]) / (d[n - 1] - d[n - 2]);
                if slope >= 0.0 {
                    f64::INFINITY
                } else {
                    d[n - 1] + (v - s[n - 1]) / slope
                }
            }
        }
    }

    /// Speeds at which δ*(x) has a kink (for splitting the quadrature).
    fn breakpoints(&self) -> Vec<f64> {
        match self {
            VnfLaw::Line { .. } => Vec::new(),
            VnfLaw::Table { speed, .. } => speed.clone(),
        }
    }

    fn validate(&self) -> Result<()> {
        match self {
            VnfLaw::Line { slope_per_deg, .. } => {
                if *slope_per_deg >= 0.0 {
                    return Err(Error::InvalidParameter {
                        name: "vnf slope",
                        value: *slope_per_deg,
                        reason: "V_nf must fall as free play grows",
                    });
                }
            }
            VnfLaw::Table { freeplay_deg, speed } => {
                if freeplay_deg.len() < 2 || freeplay_deg.len() != speed.len() {
                    return Err(Error::Numerical { what: "a V_nf table needs at least two points".into() });
                }
                for w in speed.windows(2) {
                    if w[1] >= w[0] {
                        return Err(Error::Numerical {
                            what: format!("V_nf table is not decreasing in free play ({} then {})", w[0], w[1]),
                        });
                    }
                }
            }
        }
        Ok(())
    }
}

/// The distributions, built once.
#[derive(Debug, Clone)]
pub struct RiskModel {
    pub params: RiskParams,
    pub vnf: VnfLaw,
    cruise: Triangular,
    amplitude: Gamma,
}

/// A Monte Carlo estimate with its 95 % Wilson score interval.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MonteCarlo {
    pub samples: u64,
    pub events: u64,
    pub estimate: f64,
    pub ci95: [f64; 2],
    pub seed: u64,
    /// False when too few events were seen to resolve the probability
    /// (fewer than 10): the integral is then the answer.
    pub resolved: bool,
}

/// Wilson score interval at 95 %.
pub fn wilson_interval(events: u64, samples: u64) -> [f64; 2] {
    let z = 1.959963984540054;
    let n = samples as f64;
    let p = events as f64 / n;
    let denominator = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denominator;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denominator;
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// Events a Monte Carlo estimate needs before it is called resolved.
pub const MIN_RESOLVED_EVENTS: u64 = 10;

impl RiskModel {
    pub fn new(params: RiskParams, vnf: VnfLaw) -> Result<Self> {
        vnf.validate()?;
        let positive = |name: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidParameter { name, value, reason: "must be positive" })
            }
        };
        positive("linear_flutter_speed", params.linear_flutter_speed)?;
        positive("dive_margin", params.dive_margin)?;
        positive("gamma_shape", params.gamma_shape)?;
        positive("gamma_scale_deg", params.gamma_scale_deg)?;
        positive("growth_hours", params.growth_hours)?;
        let [lo, mode, hi] = params.cruise_fractions;
        if !(lo > 0.0 && lo <= mode && mode <= hi && lo < hi) {
            return Err(Error::InvalidParameter {
                name: "cruise_fractions",
                value: mode,
                reason: "need 0 < min <= mode <= max, min < max",
            });
        }
        let vd = params.linear_flutter_speed / params.dive_margin;
        let cruise = Triangular::new(lo * vd, hi * vd, mode * vd)
            .map_err(|e| Error::Numerical { what: format!("triangular distribution: {e}") })?;
        let amplitude = Gamma::new(params.gamma_shape, 1.0 / params.gamma_scale_deg)
            .map_err(|e| Error::Numerical { what: format!("gamma distribution: {e}") })?;
        Ok(Self { params, vnf, cruise, amplitude })
    }

    /// V_D.
    pub fn dive_speed(&self) -> f64 {
        self.params.linear_flutter_speed / self.params.dive_margin
    }

    /// The cruise-speed support [min, mode, max].
    pub fn cruise_support(&self) -> [f64; 3] {
        let vd = self.dive_speed();
        self.params.cruise_fractions.map(|f| f * vd)
    }

    /// g(t) = (e^{t/T} − 1)/(e − 1).
    pub fn growth_factor(&self, hours: f64) -> f64 {
        (hours / self.params.growth_hours).exp_m1() / (std::f64::consts::E - 1.0)
    }

    /// P(A ≤ δ) and P(A > δ): the free play at t = T (Y = A).
    pub fn amplitude_cdf(&self, delta_deg: f64) -> f64 {
        self.amplitude.cdf(delta_deg)
    }
    pub fn amplitude_sf(&self, delta_deg: f64) -> f64 {
        self.amplitude.sf(delta_deg)
    }

    /// Density of Y(t) at `delta_deg`.
    pub fn freeplay_density(&self, hours: f64, delta_deg: f64) -> f64 {
        let g = self.growth_factor(hours);
        if g <= 0.0 || delta_deg <= 0.0 {
            return 0.0;
        }
        self.amplitude.pdf(delta_deg / g) / g
    }

    /// Density of the cruise speed.
    pub fn cruise_density(&self, v: f64) -> f64 {
        self.cruise.pdf(v)
    }

    /// P(flutter) after `hours` since maintenance, by Gauss–Legendre quadrature.
    pub fn probability(&self, hours: f64) -> f64 {
        let g = self.growth_factor(hours);
        let [lo, mode, hi] = self.cruise_support();
        let mut cuts = vec![lo, mode, hi];
        cuts.extend(self.vnf.breakpoints().into_iter().filter(|v| *v > lo && *v < hi));
        cuts.sort_by(f64::total_cmp);
        cuts.dedup();
        let rule = GaussLegendre::new(std::num::NonZeroUsize::new(48).expect("48 > 0"));
        let survival = |x: f64| {
            let delta = self.vnf.inverse(x);
            if delta <= 0.0 {
                1.0
            } else if g <= 0.0 || !delta.is_finite() {
                0.0
            } else {
                self.amplitude.sf(delta / g)
            }
        };
        cuts.windows(2)
            .filter(|w| w[1] > w[0])
            .map(|w| rule.integrate(w[0], w[1], |x| self.cruise.pdf(x) * survival(x)))
            .sum::<f64>()
            .clamp(0.0, 1.0)
    }

    /// Monte Carlo estimate with `samples` draws from `seed`. Deterministic
    /// for a given seed whatever the thread count: fixed chunks, each its own
    /// ChaCha stream.
    pub fn monte_carlo(&self, hours: f64, samples: u64, seed: u64) -> MonteCarlo {
        const CHUNK: u64 = 1 << 16;
        let g = self.growth_factor(hours);
        let [lo, mode, hi] = self.cruise_support();
        let cruise = rand_distr::Triangular::new(lo, hi, mode).expect("validated in new");
        let amplitude = rand_distr::Gamma::new(self.params.gamma_shape, self.params.gamma_scale_deg).expect("validated in new");
        let chunks = samples.div_ceil(CHUNK);
        let events: u64 = (0..chunks)
            .into_par_iter()
            .map(|c| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(c);
                let n = CHUNK.min(samples - c * CHUNK);
                (0..n)
                    .filter(|_| {
                        let x: f64 = cruise.sample(&mut rng);
                        let a: f64 = amplitude.sample(&mut rng);
                        x > self.vnf.speed(a * g)
                    })
                    .count() as u64
            })
            .sum();
        MonteCarlo {
            samples,
            events,
            estimate: events as f64 / samples as f64,
            ci95: wilson_interval(events, samples),
            seed,
            resolved: events >= MIN_RESOLVED_EVENTS,
        }
    }

    /// Flight hours after maintenance until P(flutter) reaches `target`
    /// (bisection; P grows with t). `None` if not reached by `max_hours`.
    pub fn hours_to(&self, target: f64, max_hours: f64) -> Option<f64> {
        if !(target > 0.0 && target < 1.0) || self.probability(max_hours) < target {
            return None;
        }
        let (mut lo, mut hi) = (0.0, max_hours);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if self.probability(mid) >= target {
                hi = mid;
            } else {
                lo = mid;
            }
            if hi - lo < 1e-6 * max_hours.max(1.0) {
                break;
            }
        }
        Some(0.5 * (lo + hi))
    }
}

/// V_nf(δ) computed by the project: for each δ on `grid_deg`, the onset of
/// LCO of the best-fit cubic of that dead band. With C₃ > 0 the cubic is
/// hardening and its Hopf bifurcation supercritical, so the onset is the
/// linear flutter speed of the spring slope C₁(δ).
pub fn model_vnf(section: &crate::model::SectionParams, grid_deg: &[f64], range_deg: f64) -> Result<VnfLaw> {
    use crate::analysis::linear::{flutter_analysis, FlutterSearch};
    let speeds: Vec<f64> = grid_deg
        .par_iter()
        .map(|&delta| -> Result<f64> {
            let (c1, _) = crate::model::best_fit_cubic(delta, range_deg)?;
            flutter_analysis(section, c1, &FlutterSearch::default())?
                .flutter_speed
                .ok_or_else(|| Error::Numerical { what: format!("no flutter below V = 10 for the best-fit cubic of {delta} deg") })
        })
        .collect::<Result<_>>()?;
    Ok(VnfLaw::Table { freeplay_deg: grid_deg.to_vec(), speed: speeds })
}
