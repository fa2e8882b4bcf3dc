//! The air a fleet flies: its turbulence, once per distinct specification.
//!
//! Surfaces whose turbulence is the same (model, σ_w, L_w, seed, on or off)
//! fly the same air: one gust, computed once a step and read by each (the
//! surfaces of one aircraft meet the same gust). A surface with a seed or an
//! intensity of its own has an atmosphere of its own. Filters are shared in
//! turn by every atmosphere of one (model, L_w). Pure and allocation-free
//! once built: capacity for one atmosphere and one filter per surface is
//! reserved at start, so a run-time change never allocates.

use crate::excitation::turbulence::{Gust, GustFilter, TurbulenceSpec};

/// One atmosphere: its gust (specification and filter state), its filter,
/// and the gust of the step under way.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Atmosphere {
    gust: Gust,
    filter: usize,
    velocity_m_s: f64,
}

/// Every atmosphere of a fleet.
#[derive(Debug, Clone)]
pub struct Atmospheres {
    atmospheres: Vec<Atmosphere>,
    filters: Vec<GustFilter>,
    step_s: f64,
    airspeed_m_s: f64,
}

impl Atmospheres {
    /// Room for `surfaces` atmospheres (allocates once).
    pub fn new(step_s: f64, airspeed_m_s: f64, surfaces: usize) -> Self {
        Self { atmospheres: Vec::with_capacity(surfaces.max(1)), filters: Vec::with_capacity(surfaces.max(1)), step_s, airspeed_m_s }
    }

    /// The atmosphere of `spec`: one already there with the same
    /// specification (the same air), else a new one. For building a fleet.
    pub fn join(&mut self, spec: TurbulenceSpec) -> usize {
        if let Some(i) = self.atmospheres.iter().position(|a| a.gust.spec == spec) {
            return i;
        }
        let filter = self.filter_for(spec, usize::MAX);
        self.atmospheres.push(Atmosphere { gust: Gust::new(spec), filter, velocity_m_s: 0.0 });
        self.atmospheres.len() - 1
    }

    /// How many distinct atmospheres there are.
    pub fn len(&self) -> usize {
        self.atmospheres.len()
    }

    pub fn is_empty(&self) -> bool {
        self.atmospheres.is_empty()
    }

    /// The specification of atmosphere `i`.
    pub fn spec(&self, i: usize) -> &TurbulenceSpec {
        &self.atmospheres[i].gust.spec
    }

    /// The frozen field follows the airspeed: each filter's time constant is L/U.
    pub fn set_airspeed(&mut self, airspeed_m_s: f64) {
        self.airspeed_m_s = airspeed_m_s;
        for f in &mut self.filters {
            f.set_airspeed_of(airspeed_m_s);
        }
    }

    /// Takes the gust of each atmosphere for the step under way.
    #[inline]
    pub fn begin_step(&mut self) {
        for a in &mut self.atmospheres {
            a.velocity_m_s = a.gust.velocity_m_s(&self.filters[a.filter]);
        }
    }

    /// The gust of atmosphere `i` over the step under way, m/s (positive down).
    #[inline]
    pub fn velocity_m_s(&self, i: usize) -> f64 {
        self.atmospheres[i].velocity_m_s
    }

    /// Advances every atmosphere over step `k` (its noise enters).
    #[inline]
    pub fn end_step(&mut self, k: u64) {
        for a in &mut self.atmospheres {
            a.gust.advance(&self.filters[a.filter], k);
        }
    }

    /// A new specification for one user of atmosphere `i`; `shared`: other
    /// surfaces fly it too, so it is copied (state and all: the gust goes on
    /// continuously) into an atmosphere of its own first. Returns the index
    /// that user flies from now on.
    pub fn change_one(&mut self, i: usize, shared: bool, spec: TurbulenceSpec) -> usize {
        let target = if shared {
            self.atmospheres.push(self.atmospheres[i]);
            self.atmospheres.len() - 1
        } else {
            i
        };
        self.respec(target, spec);
        target
    }

    /// A change of every atmosphere: `change` maps each specification.
    pub fn change_all(&mut self, change: impl Fn(TurbulenceSpec) -> TurbulenceSpec) {
        for i in 0..self.atmospheres.len() {
            let spec = change(self.atmospheres[i].gust.spec);
            self.respec(i, spec);
        }
    }

    fn respec(&mut self, i: usize, spec: TurbulenceSpec) {
        let old = self.atmospheres[i].gust.spec;
        if (spec.model, spec.scale_length_m) != (old.model, old.scale_length_m) {
            let filter = self.filter_for(spec, i);
            self.atmospheres[i].filter = filter;
        }
        self.atmospheres[i].gust.set_spec(spec);
    }

    /// A filter of `spec`'s model and scale: one already there, else a slot
    /// no atmosphere but `except` uses, else a new one (within capacity).
    fn filter_for(&mut self, spec: TurbulenceSpec, except: usize) -> usize {
        if let Some(j) = self.filters.iter().position(|f| f.model == spec.model && f.scale_length_m == spec.scale_length_m) {
            return j;
        }
        let filter = GustFilter::new(spec.model, spec.scale_length_m, self.step_s, self.airspeed_m_s);
        let atmospheres = &self.atmospheres;
        let free = (0..self.filters.len()).find(|&j| !atmospheres.iter().enumerate().any(|(k, a)| k != except && a.filter == j));
        match free {
            Some(j) => {
                self.filters[j] = filter;
                j
            }
            None => {
                self.filters.push(filter);
                self.filters.len() - 1
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::excitation::turbulence::TurbulenceModel;

    fn on(seed: u64) -> TurbulenceSpec {
        TurbulenceSpec { enabled: true, seed, ..TurbulenceSpec::default() }
    }

    #[test]
    fn the_same_air_is_shared_and_a_change_splits_it_without_a_jump() {
        let mut air = Atmospheres::new(1e-3, 50.0, 4);
        let room = (air.filters.capacity(), air.atmospheres.capacity());
        let (a, b, c) = (air.join(on(1)), air.join(on(1)), air.join(on(2)));
        assert_eq!((a, b, c, air.len()), (0, 0, 1, 2));
        for k in 0..2000 {
            air.begin_step();
            air.end_step(k);
        }
        air.begin_step();
        let before = air.velocity_m_s(a);
        // One of the two users of atmosphere 0 changes σ_w: it gets a copy.
        let mine = air.change_one(a, true, TurbulenceSpec { sigma_w_m_s: 5.0, ..on(1) });
        assert_eq!((mine, air.len()), (2, 3));
        air.begin_step();
        assert_eq!(air.velocity_m_s(mine), before, "the copy goes on from the same gust");
        assert_eq!(air.velocity_m_s(a), before);
        air.end_step(2000);
        air.begin_step();
        assert_ne!(air.velocity_m_s(mine), air.velocity_m_s(a), "other noise from then on");
        // A scale of its own takes a filter of its own; one shared stays shared.
        air.change_one(1, false, TurbulenceSpec { model: TurbulenceModel::VonKarman, ..on(2) });
        assert_eq!(air.filters.len(), 2);
        air.change_all(|s| TurbulenceSpec { model: TurbulenceModel::Dryden, ..s });
        assert!(air.atmospheres.iter().all(|a| air.filters[a.filter].model == TurbulenceModel::Dryden), "every atmosphere flies a Dryden filter after the change");
        // The room reserved at start (for 4 surfaces) was enough: nothing grew.
        assert_eq!((air.filters.capacity(), air.atmospheres.capacity()), room, "no reallocation");
    }
}
