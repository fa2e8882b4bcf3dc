//! Modes from the response alone (output-only identification), for test
//! points flown in turbulence with no rap: the natural excitation technique
//! (NExT, James, Carne & Lauffer 1993) feeding the existing ERA.
//!
//! For a stable linear system driven by broadband random input, the
//! correlation function R_ij(k) = E[y_i(t+k)·y_j(t)] is, for k > 0, a sum of
//! the system's free decays: the same poles, other amplitudes. So the
//! correlations of the measured channels against each channel as reference
//! are handed to ERA as if they were decays after as many raps, and the
//! stabilisation diagram is read as for decays
//! ([`crate::analysis::modal::identify_modes`]).
//!
//! - **Preparation.** Each channel less its mean and scaled by its RMS,
//!   block-averaged to about 16 samples per period of the dominant frequency
//!   (the peak of the differenced response's averaged spectrum), then
//!   differenced. Differencing is an FIR filter: it keeps the poles and
//!   takes the quasi-static response to the gust's slow part (the Dryden
//!   filter's real poles, periods of seconds that 120 s cannot average) out
//!   of the correlations.
//! - **Correlations** by FFT, biased (divided by N), lags 2 … 8 periods of
//!   the dominant frequency. Lags 0 and 1 carry the sensor noise (white
//!   noise differenced), and past 8 periods a damped mode is below the
//!   estimate's own noise. The gust's colour (the Dryden filter) adds real
//!   poles only; ERA keeps complex pairs.
//! - **Uncertainty.** The record is split into segments of at least 40
//!   periods each (2 to 8), each identified alone. A mode is kept only when
//!   at least half the segments find it within 5 % in frequency (a mode of
//!   the structure is in every stretch; a noise pole is not). Its 1σ is the
//!   segments' scatter / √segments, scaled by Student's t for so few
//!   (t₀.₉₅,ₖ₋₁ / z₀.₉₅), and never below the scatter across model orders.
//!   It shrinks as 1/√(record length). Measured on an independent model
//!   (tests/interop/turbulence_test_points.py, 24 points of 120 s), the
//!   damping's error / σ had an RMS of 1.0.
//!
//! Hand-written because it is the product's own analysis, and because it is
//! a few lines over the FFT and the ERA already here.

use rustfft::num_complex::Complex as C;
use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::analysis::modal::{cluster, era_candidates, sd, ModalOptions, Mode};

/// Shortest segment, in periods of the dominant frequency.
const SEGMENT_PERIODS: f64 = 40.0;
/// Most segments (more add little to the uncertainty and cost fits).
const MAX_SEGMENTS: usize = 8;
/// Correlation lags used, in periods of the dominant frequency.
const LAG_PERIODS: f64 = 8.0;
/// First lag used: lags 0 and 1 hold the differenced sensor noise.
const FIRST_LAG: usize = 2;
/// Samples per period of the dominant frequency after block-averaging.
const SAMPLES_PER_PERIOD: f64 = 16.0;

/// The modes of one test point's random response (`channels`, uniformly
/// `dt_s` apart), with their uncertainties from the record's segments.
/// Empty when the record is too short (fewer than two segments of 40
/// periods) or nothing stable is found.
pub fn identify_modes_from_response(channels: &[&[f64]], dt_s: f64, options: &ModalOptions) -> Vec<Mode> {
    let n = channels.iter().map(|c| c.len()).min().unwrap_or(0);
    if channels.is_empty() || n < 256 || !(dt_s > 0.0) || channels.iter().any(|c| c[..n].iter().any(|v| !v.is_finite())) {
        return Vec::new();
    }
    let Some(f_hz) = dominant_frequency_hz(channels, n, dt_s) else { return Vec::new() };
    let periods = n as f64 * dt_s * f_hz;
    let segments = ((periods / SEGMENT_PERIODS).floor() as usize).min(MAX_SEGMENTS);
    if segments < 2 {
        return Vec::new();
    }
    let block = ((1.0 / (SAMPLES_PER_PERIOD * f_hz * dt_s)).floor() as usize).max(1);
    let dt = dt_s * block as f64;
    let lags = (LAG_PERIODS / (f_hz * dt)).round() as usize;
    let fit = |lo: usize, hi: usize| -> Vec<Mode> {
        let Some(records) = correlations(channels, lo, hi, block, lags) else { return Vec::new() };
        let refs: Vec<&Vec<Vec<f64>>> = records.iter().collect();
        let (candidates, fits) = era_candidates(&refs, dt, options);
        cluster(candidates, fits)
    };
    let mut modes = fit(0, n);
    let length = n / segments;
    let per_segment: Vec<Vec<Mode>> = (0..segments).map(|s| fit(s * length, (s + 1) * length)).collect();
    // Student's t for k segments, against the normal's 90 % two-sided point.
    let t_factor = |k: usize| StudentsT::new(0.0, 1.0, (k - 1) as f64).map_or(10.0, |t| t.inverse_cdf(0.95) / 1.644_853_6);
    modes.retain_mut(|mode| {
        let matched: Vec<Mode> = per_segment
            .iter()
            .filter_map(|ms| ms.iter().copied().filter(|m| (m.frequency_hz / mode.frequency_hz - 1.0).abs() < 0.05).min_by(|a, b| (a.frequency_hz - mode.frequency_hz).abs().total_cmp(&(b.frequency_hz - mode.frequency_hz).abs())))
            .collect();
        if matched.len() < 2 || 2 * matched.len() < segments {
            return false;
        }
        let k = matched.len();
        let scale = t_factor(k) / (k as f64).sqrt();
        mode.frequency_sd_hz = mode.frequency_sd_hz.max(scale * sd(matched.iter().map(|m| m.frequency_hz)));
        mode.damping_ratio_sd = mode.damping_ratio_sd.max(scale * sd(matched.iter().map(|m| m.damping_ratio)));
        mode.stability = mode.stability.min(k as f64 / segments as f64);
        true
    });
    // Two modes within 5 % are one mode split by the noise (a fit at a high
    // order places a second pole beside a real one): the more stable stays.
    modes.sort_by(|a, b| b.stability.total_cmp(&a.stability).then(b.participation.total_cmp(&a.participation)));
    let mut kept: Vec<Mode> = Vec::new();
    for m in modes {
        if kept.iter().all(|k| (m.frequency_hz / k.frequency_hz - 1.0).abs() >= 0.05) {
            kept.push(m);
        }
    }
    let mut modes = kept;
    modes.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
    let top = modes.iter().map(|m| m.participation).fold(0.0, f64::max);
    if top > 0.0 {
        for m in &mut modes {
            m.participation /= top;
        }
    }
    modes
}

/// The correlations of samples `lo..hi` of every channel, prepared (see the
/// module docs), against each channel as reference: one record per
/// reference, channels × lags `FIRST_LAG..lags`.
fn correlations(channels: &[&[f64]], lo: usize, hi: usize, block: usize, lags: usize) -> Option<Vec<Vec<Vec<f64>>>> {
    let blocks = (hi - lo) / block;
    if blocks < 4 * lags || lags <= FIRST_LAG + 16 {
        return None;
    }
    let prepared: Vec<Vec<f64>> = channels
        .iter()
        .map(|c| {
            let c = &c[lo..hi];
            let mean = c.iter().sum::<f64>() / c.len() as f64;
            let rms = (c.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / c.len() as f64).sqrt();
            let rms = if rms > 0.0 { rms } else { 1.0 };
            let averaged: Vec<f64> = (0..blocks).map(|j| c[j * block..(j + 1) * block].iter().map(|v| (v - mean) / rms).sum::<f64>() / block as f64).collect();
            averaged.windows(2).map(|w| w[1] - w[0]).collect()
        })
        .collect();
    let n = prepared[0].len();
    let len = (2 * n).next_power_of_two();
    let mut planner = rustfft::FftPlanner::<f64>::new();
    let forward = planner.plan_fft_forward(len);
    let inverse = planner.plan_fft_inverse(len);
    let spectra: Vec<Vec<C<f64>>> = prepared
        .iter()
        .map(|c| {
            let mut buf: Vec<C<f64>> = (0..len).map(|k| C::new(if k < n { c[k] } else { 0.0 }, 0.0)).collect();
            forward.process(&mut buf);
            buf
        })
        .collect();
    let norm = 1.0 / (n as f64 * len as f64);
    let records = spectra
        .iter()
        .map(|reference| {
            spectra
                .iter()
                .map(|channel| {
                    let mut buf: Vec<C<f64>> = channel.iter().zip(reference).map(|(a, b)| a * b.conj()).collect();
                    inverse.process(&mut buf);
                    buf[FIRST_LAG..lags].iter().map(|v| v.re * norm).collect()
                })
                .collect()
        })
        .collect();
    Some(records)
}

/// The frequency of the largest peak of the differenced channels' spectra
/// (each normalised, Hann-windowed segments of 2¹² samples averaged; Welch).
/// Differencing weights the spectrum by frequency, so the quasi-static
/// response does not win; the band's top quarter is left out, where the
/// differenced sensor noise lives.
fn dominant_frequency_hz(channels: &[&[f64]], n: usize, dt_s: f64) -> Option<f64> {
    let len = 4096usize.min((n - 1).next_power_of_two() / 2).max(64);
    let fft = rustfft::FftPlanner::<f64>::new().plan_fft_forward(len);
    let window: Vec<f64> = (0..len).map(|k| (std::f64::consts::PI * k as f64 / len as f64).sin().powi(2)).collect();
    let mut power = vec![0.0; len / 2];
    for c in channels {
        let d: Vec<f64> = c[..n].windows(2).map(|w| w[1] - w[0]).collect();
        let variance = d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64;
        if !(variance > 0.0) {
            continue;
        }
        let mut start = 0;
        while start + len <= d.len() {
            let mut buf: Vec<C<f64>> = (0..len).map(|k| C::new(d[start + k] * window[k], 0.0)).collect();
            fft.process(&mut buf);
            for (p, b) in power.iter_mut().zip(&buf) {
                *p += b.norm_sqr() / variance;
            }
            start += len / 2;
        }
    }
    let k = (1..3 * power.len() / 4).max_by(|&a, &b| power[a].total_cmp(&power[b]))?;
    (power[k] > 0.0).then(|| k as f64 / (len as f64 * dt_s))
}

/// A test point's modes from its free decays and from its random response,
/// combined: a mode both find is merged by inverse variance
/// ([`combine`]); one found by only one method
/// is kept as it is. Returns the modes and the method's name.
pub fn merge_methods(from_decays: Vec<Mode>, from_response: Vec<Mode>) -> (Vec<Mode>, &'static str) {
    match (from_decays.is_empty(), from_response.is_empty()) {
        (_, true) => (from_decays, "free decays"),
        (true, false) => (from_response, "response correlation"),
        (false, false) => {
            let mut out = Vec::new();
            let mut used = vec![false; from_response.len()];
            for d in &from_decays {
                let nearest = from_response
                    .iter()
                    .enumerate()
                    .filter(|(i, r)| !used[*i] && (r.frequency_hz / d.frequency_hz - 1.0).abs() < 0.05)
                    .min_by(|a, b| (a.1.frequency_hz - d.frequency_hz).abs().total_cmp(&(b.1.frequency_hz - d.frequency_hz).abs()));
                match nearest {
                    Some((i, r)) => {
                        used[i] = true;
                        out.push(combine(d, r));
                    }
                    None => out.push(*d),
                }
            }
            out.extend(from_response.iter().zip(&used).filter(|(_, u)| !**u).map(|(r, _)| *r));
            out.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
            (out, "both")
        }
    }
}

/// One mode's estimate from two methods, combined by inverse variance
/// (σ floors: 0.1 % of the frequency, 0.002 in damping, so that a scatter
/// of zero does not take all the weight).
pub fn combine(a: &Mode, b: &Mode) -> Mode {
    let weight = |x: f64, floor: f64| 1.0 / x.max(floor).powi(2);
    let merge = |xa: f64, sa: f64, xb: f64, sb: f64, floor: f64| {
        let (wa, wb) = (weight(sa, floor), weight(sb, floor));
        ((wa * xa + wb * xb) / (wa + wb), (1.0 / (wa + wb)).sqrt())
    };
    let floor_f = 1e-3 * a.frequency_hz;
    let (f, f_sd) = merge(a.frequency_hz, a.frequency_sd_hz, b.frequency_hz, b.frequency_sd_hz, floor_f);
    let (z, z_sd) = merge(a.damping_ratio, a.damping_ratio_sd, b.damping_ratio, b.damping_ratio_sd, 0.002);
    Mode { frequency_hz: f, damping_ratio: z, frequency_sd_hz: f_sd, damping_ratio_sd: z_sd, stability: a.stability.max(b.stability), participation: a.participation.max(b.participation) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// Two modes driven by white noise, exactly discretised per mode (each
    /// mode a second-order system; the channels mix them).
    fn random_response(modes: &[(f64, f64)], dt: f64, n: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut states = vec![[0.0f64; 2]; modes.len()];
        let mut out: Vec<Vec<f64>> = (0..2).map(|_| Vec::with_capacity(n)).collect();
        for _ in 0..n {
            let mut y = [0.0; 2];
            for (i, &(f, z)) in modes.iter().enumerate() {
                let wn = 2.0 * std::f64::consts::PI * f;
                // Semi-implicit Euler: its discrete pole has |z|² = 1 − 2ζω·dt,
                // so at ω·dt ≤ 0.07 it realises ζ to well within the tolerance.
                let e: f64 = StandardNormal.sample(&mut rng);
                let [x, v] = states[i];
                let v = v + dt * (-2.0 * z * wn * v - wn * wn * x) + dt.sqrt() * e;
                let x = x + dt * v;
                states[i] = [x, v];
                y[0] += x * if i == 0 { 1.0 } else { 0.6 };
                y[1] += x * if i == 0 { -0.4 } else { 1.0 };
            }
            out[0].push(y[0]);
            out[1].push(y[1]);
        }
        out
    }

    #[test]
    fn finds_two_modes_of_a_random_response_and_its_uncertainty_shrinks_with_length() {
        // Statistical claims, so over seeds: each mode found within 3 % in
        // frequency and 50 % in damping from 160 s (the tight figures of
        // issue 34 are checked on the independent flight model in
        // tests/analyze_turbulence.rs), and the damping's σ from 40 s larger
        // on average than from 160 s.
        let dt = 1e-3;
        let modes = [(4.0, 0.05), (11.0, 0.08)];
        let found = |y: &Vec<Vec<f64>>| identify_modes_from_response(&[&y[0], &y[1]], dt, &ModalOptions::default());
        let (mut short_sd, mut long_sd) = (0.0, 0.0);
        for seed in 1..=4 {
            let (a, b) = (found(&random_response(&modes, dt, 40_000, seed)), found(&random_response(&modes, dt, 160_000, seed)));
            for (f, z) in modes {
                let pick = |ms: &[Mode]| *ms.iter().min_by(|p, q| (p.frequency_hz - f).abs().total_cmp(&(q.frequency_hz - f).abs())).unwrap_or_else(|| panic!("seed {seed}: no mode near {f} Hz"));
                let (ma, mb) = (pick(&a), pick(&b));
                assert!((mb.frequency_hz / f - 1.0).abs() < 0.03, "seed {seed}: {mb:?}");
                assert!((mb.damping_ratio - z).abs() < 0.5 * z, "seed {seed}: {mb:?}");
                short_sd += ma.damping_ratio_sd;
                long_sd += mb.damping_ratio_sd;
            }
        }
        assert!(long_sd < short_sd, "σ did not shrink with 4× the record: {short_sd:.4} then {long_sd:.4} (summed)");
    }

    #[test]
    fn white_noise_alone_has_no_stable_mode() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let y: Vec<Vec<f64>> = (0..2).map(|_| (0..60_000).map(|_| StandardNormal.sample(&mut rng)).collect()).collect();
        let modes = identify_modes_from_response(&[&y[0], &y[1]], 1e-3, &ModalOptions::default());
        assert!(modes.iter().all(|m| m.damping_ratio > 0.2 || m.stability < 0.75), "{modes:?}");
    }

    #[test]
    fn a_short_record_or_a_bad_sample_gives_nothing() {
        let y = random_response(&[(4.0, 0.05)], 1e-3, 5_000, 1);
        assert!(identify_modes_from_response(&[&y[0]], 1e-3, &ModalOptions::default()).is_empty());
        let mut y = random_response(&[(4.0, 0.05)], 1e-3, 60_000, 1);
        y[0][100] = f64::NAN;
        assert!(identify_modes_from_response(&[&y[0]], 1e-3, &ModalOptions::default()).is_empty());
    }

    #[test]
    fn a_point_with_decays_and_random_response_uses_both() {
        let m = |f: f64, z: f64, sd: f64| Mode { frequency_hz: f, damping_ratio: z, frequency_sd_hz: 0.01, damping_ratio_sd: sd, stability: 1.0, participation: 1.0 };
        let (modes, method) = merge_methods(vec![m(4.0, 0.05, 0.004)], vec![m(4.05, 0.07, 0.004), m(11.0, 0.1, 0.01)]);
        assert_eq!(method, "both");
        assert_eq!(modes.len(), 2, "{modes:?}");
        assert!((modes[0].damping_ratio - 0.06).abs() < 1e-9 && modes[0].damping_ratio_sd < 0.004, "equal σ: the mean, a smaller σ: {modes:?}");
        assert_eq!(modes[1].frequency_hz, 11.0, "a mode only the response found is kept");
        assert_eq!(merge_methods(vec![m(4.0, 0.05, 0.004)], vec![]).1, "free decays");
        assert_eq!(merge_methods(vec![], vec![m(4.0, 0.05, 0.004)]).1, "response correlation");
    }

    #[test]
    fn combining_weighs_by_inverse_variance() {
        let a = Mode { frequency_hz: 4.0, damping_ratio: 0.05, frequency_sd_hz: 0.01, damping_ratio_sd: 0.004, stability: 1.0, participation: 1.0 };
        let b = Mode { frequency_hz: 4.1, damping_ratio: 0.07, frequency_sd_hz: 0.04, damping_ratio_sd: 0.016, ..a };
        let c = combine(&a, &b);
        assert!(c.frequency_hz > 4.0 && c.frequency_hz < 4.01, "{c:?}");
        assert!(c.damping_ratio > 0.05 && c.damping_ratio < 0.052, "{c:?}");
        assert!(c.damping_ratio_sd < a.damping_ratio_sd);
    }
}
