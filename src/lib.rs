//! freeplay: a nonlinear aeroelastic wing section (pitch/plunge, control-surface
//! free play, Peters finite-state inflow) as a pure, deterministic core, with
//! the offline analyses of the thesis it comes from (Panchal 2020), a live
//! ROS 2 node around it, and MCAP recordings that replay bit for bit.
//!
//! # Layout
//!
//! Imports point inward, in three layers; no module imports one above it,
//! and no two modules import each other (`tests/layout.rs` checks both).
//!
//! **The core** knows no I/O, clock or middleware:
//! - [`model`]: the physics (docs/model.md): [`model::SectionParams`],
//!   [`model::PetersInflow`] and its block-modal realisation, the
//!   [`model::StiffnessLaw`]s, the dense [`model::LinearModel`] for
//!   eigen-analysis, the linear flutter speed, and the allocation-free
//!   [`model::Section`] right-hand side.
//! - [`integrate`]: fixed-step RK4 (real time) and adaptive Dormand–Prince 5(4)
//!   with dense output; both locate the switching points of non-smooth laws.
//!   For smooth laws, an exponential Adams method with the linear part exact
//!   (what sweeps run).
//! - [`detect`]: the online LCO/flutter detector (O(1) per sample).
//! - [`analysis`]: linear flutter/divergence, equilibria, time histories with
//!   steady-state fixed points, the offline classifier (the detector's ground
//!   truth), and the probability of flutter.
//! - [`surface`]: `Surface` and `Fleet`: model, RK4, detector and validated
//!   inputs, one fixed step at a time.
//! - [`stats`]: allocation-free histogram percentiles.
//! - [`excitation`]: command excitations (steps, stick raps, chirps) as
//!   functions of time, for the driver and the offline runs alike.
//!
//! **Between core and adapters**, plain data and pure logic:
//! - [`msgs`]: Rust mirrors of the ROS 2 messages, with their `.msg` text.
//! - [`config`]: the configuration file's types and their one validation.
//! - [`topics`]: the topic/QoS table, once.
//! - [`typehash`]: REP-2016 type hashes (`RIHS01_…`) of the messages.
//! - [`step`]: the step driver: inputs at step boundaries, `Fleet::step`,
//!   the output stage, and the routing of each output to a sink. The node,
//!   synthesis and replay all drive the fleet through it. Its `settings`
//!   validate run-time changes (the node's ROS 2 parameters).
//!
//! **The adapters** do I/O:
//! - [`node`]: the ROS 2 node (ros2-client): real-time thread, I/O thread,
//!   DDS endpoints, parameter services and resets, OS scheduling, diagnostics.
//! - [`record`]: the MCAP recorder (its own thread, bounded queue),
//!   synthesis, and [`record::replay`], which re-simulates a recording and
//!   compares every output bit for bit.
//! - [`playback`]: `replay --publish`, a recording back onto DDS.
//! - [`view`]: the live view: a Foxglove WebSocket server and the node's
//!   own page on one port (tokio, a thread of its own).
//! - [`local`]: the iceoryx2 zero-copy path (`freeplay/<domain>/<surface>/sample`).
//! - [`error`]: the core's error type.
//!
//! The binary (`src/main.rs`, `src/cli/`) is the command line; it alone maps
//! errors to exit codes.

// `!(x > 0.0)` is how a NaN fails a validation: `x <= 0.0` would let it
// through. Clippy's suggested partial_cmp form hides that; keep the negation.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod analysis;
pub mod config;
pub mod detect;
pub mod error;
pub mod excitation;
pub mod integrate;
pub mod local;
pub mod model;
pub mod msgs;
pub mod node;
pub mod playback;
pub mod record;
pub mod stats;
pub mod step;
pub mod surface;
pub mod topics;
pub mod typehash;
pub mod view;

pub use error::{Error, Result};
