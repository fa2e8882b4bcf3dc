//! freeplay: a nonlinear aeroelastic wing section (pitch/plunge, control-surface
//! free play, Peters finite-state inflow) as a pure, deterministic core, with
//! the offline analyses of the thesis it comes from (Panchal 2020).
//!
//! # Layout
//!
//! Imports point inward; the core never touches I/O, clocks or middleware.
//!
//! - [`model`]: the physics of `MODEL.md`: [`model::SectionParams`],
//!   [`model::PetersInflow`] and its block-modal realisation, the
//!   [`model::StiffnessLaw`]s, the dense [`model::LinearModel`] for
//!   eigen-analysis and the allocation-free [`model::Section`] right-hand side.
//! - [`integrate`]: fixed-step RK4 (real time) and adaptive Dormand–Prince 5(4)
//!   with dense output; both locate the switching points of non-smooth laws.
//!   For smooth laws, an exponential Adams method with the linear part exact
//!   (what sweeps run).
//! - [`detect`]: the online LCO/flutter detector (O(1) per sample).
//! - [`analysis`]: linear flutter/divergence, equilibria, time histories with
//!   steady-state fixed points, the offline classifier (the detector's ground
//!   truth), and the probability of flutter.
//! - [`surface`]: `Surface` and `Fleet`, what the node and replay step: model,
//!   RK4, detector and validated inputs, one fixed step at a time.
//! - [`node`]: the ROS 2 adapter (ros2-client): real-time thread, inputs,
//!   publishers, diagnostics. The only module that touches DDS.
//! - [`output`]: which messages each sample makes (state, flutter status,
//!   LCO flag): one code path for the node and for replay.
//! - [`record`]: the MCAP recorder (its own thread, bounded queue) and
//!   [`record::replay`], which re-simulates a recording and compares every
//!   output bit for bit.
//! - [`local`]: the iceoryx2 zero-copy path (`freeplay/<surface>/sample`):
//!   the plain-data sample, the node's publishers, the monitor's discovery.
//! - [`msgs`]: Rust mirrors of the ROS 2 messages, with their `.msg` text.
//! - [`error`]: the one error type of the library.
//!
//! The binary (`src/main.rs`, `src/cli/`) is the command line; it alone maps
//! errors to exit codes.

pub mod analysis;
pub mod detect;
pub mod error;
pub mod integrate;
pub mod local;
pub mod model;
pub mod msgs;
pub mod node;
pub mod output;
pub mod record;
pub mod surface;

pub use error::{Error, Result};
