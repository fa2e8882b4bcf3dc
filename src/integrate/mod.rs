//! Integrators written for this model, with switching-point location so that
//! no step straddles a kink of a non-smooth stiffness law.
//!
//! Why hand-written: the published Rust ODE crates neither locate switching
//! points of a piecewise right-hand side nor run allocation-free on fixed-size
//! states in a real-time loop; the thesis showed (Conner et al.) that stepping
//! across the free-play kinks converges to wrong attractors.
//!
//! - [`dopri5`]: adaptive Dormand–Prince 5(4) with SciPy's error control
//!   (RMS norm of err/(atol + rtol·max(|y|, |y_new|)), safety 0.9, step
//!   factor in [0.2, 10]), dense output and event location. Tolerances are
//!   always explicit ([`Tolerances`]).
//! - [`expadams`]: exponential Adams–Bashforth–Moulton for smooth laws:
//!   the linear part exact, the spring moment interpolated; adaptive, and
//!   not held to small steps by the fast inflow modes (what sweeps run).
//! - [`rk4`]: classic fixed-step RK4 with sub-steps and switching, for any
//!   system; allocation-free.
//! - [`semilinear`]: the same RK4 step for the section written as one
//!   matrix–vector product and four spring evaluations (the model is linear
//!   but for one scalar): what the real-time node runs.
//! - [`dense`]: the dense-output step both hand to [`Observer`]s, and the
//!   guard root-finding.

pub mod common;
pub mod dense;
pub mod dopri5;
pub mod expadams;
pub mod rk4;
pub mod semilinear;

pub use common::{Integration, IntegrationStats, OdeSystem, Termination, Tolerances};
pub use dense::{DenseStep, Observer, NoObserver};
pub use dopri5::{integrate_dopri5, Dopri5Options};
pub use expadams::integrate_exp_adams;
pub use rk4::{integrate_rk4, Rk4};
pub use semilinear::SemiLinearRk4;

