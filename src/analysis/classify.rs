//! Offline classification of a steady-state response, the thesis' methods
//! (§4.5) on one window: distinct fixed points (pitch extrema equal within
//! 1e-8), a Poincaré section (h̄′ crossing zero with h̄″ > 0), the largest
//! Lyapunov exponent (two trajectories 1e-8 apart, renormalised every
//! Δτ = 1, Sprott), the FFT amplitude spectrum and the normalised
//! autocorrelation. This is the ground truth the online detector is scored
//! against.
//!
//! Decision, in order:
//! - `divergent`: the run blew up;
//! - `rest`: one fixed point (or a peak-to-peak below 1e-7 rad);
//! - `periodic(n)`: 2n distinct fixed points (n ≤ 64), or n distinct
//!   Poincaré points within 1e-6 rad when the extrema have not converged to
//!   1e-8;
//! - `chaotic`: Lyapunov exponent above `LYAPUNOV_CHAOS_THRESHOLD`;
//! - `quasi_periodic`: bounded, not periodic, no positive exponent.

use std::ops::ControlFlow;

use rustfft::{num_complex::Complex, FftPlanner};
use serde::Serialize;

use crate::analysis::observe::{ExtremaObserver, FIXED_POINT_TOLERANCE, RATE_NOISE_FLOOR};
use crate::integrate::{DenseStep, Observer, SemiLinearRk4};
use crate::model::Section;

/// Largest exponent (per τ) above which a bounded response is chaotic. The
/// estimate over `LYAPUNOV_SPAN_TAU` is good to a few 1e-4 for periodic orbits.
pub const LYAPUNOV_CHAOS_THRESHOLD: f64 = 2e-3;
/// Length of the Lyapunov estimate, τ.
pub const LYAPUNOV_SPAN_TAU: f64 = 5000.0;
/// Tolerance of distinct Poincaré points.
pub const POINCARE_TOLERANCE: f64 = 1e-6;
/// Longest period reported as periodic.
pub const MAX_PERIOD: usize = 64;

/// The class of a response.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ResponseClass {
    Rest,
    Periodic,
    QuasiPeriodic,
    Chaotic,
    Divergent,
}

impl ResponseClass {
    /// The detector state that agrees with this class.
    pub fn expected_state(self) -> crate::detect::FlutterState {
        use crate::detect::FlutterState::*;
        match self {
            ResponseClass::Rest => Stable,
            ResponseClass::Periodic => Lco,
            ResponseClass::QuasiPeriodic | ResponseClass::Chaotic => Irregular,
            ResponseClass::Divergent => Divergent,
        }
    }
}

/// The classification with the evidence that decided it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Classification {
    pub class: ResponseClass,
    /// n for periodic(n), else 0.
    pub period: usize,
    /// Largest Lyapunov exponent per τ (NaN when not computed).
    pub lyapunov: f64,
    pub fixed_points: usize,
    pub poincare_points: usize,
    /// Dominant angular frequency ω/ω_θ of the pitch spectrum.
    pub dominant_frequency: f64,
    /// Spectral peaks above 1 % of the largest.
    pub spectral_peaks: usize,
    /// Height of the first autocorrelation peak after zero lag (1 for a periodic signal).
    pub autocorrelation_peak: f64,
    /// Its lag, τ (the period when periodic).
    pub autocorrelation_lag_tau: f64,
    /// Which test decided.
    pub decided_by: &'static str,
}

/// Collects what the classifier needs from a run: pitch sampled every
/// `sample_tau` (last 2¹⁶ samples kept) and the Poincaré points, after `from_tau`.
#[derive(Debug, Clone)]
pub struct ClassifierObserver {
    from_tau: f64,
    sample_tau: f64,
    next_tau: f64,
    samples: std::collections::VecDeque<f64>,
    pub poincare: Vec<(f64, f64)>,
}

const MAX_SAMPLES: usize = 1 << 16;

impl ClassifierObserver {
    pub fn new(from_tau: f64, sample_tau: f64) -> Self {
        Self { from_tau, sample_tau, next_tau: from_tau, samples: Default::default(), poincare: Vec::new() }
    }

    /// The curves the classification is read from, for a plot.
    pub fn evidence(&self) -> Evidence {
        let pitch: Vec<f64> = self.samples.iter().copied().collect();
        let n = pitch.len();
        let (spectrum, autocorrelation) = if n < 16 {
            (Vec::new(), Vec::new())
        } else {
            let bin_omega = 2.0 * std::f64::consts::PI / (n as f64 * self.sample_tau);
            (
                amplitude_spectrum(&pitch).into_iter().enumerate().map(|(k, a)| (k as f64 * bin_omega, a)).collect(),
                autocorrelation_curve(&pitch).into_iter().enumerate().map(|(k, r)| (k as f64 * self.sample_tau, r)).collect(),
            )
        };
        Evidence {
            sample_tau: self.sample_tau,
            first_sample_tau: self.next_tau - n as f64 * self.sample_tau,
            pitch,
            spectrum,
            autocorrelation,
            poincare: self.poincare.clone(),
        }
    }
}

/// What the classification is read from, as the thesis plotted it (§4.5):
/// the pitch over the steady window, its amplitude spectrum, its
/// autocorrelation and the Poincaré section.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evidence {
    /// Interval of the pitch samples, τ.
    pub sample_tau: f64,
    /// τ of the first pitch sample (the last 2¹⁶ samples of the window are kept).
    pub first_sample_tau: f64,
    pub pitch: Vec<f64>,
    /// (ω/ω_θ, amplitude) of the Hann-windowed FFT.
    pub spectrum: Vec<(f64, f64)>,
    /// (lag τ, normalised autocorrelation).
    pub autocorrelation: Vec<(f64, f64)>,
    /// (τ, θ) where h̄′ crosses zero with h̄″ > 0.
    pub poincare: Vec<(f64, f64)>,
}

impl<const S: usize> Observer<S> for ClassifierObserver {
    #[inline]
    fn observe(&mut self, step: &DenseStep<S>) -> ControlFlow<()> {
        if step.t_end() < self.from_tau {
            return ControlFlow::Continue(());
        }
        while self.next_tau <= step.t_end() {
            let s = ((self.next_tau - step.t0) / step.h).clamp(0.0, step.s_end);
            if self.samples.len() == MAX_SAMPLES {
                self.samples.pop_front();
            }
            self.samples.push_back(step.component_at(1, s));
            self.next_tau += self.sample_tau;
        }
        let from = self.from_tau;
        let poincare = &mut self.poincare;
        step.zero_crossings_above(2, RATE_NOISE_FLOOR, |s, direction| {
            let tau = step.time_at(s);
            if direction > 0.0 && tau >= from {
                poincare.push((tau, step.component_at(1, s)));
            }
        });
        ControlFlow::Continue(())
    }
    fn needs_inflow_states(&self) -> bool {
        false
    }
}

/// Largest Lyapunov exponent from `x0` (Sprott): a shadow trajectory
/// 1e-8 away, both advanced by RK4 (h = 0.05, with switching), distance
/// renormalised every Δτ = 1 over `span_tau`.
pub fn largest_lyapunov<const S: usize>(section: &Section<S>, x0: &nalgebra::SVector<f64, S>, span_tau: f64) -> f64 {
    const D0: f64 = 1e-8;
    // RK4 in matrix form (integrate::semilinear), h = 0.05: 20 sub-steps per Δτ.
    let rk4 = SemiLinearRk4::new(section, 1.0, 20);
    let mut main = section.clone();
    let mut shadow = section.clone();
    let mut x = *x0;
    let mut y = *x0;
    y[1] += D0;
    main.reset_branch(&x);
    shadow.reset_branch(&y);
    let intervals = span_tau.round().max(1.0) as usize;
    let mut sum = 0.0;
    for _ in 0..intervals {
        rk4.advance(&mut main, &mut x);
        rk4.advance(&mut shadow, &mut y);
        let d = (y - x).norm();
        if !(d.is_finite() && d > 0.0) {
            return f64::NAN;
        }
        sum += (d / D0).ln();
        y = x + (y - x) * (D0 / d);
        shadow.reset_branch(&y);
    }
    sum / intervals as f64
}

/// The Hann-windowed FFT amplitude of the pitch samples, bins 0 … n/2 − 1
/// (bin k at ω = 2πk/(n·Δτ)).
fn amplitude_spectrum(samples: &[f64]) -> Vec<f64> {
    let n = samples.len();
    let mean = samples.iter().sum::<f64>() / n as f64;
    let mut buffer: Vec<Complex<f64>> = samples
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let hann = 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / (n - 1) as f64).cos();
            Complex::new((v - mean) * hann, 0.0)
        })
        .collect();
    FftPlanner::new().plan_fft_forward(n).process(&mut buffer);
    buffer[..n / 2].iter().map(|c| c.norm()).collect()
}

fn spectrum(samples: &[f64], sample_tau: f64) -> (f64, usize) {
    let n = samples.len();
    if n < 16 {
        return (f64::NAN, 0);
    }
    let amplitude = amplitude_spectrum(samples);
    let (peak_bin, peak) = amplitude.iter().enumerate().skip(1).fold((0, 0.0), |best, (i, a)| if *a > best.1 { (i, *a) } else { best });
    let peaks = (2..amplitude.len().saturating_sub(1))
        .filter(|&i| amplitude[i] > 0.01 * peak && amplitude[i] >= amplitude[i - 1] && amplitude[i] > amplitude[i + 1])
        .count();
    let omega = 2.0 * std::f64::consts::PI * peak_bin as f64 / (n as f64 * sample_tau);
    (omega, peaks)
}

/// The normalised autocorrelation r(k), k < n/2 (empty for a constant signal).
fn autocorrelation_curve(samples: &[f64]) -> Vec<f64> {
    let n = samples.len();
    let mean = samples.iter().sum::<f64>() / n as f64;
    let size = (2 * n).next_power_of_two();
    let mut buffer: Vec<Complex<f64>> = (0..size).map(|i| Complex::new(if i < n { samples[i] - mean } else { 0.0 }, 0.0)).collect();
    let mut planner = FftPlanner::new();
    planner.plan_fft_forward(size).process(&mut buffer);
    for c in buffer.iter_mut() {
        *c = Complex::new(c.norm_sqr(), 0.0);
    }
    planner.plan_fft_inverse(size).process(&mut buffer);
    let r0 = buffer[0].re;
    if r0 <= 0.0 {
        return Vec::new();
    }
    // Unbiased normalisation so that a periodic signal peaks near 1.
    (0..n / 2).map(|k| buffer[k].re / r0 * n as f64 / (n - k) as f64).collect()
}

fn autocorrelation(samples: &[f64], sample_tau: f64) -> (f64, f64) {
    if samples.len() < 16 {
        return (f64::NAN, f64::NAN);
    }
    let curve = autocorrelation_curve(samples);
    if curve.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let r = |k: usize| curve[k];
    let half = curve.len();
    let mut k = 1;
    while k < half && r(k) > 0.0 {
        k += 1;
    }
    let mut best = (f64::NAN, f64::NAN);
    while k + 1 < half {
        if r(k) >= r(k - 1) && r(k) > r(k + 1) && r(k) > 0.0 {
            best = (r(k), k as f64 * sample_tau);
            break;
        }
        k += 1;
    }
    best
}

/// Classifies a steady window. `extrema` are (τ, θ) of the pitch extrema in
/// the window; `diverged` says whether the run blew up; `lyapunov` is the
/// exponent if computed.
pub fn classify(
    extrema: &[f64],
    classifier: &ClassifierObserver,
    diverged: bool,
    amplitude: f64,
    lyapunov: f64,
) -> Classification {
    let samples: Vec<f64> = classifier.samples.iter().copied().collect();
    let (dominant_frequency, spectral_peaks) = spectrum(&samples, classifier.sample_tau);
    let (autocorrelation_peak, autocorrelation_lag_tau) = autocorrelation(&samples, classifier.sample_tau);
    let fixed = ExtremaObserver::distinct(extrema.iter().copied(), FIXED_POINT_TOLERANCE);
    let poincare = ExtremaObserver::distinct(classifier.poincare.iter().map(|p| p.1), POINCARE_TOLERANCE);
    let mut c = Classification {
        class: ResponseClass::QuasiPeriodic,
        period: 0,
        lyapunov,
        fixed_points: fixed.len().max(1),
        poincare_points: poincare.len(),
        dominant_frequency,
        spectral_peaks,
        autocorrelation_peak,
        autocorrelation_lag_tau,
        decided_by: "no positive Lyapunov exponent",
    };
    if diverged {
        c.class = ResponseClass::Divergent;
        c.decided_by = "unbounded growth";
    } else if fixed.len() <= 1 || amplitude < 5e-8 {
        c.class = ResponseClass::Rest;
        c.decided_by = "one fixed point";
    } else if fixed.len() % 2 == 0 && fixed.len() / 2 <= MAX_PERIOD {
        c.class = ResponseClass::Periodic;
        // A large orbit can have several pitch extrema per period; the
        // Poincaré section counts the period itself.
        c.period = if !poincare.is_empty() && poincare.len() <= fixed.len() / 2 { poincare.len() } else { fixed.len() / 2 };
        c.decided_by = "fixed points";
    } else if !poincare.is_empty() && poincare.len() <= MAX_PERIOD && classifier.poincare.len() >= 4 * poincare.len() {
        c.class = ResponseClass::Periodic;
        c.period = poincare.len();
        c.decided_by = "Poincaré section";
    } else if lyapunov > LYAPUNOV_CHAOS_THRESHOLD {
        c.class = ResponseClass::Chaotic;
        c.decided_by = "positive Lyapunov exponent";
    }
    c
}
