//! The offline analyses of the thesis (chapter 4) on top of the core.

pub mod classify;
pub mod correlation;
pub mod evaluate;
pub mod flights;
pub mod history;
pub mod linear;
pub mod modal;
pub mod observe;
pub mod risk;
pub mod sweep;

pub use history::{simulate, Method, SimulationReport, SimulationSpec, SteadyState};
pub use linear::{eigenvalues, flutter_analysis, static_equilibria, FlutterAnalysis, FlutterSearch};
