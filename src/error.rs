//! The library's one error type. Typed fields, so a caller can react to the
//! cause rather than parse a message; `main` alone turns these into exit codes.

use thiserror::Error;

/// Everything the library can refuse or fail at.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// A model constant outside its physical range (μ ≤ 0, r² ≤ x_θ², …).
    #[error("invalid model parameter {name} = {value}: {reason}")]
    InvalidParameter {
        name: &'static str,
        value: f64,
        reason: &'static str,
    },
    /// The number of Peters inflow states is outside what is supported.
    #[error("inflow states N = {requested} is not supported (use 1 to {max})")]
    UnsupportedInflowStates { requested: usize, max: usize },
    /// A stiffness-law specification that does not parse.
    #[error("bad stiffness law `{spec}`: {reason}")]
    BadStiffnessSpec { spec: String, reason: String },
    /// An integrator option that makes no sense (negative tolerance, zero step, …).
    #[error("invalid integrator option {name} = {value}: {reason}")]
    InvalidIntegratorOption {
        name: &'static str,
        value: f64,
        reason: &'static str,
    },
    /// The adaptive integrator could not meet its tolerance with a step above
    /// the floor (usually a blow-up or a far too tight tolerance).
    #[error("step size underflow at tau = {tau}: step {step} below the floor")]
    StepSizeUnderflow { tau: f64, step: f64 },
    /// The integration took more steps than allowed.
    #[error("step budget of {max_steps} exhausted at tau = {tau}")]
    TooManySteps { max_steps: u64, tau: f64 },
    /// A numerical decomposition failed (should not happen for valid parameters).
    #[error("numerical failure: {what}")]
    Numerical { what: String },
    /// A file could not be read or written.
    #[error("{path}: {reason}")]
    Io { path: String, reason: String },
}

/// Result with the library's error.
pub type Result<T, E = Error> = std::result::Result<T, E>;
