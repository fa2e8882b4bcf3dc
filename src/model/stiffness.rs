//! Pitch stiffness laws M(x), x = θ − θ_c (docs/model.md §4, thesis §2.2.1).
//!
//! Two types: [`StiffnessLaw`] is what a user writes (`freeplay:0.3`, angles
//! in degrees, kept exactly as given so a recorded configuration rebuilds the
//! identical law), and [`Stiffness`] is its compiled form in radians that the
//! right-hand side evaluates.
//!
//! Non-smooth laws are piecewise linear. The integrators never step across a
//! kink: each law is evaluated on a [`Branch`] (its smooth extension past the
//! kink), exposes *guards* that stay non-negative while the branch is valid,
//! and says which branch follows when a guard crosses zero. That is the
//! switching-point location of Conner et al. / Hénon that the thesis needed.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::{Error, Result};

/// Number of guard functions a law may have: lower kink, upper kink, and the
/// direction of travel (hysteresis only).
pub const GUARD_COUNT: usize = 3;

/// A stiffness law as the user specifies it (angles in degrees).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum StiffnessLaw {
    /// M(x) = x.
    #[default]
    Linear,
    /// M(x) = C₁x + C₃x³, x in radians (thesis eq. 3.55).
    Cubic { c1: f64, c3_per_rad2: f64 },
    /// Dead band of half-width δ: 0 inside, slope 1 outside (eq. 2.17).
    FreePlay { delta_deg: f64 },
    /// tanh-smoothed dead band (eq. 2.19); `sharpness_per_rad` is ε.
    Smooth { delta_deg: f64, sharpness_per_rad: f64 },
    /// Preloaded free play (eq. 2.22): slope `inner_slope` on
    /// [α_f, α_f + δ], slope 1 outside, moment `preload_deg` at α_f.
    Preload { preload_deg: f64, start_deg: f64, delta_deg: f64, inner_slope: f64 },
    /// Hysteresis box (eq. 2.21): width δ, offset α_f, moment M₀, slope 1
    /// outside; the branch depends on the direction of travel.
    Hysteresis { delta_deg: f64, offset_deg: f64, preload_deg: f64 },
    /// Least-squares cubic of the dead band δ over ±`range_deg` (thesis §4.7.2).
    BestFit { delta_deg: f64, range_deg: f64 },
}

/// The compiled law, in radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stiffness {
    Linear,
    Cubic { c1: f64, c3: f64 },
    DeadBand { delta: f64 },
    Smooth { delta: f64, eps: f64 },
    Preload { m0: f64, alpha_f: f64, delta: f64, mf: f64 },
    Hysteresis { delta: f64, alpha_f: f64, m0: f64 },
}

/// Which smooth piece of a piecewise law is in force. `piece` is −1, 0 or +1
/// (below, inside, above the gap); `increasing` is the direction of travel,
/// which only the hysteresis law reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Branch {
    pub piece: i8,
    pub increasing: bool,
}

/// Best-fit cubic of a dead band of half-width `delta_deg`: the continuous
/// least-squares fit of C₁x + C₃x³ to the dead band over |x| ≤ `range_deg`,
/// x in degrees. Returns (C₁, C₃ per deg²). Closed form of the 2×2 normal
/// equations; by symmetry only [0, R] is integrated.
pub fn best_fit_cubic(delta_deg: f64, range_deg: f64) -> Result<(f64, f64)> {
    if !(delta_deg.is_finite() && delta_deg >= 0.0) {
        return Err(Error::InvalidParameter { name: "delta_deg", value: delta_deg, reason: "free play must be >= 0" });
    }
    if !(range_deg.is_finite() && range_deg > delta_deg) {
        return Err(Error::InvalidParameter {
            name: "range_deg",
            value: range_deg,
            reason: "the fit range must exceed the free play",
        });
    }
    let (r, d) = (range_deg, delta_deg);
    let i2 = r.powi(3) / 3.0;
    let i4 = r.powi(5) / 5.0;
    let i6 = r.powi(7) / 7.0;
    let j1 = (r.powi(3) - d.powi(3)) / 3.0 - d * (r.powi(2) - d.powi(2)) / 2.0;
    let j3 = (r.powi(5) - d.powi(5)) / 5.0 - d * (r.powi(4) - d.powi(4)) / 4.0;
    let det = i2 * i6 - i4 * i4;
    let c1 = (j1 * i6 - j3 * i4) / det;
    let c3 = (i2 * j3 - i4 * j1) / det;
    Ok((c1, c3))
}

impl StiffnessLaw {
    /// Converts to the radian form the model evaluates, validating the numbers.
    pub fn compile(&self) -> Result<Stiffness> {
        let spec = self.to_string();
        let bad = |reason: &str| Error::BadStiffnessSpec { spec: spec.clone(), reason: reason.to_string() };
        let all_finite = |vals: &[f64]| vals.iter().all(|v| v.is_finite());
        Ok(match *self {
            StiffnessLaw::Linear => Stiffness::Linear,
            StiffnessLaw::Cubic { c1, c3_per_rad2 } => {
                if !all_finite(&[c1, c3_per_rad2]) {
                    return Err(bad("coefficients must be finite"));
                }
                Stiffness::Cubic { c1, c3: c3_per_rad2 }
            }
            StiffnessLaw::FreePlay { delta_deg } => {
                if !(delta_deg.is_finite() && delta_deg >= 0.0) {
                    return Err(bad("free play must be a finite angle >= 0 degrees"));
                }
                Stiffness::DeadBand { delta: delta_deg.to_radians() }
            }
            StiffnessLaw::Smooth { delta_deg, sharpness_per_rad } => {
                if !(delta_deg.is_finite() && delta_deg >= 0.0) {
                    return Err(bad("free play must be a finite angle >= 0 degrees"));
                }
                if !(sharpness_per_rad.is_finite() && sharpness_per_rad > 0.0) {
                    return Err(bad("sharpness epsilon must be positive (per radian)"));
                }
                Stiffness::Smooth { delta: delta_deg.to_radians(), eps: sharpness_per_rad }
            }
            StiffnessLaw::Preload { preload_deg, start_deg, delta_deg, inner_slope } => {
                if !all_finite(&[preload_deg, start_deg, delta_deg, inner_slope]) || delta_deg < 0.0 {
                    return Err(bad("preload needs finite M0, alpha_f, delta >= 0 and slope"));
                }
                Stiffness::Preload {
                    m0: preload_deg.to_radians(),
                    alpha_f: start_deg.to_radians(),
                    delta: delta_deg.to_radians(),
                    mf: inner_slope,
                }
            }
            StiffnessLaw::Hysteresis { delta_deg, offset_deg, preload_deg } => {
                if !all_finite(&[delta_deg, offset_deg, preload_deg]) || delta_deg < 0.0 {
                    return Err(bad("hysteresis needs finite delta >= 0, alpha_f and M0"));
                }
                Stiffness::Hysteresis {
                    delta: delta_deg.to_radians(),
                    alpha_f: offset_deg.to_radians(),
                    m0: preload_deg.to_radians(),
                }
            }
            StiffnessLaw::BestFit { delta_deg, range_deg } => {
                let (c1, c3_per_deg2) = best_fit_cubic(delta_deg, range_deg).map_err(|e| bad(&e.to_string()))?;
                let deg_per_rad = 180.0 / std::f64::consts::PI;
                Stiffness::Cubic { c1, c3: c3_per_deg2 * deg_per_rad * deg_per_rad }
            }
        })
    }
}

impl Stiffness {
    /// True for laws with a continuous slope everywhere (no guards).
    pub fn is_smooth(&self) -> bool {
        matches!(self, Stiffness::Linear | Stiffness::Cubic { .. } | Stiffness::Smooth { .. })
    }

    /// Slope used for the linear (eigenvalue) analysis: the slope at zero
    /// deflection for smooth laws, the slope outside the gap (1) for the
    /// free-play family, whose linear flutter speed is that of the linear
    /// spring (docs/model.md §8: "above V_f the dead band system is linear
    /// outside the gap").
    pub fn linearisation_slope(&self) -> f64 {
        match *self {
            Stiffness::Linear => 1.0,
            Stiffness::Cubic { c1, .. } => c1,
            Stiffness::Smooth { delta, eps } => {
                // d/dx at 0 of ½[1 − tanh(ε(x+δ))](x+δ) + ½[1 + tanh(ε(x−δ))](x−δ).
                let t = (eps * delta).tanh();
                let sech2 = 1.0 - t * t;
                1.0 - t + eps * delta * sech2
            }
            Stiffness::DeadBand { .. } | Stiffness::Preload { .. } | Stiffness::Hysteresis { .. } => 1.0,
        }
    }

    /// The branch that holds at deflection `x_rad` moving at `rate` (used
    /// at the start of a run and after an input jump). A zero rate keeps the
    /// direction of `previous`.
    pub fn branch_at(&self, x_rad: f64, rate: f64, previous: Branch) -> Branch {
        let increasing = if rate > 0.0 {
            true
        } else if rate < 0.0 {
            false
        } else {
            previous.increasing
        };
        let piece = |lo: f64, hi: f64| -> i8 {
            if x_rad < lo {
                -1
            } else if x_rad > hi {
                1
            } else {
                0
            }
        };
        match *self {
            Stiffness::Linear | Stiffness::Cubic { .. } | Stiffness::Smooth { .. } => Branch { piece: 0, increasing },
            Stiffness::DeadBand { delta } => Branch { piece: piece(-delta, delta), increasing },
            Stiffness::Preload { alpha_f, delta, .. } => Branch { piece: piece(alpha_f, alpha_f + delta), increasing },
            Stiffness::Hysteresis { delta, alpha_f, .. } => {
                let (lo, hi) = if increasing { (alpha_f, alpha_f + delta) } else { (-alpha_f - delta, -alpha_f) };
                Branch { piece: piece(lo, hi), increasing }
            }
        }
    }

    /// M(x) on the given branch, extended smoothly past its kinks.
    #[inline(always)]
    pub fn moment_on(&self, x: f64, branch: Branch) -> f64 {
        match *self {
            Stiffness::Linear => x,
            Stiffness::Cubic { c1, c3 } => (c3 * x).mul_add(x * x, c1 * x),
            Stiffness::Smooth { delta, eps } => {
                0.5 * (1.0 - (eps * (x + delta)).tanh()) * (x + delta)
                    + 0.5 * (1.0 + (eps * (x - delta)).tanh()) * (x - delta)
            }
            Stiffness::DeadBand { delta } => match branch.piece {
                0 => 0.0,
                p if p > 0 => x - delta,
                _ => x + delta,
            },
            Stiffness::Preload { m0, alpha_f, delta, mf } => match branch.piece {
                0 => m0 + mf * (x - alpha_f),
                p if p > 0 => m0 + x - alpha_f + delta * (mf - 1.0),
                _ => m0 + x - alpha_f,
            },
            Stiffness::Hysteresis { delta, alpha_f, m0 } => match (branch.increasing, branch.piece) {
                (true, 0) => m0,
                (true, p) if p > 0 => x - alpha_f - delta + m0,
                (true, _) => x - alpha_f + m0,
                (false, 0) => -m0,
                (false, p) if p > 0 => x + alpha_f - m0,
                (false, _) => x + alpha_f + delta - m0,
            },
        }
    }

    /// M(x) with the branch chosen from x alone (direction from `rate`):
    /// the law as a plain function, for plots and fits.
    pub fn moment(&self, x: f64, rate: f64) -> f64 {
        self.moment_on(x, self.branch_at(x, rate, Branch { piece: 0, increasing: true }))
    }

    /// Guard values on `branch`: each stays ≥ 0 while the branch is valid.
    /// [0]: above the lower kink, [1]: below the upper kink, [2]: moving in
    /// the branch's direction (hysteresis). Unused guards are +1.
    #[inline]
    pub fn guards(&self, x: f64, rate: f64, branch: Branch) -> [f64; GUARD_COUNT] {
        let interval = |lo: f64, hi: f64| -> [f64; 2] {
            match branch.piece {
                0 => [x - lo, hi - x],
                p if p > 0 => [x - hi, 1.0],
                _ => [1.0, lo - x],
            }
        };
        match *self {
            Stiffness::Linear | Stiffness::Cubic { .. } | Stiffness::Smooth { .. } => [1.0; GUARD_COUNT],
            Stiffness::DeadBand { delta } => {
                let [g0, g1] = interval(-delta, delta);
                [g0, g1, 1.0]
            }
            Stiffness::Preload { alpha_f, delta, .. } => {
                let [g0, g1] = interval(alpha_f, alpha_f + delta);
                [g0, g1, 1.0]
            }
            Stiffness::Hysteresis { delta, alpha_f, .. } => {
                let (lo, hi) = if branch.increasing { (alpha_f, alpha_f + delta) } else { (-alpha_f - delta, -alpha_f) };
                let [g0, g1] = interval(lo, hi);
                [g0, g1, if branch.increasing { rate } else { -rate }]
            }
        }
    }

    /// The branch that follows when guard `guard` of `branch` crosses zero
    /// at deflection `x`.
    pub fn cross(&self, branch: Branch, guard: usize, x: f64) -> Branch {
        match guard {
            0 => Branch { piece: (branch.piece - 1).max(-1), ..branch },
            1 => Branch { piece: (branch.piece + 1).min(1), ..branch },
            _ => {
                // Reversal: the other direction's pieces, located by x.
                let flipped = Branch { increasing: !branch.increasing, ..branch };
                let rate = if flipped.increasing { 1.0 } else { -1.0 };
                self.branch_at(x, rate, flipped)
            }
        }
    }
}

// ---- the SPEC syntax: `linear`, `cubic:C1,C3`, `freeplay:D`, … ----

impl fmt::Display for StiffnessLaw {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // `{}` on f64 prints the shortest string that parses back to the same
        // bits, so Display/FromStr round-trips exactly (replay depends on it).
        match *self {
            StiffnessLaw::Linear => write!(f, "linear"),
            StiffnessLaw::Cubic { c1, c3_per_rad2 } => write!(f, "cubic:{c1},{c3_per_rad2}"),
            StiffnessLaw::FreePlay { delta_deg } => write!(f, "freeplay:{delta_deg}"),
            StiffnessLaw::Smooth { delta_deg, sharpness_per_rad } => write!(f, "smooth:{delta_deg},{sharpness_per_rad}"),
            StiffnessLaw::Preload { preload_deg, start_deg, delta_deg, inner_slope } => {
                write!(f, "preload:{preload_deg},{start_deg},{delta_deg},{inner_slope}")
            }
            StiffnessLaw::Hysteresis { delta_deg, offset_deg, preload_deg } => {
                write!(f, "hysteresis:{delta_deg},{offset_deg},{preload_deg}")
            }
            StiffnessLaw::BestFit { delta_deg, range_deg } => write!(f, "bestfit:{delta_deg},{range_deg}"),
        }
    }
}

/// The syntax, for `--help` texts.
pub const STIFFNESS_SYNTAX: &str = "linear | cubic:C1,C3 (x in rad) | freeplay:DELTA_DEG | smooth:DELTA_DEG,EPS_PER_RAD | \
preload:M0_DEG,ALPHA_F_DEG,DELTA_DEG,SLOPE | hysteresis:DELTA_DEG,ALPHA_F_DEG,M0_DEG | bestfit:DELTA_DEG[,RANGE_DEG=3]";

impl FromStr for StiffnessLaw {
    type Err = Error;

    fn from_str(spec: &str) -> Result<Self> {
        let spec_trim = spec.trim();
        let bad = |reason: String| Error::BadStiffnessSpec { spec: spec_trim.to_string(), reason };
        let (name, args) = match spec_trim.split_once(':') {
            Some((n, a)) => (n.trim(), Some(a)),
            None => (spec_trim, None),
        };
        let numbers: Vec<f64> = match args {
            None => Vec::new(),
            Some(a) => a
                .split(',')
                .map(|s| {
                    let s = s.trim();
                    s.parse::<f64>().map_err(|_| bad(format!("`{s}` is not a number")))
                })
                .collect::<Result<_>>()?,
        };
        if numbers.iter().any(|v| !v.is_finite()) {
            return Err(bad("numbers must be finite".into()));
        }
        let want = |n: usize| -> Result<()> {
            if numbers.len() == n {
                Ok(())
            } else {
                Err(bad(format!("`{name}` takes {n} number(s), got {}; syntax: {STIFFNESS_SYNTAX}", numbers.len())))
            }
        };
        let law = match name {
            "linear" => {
                want(0)?;
                StiffnessLaw::Linear
            }
            "cubic" => {
                want(2)?;
                StiffnessLaw::Cubic { c1: numbers[0], c3_per_rad2: numbers[1] }
            }
            "freeplay" | "deadband" => {
                want(1)?;
                StiffnessLaw::FreePlay { delta_deg: numbers[0] }
            }
            "smooth" => {
                want(2)?;
                StiffnessLaw::Smooth { delta_deg: numbers[0], sharpness_per_rad: numbers[1] }
            }
            "preload" => {
                want(4)?;
                StiffnessLaw::Preload {
                    preload_deg: numbers[0],
                    start_deg: numbers[1],
                    delta_deg: numbers[2],
                    inner_slope: numbers[3],
                }
            }
            "hysteresis" => {
                want(3)?;
                StiffnessLaw::Hysteresis { delta_deg: numbers[0], offset_deg: numbers[1], preload_deg: numbers[2] }
            }
            "bestfit" => {
                if numbers.len() == 1 {
                    StiffnessLaw::BestFit { delta_deg: numbers[0], range_deg: 3.0 }
                } else {
                    want(2)?;
                    StiffnessLaw::BestFit { delta_deg: numbers[0], range_deg: numbers[1] }
                }
            }
            other => return Err(bad(format!("unknown law `{other}`; syntax: {STIFFNESS_SYNTAX}"))),
        };
        law.compile()?;
        Ok(law)
    }
}

impl Serialize for StiffnessLaw {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        serializer.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for StiffnessLaw {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        let text = String::deserialize(deserializer)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}
