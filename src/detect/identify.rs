//! The damping of the oscillation, identified on line from the response
//! alone: an autoregressive model of the pitch, fitted by exponentially
//! weighted least squares, and its poles (Matsuzaki & Ando's approach to
//! flutter prediction from random response).
//!
//! Why: under turbulence the response of a stable section is a random,
//! irregular oscillation whose cycles grow and shrink at random, so the
//! detector's cycle-by-cycle tests (a repeating orbit, a measurable decay)
//! see neither an LCO nor a decay, and a growth rate read from a few cycles
//! is noise. The random response of a stable system is the output of its
//! damped modes driven by noise: its autoregressive model has their poles,
//! damped; a sustained oscillation has a pole on the unit circle. The
//! identified damping answers what the flag asks: is the oscillation
//! sustained, or the forced response of a stable system?
//!
//! - **Sampling.** The pitch is block-averaged to `SAMPLES_PER_CYCLE` samples
//!   a cycle of the frequency the detector measures (its cycles; the
//!   identifier is unit-free like the detector), and differenced: the
//!   difference removes a static offset and the slow drift of the gust's
//!   low frequencies, which would otherwise take model order. The
//!   decimation is set when the detector first knows a frequency and reset
//!   when the frequency moves by more than `RETUNE_RATIO` for
//!   `RETUNE_CYCLES` cycles.
//! - **Fit.** AR(`ORDER`) by least squares over an exponentially weighted
//!   memory of `MEMORY_CYCLES` cycles (the normal equations kept as running
//!   sums, O(ORDER²) a decimated sample, with a small ridge so that a pure
//!   sinusoid, which excites only two directions, stays well posed), solved
//!   by Cholesky every `SOLVE_EVERY` decimated samples once
//!   `WARM_CYCLES` cycles are in.
//! - **Mode.** The poles (eigenvalues of the companion matrix, by
//!   nalgebra's Schur decomposition on the stack) map to continuous time,
//!   s = ln z / Δ. Of those within `BAND` of the measured frequency, the
//!   one carrying the most of the response's variance is the oscillation's
//!   mode: its AR spectrum peak times its half-power bandwidth, ∝ the
//!   variance a lightly damped mode contributes. Spurious poles that fit
//!   little of the data carry little of it.
//!
//! Hand-written because it is the detector's own logic, O(1) per sample
//! and allocation-free like the rest of it.

use nalgebra::{Complex, SMatrix, SVector};

/// AR model order (three pole pairs: the two structural modes, and room for
/// the gust's colour and the aerodynamic lag).
pub const ORDER: usize = 6;
/// Decimated samples per cycle of the measured frequency.
const SAMPLES_PER_CYCLE: f64 = 12.0;
/// Memory of the weighted fit, in cycles.
const MEMORY_CYCLES: f64 = 32.0;
/// Cycles before the first solve.
const WARM_CYCLES: f64 = 12.0;
/// Decimated samples between solves (half a cycle).
const SOLVE_EVERY: u32 = 6;
/// A mode is looked for within this factor of the measured frequency.
const BAND: f64 = 2.5;
/// The frequency the decimation was tuned on is replaced when the measured
/// one is off by more than this factor…
const RETUNE_RATIO: f64 = 2.0;
/// … for this many cycles in a row.
const RETUNE_CYCLES: u32 = 16;
/// Ridge, relative to the mean diagonal of the normal equations.
const RIDGE: f64 = 1e-6;

/// One identified mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdentifiedMode {
    /// Per the caller's time unit.
    pub frequency: f64,
    pub damping_ratio: f64,
}

/// The on-line identifier of one signal.
#[derive(Debug, Clone)]
pub struct DampingIdentifier {
    /// Period the decimation is tuned on (caller's time unit); 0 untuned.
    tuned_period: f64,
    off_cycles: u32,
    decimation: u32,
    /// Sample interval, from the times fed.
    dt: f64,
    last_t: f64,
    block_sum: f64,
    block_n: u32,
    last_mean: f64,
    have_mean: bool,
    /// Newest first: the last ORDER + 1 differenced samples.
    history: [f64; ORDER + 1],
    filled: usize,
    normal: SMatrix<f64, ORDER, ORDER>,
    rhs: SVector<f64, ORDER>,
    forget: f64,
    weight: f64,
    since_solve: u32,
    solves: u32,
    mode: Option<IdentifiedMode>,
}

impl Default for DampingIdentifier {
    fn default() -> Self {
        Self::new()
    }
}

impl DampingIdentifier {
    pub fn new() -> Self {
        Self {
            tuned_period: 0.0,
            off_cycles: 0,
            decimation: 1,
            dt: 0.0,
            last_t: f64::NAN,
            block_sum: 0.0,
            block_n: 0,
            last_mean: 0.0,
            have_mean: false,
            history: [0.0; ORDER + 1],
            filled: 0,
            normal: SMatrix::zeros(),
            rhs: SVector::zeros(),
            forget: 1.0,
            weight: 0.0,
            since_solve: 0,
            solves: 0,
            mode: None,
        }
    }

    /// The mode identified by the newest solve; None before the first or
    /// when no pole lies in the band.
    pub fn mode(&self) -> Option<IdentifiedMode> {
        self.mode
    }

    /// Solves since the identifier last (re)started.
    pub fn solves(&self) -> u32 {
        self.solves
    }

    /// The cycle period the detector measures now (at each cycle's close).
    pub fn observe_period(&mut self, period: f64) {
        if !(period.is_finite() && period > 0.0 && self.dt > 0.0) {
            return;
        }
        if self.tuned_period == 0.0 {
            self.tune(period);
            return;
        }
        let ratio = period / self.tuned_period;
        if !(1.0 / RETUNE_RATIO..=RETUNE_RATIO).contains(&ratio) {
            self.off_cycles += 1;
            if self.off_cycles >= RETUNE_CYCLES {
                self.tune(period);
            }
        } else {
            self.off_cycles = 0;
        }
    }

    /// Restarts the fit on a decimation for `period`.
    fn tune(&mut self, period: f64) {
        let dt = self.dt;
        let last_t = self.last_t;
        *self = Self::new();
        self.dt = dt;
        self.last_t = last_t;
        self.tuned_period = period;
        self.decimation = ((period / SAMPLES_PER_CYCLE / dt).round() as u32).max(1);
        let samples_per_cycle = period / (self.decimation as f64 * dt);
        self.forget = 1.0 - 1.0 / (MEMORY_CYCLES * samples_per_cycle);
    }

    /// Feeds one (finite) sample at time `t`.
    #[inline]
    pub fn update(&mut self, t: f64, x: f64) {
        if self.last_t.is_finite() && t > self.last_t {
            let dt = t - self.last_t;
            // The interval of a steady stream; a gap is not a new rate.
            self.dt = if self.dt > 0.0 { self.dt + (dt.min(4.0 * self.dt) - self.dt) / 64.0 } else { dt };
        }
        self.last_t = t;
        if self.tuned_period == 0.0 {
            return;
        }
        self.block_sum += x;
        self.block_n += 1;
        if self.block_n < self.decimation {
            return;
        }
        let mean = self.block_sum / self.block_n as f64;
        self.block_sum = 0.0;
        self.block_n = 0;
        if !self.have_mean {
            self.have_mean = true;
            self.last_mean = mean;
            return;
        }
        let y = mean - self.last_mean;
        self.last_mean = mean;
        self.history.copy_within(0..ORDER, 1);
        self.history[0] = y;
        self.filled = (self.filled + 1).min(ORDER + 1);
        if self.filled <= ORDER {
            return;
        }
        // y_k = Σ a_i y_{k-i} + e_k: φ = (y_{k-1} … y_{k-ORDER}).
        let phi = SVector::<f64, ORDER>::from_fn(|i, _| self.history[i + 1]);
        self.normal = self.normal * self.forget + phi * phi.transpose();
        self.rhs = self.rhs * self.forget + phi * y;
        self.weight = self.weight * self.forget + 1.0;
        self.since_solve += 1;
        let cycles_in = self.weight / SAMPLES_PER_CYCLE;
        if self.since_solve >= SOLVE_EVERY && cycles_in >= WARM_CYCLES.min(0.9 * MEMORY_CYCLES) {
            self.since_solve = 0;
            self.solve();
        }
    }

    fn solve(&mut self) {
        let samples_per_cycle = self.tuned_period / (self.decimation as f64 * self.dt);
        let step = self.tuned_period / samples_per_cycle;
        let ridge = RIDGE * self.normal.trace() / ORDER as f64;
        let regularised = self.normal + SMatrix::<f64, ORDER, ORDER>::identity() * ridge;
        let Some(cholesky) = regularised.cholesky() else { return };
        let a = cholesky.solve(&self.rhs);
        // Companion matrix of z^p − a1 z^{p−1} − … − ap.
        let mut companion = SMatrix::<f64, ORDER, ORDER>::zeros();
        for i in 0..ORDER {
            companion[(0, i)] = a[i];
            if i + 1 < ORDER {
                companion[(i + 1, i)] = 1.0;
            }
        }
        if !companion.iter().all(|v| v.is_finite()) {
            return;
        }
        let Some(schur) = nalgebra::Schur::try_new(companion, 1e-12, 300) else { return };
        let poles = schur.complex_eigenvalues();
        let f_tuned = 1.0 / self.tuned_period;
        let mut best: Option<(f64, IdentifiedMode)> = None;
        for z in poles.iter().filter(|z| z.im > 0.0 && z.norm() > 0.0) {
            let s = z.ln() / step;
            let frequency = s.im / (2.0 * std::f64::consts::PI);
            if !(f_tuned / BAND..=f_tuned * BAND).contains(&frequency) {
                continue;
            }
            let damping_ratio = -s.re / s.norm();
            // The AR spectrum at the pole's frequency, 1/|A(e^{jωΔ})|²,
            // times its half-power bandwidth: ∝ the mode's variance.
            let w = Complex::from_polar(1.0, s.im * step);
            let mut den = Complex::new(1.0, 0.0);
            let mut wk = Complex::new(1.0, 0.0);
            for ai in a.iter() {
                wk /= w;
                den -= wk * *ai;
            }
            let power = damping_ratio.abs().max(1e-3) * s.im / den.norm_sqr();
            if best.map_or(true, |(p, _)| power > p) {
                best = Some((power, IdentifiedMode { frequency, damping_ratio }));
            }
        }
        self.solves += 1;
        self.mode = best.map(|(_, m)| m);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A second-order mode driven by white noise (ζ, f), sampled at `fs`.
    fn forced(zeta: f64, f_hz: f64, fs: f64, seconds: f64, seed: u64) -> Vec<f64> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let w = 2.0 * std::f64::consts::PI * f_hz;
        let dt = 1.0 / fs;
        let (mut x, mut v) = (0.0f64, 0.0f64);
        let mut out = Vec::new();
        for _ in 0..(seconds * fs) as usize {
            let u: f64 = rng.gen::<f64>() - 0.5;
            // Semi-implicit Euler at a fine step.
            v += dt * (-2.0 * zeta * w * v - w * w * x + 400.0 * u);
            x += dt * v;
            out.push(x);
        }
        out
    }

    #[test]
    fn a_randomly_forced_mode_is_identified() {
        for (zeta, seed) in [(0.07, 1u64), (0.03, 2), (0.12, 3)] {
            let fs = 1000.0;
            let x = forced(zeta, 4.0, fs, 60.0, seed);
            let mut id = DampingIdentifier::new();
            for (k, v) in x.iter().enumerate() {
                let t = k as f64 / fs;
                id.update(t, *v);
                if k == 1000 {
                    id.observe_period(0.25);
                }
            }
            let m = id.mode().expect("a mode");
            assert!((m.frequency - 4.0).abs() < 0.3, "{m:?}");
            assert!((m.damping_ratio - zeta).abs() < 0.4 * zeta + 0.01, "ζ {zeta}: {m:?}");
        }
    }

    #[test]
    fn a_sustained_oscillation_is_undamped() {
        let fs = 1000.0;
        let mut id = DampingIdentifier::new();
        for k in 0..30_000 {
            let t = k as f64 / fs;
            id.update(t, 0.01 * (2.0 * std::f64::consts::PI * 4.0 * t).sin() + 0.002);
            if k == 1000 {
                id.observe_period(0.25);
            }
        }
        let m = id.mode().expect("a mode");
        assert!(m.damping_ratio.abs() < 0.005, "{m:?}");
    }
}
