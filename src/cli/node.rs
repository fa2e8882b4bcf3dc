//! `freeplay run`: the node (the driver is `cli::drive`).

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::Context as _;
use clap::Args;

use super::UsageError;
use freeplay::config::RealTimeFactor;

/// SIGINT/SIGTERM set the returned flag (signal-hook's async-signal-safe
/// handler stores to it directly); the node and the tools poll it.
pub fn stop_flag() -> Arc<AtomicBool> {
    stop_flag_with(true)
}

/// The stop flag; with `second_exits`, a second signal exits at once (not
/// for the terminal UI, which must restore the terminal on its way out).
pub fn stop_flag_with(second_exits: bool) -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // A second signal while the first's orderly stop is under way (a
        // slow disk flushing the recording) exits at once, with 128 + the
        // signal as a shell reports it. The recording is then left as a
        // crash leaves it: readable up to its last complete chunk (closed
        // every 0.5 s). The conditional exit is registered first, so the
        // first signal only sets the flag.
        if second_exits {
            if let Err(e) = signal_hook::flag::register_conditional_shutdown(signal, 128 + signal, stop.clone()) {
                eprintln!("freeplay: warning: cannot handle a second signal {signal} ({e})");
            }
        }
        if let Err(e) = signal_hook::flag::register(signal, stop.clone()) {
            eprintln!("freeplay: warning: cannot handle signal {signal} ({e}); stop with SIGKILL");
        }
    }
    stop
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// TOML configuration (see launch-scripts/freeplay.toml); default: the
    /// built-in stabilator with a 0.3° free play.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Stop after this much simulated time, seconds (default: until SIGINT/SIGTERM).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Step this many times faster than the wall clock (0.5 is slow
    /// motion), or `max`: as fast as the host allows. Any factor but 1
    /// turns simulated time on. Overrides `[node] real_time_factor`.
    #[arg(long, value_name = "F|max")]
    pub real_time_factor: Option<RealTimeFactor>,
    /// Simulated time even at factor 1: `/clock` (rosgraph_msgs/Clock, every
    /// 1/`[node] clock_rate_hz` s of it) and every stamp in it; the
    /// recording's log times stay the host's. Drivers with `use_sim_time`
    /// (`freeplay drive`) follow `/clock`.
    #[arg(long)]
    pub sim_time: bool,
    /// Take the first step when the first valid airspeed arrives (not at
    /// once): the driver sets the start. Needs simulated time (`--sim-time`
    /// or a factor other than 1). Also `[node] start_on_input`.
    #[arg(long)]
    pub start_on_input: bool,
    /// Record to MCAP in this directory (default: `[record] dir` of the config, `recordings/`).
    #[arg(long, value_name = "DIR", conflicts_with = "no_record")]
    pub record_dir: Option<PathBuf>,
    /// Do not record.
    #[arg(long)]
    pub no_record: bool,
    /// No live view (the Foxglove WebSocket server and page, `[view]`).
    #[arg(long, conflicts_with = "view_listen")]
    pub no_view: bool,
    /// Serve the live view here (default `[view] listen`, 127.0.0.1:8765;
    /// port 0 picks a free one, printed at start). Not loopback: anyone who
    /// reaches it can fly the node (docs/view.md).
    #[arg(long, value_name = "ADDR:PORT")]
    pub view_listen: Option<String>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Write the run's summary (steps, overruns, period percentiles, …) as JSON here.
    #[arg(long, value_name = "FILE")]
    pub summary_json: Option<PathBuf>,
}

pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let mut config = super::load_config(args.config.as_deref())?;
    if args.no_view {
        config.view.enabled = Some(false);
    }
    if let Some(listen) = &args.view_listen {
        config.view.listen = listen.clone();
    }
    if args.print_config {
        // What `run` would refuse is refused here too (a surface name that
        // is no ROS 2 name token printed fine, then `run` exited 2).
        config.validate().map_err(|e| UsageError(e.to_string()))?;
        print!("{}", toml::to_string(&config)?);
        return Ok(());
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(UsageError("--duration must be positive".into()).into());
        }
    }
    if let Some(dir) = &args.record_dir {
        config.record.dir = dir.clone();
    }
    if let Some(factor) = args.real_time_factor {
        config.node.real_time_factor = factor;
    }
    config.node.sim_time |= args.sim_time;
    config.node.start_on_input |= args.start_on_input;
    // Refused before the banner, which would say the node is stepping.
    config.validate().map_err(|e| UsageError(e.to_string()))?;
    let stop = stop_flag();
    let surfaces = config.fleet.surface_names();
    let listed = if surfaces.len() > 5 { format!("{}, … ({} more)", surfaces[..5].join(", "), surfaces.len() - 5) } else { surfaces.join(", ") };
    let pace = match config.node.real_time_factor {
        f if f.is_real_time() && config.node.sim_time() => " (simulated time on /clock, real-time pace)".to_string(),
        f if f.is_real_time() => String::new(),
        RealTimeFactor::Max => " (simulated time on /clock, as fast as the host allows)".to_string(),
        f => format!(" (simulated time on /clock, {f}x real time)"),
    };
    eprintln!("freeplay: node `{}` stepping {} surface(s) at {} Hz{pace}: {listed}", config.node.name, surfaces.len(), config.fleet.step_rate_hz);
    let summary = freeplay::node::run(config, args.duration, stop, !args.no_record).map_err(|e| match e {
        freeplay::node::NodeError::Config(e) => anyhow::Error::from(UsageError(e.to_string())),
        other => anyhow::Error::from(other),
    })?;
    eprintln!(
        "freeplay: stopped after {} steps: {} overruns, {} queue drops, {} inputs accepted, {} rejected; final states: {}",
        summary.steps, summary.overruns, summary.queue_drops, summary.inputs_accepted, summary.inputs_rejected,
        final_states_line(&summary.final_states)
    );
    eprintln!(
        "freeplay: step period p50 {} µs, p99 {} µs, max {} µs; worst lateness {} µs; work per step p50 {} µs, p99 {} µs, max {} µs",
        summary.period_p50_us, summary.period_p99_us, summary.period_max_us, summary.worst_lateness_us,
        summary.busy_p50_us, summary.busy_p99_us, summary.busy_max_us
    );
    if let Some(report) = &summary.recording {
        for file in &report.files {
            eprintln!("freeplay: recorded {}", file.display());
        }
        eprintln!(
            "freeplay: recording: {} messages, {:.2} MB{}; check it with `freeplay replay --check {}`",
            report.messages,
            report.bytes as f64 / 1e6,
            match (&report.stopped, report.drops) {
                (Some(_), n) => format!(", STOPPED early ({n} messages unrecorded after it)"),
                (None, 0) => String::new(),
                (None, n) => format!(", {n} DROPPED (queue full)"),
            },
            report.files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(" ")
        );
    }
    if let Some(path) = &args.summary_json {
        std::fs::write(path, serde_json::to_string_pretty(&summary)?).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(why) = summary.recording.as_ref().and_then(|r| r.stopped.as_ref()) {
        anyhow::bail!("the recorder stopped during the run ({why}); the node stepped on, and the recording ends there, sealed");
    }
    Ok(())
}

/// "stabilator STABLE" for a few surfaces; counts per state, with the
/// flagged surfaces named (at most ten), for a fleet.
fn final_states_line(states: &[(String, &'static str)]) -> String {
    if states.len() <= 5 {
        return states.iter().map(|(n, s)| format!("{n} {s}")).collect::<Vec<_>>().join(", ");
    }
    let mut counts: Vec<(&str, usize)> = Vec::new();
    for (_, s) in states {
        match counts.iter_mut().find(|(state, _)| state == s) {
            Some((_, n)) => *n += 1,
            None => counts.push((s, 1)),
        }
    }
    let mut line = counts.iter().map(|(s, n)| format!("{n} {s}")).collect::<Vec<_>>().join(", ");
    let flagged: Vec<&str> = states.iter().filter(|(_, s)| *s != "STABLE").map(|(n, _)| n.as_str()).collect();
    if !flagged.is_empty() {
        let shown = flagged.iter().take(10).copied().collect::<Vec<_>>().join(", ");
        let more = if flagged.len() > 10 { format!(", … ({} more)", flagged.len() - 10) } else { String::new() };
        line.push_str(&format!(" (not STABLE: {shown}{more})"));
    }
    line
}
