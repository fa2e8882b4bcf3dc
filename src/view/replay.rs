//! `freeplay replay FILE --view`: a recording served to the page and to
//! Foxglove, with its recorded CDR as it is, paced in the run's time, with
//! play, pause and speed as the view's parameters `playback.paused` and
//! `playback.speed` (the page's buttons set them; so can Foxglove's
//! Parameters panel).

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::config::ViewSettings;
use crate::record::replay::{Recording, ReplayError};
use crate::step::settings::Kind;
use crate::step::Value;
use crate::view::{channel_roles, Answer, Asked, View, ViewError, ViewInput, ViewSetup};

#[derive(Debug, thiserror::Error)]
pub enum ReplayViewError {
    #[error("speed {0}: must be in (0, 1000]")]
    Speed(f64),
    #[error("{0}")]
    View(#[from] ViewError),
    #[error("reading the recording")]
    Read(#[from] ReplayError),
}

/// What a served replay did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ReplayViewReport {
    pub served: u64,
    /// The recording's time played, seconds.
    pub played_s: f64,
    /// Whether the recording was played to its end (not stopped first).
    pub ended: bool,
}

const PAUSED: &str = "playback.paused";
const SPEED: &str = "playback.speed";

fn valid_speed(speed: f64) -> bool {
    speed.is_finite() && speed > 0.0 && speed <= 1000.0
}

/// Play and pause, at a speed, in the recording's time.
struct Player {
    paused: bool,
    speed: f64,
    /// Recording time played, ns, as of `at`.
    played_ns: f64,
    at: Instant,
}

impl Player {
    fn now_ns(&mut self) -> f64 {
        let now = Instant::now();
        if !self.paused {
            self.played_ns += now.duration_since(self.at).as_secs_f64() * 1e9 * self.speed;
        }
        self.at = now;
        self.played_ns
    }

    fn values(&self) -> Vec<(String, Value)> {
        vec![(PAUSED.into(), Value::Bool(self.paused)), (SPEED.into(), Value::Double(self.speed))]
    }

    fn answer(&mut self, view: &View, asked: Asked) -> Answer {
        match asked {
            Asked::Get(names) => Answer::Values(self.values().into_iter().filter(|(n, _)| names.is_empty() || names.contains(n)).collect()),
            Asked::Set(values) => {
                self.now_ns(); // the time played so far counts at the old speed
                let results = values
                    .into_iter()
                    .map(|(name, value)| {
                        let result = match (name.as_str(), value) {
                            (PAUSED, Value::Bool(p)) => {
                                self.paused = p;
                                Ok(())
                            }
                            (SPEED, Value::Double(s)) if valid_speed(s) => {
                                self.speed = s;
                                Ok(())
                            }
                            (SPEED, _) => Err("the speed must be in (0, 1000]".into()),
                            _ => Err(format!("{name}: not a playback parameter")),
                        };
                        (name, result)
                    })
                    .collect();
                view.parameters_changed(&self.values());
                Answer::Set(results, self.values())
            }
            Asked::Reset(_) => Answer::Reset(Err("a replay has no resets".into())),
        }
    }

    /// Answers the view's questions; inputs are not taken (none advertised).
    fn serve(&mut self, view: &View) {
        while let Some(input) = view.try_input() {
            if let ViewInput::Ask(asked, replier) = input {
                replier.answer(self.answer(view, asked));
            }
        }
    }
}

/// Serves `recording` through a view on `settings.listen` until its end
/// (then, with `hold`, until `stop`), or until `stop`.
pub fn serve(recording: &Recording, settings: ViewSettings, speed: f64, hold: bool, stop: Arc<AtomicBool>, on_start: impl FnOnce(std::net::SocketAddr)) -> Result<ReplayViewReport, ReplayViewError> {
    if !valid_speed(speed) {
        return Err(ReplayViewError::Speed(speed));
    }
    let names = recording.config.fleet.surface_names();
    let table = recording.config.node.topics(&names);
    let channels: HashMap<String, usize> = channel_roles(&table).into_iter().enumerate().map(|(i, (_, topic, _))| (topic, i)).collect();
    let name = recording.parts.first().and_then(|p| p.path.file_stem()).map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned());
    let setup = ViewSetup {
        name,
        settings,
        table: table.clone(),
        surfaces: names,
        parameters: vec![(PAUSED.into(), Kind::Bool), (SPEED.into(), Kind::Double)],
        live: false,
        time: true,
        metadata: vec![("mode", "replay".into()), ("step_rate_hz", recording.config.fleet.step_rate_hz.to_string())],
    };
    let view = View::start(setup)?;
    on_start(view.addr());
    let mut player = Player { paused: false, speed, played_ns: 0.0, at: Instant::now() };
    let mut report = ReplayViewReport::default();
    // The run's time, as `replay --publish` keeps it: log time on the
    // host's clock, the node's stamps in a simulated run (its outputs and
    // diagnostics all carry them).
    let simulated = recording.simulated_time();
    let mut first: Option<u64> = None;
    let mut pace_ns = 0u64;
    let stopped = |stop: &AtomicBool| stop.load(Ordering::Relaxed);
    let truncated = recording.for_each_message(|m| {
        let Some(&channel) = channels.get(&*m.topic) else { return true };
        let key = if simulated { m.publish_time_ns.max(pace_ns) } else { m.log_time_ns };
        pace_ns = key;
        let due = key.saturating_sub(*first.get_or_insert(key)) as f64;
        loop {
            player.serve(&view);
            if stopped(&stop) {
                return false;
            }
            let now = player.now_ns();
            if now >= due {
                break;
            }
            let wait = if player.paused { 20e6 } else { ((due - now) / player.speed).min(20e6) };
            std::thread::sleep(Duration::from_nanos(wait as u64));
        }
        report.played_s = due * 1e-9;
        view.offer_cdr(channel, m.publish_time_ns, m.data.to_vec());
        report.served += 1;
        true
    })?;
    report.ended = !stopped(&stop);
    if let Some(why) = truncated {
        eprintln!("freeplay replay: note: the recording ends early: {why}");
    }
    while hold && !stopped(&stop) {
        player.serve(&view);
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(report)
}
