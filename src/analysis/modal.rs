//! Modes from measured free decays, and a flutter airspeed predicted from
//! test points: what a flight-test team does with the data of a flutter
//! clearance (stabilised test points, a rap at each, the decays analysed).
//!
//! - **Test points** ([`find_test_points`]): spans where the airspeed stays
//!   within ±`airspeed_tolerance_m_s` of the span's median for at least
//!   `min_hold_s`.
//! - **Free decays** ([`find_free_decays`]): inside a test point, each burst
//!   of response that rises above `onset_sigmas` times the channel's noise
//!   level (estimated from the median absolute deviation of the span) is
//!   taken from its largest excursion, where the excitation has ended, to
//!   where its envelope sinks to `end_sigmas` noise levels.
//! - **Modes** ([`identify_modes`]): the eigensystem realization algorithm
//!   (ERA, Juang & Pappa 1985) on each decay, every channel at once, at the
//!   model orders 4, 6, …, 2·`max_modes`. A mode is kept when it is stable
//!   across the orders (present in at least half of all fits within 3 % in
//!   frequency): the stabilisation diagram, read automatically. Its value is
//!   the median over the fits; its uncertainty is the scatter over fits and
//!   decays (1.4826 × median absolute deviation).
//! - **Prediction** ([`predict_flutter`]): the damping trend of each mode,
//!   fitted in airspeed and extrapolated to zero damping; and, where two
//!   modes coalesce, the Zimmerman–Weissenburger flutter margin fitted as a
//!   quadratic in dynamic pressure and extrapolated to zero. Intervals come
//!   from Monte Carlo draws of the modal estimates within their
//!   uncertainties (5th to 95th percentile).
//!
//! Hand-written because it is the product's own analysis, and because ERA
//! here is a few lines over nalgebra's SVD and Schur decompositions.

use nalgebra::{Complex, DMatrix, DVector};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;

use crate::error::Result;
use crate::model::flutter::eigenvalues;
use crate::model::{PhysicalScaling, SectionParams};

/// How test points, decays and modes are found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ModalOptions {
    /// A test point holds the airspeed within ± this of its median.
    pub airspeed_tolerance_m_s: f64,
    /// Shortest test point.
    pub min_hold_s: f64,
    /// A decay starts where the response exceeds this many noise levels.
    pub onset_sigmas: f64,
    /// … and ends where its envelope falls below this many.
    pub end_sigmas: f64,
    /// Longest decay analysed.
    pub max_decay_s: f64,
    /// Largest number of modes a fit may hold (model order 2·max_modes).
    pub max_modes: usize,
}

impl Default for ModalOptions {
    fn default() -> Self {
        Self { airspeed_tolerance_m_s: 1.0, min_hold_s: 2.0, onset_sigmas: 8.0, end_sigmas: 1.8, max_decay_s: 6.0, max_modes: 8 }
    }
}

/// One identified mode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Mode {
    /// Undamped natural frequency |s|/2π.
    pub frequency_hz: f64,
    /// ζ = −Re s / |s|.
    pub damping_ratio: f64,
    /// 1σ scatter of the frequency over fits and decays.
    pub frequency_sd_hz: f64,
    /// 1σ scatter of the damping ratio.
    pub damping_ratio_sd: f64,
    /// Share of the fits in which the mode appeared (its stability across orders).
    pub stability: f64,
    /// Its median share of the response (initial amplitude / largest mode's).
    pub participation: f64,
}

impl Mode {
    /// The continuous-time pole −ζω + iω√(1−ζ²), rad/s.
    pub fn pole(&self) -> Complex<f64> {
        pole_of(self.frequency_hz, self.damping_ratio)
    }
}

fn pole_of(frequency_hz: f64, damping_ratio: f64) -> Complex<f64> {
    let wn = 2.0 * std::f64::consts::PI * frequency_hz;
    let z = damping_ratio.clamp(-0.999, 0.999);
    Complex::new(-z * wn, wn * (1.0 - z * z).sqrt())
}

/// Splits a record into test points: maximal spans where the airspeed stays
/// within ± tolerance of the span's median for at least `min_hold_s`.
/// Returns index ranges. Non-finite airspeeds end a span.
pub fn find_test_points(time_s: &[f64], airspeed_m_s: &[f64], options: &ModalOptions) -> Vec<std::ops::Range<usize>> {
    let n = time_s.len().min(airspeed_m_s.len());
    let mut out = Vec::new();
    let mut i = 0;
    while i < n {
        if !airspeed_m_s[i].is_finite() {
            i += 1;
            continue;
        }
        // Grow while max − min ≤ 2·tolerance (so every sample is within
        // ±tolerance of the midrange, and of the median to within that).
        let (mut lo, mut hi) = (airspeed_m_s[i], airspeed_m_s[i]);
        let mut j = i + 1;
        while j < n {
            let u = airspeed_m_s[j];
            if !u.is_finite() || u.max(hi) - u.min(lo) > 2.0 * options.airspeed_tolerance_m_s {
                break;
            }
            lo = lo.min(u);
            hi = hi.max(u);
            j += 1;
        }
        if time_s[j - 1] - time_s[i] >= options.min_hold_s {
            out.push(i..j);
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

/// The noise level of a channel: 1.4826 × the median absolute deviation of
/// its first differences / √2 (differences remove a slow drift and the
/// decays, which occupy few samples, barely move a median).
pub fn noise_level(x: &[f64]) -> f64 {
    if x.len() < 3 {
        return 0.0;
    }
    let mut d: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).filter(|v| v.is_finite()).collect();
    let med = median(&mut d);
    let mut dev: Vec<f64> = d.iter().map(|v| (v - med).abs()).collect();
    1.4826 * median(&mut dev) / std::f64::consts::SQRT_2
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// The free decays inside one span of uniformly sampled channels (`dt_s`
/// apart): index ranges, each from the largest excursion of a burst to where
/// its envelope sinks into the noise.
///
/// With the excitation measured too (`excitation`: the commanded deflection,
/// a stick or surface position, sampled with the channels), a decay is free
/// only where the excitation is at rest: it starts no earlier than the first
/// sample after an excitation ends and stops where the next begins. Without
/// it, a rap longer than planned, or one whose end is cut short, leaves
/// forced response in the window and ERA fits it as modes. The rest value is
/// the excitation's median over the span; it is busy where it departs from
/// that by more than 8 of its noise levels (or 0.1 % of its range).
pub fn find_free_decays(channels: &[&[f64]], excitation: Option<&[f64]>, dt_s: f64, options: &ModalOptions) -> Vec<std::ops::Range<usize>> {
    let n = channels.iter().map(|c| c.len()).min().unwrap_or(0);
    let n = excitation.map_or(n, |e| n.min(e.len()));
    let busy: Vec<bool> = match excitation {
        Some(e) => {
            let mut sorted: Vec<f64> = e[..n].iter().copied().filter(|v| v.is_finite()).collect();
            let rest = median(&mut sorted);
            let range = sorted.last().copied().unwrap_or(0.0) - sorted.first().copied().unwrap_or(0.0);
            let tolerance = (8.0 * noise_level(&e[..n])).max(1e-3 * range).max(f64::MIN_POSITIVE);
            e[..n].iter().map(|v| !v.is_finite() || (v - rest).abs() > tolerance).collect()
        }
        None => vec![false; n],
    };
    if n < 16 || !(dt_s > 0.0) {
        return Vec::new();
    }
    // Each channel about its median, in units of its noise level. A channel
    // without noise (a simulation) gets a floor of 1e-6 of its range.
    let scaled: Vec<Vec<f64>> = channels
        .iter()
        .map(|c| {
            let mut sorted: Vec<f64> = c[..n].iter().copied().filter(|v| v.is_finite()).collect();
            let mid = median(&mut sorted);
            let range = sorted.last().copied().unwrap_or(0.0) - sorted.first().copied().unwrap_or(0.0);
            let sigma = noise_level(&c[..n]).max(1e-6 * range).max(f64::MIN_POSITIVE);
            c[..n].iter().map(|v| if v.is_finite() { (v - mid) / sigma } else { 0.0 }).collect()
        })
        .collect();
    let level: Vec<f64> = (0..n).map(|k| scaled.iter().map(|c| c[k].abs()).fold(0.0, f64::max)).collect();
    // Envelope: the RMS over a trailing window of 0.25 s (a running maximum
    // would sit near 3 noise levels on noise alone and never let a decay end).
    let w = ((0.25 / dt_s).round() as usize).max(2);
    let mut power = vec![0.0; n + 1];
    for k in 0..n {
        power[k + 1] = power[k] + level[k] * level[k];
    }
    let rms = |lo: usize, hi: usize| ((power[hi] - power[lo]) / (hi - lo).max(1) as f64).sqrt();
    let search = ((0.3 / dt_s).round() as usize).max(1);
    let max_len = ((options.max_decay_s / dt_s).round() as usize).max(16);
    let mut out = Vec::new();
    let mut k = 0;
    while k < n {
        if level[k] < options.onset_sigmas {
            k += 1;
            continue;
        }
        // While the excitation is on, the response is forced: wait for it to end.
        if busy[k] {
            k += 1;
            continue;
        }
        // Start at the largest excursion within `search` of the onset,
        // before the excitation next begins.
        let stop = (k + search).min(n);
        let stop = (k..stop).find(|&j| busy[j]).unwrap_or(stop);
        let start = (k..stop).max_by(|&a, &b| level[a].total_cmp(&level[b])).unwrap_or(k);
        let mut end = start + 1;
        while end < n && end - start < max_len && !busy[end] {
            if end - start > w {
                let lo = end - w;
                let envelope = rms(lo, end + 1);
                if envelope < options.end_sigmas {
                    break;
                }
                // A new burst (well above the decaying envelope) ends this decay.
                if level[end] > options.onset_sigmas && level[end] > 2.0 * std::f64::consts::SQRT_2 * envelope {
                    break;
                }
            }
            end += 1;
        }
        if (end - start) as f64 * dt_s >= 0.3 {
            out.push(start..end);
        }
        k = end.max(k + 1);
    }
    out
}

/// A burst in a random response is not a free decay: the free decays that
/// stand out of the span's own response, their largest excursion above
/// `sigmas` robust standard deviations (1.4826 × the median absolute
/// deviation of the channel's values) on some channel. A Gaussian random
/// response passes 5σ about once in 10⁶ samples; a rap meant for a decay
/// analysis stands far above the turbulence response, or it is no use.
/// Applied to every span: a rap's decay passes it by far, even where the
/// decays fill most of the span.
pub fn decays_above_the_response(decays: Vec<std::ops::Range<usize>>, channels: &[&[f64]], sigmas: f64) -> Vec<std::ops::Range<usize>> {
    let spread: Vec<(f64, f64)> = channels
        .iter()
        .map(|c| {
            let mut v: Vec<f64> = c.iter().copied().filter(|v| v.is_finite()).collect();
            let mid = median(&mut v);
            let mut dev: Vec<f64> = v.iter().map(|x| (x - mid).abs()).collect();
            (mid, 1.4826 * median(&mut dev))
        })
        .collect();
    decays
        .into_iter()
        .filter(|r| channels.iter().zip(&spread).any(|(c, (mid, sd))| c.get(r.start).is_some_and(|v| (v - mid).abs() > sigmas * sd)))
        .collect()
}

/// Discrete-time poles of an order-`order` ERA realisation of free
/// responses of one system (`records`, each channels × samples), with
/// `rows` block rows in the Hankel matrix. Several records (decays after
/// different raps) share one realisation: their Hankel matrices are set side
/// by side, H = O·[X₁ X₂ …] and the shifted one O·A·[X₁ X₂ …]. Returns the
/// poles and each one's initial amplitude (summed over channels and records,
/// from a least-squares fit of each record to the poles).
pub fn era(records: &[Vec<Vec<f64>>], order: usize, rows: usize) -> Option<Vec<(Complex<f64>, f64)>> {
    let refs: Vec<&Vec<Vec<f64>>> = records.iter().collect();
    let svd = hankel_svd(&refs, rows)?;
    era_from(&svd, &refs, order)
}

struct HankelSvd {
    u: DMatrix<f64>,
    s: DVector<f64>,
    v_t: DMatrix<f64>,
    h1: DMatrix<f64>,
}

fn hankel_svd(records: &[&Vec<Vec<f64>>], rows: usize) -> Option<HankelSvd> {
    let m = records.first()?.len();
    if m == 0 || rows < 2 || records.iter().any(|r| r.len() != m) {
        return None;
    }
    let lengths: Vec<usize> = records.iter().map(|r| r.iter().map(|c| c.len()).min().unwrap_or(0)).collect();
    if lengths.iter().any(|&n| n < 2 * rows + 2) {
        return None;
    }
    let cols: usize = lengths.iter().map(|n| n - rows - 1).sum();
    let mut h0 = DMatrix::zeros(m * rows, cols);
    let mut h1 = DMatrix::zeros(m * rows, cols);
    let mut offset = 0;
    for (y, n) in records.iter().zip(&lengths) {
        for j in 0..n - rows - 1 {
            for r in 0..m * rows {
                h0[(r, offset + j)] = y[r % m][r / m + j];
                h1[(r, offset + j)] = y[r % m][r / m + j + 1];
            }
        }
        offset += n - rows - 1;
    }
    let svd = bounded_svd(h0)?;
    Some(HankelSvd { u: svd.u?, s: svd.singular_values, v_t: svd.v_t?, h1 })
}

fn era_from(svd: &HankelSvd, records: &[&Vec<Vec<f64>>], order: usize) -> Option<Vec<(Complex<f64>, f64)>> {
    if order == 0 || order > svd.s.len() || !(svd.s[order - 1] > 0.0) {
        return None;
    }
    let u1 = svd.u.columns(0, order);
    let v1 = svd.v_t.rows(0, order).transpose();
    let s_inv_sqrt = DMatrix::from_diagonal(&svd.s.rows(0, order).map(|v| 1.0 / v.sqrt()));
    let a = &s_inv_sqrt * u1.transpose() * &svd.h1 * v1 * &s_inv_sqrt;
    if !a.iter().all(|v| v.is_finite()) {
        return None;
    }
    let poles: Vec<Complex<f64>> = nalgebra::Schur::try_new(a, f64::EPSILON, ITERATION_LIMIT)?.complex_eigenvalues().iter().copied().filter(|z| z.im >= 0.0).collect();
    let mut total = vec![0.0; poles.len()];
    for y in records {
        for (t, (_, e)) in total.iter_mut().zip(amplitudes(y, &poles)) {
            *t += e * e;
        }
    }
    Some(poles.into_iter().zip(total.into_iter().map(f64::sqrt)).collect())
}

/// Sweeps an iterative decomposition may take before it gives up.
const ITERATION_LIMIT: usize = 10_000;

/// The SVD, or None for a matrix with a non-finite entry or one that does
/// not converge: nalgebra's `svd` iterates until convergence, which a NaN
/// (or an unstable pole's r^k overflowing) never reaches. Found by the
/// fuzz test of `analyze` (tests/fuzz.rs).
fn bounded_svd(m: DMatrix<f64>) -> Option<nalgebra::SVD<f64, nalgebra::Dyn, nalgebra::Dyn>> {
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    m.try_svd(true, true, f64::EPSILON, ITERATION_LIMIT)
}

/// Least-squares amplitudes of the response in the basis z^k (a pair as
/// r^k cos kθ, r^k sin kθ).
fn amplitudes(y: &[Vec<f64>], poles: &[Complex<f64>]) -> Vec<(Complex<f64>, f64)> {
    let n = y.iter().map(|c| c.len()).min().unwrap_or(0);
    let width: usize = poles.iter().map(|z| if z.im > 1e-12 { 2 } else { 1 }).sum();
    if n == 0 || width == 0 || width >= n {
        return poles.iter().map(|&z| (z, 0.0)).collect();
    }
    let mut basis = DMatrix::zeros(n, width);
    let mut col = 0;
    for z in poles {
        let (r, th) = (z.norm(), z.arg());
        for k in 0..n {
            let rk = r.powi(k as i32);
            basis[(k, col)] = rk * (k as f64 * th).cos();
            if z.im > 1e-12 {
                basis[(k, col + 1)] = rk * (k as f64 * th).sin();
            }
        }
        col += if z.im > 1e-12 { 2 } else { 1 };
    }
    let Some(svd) = bounded_svd(basis) else { return poles.iter().map(|&z| (z, 0.0)).collect() };
    let mut energy = vec![0.0; poles.len()];
    for channel in y {
        let b = DVector::from_column_slice(&channel[..n]);
        let Ok(coef) = svd.solve(&b, 1e-12) else { continue };
        let mut col = 0;
        for (i, z) in poles.iter().enumerate() {
            let w = if z.im > 1e-12 { 2 } else { 1 };
            energy[i] += (0..w).map(|c| coef[col + c].powi(2)).sum::<f64>();
            col += w;
        }
    }
    poles.iter().zip(energy).map(|(&z, e)| (z, e.sqrt())).collect()
}

/// One pole from one fit, in physical terms.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Candidate {
    fit: usize,
    frequency_hz: f64,
    damping_ratio: f64,
    participation: f64,
}

/// The modes of a test point from its free decays (each: channels ×
/// samples, uniformly `dt_s` apart). Each channel is scaled by its spread
/// over all the decays, so that signals in different units weigh alike.
/// With two or more decays the modes come from their joint realisation, and
/// the uncertainty includes the scatter of the single-decay estimates
/// (divided by √decays, as the joint fit averages them).
pub fn identify_modes(decays: &[Vec<Vec<f64>>], dt_s: f64, options: &ModalOptions) -> Vec<Mode> {
    let Some((records, dt)) = prepare(decays, dt_s) else { return Vec::new() };
    let refs: Vec<&Vec<Vec<f64>>> = records.iter().collect();
    let fit = |set: &[&Vec<Vec<f64>>]| -> Vec<Mode> {
        let (candidates, fits) = era_candidates(set, dt, options);
        cluster(candidates, fits)
    };
    if refs.len() == 1 {
        return fit(&refs);
    }
    let mut joint = fit(&refs);
    let singles: Vec<Vec<Mode>> = refs.iter().map(|r| fit(std::slice::from_ref(r))).collect();
    // A decay that is not free (a forced stretch, a disturbance) spoils the
    // joint realisation; then the single decay with the most modes stands.
    if let Some(best) = singles.iter().max_by_key(|m| m.len()) {
        if best.len() > joint.len() {
            joint = best.clone();
        }
    }
    for mode in &mut joint {
        let matched: Vec<Mode> = singles
            .iter()
            .filter_map(|modes| modes.iter().copied().filter(|m| (m.frequency_hz / mode.frequency_hz - 1.0).abs() < 0.05).min_by(|a, b| (a.frequency_hz - mode.frequency_hz).abs().total_cmp(&(b.frequency_hz - mode.frequency_hz).abs())))
            .collect();
        if matched.len() >= 2 {
            let root_n = (matched.len() as f64).sqrt();
            mode.frequency_sd_hz = mode.frequency_sd_hz.max(sd(matched.iter().map(|m| m.frequency_hz)) / root_n);
            mode.damping_ratio_sd = mode.damping_ratio_sd.max(sd(matched.iter().map(|m| m.damping_ratio)) / root_n);
        }
    }
    joint
}

/// The candidate poles of the fits of one set of records at every order.
pub(crate) fn era_candidates(records: &[&Vec<Vec<f64>>], dt: f64, options: &ModalOptions) -> (Vec<Candidate>, usize) {
    let mut out = Vec::new();
    let mut fits = 0;
    let shortest = records.iter().map(|r| r[0].len()).min().unwrap_or(0);
    let rows = (shortest / 3).clamp(8, 60);
    let Some(svd) = hankel_svd(records, rows) else { return (out, 0) };
    let nyquist_hz = 0.5 / dt;
    for order in (4..=2 * options.max_modes).step_by(2) {
        let Some(poles) = era_from(&svd, records, order) else { continue };
        fits += 1;
        let largest = poles.iter().filter(|p| p.0.im > 1e-9).map(|p| p.1).fold(0.0, f64::max);
        for (z, amplitude) in poles {
            if z.im <= 1e-9 || !(largest > 0.0) {
                continue;
            }
            let s = z.ln() / dt;
            let frequency_hz = s.norm() / (2.0 * std::f64::consts::PI);
            let damping_ratio = -s.re / s.norm();
            let participation = amplitude / largest;
            if frequency_hz < 0.8 * nyquist_hz && (-0.2..0.6).contains(&damping_ratio) && participation >= 0.05 {
                out.push(Candidate { fit: fits, frequency_hz, damping_ratio, participation });
            }
        }
    }
    (out, fits)
}

/// The decays with each channel less its mean and scaled by its RMS over
/// all decays, block-averaged to about 16 samples per period of the
/// dominant frequency (ERA's Hankel matrix is ill-conditioned when a period
/// spans hundreds of samples). Averaging is an FIR filter: it changes a
/// free response's amplitudes, not its poles.
fn prepare(decays: &[Vec<Vec<f64>>], dt_s: f64) -> Option<(Vec<Vec<Vec<f64>>>, f64)> {
    let decays: Vec<&Vec<Vec<f64>>> = decays.iter().filter(|d| d.iter().map(|c| c.len()).min().unwrap_or(0) >= 32).collect();
    let first = decays.first()?;
    let m = first.len();
    let n0 = first.iter().map(|c| c.len()).min()?;
    let f_hz = dominant_frequency_hz(first, n0, dt_s)?;
    let block = ((1.0 / (16.0 * f_hz * dt_s)).floor() as usize).max(1);
    let centred: Vec<Vec<Vec<f64>>> = decays
        .iter()
        .map(|d| {
            let n = d.iter().map(|c| c.len()).min().unwrap_or(0);
            d.iter().map(|c| {
                let mean = c[..n].iter().sum::<f64>() / n as f64;
                c[..n].iter().map(|v| v - mean).collect()
            }).collect()
        })
        .collect();
    let scale: Vec<f64> = (0..m)
        .map(|c| {
            let (sum, count) = centred.iter().fold((0.0, 0usize), |(s, k), d| (s + d[c].iter().map(|v| v * v).sum::<f64>(), k + d[c].len()));
            let rms = (sum / count.max(1) as f64).sqrt();
            if rms > 0.0 { rms } else { 1.0 }
        })
        .collect();
    let records: Vec<Vec<Vec<f64>>> = centred
        .iter()
        .filter(|d| d[0].len() / block >= 32)
        .map(|d| {
            let len = d[0].len() / block;
            d.iter().zip(&scale).map(|(c, sc)| (0..len).map(|j| c[j * block..(j + 1) * block].iter().sum::<f64>() / (block as f64 * sc)).collect()).collect()
        })
        .collect();
    if records.is_empty() {
        return None;
    }
    Some((records, dt_s * block as f64))
}

/// The frequency of the largest spectral peak summed over channels.
fn dominant_frequency_hz(decay: &[Vec<f64>], n: usize, dt_s: f64) -> Option<f64> {
    use rustfft::num_complex::Complex as C;
    let len = n.next_power_of_two() * 2;
    let fft = rustfft::FftPlanner::<f64>::new().plan_fft_forward(len);
    let mut power = vec![0.0; len / 2];
    for c in decay {
        let mean = c[..n].iter().sum::<f64>() / n as f64;
        let scale = c[..n].iter().map(|v| (v - mean).abs()).fold(0.0, f64::max);
        if !(scale > 0.0) {
            continue;
        }
        let mut buf: Vec<C<f64>> = (0..len).map(|k| C::new(if k < n { (c[k] - mean) / scale } else { 0.0 }, 0.0)).collect();
        fft.process(&mut buf);
        for (p, b) in power.iter_mut().zip(&buf) {
            *p += b.norm_sqr();
        }
    }
    let k = (1..power.len()).max_by(|&a, &b| power[a].total_cmp(&power[b]))?;
    Some(k as f64 / (len as f64 * dt_s))
}

/// The stabilisation diagram read automatically: poles grouped within 3 %
/// in frequency, a group kept when present in at least half the fits.
pub(crate) fn cluster(mut candidates: Vec<Candidate>, fits: usize) -> Vec<Mode> {
    candidates.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
    let mut groups: Vec<Vec<Candidate>> = Vec::new();
    for c in candidates {
        match groups.last_mut() {
            Some(g) if c.frequency_hz <= g.last().map_or(0.0, |l| l.frequency_hz) * 1.03 => g.push(c),
            _ => groups.push(vec![c]),
        }
    }
    let mut modes: Vec<Mode> = groups
        .into_iter()
        .filter_map(|g| {
            // One pole per fit: the largest.
            let mut best: std::collections::BTreeMap<usize, Candidate> = std::collections::BTreeMap::new();
            for c in g {
                best.entry(c.fit).and_modify(|b| if c.participation > b.participation { *b = c }).or_insert(c);
            }
            let stability = best.len() as f64 / fits.max(1) as f64;
            if stability < 0.5 {
                return None;
            }
            let members: Vec<Candidate> = best.into_values().collect();
            let (f, f_sd) = median_and_spread(members.iter().map(|c| c.frequency_hz));
            let (z, z_sd) = median_and_spread(members.iter().map(|c| c.damping_ratio));
            let (p, _) = median_and_spread(members.iter().map(|c| c.participation));
            Some(Mode { frequency_hz: f, damping_ratio: z, frequency_sd_hz: f_sd, damping_ratio_sd: z_sd, stability, participation: p })
        })
        .collect();
    let top = modes.iter().map(|m| m.participation).fold(0.0, f64::max);
    for m in &mut modes {
        m.participation /= top;
    }
    modes
}

fn median_and_spread(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let mut v: Vec<f64> = values.collect();
    let med = median(&mut v);
    let mut dev: Vec<f64> = v.iter().map(|x| (x - med).abs()).collect();
    (med, 1.4826 * median(&mut dev))
}

pub(crate) fn sd(values: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = values.collect();
    if v.len() < 2 {
        return 0.0;
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

/// The Zimmerman–Weissenburger flutter margin of two modes (poles s₁, s₂
/// in rad/s, upper half plane). It is Routh's test function of the two-mode
/// characteristic quartic p(s) = s⁴ + A₃s³ + A₂s² + A₁s + A₀, normalised as
/// ZW did: F = (A₃A₂A₁ − A₁² − A₀A₃²)/A₃². F > 0 while both modes are
/// damped, and F = 0 where one reaches zero damping; for a two-mode
/// quasi-steady system F is quadratic in dynamic pressure.
pub fn zimmerman_weissenburger(s1: Complex<f64>, s2: Complex<f64>) -> f64 {
    let (a1, b1) = (-2.0 * s1.re, s1.norm_sqr());
    let (a2, b2) = (-2.0 * s2.re, s2.norm_sqr());
    let a3 = a1 + a2;
    let aa2 = b1 + b2 + a1 * a2;
    let aa1 = a1 * b2 + a2 * b1;
    let a0 = b1 * b2;
    (a3 * aa2 * aa1 - aa1 * aa1 - a0 * a3 * a3) / (a3 * a3)
}

/// One test point's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TestPoint {
    pub airspeed_m_s: f64,
    pub density_kg_m3: f64,
    pub start_s: f64,
    pub end_s: f64,
    /// How many free decays were analysed.
    pub decays: usize,
    /// Where the modes came from: "free decays", "response correlation"
    /// (output-only, the correlation module) or "both".
    pub method: &'static str,
    pub modes: Vec<Mode>,
}

/// A predicted flutter airspeed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Prediction {
    pub airspeed_m_s: f64,
    /// 5th to 95th percentile over the Monte Carlo draws (a draw that
    /// reaches no flutter in the search range counts as +∞; an upper end of
    /// +∞, null in JSON, means the data bound flutter from below only).
    pub interval_m_s: [f64; 2],
    /// "zimmerman-weissenburger" or "damping-trend".
    pub method: &'static str,
    /// Which tracked mode (damping trend), counted from the lowest frequency.
    pub mode: Option<usize>,
    /// The test points the fit used.
    pub points: usize,
    /// Share of the Monte Carlo draws that reached a root.
    pub confidence: f64,
}

/// The modes tracked across test points: at each point the (up to) two
/// modes with the largest participation, ordered by frequency. Returns, per
/// tracked mode, (airspeed, density, mode) for the points that have it.
pub fn track_modes(points: &[TestPoint]) -> Vec<Vec<(f64, f64, Mode)>> {
    let mut tracks: Vec<Vec<(f64, f64, Mode)>> = vec![Vec::new(), Vec::new()];
    for p in points {
        let mut top: Vec<Mode> = p.modes.clone();
        top.sort_by(|a, b| b.participation.total_cmp(&a.participation));
        top.truncate(2);
        top.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
        if top.len() == 2 {
            for (k, m) in top.into_iter().enumerate() {
                tracks[k].push((p.airspeed_m_s, p.density_kg_m3, m));
            }
        }
    }
    tracks
}

/// The prediction the data allow: ZW where two modes coalesce (their
/// frequencies closer at the fastest point than at the slowest) at three
/// or more points; otherwise the damping trend of the mode that reaches
/// zero first.
pub fn predict_flutter(points: &[TestPoint], seed: u64) -> Vec<Prediction> {
    let tracks = track_modes(points);
    if let Some(p) = zw_prediction(&tracks, seed) {
        // Where two modes coalesce, the flutter mode's damping is not
        // monotone in airspeed (it rises, then falls: a hump) and a
        // polynomial through it extrapolates a shape, not the physics; on
        // turbulence-only points it gave intervals that missed the truth
        // (docs/analysis.md). So ZW stands alone there.
        return vec![p];
    }
    tracks
        .iter()
        .enumerate()
        .filter_map(|(k, t)| damping_trend_prediction(t, k, seed))
        .min_by(|a, b| a.airspeed_m_s.total_cmp(&b.airspeed_m_s))
        .into_iter()
        .collect()
}

const DRAWS: usize = 2000;

/// Monte Carlo over draws of the estimates: `root(draw)` of each; returns
/// the 5–95 % interval, the share of draws with a root, and the nominal
/// root. A draw without a root in the search range is flutter beyond it:
/// it counts as +∞ in the percentiles, so an interval whose upper end is
/// +∞ says "no upper bound", not a narrow interval of the lucky draws.
/// Fewer than half the draws with a root: no prediction (the median is
/// beyond the range).
fn monte_carlo(nominal: Option<f64>, seed: u64, mut root: impl FnMut(&mut rand_chacha::ChaCha8Rng) -> Option<f64>) -> Option<([f64; 2], f64, f64)> {
    let nominal = nominal?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut roots: Vec<f64> = (0..DRAWS).map(|_| root(&mut rng).unwrap_or(f64::INFINITY)).collect();
    let reached = roots.iter().filter(|r| r.is_finite()).count();
    let confidence = reached as f64 / DRAWS as f64;
    if reached < DRAWS / 2 {
        return None;
    }
    roots.sort_by(f64::total_cmp);
    let pick = |q: f64| roots[((q * (DRAWS - 1) as f64).round() as usize).min(DRAWS - 1)];
    Some(([pick(0.05).min(nominal), pick(0.95).max(nominal)], confidence, nominal))
}

fn normal(mean: f64, sd: f64) -> Normal<f64> {
    Normal::new(mean, sd.max(1e-12)).unwrap_or_else(|_| Normal::new(mean, 1e-12).expect("positive sd"))
}

/// The smallest root above `from` (and below `limit`) of a polynomial given
/// by coefficients c₀ + c₁x + c₂x².
fn first_root_above(c: &[f64], from: f64, limit: f64) -> Option<f64> {
    let f = |x: f64| c.iter().enumerate().map(|(k, ck)| ck * x.powi(k as i32)).sum::<f64>();
    let steps = 400;
    let mut prev_x = from;
    let mut prev = f(from);
    for i in 1..=steps {
        let x = from + (limit - from) * i as f64 / steps as f64;
        let now = f(x);
        if prev.signum() != now.signum() {
            return Some(crate::integrate::dense::illinois(f, prev_x, x, prev, now));
        }
        prev_x = x;
        prev = now;
    }
    None
}

/// Weighted least-squares polynomial fit of degree `degree`.
fn polyfit(x: &[f64], y: &[f64], w: &[f64], degree: usize) -> Option<Vec<f64>> {
    let n = x.len();
    if n <= degree {
        return None;
    }
    let a = DMatrix::from_fn(n, degree + 1, |i, k| w[i] * x[i].powi(k as i32));
    let b = DVector::from_fn(n, |i, _| w[i] * y[i]);
    let c = bounded_svd(a)?.solve(&b, 1e-14).ok()?;
    Some(c.iter().copied().collect())
}

fn damping_trend_prediction(track: &[(f64, f64, Mode)], mode: usize, seed: u64) -> Option<Prediction> {
    if track.len() < 2 {
        return None;
    }
    let v: Vec<f64> = track.iter().map(|t| t.0).collect();
    let v_max = v.iter().copied().fold(f64::MIN, f64::max);
    let degree = if track.len() >= 4 { 2 } else { 1 };
    let sds: Vec<f64> = track.iter().map(|t| t.2.damping_ratio_sd.max(0.002)).collect();
    let w: Vec<f64> = sds.iter().map(|s| 1.0 / s).collect();
    let solve = |z: &[f64]| polyfit(&v, z, &w, degree).and_then(|c| first_root_above(&c, v_max, 2.0 * v_max));
    let zeta: Vec<f64> = track.iter().map(|t| t.2.damping_ratio).collect();
    let nominal = solve(&zeta);
    let dists: Vec<Normal<f64>> = zeta.iter().zip(&sds).map(|(&z, &s)| normal(z, s)).collect();
    let (interval, confidence, airspeed) = monte_carlo(nominal, seed ^ mode as u64, |rng| {
        let draw: Vec<f64> = dists.iter().map(|d| d.sample(rng)).collect();
        solve(&draw)
    })?;
    Some(Prediction { airspeed_m_s: airspeed, interval_m_s: interval, method: "damping-trend", mode: Some(mode), points: track.len(), confidence })
}

fn zw_prediction(tracks: &[Vec<(f64, f64, Mode)>], seed: u64) -> Option<Prediction> {
    let (low, high) = (&tracks[0], &tracks[1]);
    let n = low.len().min(high.len());
    if n < 3 {
        return None;
    }
    let gap = |i: usize| high[i].2.frequency_hz - low[i].2.frequency_hz;
    if gap(n - 1) >= gap(0) {
        return None; // no coalescence: ZW's margin says nothing here
    }
    let q: Vec<f64> = (0..n).map(|i| 0.5 * low[i].1 * low[i].0 * low[i].0).collect();
    let q_max = q.iter().copied().fold(f64::MIN, f64::max);
    let density = low[n - 1].1;
    let degree = 2;
    let nominal_modes: Vec<(Mode, Mode)> = (0..n).map(|i| (low[i].2, high[i].2)).collect();
    // Each point weighed by 1/σ of its margin, propagated from its modes'
    // uncertainties (a point whose dampings are poorly known, as a short
    // turbulence record gives, moves the fit less).
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x3b);
    let w: Vec<f64> = nominal_modes
        .iter()
        .map(|(a, b)| {
            let draws: Vec<f64> = (0..200).map(|_| zimmerman_weissenburger(jitter(a, &mut rng).pole(), jitter(b, &mut rng).pole())).collect();
            let spread = sd(draws.iter().copied());
            if spread > 0.0 { 1.0 / spread } else { 1.0 }
        })
        .collect();
    let top = w.iter().copied().fold(0.0, f64::max);
    let w: Vec<f64> = w.iter().map(|v| v / top).collect();
    let solve = |modes: &[(Mode, Mode)]| -> Option<f64> {
        let f: Vec<f64> = modes.iter().map(|(a, b)| zimmerman_weissenburger(a.pole(), b.pole())).collect();
        // Scale F to order one for the fit.
        let scale = f.iter().map(|v| v.abs()).fold(0.0, f64::max);
        if !(scale > 0.0) {
            return None;
        }
        let f: Vec<f64> = f.iter().map(|v| v / scale).collect();
        let c = polyfit(&q, &f, &w, degree)?;
        let qf = first_root_above(&c, q_max, 4.0 * q_max)?;
        Some((2.0 * qf / density).sqrt())
    };
    let nominal = solve(&nominal_modes);
    let (interval, confidence, airspeed) = monte_carlo(nominal, seed ^ 0x2a, |rng| {
        let draw: Vec<(Mode, Mode)> = nominal_modes.iter().map(|(a, b)| (jitter(a, rng), jitter(b, rng))).collect();
        solve(&draw)
    })?;
    Some(Prediction { airspeed_m_s: airspeed, interval_m_s: interval, method: "zimmerman-weissenburger", mode: None, points: n, confidence })
}

fn jitter(m: &Mode, rng: &mut rand_chacha::ChaCha8Rng) -> Mode {
    Mode {
        frequency_hz: normal(m.frequency_hz, m.frequency_sd_hz.max(1e-3 * m.frequency_hz)).sample(rng),
        damping_ratio: normal(m.damping_ratio, m.damping_ratio_sd.max(0.002)).sample(rng),
        ..*m
    }
}

/// The model's two structural modes at reduced velocity `v`, as
/// non-dimensional poles (rad per unit τ): traced from the wind-off modes
/// (the two least damped complex pairs at V ≈ 0) through V in small steps,
/// each step taking the nearest eigenvalue, so the inflow states' poles are
/// never mistaken for them.
pub fn model_structural_modes(params: &SectionParams, slope: f64, v: f64) -> Result<[Complex<f64>; 2]> {
    let start = 1e-3;
    let upper = |ev: Vec<Complex<f64>>| -> Vec<Complex<f64>> { ev.into_iter().filter(|z| z.im > 1e-9).collect() };
    let mut ev = upper(eigenvalues(params, start, slope)?);
    ev.sort_by(|a, b| (-a.re / a.norm()).total_cmp(&(-b.re / b.norm())));
    let mut modes = [ev[0], ev[1]];
    let steps = ((v - start).abs() / 0.01).ceil().max(1.0) as usize;
    for i in 1..=steps {
        let vi = start + (v - start) * i as f64 / steps as f64;
        let ev = upper(eigenvalues(params, vi, slope)?);
        for m in &mut modes {
            if let Some(next) = ev.iter().min_by(|a, b| (*a - *m).norm().total_cmp(&(*b - *m).norm())) {
                *m = *next;
            }
        }
    }
    modes.sort_by(|a, b| a.norm().total_cmp(&b.norm()));
    Ok(modes)
}

/// The model's two structural modes at an airspeed and density, in
/// physical terms: (natural frequency in Hz, damping ratio) each, the lower
/// frequency first. `slope` is the spring slope the section is linearised
/// with (a law's `linearisation_slope`).
pub fn model_modes(params: &SectionParams, slope: f64, scaling: &PhysicalScaling, airspeed_m_s: f64, density_kg_m3: f64) -> Result<[(f64, f64); 2]> {
    let p = SectionParams { mu: scaling.mass_ratio(params.mu, density_kg_m3), ..*params };
    let modes = model_structural_modes(&p, slope, scaling.reduced_velocity(airspeed_m_s))?;
    let omega = scaling.omega_theta_rad_s();
    Ok(modes.map(|s| (s.norm() * omega / (2.0 * std::f64::consts::PI), -s.re / s.norm())))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decay(modes: &[(f64, f64, f64)], dt: f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                modes
                    .iter()
                    .map(|&(f, z, a)| {
                        let w = 2.0 * std::f64::consts::PI * f;
                        a * (-z * w * t).exp() * (w * (1.0 - z * z).sqrt() * t).cos()
                    })
                    .sum()
            })
            .collect()
    }

    #[test]
    fn era_finds_two_modes_of_a_clean_decay() {
        let y = decay(&[(4.0, 0.05, 1.0), (11.0, 0.02, 0.5)], 1e-3, 3000);
        let modes = identify_modes(&[vec![y]], 1e-3, &ModalOptions::default());
        assert_eq!(era(&[vec![decay(&[(4.0, 0.05, 1.0)], 0.02, 200)]], 2, 20).map(|p| p.len()), Some(1));
        assert_eq!(modes.len(), 2, "{modes:?}");
        assert!((modes[0].frequency_hz - 4.0).abs() < 1e-3 && (modes[0].damping_ratio - 0.05).abs() < 1e-4, "{modes:?}");
        assert!((modes[1].frequency_hz - 11.0).abs() < 1e-3 && (modes[1].damping_ratio - 0.02).abs() < 1e-4, "{modes:?}");
    }

    #[test]
    fn zw_margin_is_zero_when_a_mode_has_no_damping_and_positive_when_both_decay() {
        let a = pole_of(4.0, 0.05);
        let b = pole_of(11.0, 0.02);
        assert!(zimmerman_weissenburger(a, b) > 0.0);
        let f0 = zimmerman_weissenburger(pole_of(4.0, 0.0), b);
        assert!(f0.abs() < 1e-9 * zimmerman_weissenburger(a, b).abs().max(1.0), "{f0}");
        assert!(zimmerman_weissenburger(pole_of(4.0, -0.01), b) < 0.0);
    }

    #[test]
    fn test_points_are_the_holds_not_the_ramps() {
        let dt = 0.01;
        let t: Vec<f64> = (0..3000).map(|k| k as f64 * dt).collect();
        // hold 40 for 10 s, ramp 5 m/s² to 60, hold 60 for 16 s.
        let u: Vec<f64> = t.iter().map(|&t| if t < 10.0 { 40.0 } else if t < 14.0 { 40.0 + 5.0 * (t - 10.0) } else { 60.0 }).collect();
        let spans = find_test_points(&t, &u, &ModalOptions::default());
        assert_eq!(spans.len(), 2, "{spans:?}");
        assert!(spans[0].start == 0 && (t[spans[0].end - 1] - 10.2).abs() < 0.3, "{spans:?}");
        assert!((t[spans[1].start] - 13.6).abs() < 0.3 && spans[1].end == 3000, "{spans:?}");
    }
}
