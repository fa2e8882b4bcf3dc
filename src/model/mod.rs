//! The physics (docs/model.md): section constants, Peters inflow, stiffness laws
//! and the assembled state space. Pure: no I/O, no clock, no allocation in
//! the per-step path ([`Section::derivative`]).

pub mod flutter;
pub mod gust;
pub mod inflow;
pub mod params;
pub mod stiffness;
pub mod system;

pub use flutter::{eigenvalues, flutter_speed, FlutterSearch};
pub use inflow::{ModalBasis, PetersInflow};
pub use params::{PhysicalScaling, SectionParams, MAX_INFLOW_STATES};
pub use stiffness::{best_fit_cubic, Branch, Stiffness, StiffnessLaw, GUARD_COUNT, STIFFNESS_SYNTAX};
pub use system::{LinearModel, Section, State, StructuralRows, STRUCTURAL_STATES};
