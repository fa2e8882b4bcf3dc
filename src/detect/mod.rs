//! The online LCO/flutter detector: pure, O(1) per sample, no allocation.
//!
//! Why hand-written: this is the product's own logic. It takes the thesis'
//! offline method (extrema and their repetition) and does it sample by
//! sample:
//!
//! 1. **Cycles.** A Schmitt trigger around the centre of the last cycle
//!    ((max + min)/2) starts a new cycle at each upward crossing of
//!    centre + `hysteresis_rad`. A centre the motion has not crossed for two
//!    cycle-lengths (a moved mean), or, before the first cycle, one the
//!    motion has turned back from at a top and at a bottom without crossing
//!    (the release pitch), is replaced by the middle of the range seen. Sensor noise smaller than that makes no
//!    cycle. The detector measures the noise in the signal itself
//!    ([`NoiseEstimate`]) and raises the hysteresis and the noise floor to
//!    `noise_hysteresis_sigmas` and `noise_floor_sigmas` times its σ when
//!    that is more than configured: a noisier sensor needs no retuning. A static offset (rest at a non-zero pitch) is only a centre, and
//!    secondary wiggles within a cycle only move its max and min.
//! 2. **Estimates.** Each closed cycle gives its max, min and period, kept in
//!    a fixed ring. Amplitude is (max − min)/2 of the last cycle, and
//!    frequency comes from the mean of the last periods. Growth rate σ is the
//!    least-squares slope of ln(amplitude) against time over up to 8 cycles.
//!    The damping ratio is ζ = −σ/√(σ² + ω²).
//! 3. **Candidate.** Below `noise_floor_rad` the candidate is STABLE. While
//!    the flag is down, a measurable decay is STABLE too (the response to a
//!    release, a rap or a step dying out, however periodic or irregular its
//!    cycles look): the least-squares slope of ln(amplitude) over the last
//!    `decay_window_cycles` below −`decay_min_per_cycle` and `decay_sigmas`
//!    standard errors, with the newest cycles still falling and not settling
//!    onto an orbit (Aitken's Δ² extrapolation of the amplitudes). An LCO's
//!    steadiness tolerance is widened by the amplitude's measured jitter,
//!    never by a fixed share of the hysteresis. A raised flag is not dropped
//!    by a decay, nor by a pause in the crossings while the motion spans the
//!    noise band; a quiet timeout otherwise forgets the cycles. With
//!    maxima and minima that repeat every n cycles (n ≤ `max_period`) over
//!    two repetitions (within `periodicity_tolerance` of the amplitude; twice
//!    that for n = 1, since extrema within ±1 % of an orbit differ by up to
//!    2 % and no period-n orbit is tested there), and an amplitude that has
//!    drifted by less than 0.25 % a cycle (0.5 % while still growing into
//!    the orbit) between cycles of the same phase at least
//!    `steady_lever_cycles` apart, it is LCO(n).
//!    Decaying monotonically over 3 cycles is STABLE; growing monotonically
//!    over `divergent_cycles` cycles, or any |θ| past `amplitude_limit_rad`,
//!    is DIVERGENT. Anything else, once `irregular_cycles` cycles are in, is
//!    IRREGULAR, unless the trend over the last (up to 8) cycles is decaying
//!    by over 4× the growth tolerance a cycle (an irregular transient dying
//!    out): then the verdict stands as it was.
//! 4. **Hysteresis.** A new state is taken only after the same candidate has
//!    held for `confirm_cycles` cycles; an LCO large enough for sharp
//!    evidence, growing out of STABLE, after `lco_confirm_cycles`; anything
//!    leaving IRREGULAR after twice `confirm_cycles`. With no crossing for `quiet_periods`
//!    periods (or `quiet_time`), the oscillation has stopped: STABLE, and the
//!    centre moves to the current pitch.
//!
//! 5. **Accel runs and random forcing.** A period-1 orbit growing slowly
//!    and smoothly (an accel run's LCO tracking the airspeed) is an LCO
//!    (`growing_steadily`). Under known random forcing
//!    ([`Detector::set_randomly_forced`]) the verdict rests on the damping
//!    identified from the response ([`identify`]) and on a ring-shaped
//!    envelope.
//!
//! Limitation: a period-n orbit whose small loops do not cross the cycle
//! centre is one detector cycle per orbit, so it reads as period 1 at the
//! orbit's frequency (the offline classifier counts the loops).
//!
//! Time is whatever unit the caller feeds (seconds in the node, τ offline);
//! frequency and growth rate come out per that unit.

use serde::{Deserialize, Serialize};

pub mod identify;
pub mod measured;
use identify::DampingIdentifier;

/// A new cycle this many times the last one's amplitude starts new evidence.
const JUMP_RATIO: f64 = 5.0;
pub mod trend;
pub use trend::DampingTrend;

/// What the detector says about the response.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
#[repr(u8)]
pub enum FlutterState {
    /// At rest (at any pitch) or decaying.
    #[default]
    Stable = 0,
    /// Bounded periodic oscillation.
    Lco = 1,
    /// Bounded, not periodic: quasi-periodic or chaotic.
    Irregular = 2,
    /// Growing without bound, or past the amplitude limit.
    Divergent = 3,
}

impl FlutterState {
    /// The wire name (FlutterStatus constants).
    pub fn name(self) -> &'static str {
        match self {
            FlutterState::Stable => "STABLE",
            FlutterState::Lco => "LCO",
            FlutterState::Irregular => "IRREGULAR",
            FlutterState::Divergent => "DIVERGENT",
        }
    }
    /// The state of a wire value (`FlutterStatus.state`).
    pub fn from_u8(value: u8) -> Option<Self> {
        [FlutterState::Stable, FlutterState::Lco, FlutterState::Irregular, FlutterState::Divergent].get(value as usize).copied()
    }
    /// The flag: raised for LCO, IRREGULAR and DIVERGENT.
    pub fn flag(self) -> bool {
        self != FlutterState::Stable
    }
}

/// Thresholds, with the documented defaults (pitch in radians).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    /// Drop below a running extremum that confirms it (5× a 1e-4 rad sensor noise).
    pub hysteresis_rad: f64,
    /// Half peak-to-peak below which the section counts as at rest (0.057°).
    pub noise_floor_rad: f64,
    /// |x| beyond this is DIVERGENT at once (≈ 29°).
    pub amplitude_limit_rad: f64,
    /// Repetition tolerance of the extrema, relative to the amplitude.
    pub periodicity_tolerance: f64,
    /// |growth per cycle| (ln of the amplitude ratio) below which the
    /// amplitude counts as steady.
    pub growth_tolerance_per_cycle: f64,
    /// Longest period n tested for an LCO.
    pub max_period: u32,
    /// Cycles a new state must hold before it is taken.
    pub confirm_cycles: u32,
    /// The same for an LCO whose amplitude is large enough that the
    /// repetition tolerance is not widened by the hysteresis (amplitude ×
    /// `periodicity_tolerance` ≥ `hysteresis_rad`/2, 1.4° by default). Its
    /// evidence already spans three cycles or more (maxima and minima
    /// repeating over two periods, the amplitude held over the lever arm), so
    /// one evaluation suffices, when it grows out of STABLE. Smaller orbits
    /// and leaving LCO take `confirm_cycles`; leaving IRREGULAR takes twice
    /// that (chaos passes for periodic, decaying or growing now and then).
    pub lco_confirm_cycles: u32,
    /// Cycles of monotone growth before DIVERGENT (below the amplitude limit).
    pub divergent_cycles: u32,
    /// Cycles of a bounded oscillation that is neither periodic, decaying
    /// nor growing before it can be called IRREGULAR. Periods 3 and up take
    /// longer than this to confirm, so such an LCO is flagged as IRREGULAR
    /// first and named once its period repeats.
    pub irregular_cycles: u32,
    /// Shortest lever arm, in cycles, over which an LCO's amplitude must
    /// have held (for period n, the first multiple of n at least this
    /// long). The tolerance scales with it, as `periodicity_tolerance` per 4
    /// cycles (capped at `periodicity_tolerance`), so the drift rate that
    /// separates an LCO from a slow decay (0.25 % a cycle by default) does
    /// not depend on it; a shorter arm decides sooner after the orbit settles.
    /// Leaving IRREGULAR, the arm is 4 cycles at least (chaos passes for
    /// periodic over a short arm now and then).
    pub steady_lever_cycles: u32,
    /// Periods without an extremum after which the oscillation has stopped.
    pub quiet_periods: f64,
    /// The same as an absolute time (whichever is longer), in the caller's unit.
    pub quiet_time: f64,
    /// Samples without a completed cycle after which the oscillation counts as
    /// stopped even before any period is known (2 s at 1 kHz). Also re-centres
    /// the trigger, e.g. when the motion settles away from its starting pitch.
    pub quiet_samples: u32,
    /// Cycles over which the decay of a response is measured: the
    /// least-squares slope of ln(amplitude) per cycle and its standard error.
    pub decay_window_cycles: u32,
    /// A decay at least this fast per cycle (ln of the amplitude ratio),
    /// and `decay_sigmas` standard errors below zero, is measurable: the
    /// response to a rap, a step or a release dying out. While the flag is
    /// down such a decay holds it down, however periodic or irregular the
    /// cycles look meanwhile.
    pub decay_min_per_cycle: f64,
    pub decay_sigmas: f64,
    /// The steady-amplitude tolerance of an LCO is widened to this many
    /// times the amplitude's rms jitter about its trend.
    pub jitter_sigmas: f64,
    /// A period-1 LCO's amplitude trend over its newest 4 cycles must be
    /// flat within this much per cycle at `decay_sigmas` standard errors.
    pub steady_bound_per_cycle: f64,
    /// Cycles an IRREGULAR candidate must hold out of STABLE while its
    /// envelope is lower than 3 to 8 cycles before (otherwise
    /// `confirm_cycles`).
    pub irregular_confirm_cycles: u32,
    /// The hysteresis is at least this many times the sensor noise the
    /// detector measures in the signal (its σ, from the third differences
    /// of the samples: see [`NoiseEstimate`]); 0 keeps `hysteresis_rad`
    /// fixed. The defaults were sized for 1e-4 rad (`hysteresis_rad` 5σ,
    /// `noise_floor_rad` 10σ); a noisier sensor raises both, so noise makes
    /// no cycles and no flag.
    pub noise_hysteresis_sigmas: f64,
    /// The same for the noise floor.
    pub noise_floor_sigmas: f64,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            hysteresis_rad: 5e-4,
            noise_floor_rad: 1e-3,
            amplitude_limit_rad: 0.5,
            periodicity_tolerance: 0.01,
            growth_tolerance_per_cycle: 0.005,
            max_period: 8,
            confirm_cycles: 2,
            lco_confirm_cycles: 1,
            divergent_cycles: 6,
            irregular_cycles: 6,
            steady_lever_cycles: 2,
            quiet_periods: 3.0,
            quiet_time: 0.0,
            quiet_samples: 2000,
            decay_window_cycles: 6,
            decay_min_per_cycle: 0.0025,
            decay_sigmas: 2.0,
            jitter_sigmas: 3.0,
            steady_bound_per_cycle: 0.03,
            irregular_confirm_cycles: 8,
            noise_hysteresis_sigmas: 5.0,
            noise_floor_sigmas: 10.0,
        }
    }
}

/// One detector threshold, for run-time changes by name (the node's
/// parameters, `crate::step::Tunables`).
pub struct DetectorField {
    pub name: &'static str,
    /// An integer count (u32); otherwise a float64.
    pub integer: bool,
    pub get: fn(&DetectorConfig) -> f64,
    pub set: fn(&mut DetectorConfig, f64),
}

macro_rules! detector_fields {
    (@integer Integer) => { true };
    (@integer Double) => { false };
    ($($field:ident: $kind:ident),* $(,)?) => {
        [$(DetectorField {
            name: concat!("detector.", stringify!($field)),
            integer: detector_fields!(@integer $kind),
            get: |c| c.$field as f64,
            set: |c, v| c.$field = v as _,
        }),*]
    };
}

/// Every field of [`DetectorConfig`], in its order.
pub static DETECTOR_FIELDS: [DetectorField; 22] = detector_fields!(
    hysteresis_rad: Double,
    noise_floor_rad: Double,
    amplitude_limit_rad: Double,
    periodicity_tolerance: Double,
    growth_tolerance_per_cycle: Double,
    max_period: Integer,
    confirm_cycles: Integer,
    lco_confirm_cycles: Integer,
    divergent_cycles: Integer,
    irregular_cycles: Integer,
    steady_lever_cycles: Integer,
    quiet_periods: Double,
    quiet_time: Double,
    quiet_samples: Integer,
    decay_window_cycles: Integer,
    decay_min_per_cycle: Double,
    decay_sigmas: Double,
    jitter_sigmas: Double,
    steady_bound_per_cycle: Double,
    irregular_confirm_cycles: Integer,
    noise_hysteresis_sigmas: Double,
    noise_floor_sigmas: Double,
);

impl DetectorConfig {
    /// What a configuration file or a parameter set may not hold: each
    /// threshold finite and of its sign, counts at least 1 where a count
    /// of 0 would disable a test, `max_period` within the ring.
    pub fn validate(&self) -> Result<(), crate::error::Error> {
        let invalid = |name: &'static str, value: f64, reason: &'static str| Err(crate::error::Error::InvalidParameter { name, value, reason });
        // The first entry of `list` that fails `ok`, refused with `reason`.
        let check = |list: &[(&'static str, f64)], ok: &dyn Fn(f64) -> bool, reason| match list.iter().find(|(_, v)| !ok(*v)) {
            Some(&(name, value)) => invalid(name, value, reason),
            None => Ok(()),
        };
        check(
            &[
                ("detector.hysteresis_rad", self.hysteresis_rad),
                ("detector.noise_floor_rad", self.noise_floor_rad),
                ("detector.amplitude_limit_rad", self.amplitude_limit_rad),
                ("detector.periodicity_tolerance", self.periodicity_tolerance),
                ("detector.growth_tolerance_per_cycle", self.growth_tolerance_per_cycle),
                ("detector.decay_min_per_cycle", self.decay_min_per_cycle),
                ("detector.steady_bound_per_cycle", self.steady_bound_per_cycle),
            ],
            &|v| v.is_finite() && v > 0.0,
            "must be finite and > 0",
        )?;
        check(
            &[
                ("detector.quiet_periods", self.quiet_periods),
                ("detector.quiet_time", self.quiet_time),
                ("detector.decay_sigmas", self.decay_sigmas),
                ("detector.jitter_sigmas", self.jitter_sigmas),
                ("detector.noise_hysteresis_sigmas", self.noise_hysteresis_sigmas),
                ("detector.noise_floor_sigmas", self.noise_floor_sigmas),
            ],
            &|v| v.is_finite() && v >= 0.0,
            "must be finite and >= 0",
        )?;
        if self.noise_floor_rad >= self.amplitude_limit_rad {
            return invalid("detector.noise_floor_rad", self.noise_floor_rad, "must be below amplitude_limit_rad");
        }
        if self.periodicity_tolerance >= 0.5 {
            return invalid("detector.periodicity_tolerance", self.periodicity_tolerance, "must be below 0.5 (a share of the amplitude)");
        }
        check(&[("detector.max_period", self.max_period as f64)], &|v| (1.0..=(RING / 3) as f64).contains(&v), "must be from 1 to 10 (three repetitions fit the ring)")?;
        check(
            &[
                ("detector.confirm_cycles", self.confirm_cycles as f64),
                ("detector.lco_confirm_cycles", self.lco_confirm_cycles as f64),
                ("detector.divergent_cycles", self.divergent_cycles as f64),
                ("detector.irregular_cycles", self.irregular_cycles as f64),
                ("detector.steady_lever_cycles", self.steady_lever_cycles as f64),
                ("detector.decay_window_cycles", self.decay_window_cycles as f64),
                ("detector.irregular_confirm_cycles", self.irregular_confirm_cycles as f64),
            ],
            &|v| (1.0..=RING as f64).contains(&v),
            "must be from 1 to 32 cycles",
        )?;
        if self.quiet_samples == 0 {
            return invalid("detector.quiet_samples", 0.0, "must be at least 1");
        }
        Ok(())
    }
}

/// The sensor noise in a signal, measured as it arrives: the mean absolute
/// third difference of the samples, averaged over about 1000 samples.
///
/// Why third differences: they remove the oscillation itself (a sinusoid of
/// amplitude A sampled every Δt leaves A(ωΔt)³, 5e-6 A for 1.2 Hz at
/// 200 Hz), while white noise of σ leaves σ√20. The mean absolute value of a
/// normal variable is its σ√(2/π). Coloured (low-passed) noise reads low,
/// which errs toward the configured thresholds. A step or a spike in the
/// signal lifts the estimate for about a thousand samples, then it recovers.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoiseEstimate {
    last: [f64; 3],
    seen: u32,
    mean_abs: f64,
}

impl NoiseEstimate {
    /// Samples averaged over, once warm.
    const SPAN: f64 = 1024.0;
    /// E|Δ³n| = σ √20 √(2/π).
    const SCALE: f64 = 3.568_248_232_305_542;

    /// Feeds one (finite) sample.
    #[inline]
    pub fn update(&mut self, x: f64) {
        if self.seen >= 3 {
            let d3 = (x - 3.0 * self.last[0] + 3.0 * self.last[1] - self.last[2]).abs();
            let n = (self.seen - 2) as f64;
            self.mean_abs += (d3 - self.mean_abs) / n.min(Self::SPAN);
        }
        self.last = [x, self.last[0], self.last[1]];
        self.seen = self.seen.saturating_add(1);
    }

    /// σ of the noise; 0 until 64 differences are in.
    pub fn sigma(&self) -> f64 {
        if self.seen < 67 {
            0.0
        } else {
            self.mean_abs / Self::SCALE
        }
    }
}

/// The detector's output after each sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Status {
    pub state: FlutterState,
    pub flag: bool,
    /// Half peak-to-peak pitch of the last cycle (0 at rest).
    pub amplitude_rad: f64,
    /// Oscillation frequency per time unit; NaN before two maxima.
    pub frequency: f64,
    /// n of a period-n LCO; 0 otherwise.
    pub period: u32,
    /// σ of the amplitude envelope per time unit (negative while decaying); NaN if unknown.
    pub growth_rate: f64,
    /// ζ = −σ/√(σ² + ω²); NaN if unknown.
    pub damping_ratio: f64,
    /// Cycles closed since the start (or the last reset).
    pub cycles: u64,
}

impl Default for Status {
    fn default() -> Self {
        Self {
            state: FlutterState::Stable,
            flag: false,
            amplitude_rad: 0.0,
            frequency: f64::NAN,
            period: 0,
            growth_rate: f64::NAN,
            damping_ratio: f64::NAN,
            cycles: 0,
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Cycle {
    t_start: f64,
    period: f64,
    max: f64,
    min: f64,
}

impl Cycle {
    fn amplitude(&self) -> f64 {
        0.5 * (self.max - self.min)
    }
}

/// Cycles kept: a period-8 test over three repetitions needs 24.
const RING: usize = 32;

/// Time without a cycle after which the oscillation has stopped, for a
/// period (0 while unknown); the detector keeps it, as the frequency changes
/// only at a cycle's close.
fn quiet_limit_for(config: &DetectorConfig, period: f64) -> f64 {
    (config.quiet_periods * period).max(config.quiet_time)
}

/// The online detector of one surface.
#[derive(Debug, Clone)]
pub struct Detector {
    config: DetectorConfig,
    ring: [Cycle; RING],
    count: usize,
    started: bool,
    center: f64,
    above: bool,
    cycle_open: bool,
    cycle_start_t: f64,
    cycle_max: f64,
    cycle_min: f64,
    samples_in_cycle: u32,
    samples_since_crossing: u32,
    last_cycle_samples: u32,
    // Range since the last crossing of the centre, and whether the motion
    // has turned back from its top and from its bottom within it.
    span_max: f64,
    span_min: f64,
    turned_down: bool,
    turned_up: bool,
    pending: FlutterState,
    pending_period: u32,
    pending_cycles: u32,
    status: Status,
    quiet_limit: f64,
    samples_rejected: u64,
    // A known excitation (`excite`) since the last cycle closed.
    excited: bool,
    // `count` when the verdict's evidence last restarted at a known
    // excitation: the estimates (amplitude, frequency, growth) read every
    // cycle in the ring, the verdict only those since.
    evidence_from: usize,
    noise: NoiseEstimate,
    // The thresholds in force: the configured ones, raised by the noise.
    hysteresis_rad: f64,
    noise_floor_rad: f64,
    // Known random forcing (turbulence): the verdict then rests on the
    // damping identified from the response (see `set_randomly_forced`).
    randomly_forced: bool,
    identifier: DampingIdentifier,
    // Solves of the identifier seen, and the newest in a row that found
    // the mode sustained (ζ < SUSTAINED_DAMPING) or damped (ζ > DAMPED_DAMPING).
    solves_seen: u32,
    sustained_solves: u32,
    damped_solves: u32,
}

/// Under random forcing, an identified damping below this is a sustained
/// oscillation (an LCO's, or a mode at its flutter point)…
pub const SUSTAINED_DAMPING: f64 = 0.015;
/// … and above this the forced response of a stable mode; in between, the
/// verdict stands.
pub const DAMPED_DAMPING: f64 = 0.03;
/// Solves in a row that must agree (a solve every half cycle).
const AGREEING_SOLVES: u32 = 3;
/// Cycles, and the largest spread of their amplitudes (standard deviation
/// over mean), of a ring-shaped envelope under random forcing.
const RING_CYCLES: usize = 24;
const RING_SPREAD: f64 = 0.15;

impl Detector {
    pub fn new(config: DetectorConfig) -> Self {
        Self {
            config,
            ring: [Cycle::default(); RING],
            count: 0,
            started: false,
            center: 0.0,
            above: false,
            cycle_open: false,
            cycle_start_t: 0.0,
            cycle_max: 0.0,
            cycle_min: 0.0,
            samples_in_cycle: 0,
            samples_since_crossing: 0,
            last_cycle_samples: 0,
            span_max: 0.0,
            span_min: 0.0,
            turned_down: false,
            turned_up: false,
            pending: FlutterState::Stable,
            pending_period: 0,
            pending_cycles: 0,
            status: Status::default(),
            quiet_limit: quiet_limit_for(&config, 0.0),
            samples_rejected: 0,
            excited: false,
            evidence_from: 0,
            noise: NoiseEstimate::default(),
            hysteresis_rad: config.hysteresis_rad,
            noise_floor_rad: config.noise_floor_rad,
            randomly_forced: false,
            identifier: DampingIdentifier::new(),
            solves_seen: 0,
            sustained_solves: 0,
            damped_solves: 0,
        }
    }

    /// Whether the surface is known to be randomly forced (turbulence on).
    ///
    /// The forced random response of a stable section is irregular, grows
    /// and shrinks at random and can be large, and is not what the flag
    /// asks about. So while it is on, the verdict rests on the damping of
    /// the oscillation's mode identified from the response alone
    /// ([`DampingIdentifier`]): the flag rises only once the mode is
    /// sustained (ζ below [`SUSTAINED_DAMPING`] on three solves in a row,
    /// with the motion above the noise floor) and drops once it is damped
    /// again (ζ above [`DAMPED_DAMPING`], likewise); the published damping
    /// is the identified one. The cycle tests still name the state (LCO(n),
    /// IRREGULAR, DIVERGENT), and the amplitude limit still acts at once.
    /// Switching it changes nothing already learnt but the identifier,
    /// which starts afresh when it is switched on.
    pub fn set_randomly_forced(&mut self, on: bool) {
        if on && !self.randomly_forced {
            self.identifier = DampingIdentifier::new();
            self.sustained_solves = 0;
            self.damped_solves = 0;
            self.solves_seen = 0;
        }
        self.randomly_forced = on;
    }

    /// The sensor noise σ measured in the signal so far (rad).
    pub fn noise_rad(&self) -> f64 {
        self.noise.sigma()
    }

    /// The hysteresis and noise floor in force (the configured ones, or
    /// more on a noisy signal).
    pub fn thresholds_rad(&self) -> (f64, f64) {
        (self.hysteresis_rad, self.noise_floor_rad)
    }

    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// The current status.
    pub fn status(&self) -> &Status {
        &self.status
    }

    /// Samples ignored because they were not finite.
    pub fn samples_rejected(&self) -> u64 {
        self.samples_rejected
    }

    /// A known excitation has just been applied (a command jump: a stick
    /// rap's edge, a step). With the flag down, the verdict's evidence
    /// restarts at the next cycle's close (the estimates of amplitude,
    /// frequency and growth go on reading the whole ring, as they are
    /// published): the cycles before belong to the last response,
    /// and a rap while that one still rings would otherwise read as a jump
    /// then a decay (IRREGULAR). The `JUMP_RATIO` rule does the same for
    /// excitations nobody announced (measured data), but only for jumps of
    /// five times; a rap on a ringing response may add less. With the flag
    /// up nothing changes: an excitation inside an LCO is not evidence that
    /// it stopped. Commands that keep jumping (a chirp sent as 50 Hz steps)
    /// keep restarting the evidence: the detector judges the free response
    /// after them; the amplitude limit still holds meanwhile.
    pub fn excite(&mut self) {
        self.excited = true;
    }

    /// Takes new thresholds (a run-time change, validated by the caller):
    /// what was learnt of the signal stays; the thresholds in force follow
    /// from the next sample on.
    pub fn set_config(&mut self, config: DetectorConfig) {
        self.config = config;
        let period = if self.status.frequency > 0.0 && self.status.frequency.is_finite() { 1.0 / self.status.frequency } else { 0.0 };
        self.quiet_limit = quiet_limit_for(&config, period);
        self.raise_thresholds_to_the_noise();
    }

    /// The thresholds in force: the configured ones, raised to the noise
    /// measured so far (see [`DetectorConfig::noise_hysteresis_sigmas`]).
    fn raise_thresholds_to_the_noise(&mut self) {
        let sigma = self.noise.sigma();
        self.hysteresis_rad = self.config.hysteresis_rad.max(self.config.noise_hysteresis_sigmas * sigma);
        self.noise_floor_rad = self.config.noise_floor_rad.max(self.config.noise_floor_sigmas * sigma);
    }

    /// Forgets everything (after a reset of the surface); whether the
    /// surface is randomly forced stays.
    pub fn reset(&mut self) {
        let forced = self.randomly_forced;
        *self = Self::new(self.config);
        self.randomly_forced = forced;
    }

    fn cycle(&self, back: usize) -> &Cycle {
        &self.ring[(self.count - 1 - back) % RING]
    }

    /// Feeds one pitch sample at time `t`; returns the status after it.
    #[inline]
    pub fn update(&mut self, t: f64, pitch_rad: f64) -> &Status {
        if !(pitch_rad.is_finite() && t.is_finite()) {
            self.samples_rejected += 1;
            return &self.status;
        }
        if pitch_rad.abs() > self.config.amplitude_limit_rad {
            self.status.amplitude_rad = self.status.amplitude_rad.max(pitch_rad.abs());
            self.pending = FlutterState::Divergent;
            self.pending_period = 0;
            self.take(FlutterState::Divergent, 0);
            return &self.status;
        }
        self.noise.update(pitch_rad);
        self.raise_thresholds_to_the_noise();
        if self.randomly_forced {
            self.identify(t, pitch_rad);
        }
        if !self.started {
            self.started = true;
            self.center = pitch_rad;
            self.cycle_max = pitch_rad;
            self.cycle_min = pitch_rad;
            self.cycle_start_t = t;
            self.span_max = pitch_rad;
            self.span_min = pitch_rad;
            return &self.status;
        }
        self.cycle_max = self.cycle_max.max(pitch_rad);
        self.cycle_min = self.cycle_min.min(pitch_rad);
        self.samples_in_cycle = self.samples_in_cycle.saturating_add(1);
        let h = self.hysteresis_rad;
        // The motion has left the centre behind (it started from a pitch the
        // oscillation never returns to, or the mean moved): with no crossing
        // either way for two cycle-lengths, re-centre on the range seen.
        self.samples_since_crossing = self.samples_since_crossing.saturating_add(1);
        let recentre_after = if self.last_cycle_samples > 0 { 2 * self.last_cycle_samples } else { self.config.quiet_samples / 2 };
        // Before the first cycle, sooner: a top and a bottom passed with no
        // crossing in between mean the centre (the release pitch) lies
        // outside the motion. Each turn must be a quarter of the range, so
        // that small wiggles do not count.
        self.span_max = self.span_max.max(pitch_rad);
        self.span_min = self.span_min.min(pitch_rad);
        let turn = (0.25 * (self.span_max - self.span_min)).max(2.0 * h);
        self.turned_down |= pitch_rad < self.span_max - turn;
        self.turned_up |= pitch_rad > self.span_min + turn;
        let outside = self.last_cycle_samples == 0 && self.turned_down && self.turned_up;
        if (outside || self.samples_since_crossing > recentre_after) && self.cycle_max - self.cycle_min > 4.0 * h {
            self.center = 0.5 * (self.cycle_max + self.cycle_min);
            self.samples_since_crossing = 0;
            self.reset_span(pitch_rad);
        }
        // A crossing within a quarter of the last cycle of the previous one is
        // the same cycle: moving the centre at a close can put the very next
        // samples on the other side of it.
        let too_soon = self.cycle_open && self.samples_in_cycle < self.last_cycle_samples / 4;
        if !self.above && pitch_rad > self.center + h && too_soon {
            self.above = true;
        } else if !self.above && pitch_rad > self.center + h {
            self.above = true;
            self.samples_since_crossing = 0;
            self.reset_span(pitch_rad);
            if self.cycle_open {
                self.last_cycle_samples = self.samples_in_cycle;
                let cycle = Cycle { t_start: self.cycle_start_t, period: t - self.cycle_start_t, max: self.cycle_max, min: self.cycle_min };
                // A cycle five times both of the last two, with the flag
                // down, is a new excitation: a rap while the last one still
                // rings. The cycles before it belong to another response,
                // and a jump then a decay must not read as an irregular
                // envelope. No self-excited growth gains five times over two
                // cycles short of the amplitude limit (that is ζ ≈ −0.13).
                // Both of the last two, since the cycle the rap began in is
                // partly old; two at least, since the first after a quiet
                // reset may be partial.
                let last = if self.count >= 2 { self.cycle(0).amplitude().max(self.cycle(1).amplitude()) } else { f64::INFINITY };
                if !self.status.flag && cycle.amplitude() > JUMP_RATIO * last {
                    self.count = 0;
                    self.evidence_from = 0;
                } else if !self.status.flag && self.excited {
                    self.evidence_from = self.count;
                }
                self.excited = false;
                self.ring[self.count % RING] = cycle;
                self.count += 1;
                self.status.cycles += 1;
                self.center = 0.5 * (cycle.max + cycle.min);
                self.evaluate();
            }
            self.cycle_open = true;
            self.cycle_start_t = t;
            self.cycle_max = pitch_rad;
            self.cycle_min = pitch_rad;
            self.samples_in_cycle = 0;
        } else if self.above && pitch_rad < self.center - h {
            self.above = false;
            self.samples_since_crossing = 0;
            self.reset_span(pitch_rad);
        }
        // An oscillation that stops leaves no crossings: time it out.
        let quiet_limit = self.quiet_limit;
        let quiet = (quiet_limit > 0.0 && t - self.cycle_start_t > quiet_limit) || self.samples_in_cycle > self.config.quiet_samples;
        if quiet {
            // A raised flag is not dropped by a pause in the crossings while
            // the motion still spans more than the noise band (an orbit whose
            // mean moved, a long period-n loop): the trigger re-centres and
            // the verdict stands. Otherwise the oscillation has stopped: the
            // cycles so far describe a response that is over, so they are
            // forgotten (a second rap starts its own evidence).
            let moving = self.cycle_max - self.cycle_min > 2.0 * self.noise_floor_rad;
            self.samples_in_cycle = 0;
            self.above = false;
            self.cycle_open = false;
            self.cycle_start_t = t;
            if self.status.flag && moving {
                self.center = 0.5 * (self.cycle_max + self.cycle_min);
            } else {
                self.center = pitch_rad;
                self.count = 0;
                self.evidence_from = 0;
                self.last_cycle_samples = 0;
                self.status.amplitude_rad = 0.0;
                self.status.growth_rate = f64::NAN;
                self.status.damping_ratio = f64::NAN;
                self.consider(FlutterState::Stable, 0, false);
            }
            self.cycle_max = pitch_rad;
            self.cycle_min = pitch_rad;
            self.reset_span(pitch_rad);
        }
        &self.status
    }

    /// Feeds the identifier and counts its agreeing solves.
    fn identify(&mut self, t: f64, pitch_rad: f64) {
        self.identifier.update(t, pitch_rad);
        let solves = self.identifier.solves();
        if solves == self.solves_seen {
            return;
        }
        // A new solve (or a restart at a retune: fewer solves than seen).
        self.solves_seen = solves;
        match self.identifier.mode() {
            Some(mode) => {
                let z = mode.damping_ratio;
                self.sustained_solves = if z < SUSTAINED_DAMPING { self.sustained_solves + 1 } else { 0 };
                self.damped_solves = if z > DAMPED_DAMPING { self.damped_solves + 1 } else { 0 };
            }
            None => {
                self.sustained_solves = 0;
                self.damped_solves = 0;
            }
        }
        self.publish_identified();
    }

    /// Under random forcing the published growth and damping are the
    /// identified mode's (NaN while none is).
    fn publish_identified(&mut self) {
        if !self.randomly_forced {
            return;
        }
        match self.identifier.mode() {
            Some(mode) => {
                let z = mode.damping_ratio;
                let omega = 2.0 * std::f64::consts::PI * mode.frequency;
                self.status.damping_ratio = z;
                self.status.growth_rate = -z * omega / (1.0 - z * z).max(1e-12).sqrt();
            }
            None => {
                self.status.damping_ratio = f64::NAN;
                self.status.growth_rate = f64::NAN;
            }
        }
    }

    fn reset_span(&mut self, pitch_rad: f64) {
        self.span_max = pitch_rad;
        self.span_min = pitch_rad;
        self.turned_down = false;
        self.turned_up = false;
    }

    /// Cycles of the verdict's evidence: those since the last restart.
    fn evidence(&self) -> usize {
        (self.count - self.evidence_from).min(RING)
    }

    /// σ: the least-squares slope of ln(amplitude) against time over the
    /// newest `used` cycles; NaN below 3.
    fn growth_over(&self, used: usize) -> f64 {
        let newest = self.cycle(0);
        let (mut st, mut sy, mut stt, mut sty) = (0.0, 0.0, 0.0, 0.0);
        for k in 0..used {
            let c = self.cycle(k);
            let (t, y) = (c.t_start - newest.t_start, c.amplitude().max(f64::MIN_POSITIVE).ln());
            st += t;
            sy += y;
            stt += t * t;
            sty += t * y;
        }
        let n = used as f64;
        let denominator = n * stt - st * st;
        if used >= 3 && denominator > 0.0 {
            (n * sty - st * sy) / denominator
        } else {
            f64::NAN
        }
    }

    /// Re-estimates from the cycles and weighs the new candidate.
    fn evaluate(&mut self) {
        // The estimates read the whole ring; the verdict, the evidence since
        // the last known excitation.
        let all = self.count.min(RING);
        let cycles = self.evidence();
        let newest = *self.cycle(0);
        let amplitude = newest.amplitude();
        self.status.amplitude_rad = amplitude;
        let n_period = all.min(4);
        let mean_period = (0..n_period).map(|k| self.cycle(k).period).sum::<f64>() / n_period as f64;
        if mean_period > 0.0 {
            self.status.frequency = 1.0 / mean_period;
            self.quiet_limit = quiet_limit_for(&self.config, 1.0 / self.status.frequency);
            if self.randomly_forced && n_period >= 4 {
                self.identifier.observe_period(mean_period);
            }
        }
        // Growth: least squares of ln(amplitude) against time over up to 8 cycles.
        let growth = self.growth_over(all.min(8));
        self.status.growth_rate = growth;
        let omega = 2.0 * std::f64::consts::PI * self.status.frequency;
        self.status.damping_ratio = if growth.is_finite() && omega.is_finite() { -growth / (growth * growth + omega * omega).sqrt() } else { f64::NAN };
        self.publish_identified();
        let evidence_growth = if cycles == all { growth } else { self.growth_over(cycles.min(8)) };
        let growth_per_cycle = evidence_growth * mean_period;
        // Noise widens what counts as a steady amplitude.
        let steady_tolerance = self.config.growth_tolerance_per_cycle.max(0.5 * self.hysteresis_rad / amplitude.max(f64::MIN_POSITIVE));
        let monotone = |len: usize, rising: bool| {
            cycles > len && (0..len).all(|k| (self.cycle(k).amplitude() > self.cycle(k + 1).amplitude()) == rising)
        };

        let irregular = self.config.irregular_cycles.max(3) as usize;
        let flagged = self.status.state.flag();
        let window = self.config.decay_window_cycles as usize;
        let (candidate, period) = if amplitude < self.noise_floor_rad {
            (FlutterState::Stable, 0)
        } else if !flagged && self.decaying_measurably(cycles, window, true) {
            // The response to an excitation dying out is evidence of
            // stability, whatever its cycles look like meanwhile.
            (FlutterState::Stable, 0)
        } else if let Some(n) = self.period_of_cycles(amplitude, cycles).filter(|&n| self.held_over_periods(n as usize, amplitude, cycles) || (n == 1 && self.growing_steadily(cycles))) {
            (FlutterState::Lco, n)
        } else if growth_per_cycle < -steady_tolerance && monotone(3, false) {
            // Decaying: STABLE while the flag is down. A raised flag stays up
            // (an LCO settling onto a smaller orbit, chaos shrinking for a
            // while) until the oscillation has stopped: below the noise
            // floor, or no cycle for the quiet time.
            if flagged {
                (self.status.state, self.status.period)
            } else {
                (FlutterState::Stable, 0)
            }
        } else if growth_per_cycle > steady_tolerance && monotone(self.config.divergent_cycles as usize, true) {
            (FlutterState::Divergent, 0)
        } else if cycles >= irregular && (growth_per_cycle < -4.0 * steady_tolerance || self.decaying_measurably(cycles, 2 * window, false) || self.envelope_decaying()) {
            // Decaying on the 8-cycle trend, though not monotonically (a
            // transient with beating modes, a dead band's stick-slip): no
            // new verdict either way until the trend says more.
            (self.status.state, self.status.period)
        } else if cycles >= irregular && !(monotone(irregular - 1, true) || monotone(irregular - 1, false)) {
            // An amplitude still moving one way is a transient on its way
            // somewhere (an LCO settling from above or below): no verdict yet.
            (FlutterState::Irregular, 0)
        } else {
            (self.pending, self.pending_period)
        };
        let (candidate, period) = if self.randomly_forced { self.under_random_forcing(candidate, period, amplitude) } else { (candidate, period) };
        // Above the noise-widened tolerance the LCO evidence is sharp enough
        // for `lco_confirm_cycles`; a small orbit near the floor must hold
        // for the full `confirm_cycles`.
        let sharp = amplitude * self.config.periodicity_tolerance >= 0.5 * self.hysteresis_rad;
        self.consider(candidate, period, sharp);
    }

    /// The cycle verdict under random forcing, where the identified damping
    /// decides whether there is a sustained oscillation at all (see
    /// [`Detector::set_randomly_forced`]): a flag the cycles raise stands
    /// only on a sustained mode; a sustained mode the cycles see as
    /// anything else (gusts make an LCO's cycles unequal) is an LCO; with the
    /// mode neither sustained nor damped, a raised flag stands.
    fn under_random_forcing(&self, candidate: FlutterState, period: u32, amplitude: f64) -> (FlutterState, u32) {
        let sustained = (self.sustained_solves >= AGREEING_SOLVES || self.ring_shaped()) && amplitude >= self.noise_floor_rad;
        let damped = self.damped_solves >= AGREEING_SOLVES;
        let flagged = self.status.state.flag();
        match (sustained, candidate.flag()) {
            (true, true) => (candidate, period),
            (true, false) => (FlutterState::Lco, 1),
            (false, _) if flagged && !damped => (self.status.state, self.status.period),
            (false, _) => (FlutterState::Stable, 0),
        }
    }

    /// Whether the envelope is ring-shaped over the newest `RING_CYCLES`
    /// cycles: their amplitudes within `RING_SPREAD` of their mean (the
    /// coefficient of variation). A stable section's random response has a
    /// Rayleigh-like envelope (a spread of 0.52, with amplitudes near
    /// zero); an LCO the gusts push about keeps its ring. This catches the
    /// free play's LCO in gusts, which the identifier reads as damped (the
    /// orbit is only weakly attracting and the gusts move it off and back).
    fn ring_shaped(&self) -> bool {
        let n = RING_CYCLES;
        if self.evidence() < n {
            return false;
        }
        let mean = (0..n).map(|k| self.cycle(k).amplitude()).sum::<f64>() / n as f64;
        let variance = (0..n).map(|k| (self.cycle(k).amplitude() - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        variance.sqrt() <= RING_SPREAD * mean
    }

    /// An accel run's LCO: a periodic orbit whose amplitude grows slowly and
    /// smoothly because the airspeed does (about 1 % a cycle at 1.5 m/s²),
    /// so it is neither steady to the LCO test's 0.25–0.5 % nor growing
    /// fast enough for DIVERGENT. It is a sustained oscillation, whatever
    /// its amplitude does: over the newest `decay_window_cycles + 2`
    /// cycles (8 by default), every cycle larger than the one before it
    /// but by less than `steady_bound_per_cycle`, and the least-squares
    /// growth measurably positive. A decaying response never passes, and a
    /// transient's beat rises for a few cycles only.
    fn growing_steadily(&self, cycles: usize) -> bool {
        let n = (self.config.decay_window_cycles as usize + 2).min(RING - 1);
        if cycles <= n {
            return false;
        }
        let bound = self.config.steady_bound_per_cycle;
        let each = (0..n).all(|k| {
            let (newer, older) = (self.cycle(k).amplitude(), self.cycle(k + 1).amplitude());
            newer > older && (newer / older).ln() <= bound
        });
        let (slope, se, _) = self.ln_amplitude_fit(n);
        each && slope > self.config.decay_sigmas * se && slope <= bound
    }

    /// The least-squares line of ln(amplitude) against the cycle index over
    /// the newest `n` cycles: slope per cycle, its standard error, and the
    /// rms residual (the amplitude's jitter about its trend).
    fn ln_amplitude_fit(&self, n: usize) -> (f64, f64, f64) {
        // x = cycle index (0 = oldest of the window), y = ln amplitude.
        let point = |k: usize| ((n - 1 - k) as f64, self.cycle(k).amplitude().max(f64::MIN_POSITIVE).ln());
        let m = n as f64;
        let (sx, sy) = (0..n).map(point).fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
        let (mx, my) = (sx / m, sy / m);
        let (sxx, sxy) = (0..n).map(point).fold((0.0, 0.0), |(a, b), (x, y)| (a + (x - mx) * (x - mx), b + (x - mx) * (y - my)));
        let slope = sxy / sxx;
        let ssr: f64 = (0..n).map(point).map(|(x, y)| (y - my - slope * (x - mx)).powi(2)).sum();
        let se = if n > 2 { (ssr / (m - 2.0) / sxx).sqrt() } else { f64::INFINITY };
        (slope, se, (ssr / m).sqrt())
    }

    /// Whether the amplitude of the last `window` cycles falls at a
    /// measurable rate: the least-squares slope of ln(amplitude) per
    /// cycle below −`decay_min_per_cycle` and `decay_sigmas` standard errors
    /// below zero; with `still_falling`, the newest three cycles falling
    /// beyond that error too and not settling onto an orbit (a decay onto an
    /// LCO has stopped once they no longer do). Sensor noise widens the
    /// error, so a noisy steady orbit is not taken for a decay.
    fn decaying_measurably(&self, cycles: usize, window: usize, still_falling: bool) -> bool {
        let n = cycles.min(window).min(RING);
        if n < 3 {
            return false;
        }
        let min = self.config.decay_min_per_cycle;
        let (slope, se, _) = self.ln_amplitude_fit(n);
        let measurable = |slope: f64| slope < -min.max(self.config.decay_sigmas * se);
        measurable(slope) && (!still_falling || (measurable(self.ln_amplitude_fit(3).0) && !self.settling_onto_orbit()))
    }

    /// Whether the newest three amplitudes close in on a non-zero orbit,
    /// with less than `periodicity_tolerance` of the amplitude left to go:
    /// Aitken's Δ² extrapolation of a geometric approach. A decay to rest
    /// extrapolates to zero; one onto an LCO, to the orbit's amplitude.
    fn settling_onto_orbit(&self) -> bool {
        if self.evidence() < 4 {
            return false;
        }
        let amplitude = |k: usize| self.cycle(k).amplitude();
        // Aitken's limit of the three amplitudes from `back` on (newest last).
        let limit = |back: usize| {
            let (a, b, c) = (amplitude(back + 2), amplitude(back + 1), amplitude(back));
            let (d1, d2) = (b - a, c - b);
            let dd = d2 - d1;
            (d2 < 0.0 && dd > 0.0).then(|| c - d2 * d2 / dd)
        };
        let c = amplitude(0);
        let tolerance = self.config.periodicity_tolerance * c;
        // Two overlapping extrapolations must agree: noise makes them scatter.
        match (limit(0), limit(1)) {
            (Some(now), Some(before)) => now > self.noise_floor_rad && c - now <= tolerance && (now - before).abs() <= tolerance,
            _ => false,
        }
    }

    /// The envelope (the largest amplitude of 4 cycles) now, over the one
    /// `lag` cycles back: a slow decay whose cycles beat or split shows
    /// here, where neither the monotone test nor the least-squares trend
    /// can see it. None with fewer than `lag` + 4 cycles.
    fn envelope_ratio(&self, lag: usize) -> Option<f64> {
        let envelope = |from: usize| (from..from + 4).map(|k| self.cycle(k).amplitude()).fold(0.0, f64::max);
        (self.evidence() >= lag + 4).then(|| envelope(0) / envelope(lag))
    }

    /// Fallen over the last 8 cycles by more than `decay_min_per_cycle` a cycle.
    fn envelope_decaying(&self) -> bool {
        self.envelope_ratio(8).is_some_and(|r| r.ln() < -8.0 * self.config.decay_min_per_cycle)
    }

    /// Lower than 3 to 8 cycles ago by more than the repetition tolerance
    /// (or too few cycles to tell).
    fn envelope_shrinking(&self) -> bool {
        let lag = self.evidence().saturating_sub(4).min(8);
        lag < 3 || self.envelope_ratio(lag).map_or(true, |r| r < 1.0 - self.config.periodicity_tolerance)
    }

    /// The smallest n ≤ max_period such that the cycle maxima and minima
    /// repeat every n cycles over two repetitions.
    fn period_of_cycles(&self, amplitude: f64, cycles: usize) -> Option<u32> {
        'periods: for n in 1..=self.config.max_period as usize {
            if cycles < 3 * n {
                return None;
            }
            // Period 1: extrema within ±tolerance of the orbit differ by up
            // to twice it; a period-n orbit's loops differ by more than that
            // or they would be period 1 already.
            let widen = if n == 1 { 2.0 } else { 1.0 };
            let tolerance = (widen * self.config.periodicity_tolerance * amplitude).max(self.hysteresis_rad);
            for back in 0..2 * n {
                let (a, b) = (self.cycle(back), self.cycle(back + n));
                if (a.max - b.max).abs() > tolerance || (a.min - b.min).abs() > tolerance {
                    continue 'periods;
                }
            }
            return Some(n as u32);
        }
        None
    }

    /// Whether the amplitude has held between cycles of the same phase of a
    /// period-n orbit over a lever arm of at least `steady_lever_cycles`,
    /// within `periodicity_tolerance` per 4 cycles of it: a lightly damped
    /// decay (0.3 % a cycle) repeats within tolerance from one cycle to the
    /// next but not over the arm.
    fn held_over_periods(&self, n: usize, amplitude: f64, cycles: usize) -> bool {
        // Chaos passes for periodic over a short arm now and then: out of
        // IRREGULAR the arm is 4 cycles at least.
        let lever = if self.status.state == FlutterState::Irregular { self.config.steady_lever_cycles.max(4) } else { self.config.steady_lever_cycles };
        let lag = n * (lever.max(1) as usize).div_ceil(n);
        if cycles <= lag {
            return false;
        }
        let older = self.cycle(lag).amplitude();
        let drift = self.config.periodicity_tolerance * (lag.min(4) as f64 / 4.0);
        // What widens it is the amplitude's measured jitter about its trend
        // over the newest 4 cycles (sensor noise, a period-n orbit's unequal
        // loops), not a fixed share of the hysteresis: a clean slow decay at
        // small amplitude has no jitter and so cannot pass for steady. And
        // that trend must be known to be flat: near the noise floor the
        // jitter can hide a decay of a few per cent a cycle.
        let recent = cycles.min(4);
        let (slope, se, jitter) = if recent >= 3 { self.ln_amplitude_fit(recent) } else { (0.0, f64::INFINITY, f64::INFINITY) };
        // An orbit grown into from below may still be closing the last of its
        // gap over the arm: a growing response is no sign of stability, so
        // growth is allowed twice the drift a decay is.
        let drift = if amplitude > older { 2.0 * drift } else { drift };
        let tolerance = drift.max(self.config.jitter_sigmas * jitter);
        // (A period-n orbit's loops differ by design: its repetition over
        // same-phase cycles is the test.)
        let flat = n > 1 || slope.abs() + self.config.decay_sigmas * se <= self.config.steady_bound_per_cycle;
        // A period-1 orbit closing in geometrically with less than the
        // tolerance left to go has settled, though the lever arm still sees
        // the last of the approach.
        (n == 1 && self.settling_onto_orbit()) || (flat && (amplitude - older).abs() <= amplitude * tolerance)
    }

    /// Hysteresis: a candidate becomes the state after holding long enough.
    fn consider(&mut self, candidate: FlutterState, period: u32, sharp: bool) {
        if candidate == self.pending && period == self.pending_period {
            self.pending_cycles += 1;
        } else {
            self.pending = candidate;
            self.pending_period = period;
            self.pending_cycles = 1;
        }
        let same = candidate == self.status.state && period == self.status.period;
        // Hysteresis by where the state comes from: an LCO growing out of
        // rest is called on sharp evidence at once; chaos passes for
        // periodic, decaying or growing now and then, so leaving IRREGULAR
        // takes twice the evidence.
        let needed = match (candidate, self.status.state) {
            (FlutterState::Lco, FlutterState::Stable) if sharp => self.config.lco_confirm_cycles,
            (_, FlutterState::Irregular) => 2 * self.config.confirm_cycles,
            // A bounded response that is neither periodic nor decaying
            // measurably may still be a slow transient whose cycles beat or
            // split: chaos must outlast that before the flag rises.
            (FlutterState::Irregular, FlutterState::Stable) if self.envelope_shrinking() => self.config.irregular_confirm_cycles,
            _ => self.config.confirm_cycles,
        };
        if same || self.pending_cycles >= needed.max(1) {
            self.take(candidate, period);
        }
    }

    fn take(&mut self, state: FlutterState, period: u32) {
        self.status.state = state;
        self.status.flag = state.flag();
        self.status.period = if state == FlutterState::Lco { period } else { 0 };
    }
}
