//! Section constants (non-dimensional, thesis Table 3.1) and the physical
//! scaling that turns airspeed and density into reduced velocity and mass ratio
//! (docs/model.md §5–6).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Largest number of Peters inflow states the crate supports. The b-coefficients
/// grow like C(2N, N); past 16 they reach 1e8 and the model is no more accurate.
pub const MAX_INFLOW_STATES: usize = 16;

/// Non-dimensional constants of the typical section. The default is the
/// thesis case (docs/model.md §5): a = −1/3, e = −1/10, σ = 2/5, r = 2/5, μ = 50, N = 9.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SectionParams {
    /// Elastic-axis position, semi-chords aft of mid-chord.
    pub a: f64,
    /// Centre-of-mass position, semi-chords aft of mid-chord.
    pub e: f64,
    /// Plunge-to-pitch natural frequency ratio ω_h/ω_θ.
    pub sigma: f64,
    /// Radius of gyration about the elastic axis, in semi-chords.
    pub r: f64,
    /// Mass ratio m/(πρb²).
    pub mu: f64,
    /// Number of Peters inflow states N.
    pub inflow_states: usize,
}

impl Default for SectionParams {
    fn default() -> Self {
        Self {
            a: -1.0 / 3.0,
            e: -0.1,
            sigma: 0.4,
            r: 0.4,
            mu: 50.0,
            inflow_states: 9,
        }
    }
}

impl SectionParams {
    /// Static unbalance x_θ = e − a (semi-chords).
    pub fn x_theta(&self) -> f64 {
        self.e - self.a
    }

    /// r², the squared radius of gyration.
    pub fn r2(&self) -> f64 {
        self.r * self.r
    }

    /// Checks every constant; the error names the first one out of range.
    pub fn validate(&self) -> Result<()> {
        let finite = |name, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(Error::InvalidParameter { name, value, reason: "must be finite" })
            }
        };
        finite("a", self.a)?;
        finite("e", self.e)?;
        finite("sigma", self.sigma)?;
        finite("r", self.r)?;
        finite("mu", self.mu)?;
        if !(-1.0..=1.0).contains(&self.a) {
            return Err(Error::InvalidParameter {
                name: "a",
                value: self.a,
                reason: "the elastic axis must lie on the chord (-1 <= a <= 1)",
            });
        }
        if !(-1.0..=1.0).contains(&self.e) {
            return Err(Error::InvalidParameter {
                name: "e",
                value: self.e,
                reason: "the centre of mass must lie on the chord (-1 <= e <= 1)",
            });
        }
        if self.sigma <= 0.0 {
            return Err(Error::InvalidParameter {
                name: "sigma",
                value: self.sigma,
                reason: "the frequency ratio must be positive",
            });
        }
        if self.r <= 0.0 {
            return Err(Error::InvalidParameter {
                name: "r",
                value: self.r,
                reason: "the radius of gyration must be positive",
            });
        }
        if self.mu <= 0.0 {
            return Err(Error::InvalidParameter {
                name: "mu",
                value: self.mu,
                reason: "the mass ratio must be positive",
            });
        }
        let x_theta = self.x_theta();
        if self.r2() <= x_theta * x_theta {
            return Err(Error::InvalidParameter {
                name: "r",
                value: self.r,
                reason: "r^2 must exceed x_theta^2 = (e - a)^2, or the mass matrix is not positive definite",
            });
        }
        if self.inflow_states < 1 || self.inflow_states > MAX_INFLOW_STATES {
            return Err(Error::UnsupportedInflowStates {
                requested: self.inflow_states,
                max: MAX_INFLOW_STATES,
            });
        }
        Ok(())
    }
}

/// Physical size of the section, for the live node (docs/model.md §6). The default
/// is a sensible stabilator: b = 0.5 m, f_θ = 10 Hz, μ = 50 at sea-level density.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhysicalScaling {
    /// Semi-chord b.
    pub semi_chord_m: f64,
    /// Pitch natural frequency f_θ (ω_θ = 2π f_θ).
    pub pitch_frequency_hz: f64,
    /// Density at which `SectionParams::mu` holds.
    pub reference_density_kg_m3: f64,
}

impl Default for PhysicalScaling {
    fn default() -> Self {
        Self {
            semi_chord_m: 0.5,
            pitch_frequency_hz: 10.0,
            reference_density_kg_m3: 1.225,
        }
    }
}

impl PhysicalScaling {
    /// Checks that every size is positive and finite.
    pub fn validate(&self) -> Result<()> {
        for (name, value) in [
            ("semi_chord_m", self.semi_chord_m),
            ("pitch_frequency_hz", self.pitch_frequency_hz),
            ("reference_density_kg_m3", self.reference_density_kg_m3),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(Error::InvalidParameter { name, value, reason: "must be positive and finite" });
            }
        }
        Ok(())
    }

    /// ω_θ in rad/s.
    pub fn omega_theta_rad_s(&self) -> f64 {
        2.0 * std::f64::consts::PI * self.pitch_frequency_hz
    }

    /// b ω_θ, the airspeed of unit reduced velocity.
    pub fn velocity_scale_m_s(&self) -> f64 {
        self.semi_chord_m * self.omega_theta_rad_s()
    }

    /// V = U / (b ω_θ).
    pub fn reduced_velocity(&self, airspeed_m_s: f64) -> f64 {
        airspeed_m_s / self.velocity_scale_m_s()
    }

    /// U = V b ω_θ.
    pub fn airspeed_m_s(&self, reduced_velocity: f64) -> f64 {
        reduced_velocity * self.velocity_scale_m_s()
    }

    /// μ(ρ) = μ_ref ρ_ref / ρ: the mass ratio scales inversely with density.
    pub fn mass_ratio(&self, mu_ref: f64, density_kg_m3: f64) -> f64 {
        mu_ref * self.reference_density_kg_m3 / density_kg_m3
    }

    /// Non-dimensional time τ = ω_θ t.
    pub fn tau(&self, time_s: f64) -> f64 {
        time_s * self.omega_theta_rad_s()
    }
}
