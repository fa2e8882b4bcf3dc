//! A data-based flutter prediction: the damping trend of the decays the
//! detector measured, across the airspeeds flown, extrapolated to zero
//! damping. This is the flight-test engineer's classic "damping versus
//! airspeed" plot done online; it needs nothing of the model.
//!
//! Pure and allocation-free (a fixed table of airspeed bins). Why
//! hand-written: it is a few sums over a fixed table, fed one detector cycle
//! at a time.

use super::{FlutterState, Status};

/// Airspeed bins kept (the least recently fed one is replaced).
const BINS: usize = 16;
/// Points per bin after which its mean becomes a running mean.
const BIN_MEMORY: f64 = 8.0;

#[derive(Debug, Clone, Copy, Default)]
struct Bin {
    airspeed_m_s: f64,
    damping_ratio: f64,
    points: f64,
    fed: u64,
}

/// The damping trend of one surface.
#[derive(Debug, Clone)]
pub struct DampingTrend {
    bins: [Bin; BINS],
    /// Half the width of an airspeed bin.
    half_width_m_s: f64,
    last_cycle: u64,
    feeds: u64,
    /// The prediction, refitted when a point comes in (not on every step).
    predicted_m_s: f64,
}

impl Default for DampingTrend {
    fn default() -> Self {
        Self::new(1.0)
    }
}

impl DampingTrend {
    /// Bins `bin_width_m_s` wide.
    pub fn new(bin_width_m_s: f64) -> Self {
        Self { bins: [Bin::default(); BINS], half_width_m_s: 0.5 * bin_width_m_s, last_cycle: 0, feeds: 0, predicted_m_s: f64::NAN }
    }

    /// Takes the status after a sample at `airspeed_m_s`: once per closed
    /// cycle, a measured decay (STABLE with a finite positive damping ratio
    /// and an amplitude above the floor) adds a point to its airspeed's bin.
    pub fn observe(&mut self, airspeed_m_s: f64, status: &Status) {
        if status.cycles == self.last_cycle {
            return;
        }
        self.last_cycle = status.cycles;
        let zeta = status.damping_ratio;
        if status.state != FlutterState::Stable || !(zeta.is_finite() && zeta > 0.0 && zeta < 1.0) || status.amplitude_rad <= 0.0 || !airspeed_m_s.is_finite() {
            return;
        }
        self.feeds += 1;
        let slot = match self.bins.iter().position(|b| b.points > 0.0 && (b.airspeed_m_s - airspeed_m_s).abs() <= self.half_width_m_s) {
            Some(i) => i,
            None => {
                // A new airspeed: an empty bin, else the least recently fed.
                let i = (0..BINS).min_by_key(|&i| if self.bins[i].points == 0.0 { 0 } else { self.bins[i].fed }).unwrap_or(0);
                self.bins[i] = Bin::default();
                i
            }
        };
        let bin = &mut self.bins[slot];
        let weight = 1.0 / (bin.points + 1.0).min(BIN_MEMORY);
        bin.airspeed_m_s += weight * (airspeed_m_s - bin.airspeed_m_s);
        bin.damping_ratio += weight * (zeta - bin.damping_ratio);
        bin.points += 1.0;
        bin.fed = self.feeds;
        self.predicted_m_s = self.fit();
    }

    /// The airspeed at which the least-squares line of damping ratio
    /// against airspeed reaches zero: NaN until two bins at least 2 m/s
    /// apart say the damping falls with airspeed.
    pub fn predicted_flutter_airspeed_m_s(&self) -> f64 {
        self.predicted_m_s
    }

    fn fit(&self) -> f64 {
        let used = self.bins.iter().filter(|b| b.points > 0.0);
        let (mut n, mut sv, mut sz, mut svv, mut svz, mut lo, mut hi) = (0.0, 0.0, 0.0, 0.0, 0.0, f64::INFINITY, f64::NEG_INFINITY);
        for b in used {
            n += 1.0;
            sv += b.airspeed_m_s;
            sz += b.damping_ratio;
            svv += b.airspeed_m_s * b.airspeed_m_s;
            svz += b.airspeed_m_s * b.damping_ratio;
            lo = lo.min(b.airspeed_m_s);
            hi = hi.max(b.airspeed_m_s);
        }
        let denominator = n * svv - sv * sv;
        if n < 2.0 || hi - lo < 2.0 || denominator <= 0.0 {
            return f64::NAN;
        }
        let slope = (n * svz - sv * sz) / denominator;
        let intercept = (sz - slope * sv) / n;
        if slope < 0.0 {
            -intercept / slope
        } else {
            f64::NAN
        }
    }
}
