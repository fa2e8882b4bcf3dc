//! Command-line front end: argument types shared by the analysis commands,
//! and one module per command. Each command returns `anyhow::Result<()>`;
//! `main` alone maps the outcome to an exit code.

pub mod bench;
pub mod classify;
pub mod eval;
pub mod flutter;
pub mod monitor;
pub mod node;
pub mod replay;
pub mod risk;
pub mod simulate;
pub mod sweep;

use clap::Args;
use freeplay::model::{SectionParams, StiffnessLaw, STIFFNESS_SYNTAX};

/// A usage error found after parsing (a value out of range): exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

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
