//! Command-line front end: argument types shared by the analysis commands,
//! and one module per command. Each command returns `anyhow::Result<()>`;
//! `main` alone maps the outcome to an exit code.

pub mod analyze;
pub mod bench;
pub mod classify;
pub mod drive;
pub mod eval;
pub mod latency;
pub mod flutter;
pub mod gust;
pub mod monitor;
pub mod node;
pub mod replay;
pub mod resim;
pub mod risk;
pub mod simulate;
pub mod soak;
pub mod sweep;
pub mod watch;

use clap::{Args, ValueEnum};
use freeplay::analysis::history::Method;
use freeplay::integrate::{expadams, Tolerances};
use freeplay::model::{SectionParams, StiffnessLaw, STIFFNESS_SYNTAX};

/// A usage error found after parsing (a value out of range): exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// A library error that a flag caused (a parameter or integrator option out
/// of range) as a usage error (exit code 2); any other error as it is.
pub fn flag_errors_as_usage(e: anyhow::Error) -> anyhow::Error {
    match e.downcast::<freeplay::Error>() {
        Ok(lib @ (freeplay::Error::InvalidParameter { .. } | freeplay::Error::InvalidIntegratorOption { .. })) => {
            UsageError(lib.to_string()).into()
        }
        Ok(other) => other.into(),
        Err(e) => e,
    }
}

/// The adaptive integrators `sweep` and `classify` choose from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AdaptiveMethod {
    /// exp-adams for smooth laws, dp45 for laws with switches.
    Auto,
    /// Adaptive Dormand–Prince 5(4), the thesis' ode45 (default tolerances RelTol 1e-7, AbsTol 1e-6).
    Dp45,
    /// Exponential Adams–Bashforth–Moulton, order 8: the linear part exact, so not held to short steps by the fast inflow modes; smooth laws only (default tolerances 1e-10, 1e-10: see --rtol).
    ExpAdams,
}

impl AdaptiveMethod {
    /// `Auto` made concrete for these laws (`switching`: the first that
    /// switches, if any); exp-adams asked for on a switching law is refused.
    pub fn resolve(self, switching: Option<&StiffnessLaw>) -> Result<Self, UsageError> {
        match (self, switching) {
            (AdaptiveMethod::Auto, None) => Ok(AdaptiveMethod::ExpAdams),
            (AdaptiveMethod::Auto, Some(_)) => Ok(AdaptiveMethod::Dp45),
            (AdaptiveMethod::ExpAdams, Some(law)) => {
                Err(UsageError(format!("--method exp-adams needs a smooth stiffness law; {law} switches (use --method dp45)")))
            }
            (other, _) => Ok(other),
        }
    }

    /// The method's own default tolerances (call on a resolved method).
    pub fn default_tolerances(self) -> Tolerances {
        if self == AdaptiveMethod::ExpAdams { expadams::DEFAULT_TOLERANCES } else { Tolerances::default() }
    }

    /// The integrator with these tolerances (call on a resolved method).
    pub fn method(self, rtol: f64, atol: f64) -> Method {
        match self {
            AdaptiveMethod::ExpAdams => Method::ExpAdams { rtol, atol, max_step: f64::INFINITY },
            _ => Method::Dp45 { rtol, atol, max_step: f64::INFINITY },
        }
    }
}

/// The model flags every analysis command takes; defaults = the thesis case.
#[derive(Debug, Clone, Args)]
pub struct ModelArgs {
    /// Elastic-axis position a (semi-chords aft of mid-chord).
    #[arg(long, default_value_t = -1.0 / 3.0, allow_negative_numbers = true, help_heading = "Model")]
    pub a: f64,
    /// Centre-of-mass position e (semi-chords aft of mid-chord).
    #[arg(long, default_value_t = -0.1, allow_negative_numbers = true, help_heading = "Model")]
    pub e: f64,
    /// Frequency ratio σ = ω_h/ω_θ.
    #[arg(long, default_value_t = 0.4, allow_negative_numbers = true, help_heading = "Model")]
    pub sigma: f64,
    /// Radius of gyration r (semi-chords).
    #[arg(long, default_value_t = 0.4, allow_negative_numbers = true, help_heading = "Model")]
    pub r: f64,
    /// Mass ratio μ = m/(πρb²).
    #[arg(long, default_value_t = 50.0, allow_negative_numbers = true, help_heading = "Model")]
    pub mu: f64,
    /// Number of Peters inflow states N (1–16).
    #[arg(long, default_value_t = 9, help_heading = "Model")]
    pub inflow_states: usize,
    /// Pitch stiffness law.
    #[arg(long, default_value = "linear", value_parser = parse_law, help_heading = "Model",
          long_help = format!("Pitch stiffness law M(x), x = θ − θ_c. Syntax:\n  {}", STIFFNESS_SYNTAX.replace(" | ", "\n  ")))]
    pub stiffness: StiffnessLaw,
    /// Initial pitch θ(0) in degrees (the rest of the state starts at zero).
    #[arg(long, default_value_t = -3.0, allow_negative_numbers = true, help_heading = "Model")]
    pub theta0_deg: f64,
}

fn parse_law(text: &str) -> Result<StiffnessLaw, String> {
    text.parse::<StiffnessLaw>().map_err(|e| e.to_string())
}

impl ModelArgs {
    /// The section constants, validated (an invalid one is a usage error).
    pub fn params(&self) -> Result<SectionParams, UsageError> {
        let params = SectionParams {
            a: self.a,
            e: self.e,
            sigma: self.sigma,
            r: self.r,
            mu: self.mu,
            inflow_states: self.inflow_states,
        };
        params.validate().map_err(|e| UsageError(e.to_string()))?;
        if !self.theta0_deg.is_finite() {
            return Err(UsageError(format!("--theta0-deg must be finite, got {}", self.theta0_deg)));
        }
        Ok(params)
    }

    /// One line naming the model, for human summaries.
    pub fn describe(&self) -> String {
        format!(
            "a = {:.4}, e = {}, σ = {}, r = {}, μ = {}, N = {}, stiffness {}",
            self.a, self.e, self.sigma, self.r, self.mu, self.inflow_states, self.stiffness
        )
    }
}

/// Turbulence and the physical scale it needs, for the offline commands.
#[derive(Debug, Clone, Args)]
pub struct TurbulenceArgs {
    /// Fly vertical turbulence: dryden:SIGMA_W[,L_W] or vonkarman:SIGMA_W[,L_W]
    /// (SIGMA_W m/s or light | moderate | severe, MIL-F-8785C at 7500 ft:
    /// 2.04, 3.08, 7.19 m/s; L_W m, default 533.4). The gust is held over
    /// each 1 ms sample and the run integrated the node's way (fixed-step
    /// RK4, two sub-steps a sample): --method and its tolerances do not apply.
    #[arg(long, value_name = "MODEL:SIGMA_W[,L_W]", value_parser = parse_turbulence, help_heading = "Turbulence")]
    pub turbulence: Option<freeplay::excitation::turbulence::TurbulenceSpec>,
    /// Seed of the turbulence (and of any sensor noise): the noise of sample
    /// k is a function of the seed and k alone, the same on every machine.
    #[arg(long, default_value_t = 1, help_heading = "Turbulence")]
    pub seed: u64,
    /// Semi-chord b of the physical section, m (airspeed U = V b ω_θ for the
    /// turbulence; with --pitch-frequency-hz, the seconds of --command).
    #[arg(long, default_value_t = 0.5, help_heading = "Physical scale")]
    pub semi_chord_m: f64,
    /// Pitch natural frequency f_θ of the physical section, Hz (τ = 2π f_θ t).
    #[arg(long, default_value_t = 10.0, help_heading = "Physical scale")]
    pub pitch_frequency_hz: f64,
}

fn parse_turbulence(text: &str) -> Result<freeplay::excitation::turbulence::TurbulenceSpec, String> {
    text.parse().map_err(|e: freeplay::excitation::turbulence::TurbulenceError| e.to_string())
}

impl TurbulenceArgs {
    /// The physical scale, validated.
    pub fn scaling(&self) -> Result<freeplay::model::PhysicalScaling, UsageError> {
        let scaling = freeplay::model::PhysicalScaling { semi_chord_m: self.semi_chord_m, pitch_frequency_hz: self.pitch_frequency_hz, ..Default::default() };
        scaling.validate().map_err(|e| UsageError(e.to_string()))?;
        Ok(scaling)
    }

    /// Sets the turbulence, its seed and the scale on `spec`.
    pub fn apply(&self, spec: &mut freeplay::analysis::history::SimulationSpec) -> Result<(), UsageError> {
        let scaling = self.scaling()?;
        spec.turbulence = self.turbulence.map(|t| freeplay::excitation::turbulence::TurbulenceSpec { seed: self.seed, ..t });
        spec.noise_seed = self.seed;
        spec.tau_per_s = scaling.omega_theta_rad_s();
        spec.velocity_scale_m_s = scaling.velocity_scale_m_s();
        // The detector's (and the gust's) sample: 1 ms of the physical
        // section (exactly the default's at the default 10 Hz).
        spec.detector_step_tau = freeplay::analysis::history::DEFAULT_DETECTOR_STEP_TAU * (self.pitch_frequency_hz / 10.0);
        spec.response_window_tau = scaling.tau(0.5);
        Ok(())
    }
}

/// Prints one JSON object on stdout.
pub fn print_json(value: &serde_json::Value) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(value)?);
    Ok(())
}

/// The configuration in `path` (TOML), or the built-in one; a file that does
/// not parse or validate is a usage error naming it.
pub fn load_config(path: Option<&std::path::Path>) -> anyhow::Result<freeplay::config::Config> {
    use anyhow::Context;
    let Some(path) = path else { return Ok(freeplay::config::Config::default()) };
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(freeplay::config::Config::from_toml(&text).map_err(|e| UsageError(format!("{}: {e}", path.display())))?)
}
