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

use crate::model::{flutter_speed, FlutterSearch};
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
}

impl InputError {
    /// Causes, for counters and rate-limited logs.
    pub const CAUSES: [&'static str; 6] =
        ["airspeed_not_finite", "airspeed_negative", "airspeed_too_high", "density_out_of_range", "deflection_not_finite", "deflection_out_of_range"];

    pub fn cause(&self) -> usize {
        match self {
            InputError::AirspeedNotFinite(_) => 0,
            InputError::AirspeedNegative(_) => 1,
            InputError::AirspeedTooHigh { .. } => 2,
            InputError::DensityOutOfRange { .. } => 3,
            InputError::DeflectionNotFinite(_) => 4,
            InputError::DeflectionOutOfRange { .. } => 5,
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
}

impl Default for InputLimits {
    fn default() -> Self {
        Self { max_airspeed_m_s: None, min_density_kg_m3: 0.01, max_density_kg_m3: 3.0, max_deflection_deg: 30.0 }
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
}

impl Default for SurfaceSpec {
    fn default() -> Self {
        Self {
            name: "stabilator".into(),
            stiffness: StiffnessLaw::FreePlay { delta_deg: 0.3 },
            theta0_deg: 1.0,
            detector: DetectorConfig::default(),
        }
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

/// Linear flutter airspeed versus mass ratio, tabulated once per law slope
/// (the eigen-analysis allocates, so it stays out of the step).
#[derive(Debug, Clone)]
struct FlutterTable {
    mu: Vec<f64>,
    airspeed_m_s: Vec<f64>,
}

impl FlutterTable {
    fn new(params: &SectionParams, scaling: &PhysicalScaling, slope: f64, limits: &InputLimits) -> Result<Self> {
        let mu_at = |rho: f64| scaling.mass_ratio(params.mu, rho);
        let (lo, hi) = (mu_at(limits.max_density_kg_m3), mu_at(limits.min_density_kg_m3));
        let n = 24;
        let search = FlutterSearch { max_speed: 10.0, step: 1e-2, tolerance: 1e-7 };
        let mut mu = Vec::with_capacity(n);
        let mut airspeed = Vec::with_capacity(n);
        for i in 0..n {
            let m = lo * (hi / lo).powf(i as f64 / (n - 1) as f64);
            let p = SectionParams { mu: m, ..*params };
            let v = flutter_speed(&p, slope, &search)?.unwrap_or(f64::INFINITY);
            mu.push(m);
            airspeed.push(scaling.airspeed_m_s(v));
        }
        Ok(Self { mu, airspeed_m_s: airspeed })
    }

    fn at(&self, mu: f64) -> f64 {
        let i = self.mu.partition_point(|&m| m < mu).clamp(1, self.mu.len() - 1);
        let (m0, m1) = (self.mu[i - 1], self.mu[i]);
        let w = ((mu - m0) / (m1 - m0)).clamp(0.0, 1.0);
        self.airspeed_m_s[i - 1] + w * (self.airspeed_m_s[i] - self.airspeed_m_s[i - 1])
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
    flutter: Arc<FlutterTable>,
    divergence_limit_rad: f64,
    resets: u64,
    divergent_until_step: u64,
}

impl Surface {
    fn new(index: usize, spec: &SurfaceSpec, fleet: &FleetSpec, basis: Arc<ModalBasis>, flutter: Arc<FlutterTable>, stiffness: Stiffness) -> Self {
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
            flutter,
            divergence_limit_rad: fleet.divergence_limit_rad,
            resets: 0,
            divergent_until_step: 0,
        }
    }

    /// Sets airspeed and density (already validated by the fleet).
    fn apply_air_data(&mut self, airspeed_m_s: f64, density_kg_m3: f64) {
        self.airspeed_m_s = airspeed_m_s;
        self.density_kg_m3 = density_kg_m3;
        let mu = self.scaling.mass_ratio(self.mu_ref, density_kg_m3);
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

    /// Linear flutter airspeed at `density_kg_m3` (from the tabulated V_f(μ)).
    pub fn linear_flutter_airspeed_m_s(&self, density_kg_m3: f64) -> f64 {
        self.flutter.at(self.scaling.mass_ratio(self.mu_ref, density_kg_m3))
    }

    /// The sample at the start of step `k`, then advances over step k.
    pub fn step(&mut self, k: u64, stepper: &SemiLinearRk4<NODE_STATE_SIZE>) -> Sample {
        let b = self.scaling.semi_chord_m;
        let omega = self.scaling.omega_theta_rad_s();
        let sim_time_s = k as f64 * self.step_s;
        let mut status = *self.detector.update(sim_time_s, self.x[1]);
        if k < self.divergent_until_step {
            status.state = FlutterState::Divergent;
            status.flag = true;
            status.period = 0;
        }
        let v_f = self.flutter.at(self.section.params().mu);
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
            induced_flow_m_s: self.section.induced_flow(&self.x) * b * omega,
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
        }
        let basis = Arc::new(ModalBasis::new(&PetersInflow::new(spec.section.inflow_states)?)?);
        let mut tables: Vec<(f64, Arc<FlutterTable>)> = Vec::new();
        let mut surfaces = Vec::with_capacity(spec.surfaces.len());
        for (i, s) in spec.surfaces.iter().enumerate() {
            let stiffness = s.stiffness.compile()?;
            let slope = stiffness.linearisation_slope();
            let table = match tables.iter().find(|(sl, _)| *sl == slope) {
                Some((_, t)) => t.clone(),
                None => {
                    let t = Arc::new(FlutterTable::new(&spec.section, &spec.scaling, slope, &spec.limits)?);
                    tables.push((slope, t.clone()));
                    t
                }
            };
            surfaces.push(Surface::new(i, s, &spec, basis.clone(), table, stiffness));
        }
        let reference_vf = surfaces[0].flutter.at(spec.section.mu);
        let max_airspeed_m_s = spec.limits.max_airspeed_m_s.unwrap_or(3.0 * reference_vf);
        // Every surface flies the same section at the same air data, and the
        // RK4 table does not depend on the stiffness law: one for the fleet.
        let stepper = SemiLinearRk4::new(&surfaces[0].section, spec.scaling.tau(1.0 / spec.step_rate_hz), spec.substeps);
        Ok(Self { spec, surfaces, max_airspeed_m_s, stepper })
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
            _ => {}
        }
    }

    /// Steps every surface over step `k`, handing each sample to `out`.
    /// Allocation-free.
    pub fn step(&mut self, k: u64, mut out: impl FnMut(&Sample)) {
        for s in &mut self.surfaces {
            let sample = s.step(k, &self.stepper);
            out(&sample);
        }
    }
}
