//! Command-line front end: argument types shared by the analysis commands,
//! and one module per command. Each command returns `anyhow::Result<()>`;
//! `main` alone maps the outcome to an exit code.

pub mod analyze;
pub mod bench;
pub mod classify;
pub mod eval;
pub mod latency;
pub mod flutter;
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
