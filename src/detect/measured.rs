//! The detector on a measured signal (`freeplay watch`): samples arrive
//! with a stamp each (the message header's, else the arrival time), at a
//! rate nobody promised, with gaps, rate changes, repeats and NaNs. This
//! keeps the time base and counts what it had to refuse, then hands each
//! good sample to the same [`Detector`] the simulated surfaces use.
//! Allocation-free; knows nothing of DDS or clocks.

use serde::Serialize;

use super::{Detector, DetectorConfig, Status};

/// What was counted on a measured signal.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct SignalCounters {
    /// Samples handed to the detector.
    pub samples: u64,
    /// Values that were NaN or infinite (refused).
    pub not_finite: u64,
    /// Stamps not after the previous one (refused).
    pub out_of_order: u64,
    /// Intervals longer than 5× the running mean interval.
    pub gaps: u64,
    /// Times the interval settled at a new value (by more than 30 %).
    pub rate_changes: u64,
}

/// A measured signal's time base and detector.
#[derive(Debug, Clone)]
pub struct MeasuredSignal {
    detector: Detector,
    scale: f64,
    first_ns: Option<i64>,
    last_ns: i64,
    /// Running mean interval, seconds (exponential, 1/32).
    mean_dt_s: f64,
    /// Consecutive intervals off the mean by more than 30 %.
    off_rate: u32,
    counters: SignalCounters,
}

impl MeasuredSignal {
    /// `scale` multiplies each value before the detector (whose thresholds
    /// are in `config`'s units).
    pub fn new(config: DetectorConfig, scale: f64) -> Self {
        Self { detector: Detector::new(config), scale, first_ns: None, last_ns: 0, mean_dt_s: f64::NAN, off_rate: 0, counters: SignalCounters::default() }
    }

    /// One sample. Returns the detector's status if the sample was taken.
    pub fn push(&mut self, stamp_ns: i64, value: f64) -> Option<&Status> {
        if !value.is_finite() {
            self.counters.not_finite += 1;
            return None;
        }
        let first = *self.first_ns.get_or_insert(stamp_ns);
        if self.counters.samples > 0 {
            if stamp_ns <= self.last_ns {
                self.counters.out_of_order += 1;
                return None;
            }
            let dt = (stamp_ns - self.last_ns) as f64 * 1e-9;
            if self.mean_dt_s.is_nan() {
                self.mean_dt_s = dt;
            } else if dt > 5.0 * self.mean_dt_s {
                self.counters.gaps += 1; // a gap does not move the mean
            } else {
                if (dt / self.mean_dt_s - 1.0).abs() > 0.3 {
                    self.off_rate += 1;
                    if self.off_rate >= 16 {
                        self.counters.rate_changes += 1;
                        self.mean_dt_s = dt;
                        self.off_rate = 0;
                    }
                } else {
                    self.off_rate = 0;
                }
                self.mean_dt_s += (dt - self.mean_dt_s) / 32.0;
            }
        }
        self.last_ns = stamp_ns;
        self.counters.samples += 1;
        let t = (stamp_ns - first) as f64 * 1e-9;
        Some(self.detector.update(t, value * self.scale))
    }

    /// The signal is the response to random forcing (see
    /// [`Detector::set_randomly_forced`]).
    pub fn set_randomly_forced(&mut self, on: bool) {
        self.detector.set_randomly_forced(on);
    }

    pub fn counters(&self) -> SignalCounters {
        self.counters
    }

    /// The running sample rate, Hz (NaN before two samples).
    pub fn rate_hz(&self) -> f64 {
        1.0 / self.mean_dt_s
    }

    pub fn status(&self) -> &Status {
        self.detector.status()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn nan_repeats_gaps_and_rate_changes_are_counted_never_fed() {
        let mut s = MeasuredSignal::new(DetectorConfig::default(), 1.0);
        let ms = 1_000_000;
        for k in 0..100 {
            assert!(s.push(k * ms, 0.01 * (k as f64 * 0.1).sin()).is_some());
        }
        assert!(s.push(100 * ms, f64::NAN).is_none());
        assert!(s.push(99 * ms, 0.0).is_none(), "a stamp before the last is refused");
        assert!(s.push(150 * ms, 0.0).is_some()); // a 51 ms gap
        for k in 0..100 {
            s.push(150 * ms + (k + 1) * 2 * ms, 0.0); // now 500 Hz
        }
        let c = s.counters();
        assert_eq!((c.not_finite, c.out_of_order, c.gaps, c.rate_changes), (1, 1, 1, 1), "{c:?}");
        assert_eq!(c.samples, 201);
        assert!((s.rate_hz() - 500.0).abs() < 10.0, "{}", s.rate_hz());
    }

    /// The signal of tests/interop/signal_peer.py: noise, three decaying
    /// raps, then a sustained oscillation; at several rates and dampings.
    fn synthetic(rate_hz: f64, f_hz: f64, zeta: f64, noise: f64, amplitude: f64) -> Vec<(i64, f64)> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let gauss = rand_distr::Normal::new(0.0, noise).unwrap();
        let w = 2.0 * std::f64::consts::PI * f_hz;
        let wd = w * (1.0 - zeta * zeta).sqrt();
        let (raps, sustained, end) = ([1.0, 3.5, 6.0], 10.0, 14.0);
        (0..((end * rate_hz) as i64))
            .map(|k| {
                let t = k as f64 / rate_hz;
                let mut x = rand_distr::Distribution::sample(&gauss, &mut rng);
                for r in raps {
                    if t >= r {
                        x += amplitude * (-zeta * w * (t - r)).exp() * (wd * (t - r)).sin();
                    }
                }
                if t >= sustained {
                    x += amplitude * (w * (t - sustained)).sin();
                }
                ((t * 1e9) as i64, x)
            })
            .collect()
    }

    #[test]
    fn decaying_raps_never_flag_and_a_sustained_oscillation_flags_within_five_cycles() {
        for (rate, f, zeta) in [(200.0, 5.0, 0.05), (1000.0, 5.0, 0.05), (500.0, 8.0, 0.03), (200.0, 3.0, 0.08)] {
            let mut s = MeasuredSignal::new(DetectorConfig::default(), 1.0);
            let mut first = None;
            let mut last = None;
            for (ns, x) in synthetic(rate, f, zeta, 5e-5, 0.02) {
                let st = *s.push(ns, x).unwrap();
                if last != Some(st.state) {
                    eprintln!("{rate} Hz {f} Hz ζ {zeta}: {:.3} s {}", ns as f64 * 1e-9, st.state.name());
                    last = Some(st.state);
                }
                if st.flag && first.is_none() {
                    first = Some(ns as f64 * 1e-9);
                }
            }
            let first = first.expect("the oscillation is flagged");
            assert!(first >= 10.0, "{rate} Hz, {f} Hz, ζ {zeta}: flag at {first:.2} s, during the decays");
            assert!((first - 10.0) * f <= 5.0, "{rate} Hz, {f} Hz, ζ {zeta}: flag {:.2} cycles after the oscillation began", (first - 10.0) * f);
            assert!(s.status().flag);
        }
    }
}
