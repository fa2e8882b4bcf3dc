//! Dense output of one step, its observers, and the location of guard roots.

use std::ops::ControlFlow;

use nalgebra::SVector;

use crate::model::GUARD_COUNT;

/// One accepted step [t0, t0 + s_end·h] with a polynomial interpolant
/// x(t0 + s h) = x0 + h (q₀ s + q₁ s² + q₂ s³ + q₃ s⁴ + q₄ s⁵), s ∈ [0, s_end].
/// Dormand–Prince gives its 4th-order continuous extension (q₄ = 0); RK4 a
/// cubic Hermite; the exponential Adams method a quintic Hermite.
#[derive(Debug, Clone, Copy)]
pub struct DenseStep<const S: usize> {
    pub t0: f64,
    pub h: f64,
    /// Fraction of `h` actually taken (< 1 when the step ended at a switch).
    pub s_end: f64,
    pub x0: SVector<f64, S>,
    pub q: [SVector<f64, S>; 5],
    /// False when only the structural components (h̄, θ, h̄′, θ′) of `q` were
    /// computed, because no observer asked for the inflow states (saves a
    /// third of the adaptive integrator's bookkeeping).
    pub full: bool,
}

impl<const S: usize> DenseStep<S> {
    /// Cubic Hermite interpolant of a step from (x0, f0) to (x1, f1).
    pub fn hermite(t0: f64, h: f64, x0: &SVector<f64, S>, f0: &SVector<f64, S>, x1: &SVector<f64, S>, f1: &SVector<f64, S>) -> Self {
        let slope = (x1 - x0) / h;
        Self {
            t0,
            h,
            s_end: 1.0,
            x0: *x0,
            q: [*f0, slope * 3.0 - f0 * 2.0 - f1, f0 + f1 - slope * 2.0, SVector::zeros(), SVector::zeros()],
            full: true,
        }
    }

    /// End time of the step.
    pub fn t_end(&self) -> f64 {
        self.t0 + self.s_end * self.h
    }

    /// Interpolated state at fraction `s`. Needs a full dense step (an
    /// observer whose `needs_inflow_states` is true).
    pub fn state_at(&self, s: f64) -> SVector<f64, S> {
        debug_assert!(self.full, "state_at on a step with structural dense output only");
        let mut x = self.x0;
        let c = [s, s * s, s * s * s, s * s * s * s, s * s * s * s * s];
        #[allow(clippy::needless_range_loop)] // the index runs over several arrays of one length
        for k in 0..5 {
            x.axpy(self.h * c[k], &self.q[k], 1.0);
        }
        x
    }

    /// One interpolated component at fraction `s` (Horner; cheap). Inflow
    /// components (i ≥ 4) need a full dense step.
    #[inline]
    pub fn component_at(&self, i: usize, s: f64) -> f64 {
        debug_assert!(self.full || i < crate::model::STRUCTURAL_STATES);
        // Fused Horner: the sweeps' observers evaluate this at every
        // detector sample, and the unfused chain was their critical path.
        let q = &self.q;
        let poly = q[4][i].mul_add(s, q[3][i]).mul_add(s, q[2][i]).mul_add(s, q[1][i]).mul_add(s, q[0][i]);
        (self.h * s).mul_add(poly, self.x0[i])
    }

    /// A bound on |x_i(s) − x0_i| over the step (s ≤ 1): |h| Σₖ|qₖ|.
    #[inline]
    pub fn variation_bound(&self, i: usize) -> f64 {
        self.h.abs() * self.q.iter().map(|q| q[i].abs()).sum::<f64>()
    }

    /// Derivative d/dτ of component `i` of the interpolant at fraction `s`.
    pub fn component_rate_at(&self, i: usize, s: f64) -> f64 {
        (((5.0 * self.q[4][i] * s + 4.0 * self.q[3][i]) * s + 3.0 * self.q[2][i]) * s + 2.0 * self.q[1][i]) * s + self.q[0][i]
    }

    /// The time at fraction `s`.
    pub fn time_at(&self, s: f64) -> f64 {
        self.t0 + s * self.h
    }

    /// Roots s ∈ (0, s_end] where component `i` crosses `level`, in order,
    /// with the direction (+1 upward). Sampled on 8 sub-intervals so a double
    /// crossing within one step is still seen, then refined.
    ///
    /// Most steps cross nothing, so they are excluded first by
    /// [`Self::variation_bound`]: exact, so the result is the same.
    #[inline]
    pub fn crossings(&self, i: usize, level: f64, on_root: impl FnMut(f64, f64)) {
        let g_prev = self.component_at(i, 0.0) - level;
        if g_prev.abs() > self.variation_bound(i) * (1.0 + 1e-12) {
            return;
        }
        self.scan_crossings(i, level, g_prev, on_root);
    }

    /// [`Self::crossings`] of zero, on steps where component `i` may exceed
    /// `floor` in magnitude (below it, a rate at rest is rounding noise):
    /// the two tests share one bound, as every step of a sweep makes them.
    #[inline]
    pub fn zero_crossings_above(&self, i: usize, floor: f64, on_root: impl FnMut(f64, f64)) {
        let bound = self.variation_bound(i);
        let start = self.x0[i].abs();
        if start + bound < floor {
            return;
        }
        let g_prev = self.component_at(i, 0.0);
        if g_prev.abs() > bound * (1.0 + 1e-12) {
            return;
        }
        self.scan_crossings(i, 0.0, g_prev, on_root);
    }

    fn scan_crossings(&self, i: usize, level: f64, mut g_prev: f64, mut on_root: impl FnMut(f64, f64)) {
        const SAMPLES: usize = 8;
        let mut s_prev = 0.0;
        for k in 1..=SAMPLES {
            let s = self.s_end * k as f64 / SAMPLES as f64;
            let g = self.component_at(i, s) - level;
            // A root at s_prev exactly (g_prev == 0) was reported by the previous step or sample.
            if (g_prev < 0.0 && g >= 0.0) || (g_prev > 0.0 && g <= 0.0) {
                let root = illinois(|u| self.component_at(i, u) - level, s_prev, s, g_prev, g);
                on_root(root, if g > g_prev { 1.0 } else { -1.0 });
            }
            s_prev = s;
            g_prev = g;
        }
    }
}

/// Receives every accepted step of an integration.
pub trait Observer<const S: usize> {
    /// Looks at one step; `Break` stops the integration after it.
    fn observe(&mut self, step: &DenseStep<S>) -> ControlFlow<()>;
    /// Whether this observer reads the inflow components of the dense
    /// output; the structural ones (h̄, θ, h̄′, θ′) are always there.
    fn needs_inflow_states(&self) -> bool {
        true
    }
    /// The vertical gust (m/s) held over the steps that follow, until the
    /// next call (turbulent runs only).
    fn gust(&mut self, _gust_m_s: f64) {}
}

/// Observes nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoObserver;

impl<const S: usize> Observer<S> for NoObserver {
    fn observe(&mut self, _step: &DenseStep<S>) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
    fn needs_inflow_states(&self) -> bool {
        false
    }
}

impl<const S: usize, A: Observer<S>, B: Observer<S>> Observer<S> for (A, B) {
    #[inline]
    fn observe(&mut self, step: &DenseStep<S>) -> ControlFlow<()> {
        let first = self.0.observe(step);
        let second = self.1.observe(step);
        if first.is_break() || second.is_break() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
    fn needs_inflow_states(&self) -> bool {
        self.0.needs_inflow_states() || self.1.needs_inflow_states()
    }
    fn gust(&mut self, gust_m_s: f64) {
        self.0.gust(gust_m_s);
        self.1.gust(gust_m_s);
    }
}

impl<const S: usize, O: Observer<S>> Observer<S> for Option<O> {
    #[inline]
    fn observe(&mut self, step: &DenseStep<S>) -> ControlFlow<()> {
        match self {
            Some(o) => o.observe(step),
            None => ControlFlow::Continue(()),
        }
    }
    fn needs_inflow_states(&self) -> bool {
        self.as_ref().is_some_and(|o| o.needs_inflow_states())
    }
    fn gust(&mut self, gust_m_s: f64) {
        if let Some(o) = self {
            o.gust(gust_m_s);
        }
    }
}

impl<const S: usize, O: Observer<S> + ?Sized> Observer<S> for &mut O {
    #[inline]
    fn observe(&mut self, step: &DenseStep<S>) -> ControlFlow<()> {
        (**self).observe(step)
    }
    fn needs_inflow_states(&self) -> bool {
        (**self).needs_inflow_states()
    }
    fn gust(&mut self, gust_m_s: f64) {
        (**self).gust(gust_m_s)
    }
}

/// Illinois (modified regula falsi) root of `g` on [a, b] with g(a), g(b) of
/// opposite sign (or zero). Converges superlinearly; stops at 1e-15 of the
/// bracket or after 100 iterations.
pub fn illinois(mut g: impl FnMut(f64) -> f64, mut a: f64, mut b: f64, mut ga: f64, mut gb: f64) -> f64 {
    if ga == 0.0 {
        return a;
    }
    if gb == 0.0 {
        return b;
    }
    let mut side = 0i8;
    for _ in 0..100 {
        let c = (a * gb - b * ga) / (gb - ga);
        if !(c > a.min(b) && c < a.max(b)) || (b - a).abs() <= 1e-15 {
            return if c.is_finite() { c.clamp(a.min(b), a.max(b)) } else { 0.5 * (a + b) };
        }
        let gc = g(c);
        if gc == 0.0 {
            return c;
        }
        if (gc > 0.0) == (gb > 0.0) {
            b = c;
            gb = gc;
            if side == 1 {
                ga *= 0.5;
            }
            side = 1;
        } else {
            a = c;
            ga = gc;
            if side == -1 {
                gb *= 0.5;
            }
            side = -1;
        }
    }
    0.5 * (a + b)
}

/// The earliest fraction s ∈ [0, s_end] at which a guard drops below zero,
/// and which guard. A guard ≤ 0 at the start (just crossed) counts as zero
/// there: it fires only if it goes negative.
pub fn first_guard_crossing<const S: usize>(
    step: &DenseStep<S>,
    guards: impl Fn(&SVector<f64, S>) -> [f64; GUARD_COUNT],
) -> Option<(f64, usize)> {
    const SAMPLES: usize = 8;
    let at = |s: f64| guards(&step.state_at(s));
    let mut prev = at(0.0).map(|g| g.max(0.0));
    let mut s_prev = 0.0;
    for k in 1..=SAMPLES {
        let s = step.s_end * k as f64 / SAMPLES as f64;
        let now = at(s);
        let mut best: Option<(f64, usize)> = None;
        for i in 0..GUARD_COUNT {
            if now[i] < 0.0 {
                let root = illinois(|u| at(u)[i], s_prev, s, prev[i], now[i]);
                if best.map_or(true, |(b, _)| root < b) {
                    best = Some((root, i));
                }
            }
        }
        if best.is_some() {
            return best;
        }
        prev = now;
        s_prev = s;
    }
    None
}
