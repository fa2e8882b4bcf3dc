//! `Surface` and `Fleet`: what the live node and replay step. Pure and
//! deterministic: model + RK4 (matrix form, integrate::semilinear) + detector + the inputs in force, advanced one
//! fixed step Δt at a time by the step index the caller passes. No clock, no
//! I/O, no allocation in [`Surface::step`].
//!
//! Step k covers [kΔt, (k+1)Δt). Its sample is the state at kΔt with the
//! inputs in force during step k; inputs applied between `step(k)` and
//! `step(k+1)` take effect at the start of step k+1.
//!
//! Divergence policy: if |θ| exceeds `divergence_limit_rad` (1 rad) or the
//! state stops being finite (a dead band above V_f grows without bound), the
//! surface is reset to its initial condition, the reset is counted, and the
//! status reads DIVERGENT (flag up) for one second of simulated time after
//! each reset. Nothing non-finite ever leaves a sample.

use std::sync::Arc;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::model::flutter::FlutterCurve;
use crate::excitation::atmosphere::Atmospheres;
use crate::excitation::turbulence::{check_scale_length, check_sigma_w, TurbulenceModel, TurbulenceSpec};
use crate::detect::{DampingTrend, Detector, DetectorConfig, FlutterState, Status, DETECTOR_FIELDS};
use crate::error::{Error, Result};
use crate::integrate::SemiLinearRk4;
use crate::model::{ModalBasis, PetersInflow, PhysicalScaling, Section, SectionParams, State, Stiffness, StiffnessLaw};

/// State size of the node's sections (N = 9 inflow states).
pub const NODE_STATE_SIZE: usize = 13;

/// Why an input was refused. The previous input stays in force.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum InputError {
    #[error("airspeed is not finite ({0})")]
    AirspeedNotFinite(f64),
    #[error("airspeed {0} m/s is negative")]
    AirspeedNegative(f64),
    #[error("airspeed {value} m/s is above the limit {limit} m/s")]
    AirspeedTooHigh { value: f64, limit: f64 },
    #[error("air density {value} kg/m^3 is outside [{min}, {max}]")]
    DensityOutOfRange { value: f64, min: f64, max: f64 },
    #[error("deflection is not finite ({0})")]
    DeflectionNotFinite(f64),
    #[error("deflection {value} rad is beyond ±{limit} rad")]
    DeflectionOutOfRange { value: f64, limit: f64 },
    #[error("gust velocity is not finite ({0})")]
    GustNotFinite(f64),
    #[error("gust velocity {value} m/s is beyond ±{limit} m/s")]
    GustTooLarge { value: f64, limit: f64 },
}

impl InputError {
    /// Causes, for counters and rate-limited logs.
    pub const CAUSES: [&'static str; 8] = [
        "airspeed_not_finite",
        "airspeed_negative",
        "airspeed_too_high",
        "density_out_of_range",
        "deflection_not_finite",
        "deflection_out_of_range",
        "gust_not_finite",
        "gust_too_large",
    ];

    pub fn cause(&self) -> usize {
        match self {
            InputError::AirspeedNotFinite(_) => 0,
            InputError::AirspeedNegative(_) => 1,
            InputError::AirspeedTooHigh { .. } => 2,
            InputError::DensityOutOfRange { .. } => 3,
            InputError::DeflectionNotFinite(_) => 4,
            InputError::DeflectionOutOfRange { .. } => 5,
            InputError::GustNotFinite(_) => 6,
            InputError::GustTooLarge { .. } => 7,
        }
    }
}

/// Limits of acceptable inputs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InputLimits {
    /// Highest accepted airspeed; `None` = 3 × the linear flutter airspeed.
    pub max_airspeed_m_s: Option<f64>,
    pub min_density_kg_m3: f64,
    pub max_density_kg_m3: f64,
    pub max_deflection_deg: f64,
    /// Largest |vertical gust| accepted on the gust topic, m/s.
    pub max_gust_m_s: f64,
}

impl Default for InputLimits {
    fn default() -> Self {
        Self { max_airspeed_m_s: None, min_density_kg_m3: 0.01, max_density_kg_m3: 3.0, max_deflection_deg: 30.0, max_gust_m_s: 30.0 }
    }
}

/// `divergence_limit_rad`: finite and > 0 (the configuration and the
/// parameter share these checks, so both refuse the same values).
pub fn check_divergence_limit(v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter { name: "divergence_limit_rad", value: v, reason: "must be finite and > 0" })
    }
}

/// `limits.max_airspeed_m_s`: finite and > 0.
pub fn check_max_airspeed(v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter { name: "limits.max_airspeed_m_s", value: v, reason: "must be finite and > 0" })
    }
}

/// `limits.max_deflection_deg`: in (0, 90].
pub fn check_max_deflection(v: f64) -> Result<()> {
    if v > 0.0 && v <= 90.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter { name: "limits.max_deflection_deg", value: v, reason: "must be in (0, 90] degrees" })
    }
}

impl InputLimits {
    fn validate(&self) -> Result<()> {
        if let Some(v) = self.max_airspeed_m_s {
            check_max_airspeed(v)?;
        }
        check_max_deflection(self.max_deflection_deg)?;
        if !(self.max_gust_m_s.is_finite() && self.max_gust_m_s > 0.0 && self.max_gust_m_s <= 100.0) {
            return Err(Error::InvalidParameter { name: "limits.max_gust_m_s", value: self.max_gust_m_s, reason: "must be in (0, 100] m/s" });
        }
        if !(self.min_density_kg_m3.is_finite() && self.min_density_kg_m3 > 0.0 && self.max_density_kg_m3.is_finite() && self.max_density_kg_m3 > self.min_density_kg_m3) {
            return Err(Error::InvalidParameter { name: "limits.min_density_kg_m3", value: self.min_density_kg_m3, reason: "densities must be finite, with 0 < min < max" });
        }
        Ok(())
    }
}

/// A run-time change as it takes effect (validated before, by
/// `crate::step::Tunables`). Plain data: it travels in the real-time
/// thread's inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Change {
    /// A detector threshold: `field` indexes [`crate::detect::DETECTOR_FIELDS`].
    Detector { surface: usize, field: u8, value: f64 },
    /// The surface's law, compiled (compiling allocates; the step must not).
    Stiffness { surface: usize, stiffness: Stiffness },
    DivergenceLimit(f64),
    StateDecimation(u64),
    StatusRate(f64),
    /// Input limits: checked by the adapter before inputs reach the core,
    /// so they take effect when accepted; recorded all the same.
    MaxAirspeed(f64),
    MaxDeflectionDeg(f64),
    /// A field of the turbulence of one surface, or of every surface.
    Turbulence { surface: Option<usize>, field: TurbulenceField, value: f64 },
}

/// The run-time fields of a surface's turbulence (its model is fixed at start).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TurbulenceField {
    Enabled,
    SigmaW,
    ScaleLength,
    Seed,
}

impl TurbulenceField {
    pub const ALL: [TurbulenceField; 4] = [TurbulenceField::Enabled, TurbulenceField::SigmaW, TurbulenceField::ScaleLength, TurbulenceField::Seed];

    /// The parameter's name (relative to the node or the surface).
    pub fn name(self) -> &'static str {
        match self {
            TurbulenceField::Enabled => "turbulence.enabled",
            TurbulenceField::SigmaW => "turbulence.sigma_w_m_s",
            TurbulenceField::ScaleLength => "turbulence.scale_length_m",
            TurbulenceField::Seed => "turbulence.seed",
        }
    }

    pub fn get(self, spec: &TurbulenceSpec) -> f64 {
        match self {
            TurbulenceField::Enabled => f64::from(u8::from(spec.enabled)),
            TurbulenceField::SigmaW => spec.sigma_w_m_s,
            TurbulenceField::ScaleLength => spec.scale_length_m,
            TurbulenceField::Seed => spec.seed as f64,
        }
    }

    /// `spec` with this field at `value`, validated.
    pub fn with(self, spec: TurbulenceSpec, value: f64) -> Result<TurbulenceSpec> {
        let invalid = |e: crate::excitation::turbulence::TurbulenceError| Error::InvalidParameter { name: self.name(), value, reason: match e {
            crate::excitation::turbulence::TurbulenceError::OutOfRange { reason, .. } => reason,
            crate::excitation::turbulence::TurbulenceError::Syntax { reason, .. } => reason,
        } };
        let mut s = spec;
        match self {
            TurbulenceField::Enabled => s.enabled = value != 0.0,
            TurbulenceField::SigmaW => {
                check_sigma_w(value).map_err(invalid)?;
                s.sigma_w_m_s = value;
            }
            TurbulenceField::ScaleLength => {
                check_scale_length(value).map_err(invalid)?;
                s.scale_length_m = value;
            }
            TurbulenceField::Seed => {
                if !((0.0..=9.007_199_254_740_992e15).contains(&value) && value.fract() == 0.0) {
                    return Err(Error::InvalidParameter { name: self.name(), value, reason: "must be a whole number from 0 to 2^53" });
                }
                s.seed = value as u64;
            }
        }
        Ok(s)
    }
}

/// A surface's departures from the fleet's turbulence (`[fleet.surfaces.turbulence]`):
/// each field given replaces the fleet's.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TurbulenceOverride {
    pub enabled: Option<bool>,
    pub model: Option<TurbulenceModel>,
    #[serde(deserialize_with = "crate::excitation::turbulence::optional_sigma_from_number_or_name", skip_serializing_if = "Option::is_none")]
    pub sigma_w_m_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scale_length_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

impl TurbulenceOverride {
    /// The fleet's turbulence with this surface's departures.
    pub fn apply(&self, fleet: TurbulenceSpec) -> TurbulenceSpec {
        TurbulenceSpec {
            enabled: self.enabled.unwrap_or(fleet.enabled),
            model: self.model.unwrap_or(fleet.model),
            sigma_w_m_s: self.sigma_w_m_s.unwrap_or(fleet.sigma_w_m_s),
            scale_length_m: self.scale_length_m.unwrap_or(fleet.scale_length_m),
            seed: self.seed.unwrap_or(fleet.seed),
        }
    }
}

/// One surface as configured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SurfaceSpec {
    /// Namespace of its topics (`/<name>/state`, …).
    pub name: String,
    pub stiffness: StiffnessLaw,
    /// Initial pitch, degrees (the rest starts at zero).
    pub theta0_deg: f64,
    pub detector: DetectorConfig,
    /// Where this surface's turbulence differs from the fleet's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub turbulence: Option<TurbulenceOverride>,
}

impl Default for SurfaceSpec {
    fn default() -> Self {
        Self {
            name: "stabilator".into(),
            stiffness: StiffnessLaw::FreePlay { delta_deg: 0.3 },
            theta0_deg: 1.0,
            detector: DetectorConfig::default(),
            turbulence: None,
        }
    }
}

impl SurfaceSpec {
    /// The turbulence this surface flies, given the fleet's.
    pub fn turbulence(&self, fleet: TurbulenceSpec) -> TurbulenceSpec {
        self.turbulence.map_or(fleet, |o| o.apply(fleet))
    }
}

/// What every surface of a fleet shares.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FleetSpec {
    pub section: SectionParams,
    pub scaling: PhysicalScaling,
    /// Step rate of the node (Δt = 1 / rate).
    pub step_rate_hz: f64,
    /// RK4 sub-steps per step.
    pub substeps: u32,
    /// Airspeed in force before the first airspeed message.
    pub initial_airspeed_m_s: f64,
    pub limits: InputLimits,
    /// |θ| beyond which a surface is reset (see the module docs).
    pub divergence_limit_rad: f64,
    /// The atmosphere's turbulence (off by default), for every surface
    /// but where a surface says otherwise.
    pub turbulence: TurbulenceSpec,
    pub surfaces: Vec<SurfaceSpec>,
}

impl Default for FleetSpec {
    fn default() -> Self {
        Self {
            section: SectionParams::default(),
            scaling: PhysicalScaling::default(),
            step_rate_hz: 1000.0,
            substeps: 2,
            initial_airspeed_m_s: 30.0,
            limits: InputLimits::default(),
            divergence_limit_rad: 1.0,
            turbulence: TurbulenceSpec::default(),
            surfaces: vec![SurfaceSpec::default()],
        }
    }
}

/// One step's output of one surface.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    pub surface: usize,
    pub step: u64,
    pub sim_time_s: f64,
    pub airspeed_m_s: f64,
    pub density_kg_m3: f64,
    pub reduced_velocity: f64,
    pub command_rad: f64,
    pub pitch_rad: f64,
    pub pitch_rate_rad_s: f64,
    pub plunge_m: f64,
    pub plunge_rate_m_s: f64,
    pub induced_flow_m_s: f64,
    /// The vertical gust flown over this step, m/s, positive down (the
    /// sense of the plunge): turbulence plus the measured gust input.
    pub gust_velocity_m_s: f64,
    pub status: Status,
    pub linear_flutter_airspeed_m_s: f64,
    pub flutter_margin: f64,
    /// Data-based: where the damping trend of the decays measured across
    /// the airspeeds flown reaches zero (NaN until known), and
    /// 1 − airspeed / that airspeed.
    pub measured_flutter_airspeed_m_s: f64,
    pub measured_flutter_margin: f64,
    pub resets: u64,
}

/// The linear flutter curve V_f(μ) of a slope over the density limits,
/// shared by every fleet of the process that asks for the same one:
/// replay, synthesis and tests build many fleets, and each curve costs
/// about a thousand eigen-analyses (`FlutterCurve::new`).
fn flutter_curve(params: &SectionParams, scaling: &PhysicalScaling, slope: f64, limits: &InputLimits) -> Result<Arc<FlutterCurve>> {
    type Key = [u64; 11];
    static CURVES: std::sync::Mutex<Vec<(Key, Arc<FlutterCurve>)>> = std::sync::Mutex::new(Vec::new());
    let mu_at = |rho: f64| scaling.mass_ratio(params.mu, rho);
    let (lo, hi) = (mu_at(limits.max_density_kg_m3), mu_at(limits.min_density_kg_m3));
    let key: Key = [params.a, params.e, params.sigma, params.r, params.mu, params.inflow_states as f64, slope, lo, hi, 0.0, 0.0].map(f64::to_bits);
    if let Some((_, c)) = CURVES.lock().unwrap_or_else(|p| p.into_inner()).iter().find(|(k, _)| *k == key) {
        return Ok(c.clone());
    }
    let curve = Arc::new(FlutterCurve::new(params, slope, lo, hi)?);
    CURVES.lock().unwrap_or_else(|p| p.into_inner()).push((key, curve.clone()));
    Ok(curve)
}

fn turbulence_reason(e: &crate::excitation::turbulence::TurbulenceError) -> &'static str {
    match e {
        crate::excitation::turbulence::TurbulenceError::OutOfRange { reason, .. } | crate::excitation::turbulence::TurbulenceError::Syntax { reason, .. } => reason,
    }
}

/// One simulated surface.
#[derive(Debug, Clone)]
pub struct Surface {
    pub name: String,
    index: usize,
    section: Section<NODE_STATE_SIZE>,
    x: State<NODE_STATE_SIZE>,
    x0: State<NODE_STATE_SIZE>,
    step_s: f64,
    detector: Detector,
    trend: DampingTrend,
    scaling: PhysicalScaling,
    mu_ref: f64,
    airspeed_m_s: f64,
    density_kg_m3: f64,
    command_rad: f64,
    flutter: Arc<FlutterCurve>,
    /// V_f at the density in force, m/s (looked up when the density changes).
    flutter_airspeed_m_s: f64,
    divergence_limit_rad: f64,
    resets: u64,
    divergent_until_step: u64,
    /// The surface's atmosphere (its turbulence) in the fleet's.
    atmosphere: usize,
    /// The measured gust in force (the gust topic), m/s.
    measured_gust_m_s: f64,
    /// Whether a non-zero measured gust has come in since the start.
    measured_gust_seen: bool,
    /// 1/(b ω_θ): w̄ = w_g / (b ω_θ), a multiply on the step's path.
    inverse_velocity_scale: f64,
}

impl Surface {
    fn new(index: usize, spec: &SurfaceSpec, fleet: &FleetSpec, basis: Arc<ModalBasis>, flutter: Arc<FlutterCurve>, stiffness: Stiffness, atmosphere: usize) -> Self {
        let rho = fleet.scaling.reference_density_kg_m3;
        let v = fleet.scaling.reduced_velocity(fleet.initial_airspeed_m_s);
        let mut section = Section::with_basis(&fleet.section, basis, stiffness, v);
        let x0 = section.initial_state(spec.theta0_deg.to_radians());
        section.reset_branch(&x0);
        let step_s = 1.0 / fleet.step_rate_hz;
        Self {
            name: spec.name.clone(),
            index,
            section,
            x: x0,
            x0,
            step_s,
            detector: Detector::new(spec.detector),
            trend: DampingTrend::default(),
            scaling: fleet.scaling,
            mu_ref: fleet.section.mu,
            airspeed_m_s: fleet.initial_airspeed_m_s,
            density_kg_m3: rho,
            command_rad: 0.0,
            flutter_airspeed_m_s: fleet.scaling.airspeed_m_s(flutter.at(fleet.section.mu)),
            flutter,
            divergence_limit_rad: fleet.divergence_limit_rad,
            resets: 0,
            divergent_until_step: 0,
            atmosphere,
            measured_gust_m_s: 0.0,
            measured_gust_seen: false,
            inverse_velocity_scale: 1.0 / fleet.scaling.velocity_scale_m_s(),
        }
    }

    /// Sets airspeed and density (already validated by the fleet).
    fn apply_air_data(&mut self, airspeed_m_s: f64, density_kg_m3: f64) {
        self.airspeed_m_s = airspeed_m_s;
        self.density_kg_m3 = density_kg_m3;
        let mu = self.scaling.mass_ratio(self.mu_ref, density_kg_m3);
        if mu != self.section.params().mu {
            self.flutter_airspeed_m_s = self.scaling.airspeed_m_s(self.flutter.at(mu));
        }
        self.section.set_flight_condition(self.scaling.reduced_velocity(airspeed_m_s), mu);
    }

    fn apply_command(&mut self, command_rad: f64) {
        if command_rad != self.command_rad {
            self.detector.excite();
        }
        self.command_rad = command_rad;
        self.section.set_command(command_rad, &self.x);
    }

    /// Back to the initial condition: the state, the stiffness branch, the
    /// detector and the damping trend (the inputs in force stay).
    fn reset(&mut self) {
        self.x = self.x0;
        self.section.reset_branch(&self.x);
        self.detector.reset();
        self.trend = DampingTrend::default();
        self.divergent_until_step = 0;
    }

    /// Takes a run-time change (validated by [`crate::step::Tunables`]).
    fn apply_change(&mut self, change: &Change) {
        match *change {
            Change::Detector { field, value, .. } => {
                let mut config = *self.detector.config();
                (DETECTOR_FIELDS[field as usize].set)(&mut config, value);
                self.detector.set_config(config);
            }
            // The flutter table stays: the change kept the law's slope.
            Change::Stiffness { stiffness, .. } => self.section.set_stiffness(stiffness, &self.x),
            Change::DivergenceLimit(v) => self.divergence_limit_rad = v,
            _ => {}
        }
    }

    /// Linear flutter airspeed at `density_kg_m3` (from the flutter curve:
    /// exact at the reference density, within 1e-7 elsewhere).
    pub fn linear_flutter_airspeed_m_s(&self, density_kg_m3: f64) -> f64 {
        self.scaling.airspeed_m_s(self.flutter.at(self.scaling.mass_ratio(self.mu_ref, density_kg_m3)))
    }


    /// The sample at the start of step `k`, then advances over step k.
    /// `turbulence_m_s`: the gust of this surface's atmosphere over step k.
    pub fn step(&mut self, k: u64, stepper: &SemiLinearRk4<NODE_STATE_SIZE>, turbulence_m_s: f64) -> Sample {
        // The gust held over this step: turbulence, then the measured input.
        let gust_m_s = turbulence_m_s + self.measured_gust_m_s;
        self.section.set_gust(gust_m_s * self.inverse_velocity_scale);
        let b = self.scaling.semi_chord_m;
        let omega = self.scaling.omega_theta_rad_s();
        let sim_time_s = k as f64 * self.step_s;
        let mut status = *self.detector.update(sim_time_s, self.x[1]);
        if k < self.divergent_until_step {
            status.state = FlutterState::Divergent;
            status.flag = true;
            status.period = 0;
        }
        let v_f = self.flutter_airspeed_m_s;
        self.trend.observe(self.airspeed_m_s, &status);
        let measured_v_f = self.trend.predicted_flutter_airspeed_m_s();
        let sample = Sample {
            surface: self.index,
            step: k,
            sim_time_s,
            airspeed_m_s: self.airspeed_m_s,
            density_kg_m3: self.density_kg_m3,
            reduced_velocity: self.section.reduced_velocity(),
            command_rad: self.command_rad,
            pitch_rad: self.x[1],
            pitch_rate_rad_s: self.x[3] * omega,
            plunge_m: self.x[0] * b,
            plunge_rate_m_s: self.x[2] * b * omega,
            induced_flow_m_s: self.section.physical_induced_flow(&self.x) * b * omega,
            gust_velocity_m_s: gust_m_s,
            status,
            linear_flutter_airspeed_m_s: v_f,
            flutter_margin: if v_f.is_finite() { 1.0 - self.airspeed_m_s / v_f } else { 1.0 },
            measured_flutter_airspeed_m_s: measured_v_f,
            measured_flutter_margin: 1.0 - self.airspeed_m_s / measured_v_f,
            resets: self.resets,
        };
        stepper.advance(&mut self.section, &mut self.x);
        if !(self.x.iter().all(|v| v.is_finite()) && self.x[1].abs() <= self.divergence_limit_rad) {
            self.x = self.x0;
            self.section.reset_branch(&self.x);
            self.detector.reset();
            self.resets += 1;
            self.divergent_until_step = k + 1 + (1.0 / self.step_s).round() as u64;
        }
        sample
    }
}

/// Every surface of a node, stepped together.
#[derive(Debug, Clone)]
pub struct Fleet {
    pub spec: FleetSpec,
    surfaces: Vec<Surface>,
    max_airspeed_m_s: f64,
    /// The RK4 step of the fleet's section at the current air data
    /// (integrate::semilinear), shared by every surface.
    stepper: SemiLinearRk4<NODE_STATE_SIZE>,
    /// The turbulence: one atmosphere per distinct specification, shared
    /// by the surfaces that fly it (excitation::atmosphere).
    atmospheres: Atmospheres,
}

impl Fleet {
    /// Builds the fleet (allocates; eigen-analysis for the flutter tables).
    pub fn new(spec: FleetSpec) -> Result<Self> {
        spec.section.validate()?;
        spec.scaling.validate()?;
        if spec.section.inflow_states + 4 != NODE_STATE_SIZE {
            return Err(Error::UnsupportedInflowStates { requested: spec.section.inflow_states, max: 9 });
        }
        if !(spec.step_rate_hz.is_finite() && spec.step_rate_hz > 0.0 && spec.step_rate_hz <= 100_000.0) {
            return Err(Error::InvalidParameter { name: "step_rate_hz", value: spec.step_rate_hz, reason: "must be in (0, 100000]" });
        }
        check_divergence_limit(spec.divergence_limit_rad)?;
        spec.limits.validate()?;
        if spec.surfaces.is_empty() {
            return Err(Error::InvalidParameter { name: "surfaces", value: 0.0, reason: "configure at least one surface" });
        }
        for (i, s) in spec.surfaces.iter().enumerate() {
            if s.name.is_empty() || !s.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') || s.name.starts_with(|c: char| c.is_ascii_digit()) {
                return Err(Error::InvalidParameter { name: "surface name", value: i as f64, reason: "names are ROS 2 name tokens: letters, digits, underscores, not starting with a digit" });
            }
            if spec.surfaces[..i].iter().any(|o| o.name == s.name) {
                return Err(Error::InvalidParameter { name: "surface name", value: i as f64, reason: "surface names must be unique" });
            }
            s.detector.validate()?;
            s.turbulence(spec.turbulence).validate().map_err(|e| Error::InvalidParameter { name: "turbulence", value: i as f64, reason: turbulence_reason(&e) })?;
        }
        spec.turbulence.validate().map_err(|e| Error::InvalidParameter { name: "turbulence", value: 0.0, reason: turbulence_reason(&e) })?;
        let basis = Arc::new(ModalBasis::new(&PetersInflow::new(spec.section.inflow_states)?)?);
        let mut curves: Vec<(f64, Arc<FlutterCurve>)> = Vec::new();
        let mut surfaces = Vec::with_capacity(spec.surfaces.len());
        let step_s = 1.0 / spec.step_rate_hz;
        let mut atmospheres = Atmospheres::new(step_s, spec.initial_airspeed_m_s, spec.surfaces.len());
        for (i, s) in spec.surfaces.iter().enumerate() {
            let stiffness = s.stiffness.compile()?;
            let slope = stiffness.linearisation_slope();
            let curve = match curves.iter().find(|(sl, _)| *sl == slope) {
                Some((_, c)) => c.clone(),
                None => {
                    let c = flutter_curve(&spec.section, &spec.scaling, slope, &spec.limits)?;
                    curves.push((slope, c.clone()));
                    c
                }
            };
            let atmosphere = atmospheres.join(s.turbulence(spec.turbulence));
            surfaces.push(Surface::new(i, s, &spec, basis.clone(), curve, stiffness, atmosphere));
        }
        let reference_vf = surfaces[0].flutter_airspeed_m_s;
        let max_airspeed_m_s = spec.limits.max_airspeed_m_s.unwrap_or(3.0 * reference_vf);
        // Every surface flies the same section at the same air data, and the
        // RK4 table does not depend on the stiffness law: one for the fleet.
        let stepper = SemiLinearRk4::new(&surfaces[0].section, spec.scaling.tau(step_s), spec.substeps);
        let mut fleet = Self { spec, surfaces, max_airspeed_m_s, stepper, atmospheres };
        fleet.update_random_forcing();
        Ok(fleet)
    }

    pub fn surfaces(&self) -> &[Surface] {
        &self.surfaces
    }

    /// Highest airspeed accepted.
    pub fn max_airspeed_m_s(&self) -> f64 {
        self.max_airspeed_m_s
    }

    /// The input checks as a copyable value, for the adapter threads (the
    /// fleet itself lives on the real-time thread).
    pub fn validator(&self) -> Validator {
        Validator { limits: self.spec.limits, reference_density_kg_m3: self.spec.scaling.reference_density_kg_m3, max_airspeed_m_s: self.max_airspeed_m_s }
    }
}

/// The input checks of a fleet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Validator {
    limits: InputLimits,
    reference_density_kg_m3: f64,
    max_airspeed_m_s: f64,
}

impl Validator {
    /// Takes an input-limit change (validated by [`crate::step::Tunables`]).
    pub fn apply_change(&mut self, change: &Change) {
        match *change {
            Change::MaxAirspeed(v) => self.max_airspeed_m_s = v,
            Change::MaxDeflectionDeg(v) => self.limits.max_deflection_deg = v,
            _ => {}
        }
    }

    /// Validates air data: a density of 0 or NaN means the configured one.
    pub fn validate_air_data(&self, airspeed_m_s: f64, density_kg_m3: f64) -> std::result::Result<(f64, f64), InputError> {
        if !airspeed_m_s.is_finite() {
            return Err(InputError::AirspeedNotFinite(airspeed_m_s));
        }
        if airspeed_m_s < 0.0 {
            return Err(InputError::AirspeedNegative(airspeed_m_s));
        }
        if airspeed_m_s > self.max_airspeed_m_s {
            return Err(InputError::AirspeedTooHigh { value: airspeed_m_s, limit: self.max_airspeed_m_s });
        }
        let l = &self.limits;
        let density = if density_kg_m3 == 0.0 || density_kg_m3.is_nan() { self.reference_density_kg_m3 } else { density_kg_m3 };
        if !(density >= l.min_density_kg_m3 && density <= l.max_density_kg_m3) {
            return Err(InputError::DensityOutOfRange { value: density, min: l.min_density_kg_m3, max: l.max_density_kg_m3 });
        }
        Ok((airspeed_m_s, density))
    }

    /// Validates a measured gust (m/s, positive down).
    pub fn validate_gust(&self, gust_velocity_m_s: f64) -> std::result::Result<f64, InputError> {
        if !gust_velocity_m_s.is_finite() {
            return Err(InputError::GustNotFinite(gust_velocity_m_s));
        }
        if gust_velocity_m_s.abs() > self.limits.max_gust_m_s {
            return Err(InputError::GustTooLarge { value: gust_velocity_m_s, limit: self.limits.max_gust_m_s });
        }
        Ok(gust_velocity_m_s)
    }

    /// Validates a deflection command.
    pub fn validate_command(&self, deflection_rad: f64) -> std::result::Result<f64, InputError> {
        if !deflection_rad.is_finite() {
            return Err(InputError::DeflectionNotFinite(deflection_rad));
        }
        let limit = self.limits.max_deflection_deg.to_radians();
        if deflection_rad.abs() > limit {
            return Err(InputError::DeflectionOutOfRange { value: deflection_rad, limit });
        }
        Ok(deflection_rad)
    }
}

impl FleetSpec {
    /// The surface names in fleet order (topic namespaces, channel order).
    pub fn surface_names(&self) -> Vec<String> {
        self.surfaces.iter().map(|s| s.name.clone()).collect()
    }
}

impl Fleet {
    /// The surface names in fleet order.
    pub fn names(&self) -> Vec<String> {
        self.spec.surface_names()
    }

    /// Applies validated air data to every surface (takes effect at the next step).
    pub fn apply_air_data(&mut self, airspeed_m_s: f64, density_kg_m3: f64) {
        for s in &mut self.surfaces {
            s.apply_air_data(airspeed_m_s, density_kg_m3);
        }
        if let Some(first) = self.surfaces.first() {
            self.stepper.update(&first.section);
        }
        // The frozen field: each filter's time constant follows L/U.
        self.atmospheres.set_airspeed(airspeed_m_s);
    }

    /// Applies a validated measured gust (m/s, positive down) to every
    /// surface: it holds until the next, on top of any turbulence.
    pub fn apply_gust(&mut self, gust_velocity_m_s: f64) {
        for s in &mut self.surfaces {
            s.measured_gust_m_s = gust_velocity_m_s;
        }
        self.update_random_forcing();
    }

    /// Tells each surface's detector whether it is randomly forced: its
    /// turbulence is on, or a measured gust has come in (an externally
    /// generated or measured gust is random forcing too, and once one has
    /// come the stream is taken to go on).
    fn update_random_forcing(&mut self) {
        for s in &mut self.surfaces {
            s.measured_gust_seen |= s.measured_gust_m_s != 0.0;
            let forced = self.atmospheres.spec(s.atmosphere).is_active() || s.measured_gust_seen;
            s.detector.set_randomly_forced(forced);
        }
    }

    /// Applies a validated command to surface `index`.
    pub fn apply_command(&mut self, index: usize, deflection_rad: f64) {
        if let Some(s) = self.surfaces.get_mut(index) {
            s.apply_command(deflection_rad);
        }
    }

    /// Resets surface `index` to its initial condition.
    pub fn reset(&mut self, index: usize) {
        if let Some(s) = self.surfaces.get_mut(index) {
            s.reset();
        }
    }

    /// Applies a validated run-time change (those of the adapter or the
    /// router, e.g. the input limits, change nothing here). Allocation-free.
    pub fn apply_change(&mut self, change: &Change) {
        match *change {
            Change::Detector { surface, .. } | Change::Stiffness { surface, .. } => {
                if let Some(s) = self.surfaces.get_mut(surface) {
                    s.apply_change(change);
                }
            }
            Change::DivergenceLimit(v) => {
                self.spec.divergence_limit_rad = v;
                self.surfaces.iter_mut().for_each(|s| s.apply_change(change));
            }
            Change::Turbulence { surface: Some(i), field, value } => {
                let Some(s) = self.surfaces.get(i) else { return };
                let a = s.atmosphere;
                // Validated by `Tunables` before it got here.
                let Ok(spec) = field.with(*self.atmospheres.spec(a), value) else { return };
                let shared = self.surfaces.iter().enumerate().any(|(k, o)| k != i && o.atmosphere == a);
                self.surfaces[i].atmosphere = self.atmospheres.change_one(a, shared, spec);
            }
            Change::Turbulence { surface: None, field, value } => {
                if let Ok(spec) = field.with(self.spec.turbulence, value) {
                    self.spec.turbulence = spec;
                }
                self.atmospheres.change_all(|s| field.with(s, value).unwrap_or(s));
            }
            _ => {}
        }
        if matches!(change, Change::Turbulence { .. }) {
            self.update_random_forcing();
        }
    }

    /// The turbulence surface `i` flies now.
    pub fn turbulence_of(&self, i: usize) -> Option<&TurbulenceSpec> {
        self.surfaces.get(i).map(|s| self.atmospheres.spec(s.atmosphere))
    }

    /// How many distinct atmospheres the fleet flies (surfaces of one
    /// turbulence share one).
    pub fn atmospheres(&self) -> usize {
        self.atmospheres.len()
    }

    /// Steps every surface over step `k`, handing each sample to `out`.
    /// Allocation-free.
    pub fn step(&mut self, k: u64, mut out: impl FnMut(&Sample)) {
        self.atmospheres.begin_step();
        for s in &mut self.surfaces {
            let sample = s.step(k, &self.stepper, self.atmospheres.velocity_m_s(s.atmosphere));
            out(&sample);
        }
        self.atmospheres.end_step(k);
    }
}
