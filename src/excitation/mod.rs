//! Command excitations, as flight tests use them: a step, a stick rap (a
//! short pulse) and a chirp (a linear frequency sweep), in seconds and
//! degrees. `freeplay drive` publishes them over DDS; `freeplay simulate`
//! and the detector evaluation fly them offline, so that a rap case runs
//! without DDS. Pure: a command is a function of time.

pub mod atmosphere;
pub mod turbulence;

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

/// The syntax, for `--help` and errors.
pub const EXCITATION_SYNTAX: &str = "step:T_S:DEG, pulse:T_S:WIDTH_S:DEG or chirp:T0_S:T1_S:F0_HZ:F1_HZ:AMP_DEG";

/// Why an excitation does not parse.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("`{text}`: {reason} (use {EXCITATION_SYNTAX})")]
pub struct ExcitationError {
    pub text: String,
    pub reason: &'static str,
}

/// One command excitation (times in seconds, angles in degrees).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Excitation {
    /// The command steps to `deflection_deg` at `at_s` and stays.
    Step { at_s: f64, deflection_deg: f64 },
    /// A rap: `deflection_deg` from `at_s` for `width_s`, then back to 0.
    Pulse { at_s: f64, width_s: f64, deflection_deg: f64 },
    /// A linear chirp from `f0_hz` to `f1_hz` between `from_s` and `to_s`.
    Chirp { from_s: f64, to_s: f64, f0_hz: f64, f1_hz: f64, amplitude_deg: f64 },
}

impl FromStr for Excitation {
    type Err = ExcitationError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let error = |reason| ExcitationError { text: text.to_string(), reason };
        let fields: Vec<&str> = text.trim().split(':').collect();
        let n: Vec<f64> = fields[1..].iter().map(|f| f.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|_| error("expected numbers"))?;
        if n.iter().any(|v| !v.is_finite()) {
            return Err(error("numbers must be finite"));
        }
        let e = match (fields[0], n.as_slice()) {
            ("step", [t, d]) => Excitation::Step { at_s: *t, deflection_deg: *d },
            ("pulse", [t, w, d]) if *w > 0.0 => Excitation::Pulse { at_s: *t, width_s: *w, deflection_deg: *d },
            ("pulse", [_, _, _]) => return Err(error("the width must be positive")),
            ("chirp", [t0, t1, f0, f1, a]) if t1 > t0 && *f0 >= 0.0 && *f1 >= 0.0 => {
                Excitation::Chirp { from_s: *t0, to_s: *t1, f0_hz: *f0, f1_hz: *f1, amplitude_deg: *a }
            }
            ("chirp", [_, _, _, _, _]) => return Err(error("a chirp needs T1 > T0 and frequencies >= 0")),
            _ => return Err(error("unknown form")),
        };
        if e.start_s() < 0.0 {
            return Err(error("times must be >= 0"));
        }
        Ok(e)
    }
}

impl fmt::Display for Excitation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Excitation::Step { at_s, deflection_deg } => write!(f, "step:{at_s}:{deflection_deg}"),
            Excitation::Pulse { at_s, width_s, deflection_deg } => write!(f, "pulse:{at_s}:{width_s}:{deflection_deg}"),
            Excitation::Chirp { from_s, to_s, f0_hz, f1_hz, amplitude_deg } => write!(f, "chirp:{from_s}:{to_s}:{f0_hz}:{f1_hz}:{amplitude_deg}"),
        }
    }
}

impl serde::Serialize for Excitation {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(&self.to_string())
    }
}

impl Excitation {
    fn start_s(&self) -> f64 {
        match *self {
            Excitation::Step { at_s, .. } | Excitation::Pulse { at_s, .. } => at_s,
            Excitation::Chirp { from_s, .. } => from_s,
        }
    }

    /// The command at time `t_s`, radians.
    pub fn deflection_rad(&self, t_s: f64) -> f64 {
        match *self {
            Excitation::Step { at_s, deflection_deg } => {
                if t_s >= at_s {
                    deflection_deg.to_radians()
                } else {
                    0.0
                }
            }
            Excitation::Pulse { at_s, width_s, deflection_deg } => {
                if t_s >= at_s && t_s < at_s + width_s {
                    deflection_deg.to_radians()
                } else {
                    0.0
                }
            }
            Excitation::Chirp { from_s, to_s, f0_hz, f1_hz, amplitude_deg } => {
                if t_s < from_s || t_s > to_s {
                    return 0.0;
                }
                let u = t_s - from_s;
                let k = (f1_hz - f0_hz) / (to_s - from_s);
                amplitude_deg.to_radians() * (2.0 * std::f64::consts::PI * (f0_hz * u + 0.5 * k * u * u)).sin()
            }
        }
    }

    /// Where the command jumps, seconds (a step's and a pulse's edges).
    pub fn jumps_s(&self) -> Vec<f64> {
        match *self {
            Excitation::Step { at_s, .. } => vec![at_s],
            Excitation::Pulse { at_s, width_s, .. } => vec![at_s, at_s + width_s],
            Excitation::Chirp { .. } => Vec::new(),
        }
    }

    /// Where the command varies continuously, seconds (a chirp's span).
    pub fn varying_s(&self) -> Option<(f64, f64)> {
        match *self {
            Excitation::Chirp { from_s, to_s, .. } => Some((from_s, to_s)),
            _ => None,
        }
    }
}

/// Several excitations, summed.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct CommandSchedule {
    pub excitations: Vec<Excitation>,
}

impl CommandSchedule {
    pub fn new(excitations: Vec<Excitation>) -> Self {
        Self { excitations }
    }

    pub fn is_empty(&self) -> bool {
        self.excitations.is_empty()
    }

    /// The summed command at `t_s`, radians.
    pub fn deflection_rad(&self, t_s: f64) -> f64 {
        self.excitations.iter().map(|e| e.deflection_rad(t_s)).sum()
    }

    /// The times in [`0`, `end_s`) at which a piecewise-constant command
    /// must be re-applied: every jump, and every `sample_s` inside a chirp.
    /// Sorted, without duplicates, without 0.
    pub fn change_times_s(&self, end_s: f64, sample_s: f64) -> Vec<f64> {
        let mut times: Vec<f64> = self.excitations.iter().flat_map(|e| e.jumps_s()).collect();
        for (a, b) in self.excitations.iter().filter_map(|e| e.varying_s()) {
            let n = ((b.min(end_s) - a) / sample_s).ceil().max(0.0) as usize;
            times.extend((0..=n).map(|i| a + i as f64 * sample_s).filter(|t| *t <= b));
        }
        times.retain(|t| *t > 0.0 && *t < end_s);
        times.sort_by(f64::total_cmp);
        times.dedup();
        times
    }
}

/// A schedule played on a sampled time base that may jump: a driver
/// following `/clock` from a simulation that runs ahead of it. A pulse whose
/// start falls between two samples (a jump past the whole pulse) would be
/// lost; here it goes out late, from the first sample at or after its start,
/// for its whole width. Steps and chirps are sampled as they are.
#[derive(Debug, Clone)]
pub struct LatchedSchedule {
    excitations: Vec<Excitation>,
    /// Each pulse's first sample time, once it has started.
    started_s: Vec<Option<f64>>,
}

impl LatchedSchedule {
    pub fn new(excitations: Vec<Excitation>) -> Self {
        let started_s = vec![None; excitations.len()];
        Self { excitations, started_s }
    }

    pub fn is_empty(&self) -> bool {
        self.excitations.is_empty()
    }

    /// The summed command at sample time `t_s` (non-decreasing from call to
    /// call), radians.
    pub fn deflection_rad(&mut self, t_s: f64) -> f64 {
        let mut sum = 0.0;
        for (e, started) in self.excitations.iter().zip(&mut self.started_s) {
            sum += match *e {
                Excitation::Pulse { at_s, width_s, deflection_deg } if t_s >= at_s => {
                    let from_s = *started.get_or_insert(t_s);
                    if t_s < from_s + width_s {
                        deflection_deg.to_radians()
                    } else {
                        0.0
                    }
                }
                _ => e.deflection_rad(t_s),
            };
        }
        sum
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_prints_and_evaluates_each_form() {
        let rap: Excitation = "pulse:2:0.05:1".parse().unwrap();
        assert_eq!(rap, Excitation::Pulse { at_s: 2.0, width_s: 0.05, deflection_deg: 1.0 });
        assert_eq!(rap.to_string().parse::<Excitation>().unwrap(), rap);
        assert_eq!(rap.deflection_rad(1.99), 0.0);
        assert_eq!(rap.deflection_rad(2.0), 1f64.to_radians());
        assert_eq!(rap.deflection_rad(2.05), 0.0);
        let step: Excitation = "step:1:-2".parse().unwrap();
        assert_eq!(step.deflection_rad(5.0), (-2f64).to_radians());
        let chirp: Excitation = "chirp:0:10:1:5:0.5".parse().unwrap();
        assert!(chirp.deflection_rad(3.3).abs() <= 0.5f64.to_radians());
        assert_eq!(chirp.deflection_rad(10.5), 0.0);
    }

    #[test]
    fn a_latched_pulse_is_never_lost_in_a_jump() {
        let raps = || vec!["pulse:2:0.05:1".parse().unwrap(), "pulse:4:0.05:-1".parse().unwrap(), "step:5:0.5".parse().unwrap()];
        let on = 1f64.to_radians();
        // Sampled on time at 100 Hz: the same command as the schedule's.
        let mut latched = LatchedSchedule::new(raps());
        let plain = CommandSchedule::new(raps());
        for k in 0..700 {
            let t = k as f64 / 100.0;
            assert_eq!(latched.deflection_rad(t), plain.deflection_rad(t), "t = {t}");
        }
        // A time base that jumps over both pulses: each goes out late, for
        // its whole width, and the step is where it would be.
        let mut latched = LatchedSchedule::new(raps());
        let samples = [1.9, 2.3, 2.32, 2.349, 2.35, 3.0, 4.2, 4.26, 5.5];
        let sent: Vec<f64> = samples.iter().map(|&t| latched.deflection_rad(t)).collect();
        assert_eq!(sent, vec![0.0, on, on, on, 0.0, 0.0, -on, 0.0, 0.5f64.to_radians()]);
        assert!(samples.iter().all(|&t| plain.deflection_rad(t) == if t >= 5.0 { 0.5f64.to_radians() } else { 0.0 }), "the plain schedule loses both");
    }

    #[test]
    fn refuses_what_it_cannot_fly_with_the_syntax() {
        for bad in ["pulse:1:0:1", "pulse:1:-1:1", "chirp:5:1:1:2:1", "step:x:1", "ramp:1:2", "step:-1:1", "step:1:NaN", "pulse:1:2"] {
            let e = bad.parse::<Excitation>().unwrap_err();
            assert!(e.to_string().contains("step:T_S:DEG"), "{e}");
        }
    }

    #[test]
    fn change_times_cover_jumps_and_sample_chirps() {
        let s = CommandSchedule::new(vec!["pulse:1:0.05:1".parse().unwrap(), "step:3:1".parse().unwrap(), "chirp:4:4.01:1:2:1".parse().unwrap()]);
        let t = s.change_times_s(10.0, 0.005);
        assert_eq!(&t[..3], &[1.0, 1.05, 3.0]);
        assert_eq!(t.len(), 3 + 3, "{t:?}");
        assert!(s.change_times_s(2.0, 0.005).iter().all(|t| *t < 2.0));
        assert_eq!(s.deflection_rad(1.01), 1f64.to_radians());
        assert_eq!(s.deflection_rad(3.5), 1f64.to_radians());
    }
}
