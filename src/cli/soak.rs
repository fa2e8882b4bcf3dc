//! `freeplay bench --soak MINUTES`: the live node under a long load
//! (issue 18). Figures are printed, never asserted, except that the
//! recording must replay bit for bit.
//!
//! - The node is this executable's `freeplay run` in a child process, as a
//!   user runs it: N surfaces (100) at 1 kHz, recording with rotation
//!   (every 5 minutes), its local iceoryx2 samples on.
//! - This process drives it over DDS on loopback: the airspeed and every
//!   surface's command, each at 50 Hz, one message in ten out of range or
//!   NaN (in turn: NaN, negative, absurd).
//! - It samples the child's resident set (`VmRSS` in /proc) every second.
//!   Warm-up is the first sixth of the run, at most 5 minutes; the growth
//!   is the largest RSS after it less the RSS when it ends, and the trend
//!   is a least-squares slope over the samples after it.
//! - At the end: queue and record drops, overruns, inputs refused against
//!   bad inputs sent (from the node's `--summary-json`), then `replay
//!   --check` of every rotated part together (each part holds its run from
//!   where the previous ended: replay needs them in a row, and checks every
//!   message of each).
//!
//! States are published (and recorded) every 10th step, 100 Hz a surface:
//! 10,000 state messages a second for 100 surfaces, which RustDDS on this
//! 2-core host sustains beside the load; the capacity benchmark
//! (bench-node.sh) measures the step load itself.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use serde_json::{json, Value};

use super::print_json;
use freeplay::config::NodeSettings;
use freeplay::msgs::{Airspeed, Header, SurfaceCommand, Time};
use freeplay::node::dds;
use freeplay::topics::Role;

/// What the soak runs (from `freeplay bench --soak …`).
#[derive(Debug, Clone)]
pub struct SoakSpec {
    pub minutes: f64,
    pub surfaces: usize,
    pub rotate_s: f64,
    pub input_rate_hz: f64,
    /// Where the recording goes (kept when given, else a temporary directory).
    pub dir: Option<PathBuf>,
    pub json: bool,
}

/// Kills the child node if the soak ends early (an error, a panic).
struct ChildGuard(Option<Child>);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Some(child) = &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// The resident set of process `pid`, bytes (None once it has gone).
fn rss_bytes(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse::<u64>().ok().map(|kib| kib * 1024)
}

fn config_toml(spec: &SoakSpec, record_dir: &Path) -> String {
    let mut toml = format!(
        "[node]\nname = \"freeplay_soak\"\nstate_decimation = 10\nstatus_rate_hz = 10.0\n\n[record]\ndir = {:?}\nmax_file_s = {}\n\n",
        record_dir.display().to_string(),
        spec.rotate_s
    );
    for i in 0..spec.surfaces {
        // Free plays from 0.05° to 2°: some rest, some in their LCO.
        let freeplay_deg = 0.05 + 1.95 * i as f64 / (spec.surfaces.max(2) - 1) as f64;
        toml.push_str(&format!("[[fleet.surfaces]]\nname = \"soak{i}\"\nstiffness = \"freeplay:{freeplay_deg:.4}\"\ntheta0_deg = 1.0\n\n"));
    }
    toml
}

/// The k-th message of a stream: good, or (every 10th) bad in turn.
fn airspeed_at(k: u64, t_s: f64) -> f64 {
    match (k % 10 == 9).then_some((k / 10) % 3) {
        Some(0) => f64::NAN,
        Some(1) => -5.0,
        Some(_) => 1.0e4,
        // 30 → 80 → 30 m/s over 10 minutes.
        None => {
            let phase = (t_s % 600.0) / 300.0;
            30.0 + 50.0 * (1.0 - (phase - 1.0).abs())
        }
    }
}

fn deflection_at(k: u64, t_s: f64, surface: usize) -> f64 {
    match (k % 10 == 9).then_some((k / 10) % 3) {
        Some(0) => f64::NAN,
        Some(1) => -(45f64.to_radians()),
        Some(_) => 1.0e3,
        // ±0.5° at 0.2 Hz, a phase a surface.
        None => 0.5f64.to_radians() * (std::f64::consts::TAU * (0.2 * t_s + surface as f64 / 17.0)).sin(),
    }
}

/// Least-squares slope of `ys` over `xs`.
fn slope(xs: &[f64], ys: &[f64]) -> f64 {
    let n = xs.len() as f64;
    if xs.len() < 2 {
        return 0.0;
    }
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxy: f64 = xs.iter().zip(ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

pub fn run(spec: &SoakSpec) -> anyhow::Result<()> {
    anyhow::ensure!(spec.minutes.is_finite() && spec.minutes > 0.0 && spec.minutes <= 24.0 * 60.0, "--soak takes 0 < MINUTES <= 1440");
    anyhow::ensure!((1..=2000).contains(&spec.surfaces), "--soak-surfaces takes 1 to 2000");
    anyhow::ensure!(spec.rotate_s.is_finite() && spec.rotate_s >= 1.0, "--soak-rotate-s takes at least 1 s");
    let duration_s = spec.minutes * 60.0;
    let temporary = spec.dir.is_none();
    let dir = spec.dir.clone().unwrap_or_else(|| std::env::temp_dir().join(format!("freeplay-soak-{}", std::process::id())));
    let record_dir = dir.join("recording");
    if record_dir.exists() {
        anyhow::ensure!(std::fs::read_dir(&record_dir)?.next().is_none(), "{} is not empty: the soak checks every file in it", record_dir.display());
    }
    std::fs::create_dir_all(&record_dir).with_context(|| format!("creating {}", record_dir.display()))?;
    let config_path = dir.join("soak.toml");
    std::fs::write(&config_path, config_toml(spec, &record_dir)).with_context(|| format!("writing {}", config_path.display()))?;
    let summary_path = dir.join("summary.json");
    let log_path = dir.join("node.log");

    // The node, confined to loopback like everything here.
    let settings = NodeSettings { name: "freeplay_soak_driver".into(), ..NodeSettings::default() };
    let domain = dds::domain_id(&settings).max(1);
    let exe = std::env::current_exe().context("finding this executable")?;
    let log = std::fs::File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
    let child = Command::new(&exe)
        .args(["run", "--duration", &duration_s.to_string(), "--config"])
        .arg(&config_path)
        .arg("--summary-json")
        .arg(&summary_path)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .with_context(|| format!("starting {} run", exe.display()))?;
    let pid = child.id();
    let mut child = ChildGuard(Some(child));
    eprintln!(
        "freeplay bench --soak: node pid {pid}, {} surfaces at 1 kHz for {:.1} min, inputs at {} Hz (1 in 10 bad), rotation every {} s, in {}",
        spec.surfaces,
        spec.minutes,
        spec.input_rate_hz,
        spec.rotate_s,
        dir.display()
    );

    // The driver: the node's own topic table, every input stream.
    let names: Vec<String> = (0..spec.surfaces).map(|i| format!("soak{i}")).collect();
    let settings = NodeSettings { domain_id: Some(domain), ..settings };
    let ctx = dds::context(&settings)?;
    let mut node = dds::node(&ctx, "freeplay_soak_driver", false)?;
    let table = settings.topics(&names);
    let air = dds::publisher::<Airspeed>(&ctx, &mut node, table.spec(Role::AirData))?;
    let commands = (0..spec.surfaces).map(|i| dds::publisher::<SurfaceCommand>(&ctx, &mut node, table.spec(Role::Command(i)))).collect::<Result<Vec<_>, _>>()?;

    let started = Instant::now();
    let warm_up_s = (duration_s / 6.0).min(300.0);
    let period = Duration::from_secs_f64(1.0 / spec.input_rate_hz);
    // Inputs start once discovery has had time (the node's first seconds).
    let first_input = Duration::from_secs(3).min(Duration::from_secs_f64(duration_s / 4.0));
    let (mut sent_good, mut sent_bad, mut publish_errors) = (0u64, 0u64, 0u64);
    let mut rss: Vec<(f64, u64)> = Vec::new();
    let mut next_rss = started;
    let mut next_print = started + Duration::from_secs(30);
    let mut k = 0u64;
    let status = loop {
        if let Some(status) = child.0.as_mut().expect("running").try_wait()? {
            break status;
        }
        let now = Instant::now();
        let elapsed = now - started;
        anyhow::ensure!(elapsed.as_secs_f64() < duration_s + 120.0, "the node did not stop 120 s after its --duration; see {}", log_path.display());
        if now >= next_rss {
            next_rss += Duration::from_secs(1);
            if let Some(bytes) = rss_bytes(pid) {
                rss.push((elapsed.as_secs_f64(), bytes));
            }
        }
        if now >= next_print {
            next_print += Duration::from_secs(30);
            let mib = rss.last().map_or(0.0, |r| r.1 as f64 / 1048576.0);
            eprintln!("freeplay bench --soak: {:5.1} of {:.1} min, node RSS {mib:.1} MiB, inputs sent {} ({} bad)", elapsed.as_secs_f64() / 60.0, spec.minutes, sent_good + sent_bad, sent_bad);
        }
        if elapsed >= first_input && elapsed.as_secs_f64() < duration_s - 0.5 {
            let t = elapsed.as_secs_f64();
            let stamp = Time::from_nanos(freeplay::node::io::unix_now_ns());
            let airspeed = airspeed_at(k, t);
            let header = Header { stamp, frame_id: "soak".into() };
            if air.publish(Airspeed { header: header.clone(), true_airspeed_m_s: airspeed, air_density_kg_m3: 0.0 }).is_err() {
                publish_errors += 1;
            }
            for (i, publisher) in commands.iter().enumerate() {
                if publisher.publish(SurfaceCommand { header: header.clone(), deflection_rad: deflection_at(k, t, i) }).is_err() {
                    publish_errors += 1;
                }
            }
            let streams = 1 + spec.surfaces as u64;
            if k % 10 == 9 {
                sent_bad += streams;
            } else {
                sent_good += streams;
            }
            k += 1;
        }
        let next_tick = started + first_input + period * k as u32;
        let wake = next_tick.min(next_rss).max(Instant::now());
        std::thread::sleep(wake - Instant::now().min(wake));
    };
    child.0 = None;
    let mut log_tail = String::new();
    if !status.success() {
        log_tail = std::fs::read_to_string(&log_path).unwrap_or_default().lines().rev().take(5).collect::<Vec<_>>().join("\n");
    }
    anyhow::ensure!(status.success(), "the node exited with {status}: {log_tail}");
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(&summary_path).with_context(|| format!("reading {}", summary_path.display()))?)?;

    // Memory after warm-up.
    let after: Vec<&(f64, u64)> = rss.iter().filter(|(t, _)| *t >= warm_up_s).collect();
    let at_warm_up = after.first().map_or(0, |r| r.1);
    let max_after = after.iter().map(|r| r.1).max().unwrap_or(0);
    let final_rss = after.last().map_or(0, |r| r.1);
    let xs: Vec<f64> = after.iter().map(|r| r.0 / 3600.0).collect();
    let ys: Vec<f64> = after.iter().map(|r| r.1 as f64 / 1048576.0).collect();
    let trend = slope(&xs, &ys);

    // Every part, in a row, bit for bit.
    let mut parts: Vec<PathBuf> = std::fs::read_dir(&record_dir)?.flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|e| e == "mcap")).collect();
    parts.sort();
    eprintln!("freeplay bench --soak: the node stopped; replay --check of {} parts …", parts.len());
    let checked = Instant::now();
    let recording = freeplay::record::replay::Recording::open(&parts)?;
    let check = freeplay::record::replay::check(&recording)?;
    let check_s = checked.elapsed().as_secs_f64();
    let bytes: u64 = parts.iter().map(|p| std::fs::metadata(p).map_or(0, |m| m.len())).sum();
    let mib = |b: u64| b as f64 / 1048576.0;
    let result = json!({
        "minutes": spec.minutes,
        "surfaces": spec.surfaces,
        "step_rate_hz": 1000,
        "input_rate_hz": spec.input_rate_hz,
        "rotate_s": spec.rotate_s,
        "warm_up_s": warm_up_s,
        "rss_samples": rss.len(),
        "rss_at_warm_up_mib": mib(at_warm_up),
        "rss_max_after_warm_up_mib": mib(max_after),
        "rss_final_mib": mib(final_rss),
        "rss_growth_after_warm_up_mib": mib(max_after.saturating_sub(at_warm_up)),
        "rss_trend_mib_per_hour": trend,
        // Every sample, [seconds, MiB]: where growth happens (rotations, warm-up).
        "rss_series_mib": rss.iter().map(|&(t, b)| [t, mib(b)]).collect::<Vec<_>>(),
        "steps": summary["steps"],
        "overruns": summary["overruns"],
        "worst_lateness_us": summary["worst_lateness_us"],
        "period_p99_us": summary["period_p99_us"],
        "busy_p99_us": summary["busy_p99_us"],
        "queue_drops": summary["queue_drops"],
        "record_drops": summary["recording"]["drops"],
        "recorder_stopped": summary["recording"]["stopped"],
        "inputs_sent_good": sent_good,
        "inputs_sent_bad": sent_bad,
        "publish_errors": publish_errors,
        "inputs_accepted": summary["inputs_accepted"],
        "inputs_rejected": summary["inputs_rejected"],
        "parts": parts.len(),
        "recording_mib": mib(bytes),
        "replay_identical": check.identical,
        "replay_steps": check.steps,
        "replay_messages_compared": check.messages_compared,
        "replay_truncated": check.truncated,
        "replay_s": check_s,
        "dir": if temporary { Value::Null } else { json!(dir) },
    });
    if temporary {
        let _ = std::fs::remove_dir_all(&dir);
    }
    anyhow::ensure!(check.identical, "the soak's recording does not replay bit for bit: {:?} ({})", check.first_mismatch, result);
    if spec.json {
        return print_json(&result);
    }
    let mut out = std::io::stdout().lock();
    writeln!(out, "freeplay soak: {} surfaces at 1 kHz for {:.1} min, inputs at {} Hz (1 in 10 bad), rotation every {} s", spec.surfaces, spec.minutes, spec.input_rate_hz, spec.rotate_s)?;
    writeln!(out, "  node RSS after a {warm_up_s:.0} s warm-up: {:.2} MiB, max {:.2} MiB, final {:.2} MiB: growth {:.3} MiB (trend {trend:+.2} MiB/h)", mib(at_warm_up), mib(max_after), mib(final_rss), mib(max_after.saturating_sub(at_warm_up)))?;
    writeln!(out, "  steps {}, overruns {}, worst lateness {} µs; queue drops {}, record drops {}", summary["steps"], summary["overruns"], summary["worst_lateness_us"], summary["queue_drops"], summary["recording"]["drops"])?;
    writeln!(out, "  inputs sent {} good + {} bad; node accepted {}, refused {}", sent_good, sent_bad, summary["inputs_accepted"], summary["inputs_rejected"])?;
    writeln!(out, "  recording: {} parts, {:.0} MiB; replay --check of all: {} ({} steps, {} messages, {check_s:.0} s)", parts.len(), mib(bytes), if check.identical { "identical" } else { "DIFFERENT" }, check.steps, check.messages_compared)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_input_in_ten_is_bad_and_the_good_ones_are_in_range() {
        let bad = (0..1000u64).filter(|&k| !(0.0..=100.0).contains(&airspeed_at(k, k as f64 * 0.02))).count();
        assert_eq!(bad, 100);
        let bad = (0..1000u64).filter(|&k| !(deflection_at(k, k as f64 * 0.02, 3).abs() < 0.01)).count();
        assert_eq!(bad, 100);
    }

    #[test]
    fn slope_of_a_line() {
        let xs = [0.0, 1.0, 2.0, 3.0];
        let ys = [1.0, 3.0, 5.0, 7.0];
        assert!((slope(&xs, &ys) - 2.0).abs() < 1e-12);
        assert_eq!(slope(&[1.0], &[5.0]), 0.0);
    }
}
