//! What every integrator shares: the system trait, tolerances, statistics
//! and the outcome of a run. Its own file, so that the integrators import it
//! and not the module root that re-exports them.

use std::ops::ControlFlow;

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::integrate::dense::{DenseStep, Observer};
use crate::model::{Section, GUARD_COUNT};

/// A system the integrators can advance: a right-hand side that is smooth on
/// the current branch, guard functions that stay ≥ 0 while the branch holds,
/// and a way to cross into the next branch.
pub trait OdeSystem<const S: usize> {
    /// x′ on the current branch.
    fn derivative(&self, x: &SVector<f64, S>, dx: &mut SVector<f64, S>);
    /// A scalar ℓ(x) = wᵀx, linear in the state, that the right-hand side
    /// needs (λ̄₀ for the section). Runge–Kutta stage inputs are linear
    /// combinations of the state and the stage derivatives, so integrators
    /// carry ℓ along the same combinations instead of recomputing the dot
    /// product on the critical path of every stage; it is recomputed from
    /// the state at the start of each step, so nothing accumulates.
    /// Systems without one keep the default (0, ignored).
    #[inline(always)]
    fn tracked(&self, _x: &SVector<f64, S>) -> f64 {
        0.0
    }
    /// x′ given the tracked scalar's value at `x`; returns its rate wᵀx′.
    #[inline(always)]
    fn derivative_tracked(&self, x: &SVector<f64, S>, _tracked: f64, dx: &mut SVector<f64, S>) -> f64 {
        self.derivative(x, dx);
        0.0
    }
    /// True if the system never switches (lets integrators skip guard checks).
    fn is_smooth(&self) -> bool {
        true
    }
    /// Guard values at `x`; a crossing below zero ends the branch.
    fn guards(&self, _x: &SVector<f64, S>) -> [f64; GUARD_COUNT] {
        [1.0; GUARD_COUNT]
    }
    /// Moves to the branch beyond guard `guard`, crossed at `x`.
    fn cross(&mut self, _guard: usize, _x: &SVector<f64, S>) {}
}

impl<const S: usize> OdeSystem<S> for Section<S> {
    #[inline(always)]
    fn derivative(&self, x: &SVector<f64, S>, dx: &mut SVector<f64, S>) {
        Section::derivative(self, x, dx)
    }
    #[inline(always)]
    fn tracked(&self, x: &SVector<f64, S>) -> f64 {
        self.induced_flow(x)
    }
    #[inline(always)]
    fn derivative_tracked(&self, x: &SVector<f64, S>, lambda0: f64, dx: &mut SVector<f64, S>) -> f64 {
        self.derivative_given_induced_flow(x, lambda0, dx)
    }
    fn is_smooth(&self) -> bool {
        self.stiffness().is_smooth()
    }
    #[inline]
    fn guards(&self, x: &SVector<f64, S>) -> [f64; GUARD_COUNT] {
        Section::guards(self, x)
    }
    fn cross(&mut self, guard: usize, x: &SVector<f64, S>) {
        Section::cross(self, guard, x)
    }
}

/// Relative and absolute tolerance of the adaptive integrator. The thesis
/// baseline (MATLAB ode45 below V_f) is RelTol 1e-7, AbsTol 1e-6.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tolerances {
    pub rtol: f64,
    pub atol: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Self { rtol: 1e-7, atol: 1e-6 }
    }
}

impl Tolerances {
    /// Rejects tolerances that are not positive and finite, or so tight that
    /// double precision cannot meet them.
    pub fn validate(&self) -> Result<()> {
        if !(self.rtol.is_finite() && self.rtol >= 1e-14) {
            return Err(Error::InvalidIntegratorOption { name: "rtol", value: self.rtol, reason: "must be >= 1e-14" });
        }
        if !(self.atol.is_finite() && self.atol > 0.0) {
            return Err(Error::InvalidIntegratorOption { name: "atol", value: self.atol, reason: "must be positive" });
        }
        Ok(())
    }
}

/// Counters of one integration.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct IntegrationStats {
    pub accepted_steps: u64,
    pub rejected_steps: u64,
    pub derivative_evaluations: u64,
    /// Branch switches located (kinks and reversals crossed).
    pub switches: u64,
}

/// How an integration ended.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// Reached the requested end time.
    Reached,
    /// An observer asked to stop.
    Stopped,
    /// The state left the bounded region (|x| above the blow-up limit or not
    /// finite): unbounded growth.
    Diverged,
}

/// Result of an integration: where it stopped and what it cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Integration {
    pub tau: f64,
    pub termination: Termination,
    pub stats: IntegrationStats,
}

pub(crate) fn is_bounded<const S: usize>(x: &SVector<f64, S>, limit: f64) -> bool {
    x.iter().all(|v| v.abs() <= limit)
}

/// Runs `obs` and maps its answer to whether to go on.
pub(crate) fn keep_going<const S: usize, O: Observer<S>>(obs: &mut O, step: &DenseStep<S>) -> bool {
    matches!(obs.observe(step), ControlFlow::Continue(()))
}
