//! Observers of an integration shared by the time history and the
//! classifier: the pitch extrema (the steady state's fixed points) and the
//! online detector fed on a fixed τ grid, with the tolerances they share.
//! Kept apart from `history` and `classify` so that neither imports the
//! other's internals.

use std::ops::ControlFlow;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;

use crate::detect::{Detector, DetectorConfig, FlutterState};
use crate::integrate::{DenseStep, Observer};

/// Peaks closer than this are the same fixed point (thesis §4.5.1).
pub const FIXED_POINT_TOLERANCE: f64 = 1e-8;

/// Rates (rad or semi-chords per τ) below which a zero crossing is rounding
/// noise at rest, not a turning point: an oscillation that slow has an
/// amplitude far below [`FIXED_POINT_TOLERANCE`].
pub const RATE_NOISE_FLOOR: f64 = 1e-12;

/// The online detector's verdict at the end of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DetectorSummary {
    pub state: FlutterState,
    pub flag: bool,
    pub period: u32,
    pub amplitude_rad: f64,
    /// ω/ω_θ.
    pub frequency: f64,
    /// Envelope growth rate per τ.
    pub growth_rate: f64,
    pub damping_ratio: f64,
    /// When the final state was first entered, τ and cycles of the response.
    pub first_reached_tau: f64,
    pub first_reached_cycles: f64,
    /// The last change of state, τ.
    pub last_change_tau: f64,
    pub state_changes: u64,
    /// When the flag first went up (None if never).
    pub flag_first_raised_tau: Option<f64>,
    /// When the flag last went up from down (None if never).
    pub flag_last_raised_tau: Option<f64>,
    pub sensor_noise_rad: f64,
}

/// Feeds the online detector from the dense output on a fixed τ grid, as
/// the node would at 1 kHz, optionally with sensor noise.
pub struct DetectorObserver {
    pub detector: Detector,
    step_tau: f64,
    next_tau: f64,
    noise: Option<(Normal<f64>, ChaCha8Rng)>,
    first_entered: [Option<f64>; 4],
    last_state: FlutterState,
    pub last_change_tau: f64,
    pub changes: u64,
    flag_first: Option<f64>,
    flag_last: Option<f64>,
    until_steady: Option<f64>,
    // Pitch range over the current hold interval (until-steady on a rest):
    // stop only once the motion is within the fixed-point tolerance.
    range_start_tau: f64,
    range: (f64, f64),
    at_rest: bool,
}

impl DetectorObserver {
    pub fn new(config: DetectorConfig, step_tau: f64, noise_rad: f64, seed: u64, until_steady: Option<f64>) -> Self {
        let noise = (noise_rad > 0.0).then(|| (Normal::new(0.0, noise_rad).expect("σ validated"), ChaCha8Rng::seed_from_u64(seed)));
        let mut first_entered = [None; 4];
        first_entered[FlutterState::Stable as usize] = Some(0.0);
        Self {
            detector: Detector::new(config),
            step_tau,
            next_tau: 0.0,
            noise,
            first_entered,
            last_state: FlutterState::Stable,
            last_change_tau: 0.0,
            changes: 0,
            flag_first: None,
            flag_last: None,
            until_steady,
            range_start_tau: 0.0,
            range: (f64::INFINITY, f64::NEG_INFINITY),
            at_rest: false,
        }
    }

    /// A command jump at the current time (`Detector::excite`).
    pub fn excite(&mut self) {
        self.detector.excite();
    }

    /// The summary for a run that ended at `tau_end`.
    pub fn summary(&self, sensor_noise_rad: f64) -> DetectorSummary {
        let status = self.detector.status();
        let omega = 2.0 * std::f64::consts::PI * status.frequency;
        let first = self.first_entered[status.state as usize].unwrap_or(self.last_change_tau);
        DetectorSummary {
            state: status.state,
            flag: status.flag,
            period: status.period,
            amplitude_rad: status.amplitude_rad,
            frequency: omega,
            growth_rate: status.growth_rate,
            damping_ratio: status.damping_ratio,
            first_reached_tau: first,
            first_reached_cycles: if omega.is_finite() { first * omega / (2.0 * std::f64::consts::PI) } else { f64::NAN },
            last_change_tau: self.last_change_tau,
            state_changes: self.changes,
            flag_first_raised_tau: self.flag_first,
            flag_last_raised_tau: self.flag_last,
            sensor_noise_rad,
        }
    }
}

impl<const S: usize> Observer<S> for DetectorObserver {
    #[inline]
    fn observe(&mut self, step: &DenseStep<S>) -> ControlFlow<()> {
        let (t_end, inv_h) = (step.t_end(), 1.0 / step.h);
        while self.next_tau <= t_end {
            let s = ((self.next_tau - step.t0) * inv_h).clamp(0.0, step.s_end);
            let mut pitch = step.component_at(1, s);
            self.range = (self.range.0.min(pitch), self.range.1.max(pitch));
            if let Some((normal, rng)) = &mut self.noise {
                pitch += normal.sample(rng);
            }
            let state = self.detector.update(self.next_tau, pitch).state;
            if state != self.last_state {
                let previous = self.last_state;
                self.changes += 1;
                self.last_change_tau = self.next_tau;
                self.last_state = state;
                self.first_entered[state as usize].get_or_insert(self.next_tau);
                if state.flag() && !previous.flag() {
                    self.flag_first.get_or_insert(self.next_tau);
                    self.flag_last = Some(self.next_tau);
                }
            }
            self.next_tau += self.step_tau;
        }
        let Some(hold) = self.until_steady else { return ControlFlow::Continue(()) };
        if step.t_end() - self.range_start_tau >= hold {
            self.at_rest = self.range.1 - self.range.0 < FIXED_POINT_TOLERANCE;
            self.range_start_tau = step.t_end();
            self.range = (f64::INFINITY, f64::NEG_INFINITY);
        }
        let held = step.t_end() - self.last_change_tau >= hold && step.t_end() >= 2.0 * hold;
        // A rest must have stopped moving (its extrema merge as fixed points).
        if held && (self.last_state != FlutterState::Stable || self.at_rest) {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
    fn needs_inflow_states(&self) -> bool {
        false
    }
}

/// Collects pitch extrema and the pitch range in the steady window.
#[derive(Debug, Clone)]
pub struct ExtremaObserver {
    from_tau: f64,
    /// (τ, θ, +1 for a maximum / −1 for a minimum).
    pub extrema: Vec<(f64, f64, i8)>,
}

impl ExtremaObserver {
    pub fn new(from_tau: f64) -> Self {
        Self { from_tau, extrema: Vec::new() }
    }

    /// Distinct extremum values: sorted, then chained while neighbours are
    /// within `tolerance`; each cluster is represented by its mean.
    pub fn distinct(values: impl IntoIterator<Item = f64>, tolerance: f64) -> Vec<f64> {
        let mut v: Vec<f64> = values.into_iter().collect();
        v.sort_by(f64::total_cmp);
        let mut out = Vec::new();
        let mut cluster: Vec<f64> = Vec::new();
        for x in v {
            if let Some(&last) = cluster.last() {
                if x - last >= tolerance {
                    out.push(cluster.iter().sum::<f64>() / cluster.len() as f64);
                    cluster.clear();
                }
            }
            cluster.push(x);
        }
        if !cluster.is_empty() {
            out.push(cluster.iter().sum::<f64>() / cluster.len() as f64);
        }
        out
    }
}

impl<const S: usize> Observer<S> for ExtremaObserver {
    #[inline]
    fn observe(&mut self, step: &DenseStep<S>) -> ControlFlow<()> {
        if step.t_end() < self.from_tau {
            return ControlFlow::Continue(());
        }
        // At rest θ′ is rounding noise that changes sign every step: those
        // are not extrema (and would cost millions of entries per run).
        let from = self.from_tau;
        let mut found: [(f64, f64, i8); 8] = [(0.0, 0.0, 0); 8];
        let mut count = 0;
        step.zero_crossings_above(3, RATE_NOISE_FLOOR, |s, direction| {
            if count < found.len() {
                // θ′ falling through zero is a maximum of θ.
                found[count] = (step.time_at(s), step.component_at(1, s), if direction < 0.0 { 1 } else { -1 });
                count += 1;
            }
        });
        for &(tau, theta, kind) in &found[..count] {
            if tau >= from {
                self.extrema.push((tau, theta, kind));
            }
        }
        ControlFlow::Continue(())
    }
    fn needs_inflow_states(&self) -> bool {
        false
    }
}

/// Percentiles of a set of values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    pub p10: f64,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub max: f64,
}

impl Percentiles {
    /// Nearest-rank percentiles (NaN for no values).
    pub fn of(mut values: Vec<f64>) -> Self {
        values.sort_by(f64::total_cmp);
        let at = |q: f64| {
            if values.is_empty() {
                return f64::NAN;
            }
            let rank = ((q * values.len() as f64).ceil() as usize).clamp(1, values.len());
            values[rank - 1]
        };
        Self { p10: at(0.10), p50: at(0.50), p90: at(0.90), p99: at(0.99), max: at(1.0) }
    }
}

/// A response to turbulence in numbers: the pitch's mean and RMS about it,
/// and the distribution of the oscillation's size, as half the pitch range
/// of each window of fixed length (the "amplitude" a flight-test engineer
/// reads off a strip chart over that window).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResponseStatistics {
    pub samples: u64,
    pub pitch_mean_rad: f64,
    pub pitch_rms_rad: f64,
    pub window_tau: f64,
    pub windows: usize,
    /// Half the pitch range in each window, rad.
    pub window_amplitude_rad: Percentiles,
    /// RMS of the gust flown (m/s) over the same span.
    pub gust_rms_m_s: f64,
    /// Every window's half range, in order (not serialised: a long run has
    /// thousands).
    #[serde(skip)]
    pub window_amplitudes_rad: Vec<f64>,
}

impl ResponseStatistics {
    /// The fraction of windows whose half range is below `threshold_rad`.
    pub fn fraction_below(&self, threshold_rad: f64) -> f64 {
        if self.window_amplitudes_rad.is_empty() {
            return f64::NAN;
        }
        self.window_amplitudes_rad.iter().filter(|a| **a < threshold_rad).count() as f64 / self.window_amplitudes_rad.len() as f64
    }
}

/// Samples the pitch on a fixed τ grid from `from_tau` on and keeps the
/// statistics of [`ResponseStatistics`]. Allocates one value per window.
#[derive(Debug, Clone)]
pub struct ResponseObserver {
    from_tau: f64,
    step_tau: f64,
    next_tau: f64,
    window_samples: u64,
    window: (f64, f64, u64),
    amplitudes: Vec<f64>,
    count: u64,
    mean: f64,
    m2: f64,
    gust_m_s: f64,
    gust_sum2: f64,
}

impl ResponseObserver {
    pub fn new(from_tau: f64, step_tau: f64, window_tau: f64) -> Self {
        let first = (from_tau / step_tau).ceil() * step_tau;
        Self {
            from_tau,
            step_tau,
            next_tau: first,
            window_samples: ((window_tau / step_tau).round() as u64).max(2),
            window: (f64::INFINITY, f64::NEG_INFINITY, 0),
            amplitudes: Vec::new(),
            count: 0,
            mean: 0.0,
            m2: 0.0,
            gust_m_s: 0.0,
            gust_sum2: 0.0,
        }
    }

    fn sample(&mut self, pitch: f64) {
        // Welford: the mean and the sum of squares about it.
        self.count += 1;
        let delta = pitch - self.mean;
        self.mean += delta / self.count as f64;
        self.m2 += delta * (pitch - self.mean);
        self.gust_sum2 += self.gust_m_s * self.gust_m_s;
        let (lo, hi, n) = &mut self.window;
        *lo = lo.min(pitch);
        *hi = hi.max(pitch);
        *n += 1;
        if *n == self.window_samples {
            self.amplitudes.push(0.5 * (*hi - *lo));
            self.window = (f64::INFINITY, f64::NEG_INFINITY, 0);
        }
    }

    pub fn statistics(&self) -> ResponseStatistics {
        let n = self.count.max(1) as f64;
        ResponseStatistics {
            samples: self.count,
            pitch_mean_rad: self.mean,
            pitch_rms_rad: (self.m2 / n).sqrt(),
            window_tau: self.window_samples as f64 * self.step_tau,
            windows: self.amplitudes.len(),
            window_amplitude_rad: Percentiles::of(self.amplitudes.clone()),
            gust_rms_m_s: (self.gust_sum2 / n).sqrt(),
            window_amplitudes_rad: self.amplitudes.clone(),
        }
    }

    /// Where the observed span starts.
    pub fn from_tau(&self) -> f64 {
        self.from_tau
    }
}

impl<const S: usize> Observer<S> for ResponseObserver {
    #[inline]
    fn observe(&mut self, step: &DenseStep<S>) -> ControlFlow<()> {
        let (t_end, inv_h) = (step.t_end(), 1.0 / step.h);
        while self.next_tau <= t_end {
            let s = ((self.next_tau - step.t0) * inv_h).clamp(0.0, step.s_end);
            self.sample(step.component_at(1, s));
            self.next_tau += self.step_tau;
        }
        ControlFlow::Continue(())
    }
    fn needs_inflow_states(&self) -> bool {
        false
    }
    fn gust(&mut self, gust_m_s: f64) {
        self.gust_m_s = gust_m_s;
    }
}
