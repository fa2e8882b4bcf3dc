//! `freeplay detector-eval`: the online detector scored against the offline classifier.

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;

use super::{print_json, UsageError};
use freeplay::analysis::evaluate::{evaluate, held_out_set, labelled_set};
use freeplay::analysis::flights::{evaluate_flights, ramp_set, turbulence_set, Flight};

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Length of each time history, τ.
    #[arg(long, default_value_t = 1e5)]
    pub duration: f64,
    /// Cubic-section speeds as START:END:STEP.
    #[arg(long, default_value = "0.5:4.2:0.05")]
    pub speeds: String,
    /// Which cases: `labelled` (what the defaults were tuned on),
    /// `held-out` (other free plays, release pitches, raps, and three times
    /// the sensor noise), or flights on the node's own fleet at 1 kHz:
    /// `ramps` (airspeed ramps of 0.5–3 m/s² through the free play's onset
    /// and the linear flutter boundary, with and without raps) and
    /// `turbulence` (light, moderate and severe, at stable airspeeds and
    /// above the free play's onset). `--speeds` and `--duration` apply to
    /// the first two only; docs/analysis.md has how each flight is labelled.
    #[arg(long, value_enum, default_value_t = CaseSet::Labelled)]
    pub set: CaseSet,
    /// Print one JSON object instead of the report.
    #[arg(long)]
    pub json: bool,
    /// List every case, not only the disagreements.
    #[arg(long)]
    pub all: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CaseSet {
    Labelled,
    HeldOut,
    Ramps,
    Turbulence,
}

/// Parses START:END:STEP into the grid (END included within half a step).
pub fn parse_range(text: &str) -> Result<Vec<f64>, UsageError> {
    let parts: Vec<f64> = text.split(':').map(|p| p.trim().parse::<f64>()).collect::<Result<_, _>>()
        .map_err(|_| UsageError(format!("`{text}`: expected START:END:STEP numbers")))?;
    let [start, end, step] = parts[..] else { return Err(UsageError(format!("`{text}`: expected START:END:STEP"))) };
    if !(step > 0.0 && end >= start && start >= 0.0 && ((end - start) / step) < 1e6) {
        return Err(UsageError(format!("`{text}`: need 0 <= START <= END and STEP > 0")));
    }
    let n = ((end - start) / step + 0.5).floor() as usize;
    Ok((0..=n).map(|i| ((start + i as f64 * step) * 1e9).round() / 1e9).collect())
}

pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let speeds = parse_range(&args.speeds)?;
    if !(args.duration > 100.0) {
        return Err(UsageError("--duration must exceed 100".into()).into());
    }
    let cases = match args.set {
        CaseSet::Labelled => labelled_set(&speeds)?,
        CaseSet::HeldOut => held_out_set()?,
        CaseSet::Ramps => return run_flights(args, "ramps", ramp_set()),
        CaseSet::Turbulence => return run_flights(args, "turbulence", turbulence_set()),
    };
    let bar = progress_bar(args, cases.len(), "cases");
    let report = evaluate(&cases, args.duration, &|| bar.inc(1))?;
    bar.finish_and_clear();
    if args.json {
        return print_json(&serde_json::to_value(&report)?);
    }
    let noise = report.cases.iter().map(|r| r.case.sensor_noise_rad).fold(0.0, f64::max);
    println!("Online detector vs offline classifier: {} {} cases (τ = {} each; half with {noise:e} rad sensor noise)",
        report.cases.len(), if args.set == CaseSet::Labelled { "labelled" } else { "held-out" }, report.duration_tau);
    println!("  agreement {:.1} %   false alarms (any rise of the flag on a case that comes to rest) {} of {} stable cases",
        100.0 * report.agreement, report.false_alarms, report.stable_cases);
    println!("    of which on rap and step cases {} of {}; by the former figure (raised after the first half) {}",
        report.rap_false_alarms, report.rap_cases, report.false_alarms_after_first_half);
    match (report.latency_cycles_median, report.latency_cycles_max) {
        (Some(m), Some(x)) => println!("  LCO flagged after settling: median {m:.1} cycles, worst {x:.1} (LCO state itself: median {:.1}, worst {:.1})",
            report.lco_state_latency_cycles_median.unwrap_or(f64::NAN), report.lco_state_latency_cycles_max.unwrap_or(f64::NAN)),
        _ => println!("  LCO latency: no periodic case detected"),
    }
    println!("\n  classifier \\ detector   STABLE    LCO  IRREGULAR  DIVERGENT");
    for (name, row) in ["rest", "periodic", "quasi_periodic", "chaotic", "divergent"].iter().zip(report.confusion) {
        println!("  {name:<22} {:>6} {:>6} {:>10} {:>10}", row[0], row[1], row[2], row[3]);
    }
    let listed: Vec<_> = report.cases.iter().filter(|r| args.all || !r.agrees || r.false_alarm || r.transient_flag).collect();
    if !listed.is_empty() {
        println!("\n  {}:", if args.all { "cases" } else { "disagreements" });
        for r in listed {
            let commands: Vec<String> = r.case.commands.iter().map(|c| c.to_string()).collect();
            println!("    {:<22} V = {:<6} noise {:<7} {:<28} class {:?}({}) detector {}({}) changes {}{}",
                r.case.law.to_string(), r.case.speed, r.case.sensor_noise_rad, if commands.is_empty() { "release".to_string() } else { commands.join(",") },
                r.class, r.period, r.detector_state.name(), r.detector_period, r.state_changes,
                if r.false_alarm { "  FALSE ALARM" } else { "" });
        }
    }
    Ok(())
}

fn progress_bar(args: &EvalArgs, len: usize, what: &str) -> ProgressBar {
    if !args.json && std::io::stderr().is_terminal() {
        let bar = ProgressBar::new(len as u64);
        bar.set_style(ProgressStyle::with_template(&format!("{{bar:40}} {{pos}}/{{len}} {what}, {{eta}} left")).expect("valid template"));
        bar
    } else {
        ProgressBar::hidden()
    }
}

/// The flight sets: flown on the node's `Fleet`, scored from the pitch
/// (freeplay::analysis::flights).
fn run_flights(args: &EvalArgs, set: &'static str, flights: Vec<Flight>) -> anyhow::Result<()> {
    let bar = progress_bar(args, flights.len(), "flights");
    let report = evaluate_flights(set, &flights, &|| bar.inc(1))?;
    bar.finish_and_clear();
    if args.json {
        return print_json(&serde_json::to_value(&report)?);
    }
    println!("Online detector on {} {set} flights (the node's fleet at 1 kHz, labels from the pitch: docs/analysis.md)", report.flights);
    println!("  false alarms (a rise of the flag where the noise-free system is stable): {} of {} flights{}", report.false_alarms, report.stable_flights,
        if set == "turbulence" { format!(", of which in severe turbulence {}", report.false_alarms_severe) } else { String::new() });
    println!("  sustained oscillations: {} flagged of {} ({} missed)", report.events - report.misses, report.events, report.misses);
    match (report.latency_median_s, report.latency_max_s) {
        (Some(m), Some(x)) => println!("  latency from the oscillation's start (or its rap): median {m:.1} s, worst {x:.1} s"),
        _ => println!("  latency: no oscillation flagged"),
    }
    if report.damping_flights > 0 {
        println!("  published damping after 20 s (median) within max(0.02, 30 %) of the model's mode: {} of {} linear-law flights", report.damping_within, report.damping_flights);
    }
    let listed: Vec<_> = report.results.iter().filter(|r| args.all || r.false_alarm_at_s.is_some() || r.events.iter().any(|e| !e.flagged || e.latency_s.is_some_and(|l| l > 3.0))).collect();
    if !listed.is_empty() {
        println!("\n  {}:", if args.all { "flights" } else { "false alarms, misses and flags later than 3 s" });
        for r in listed {
            let events: Vec<String> = r.events.iter().map(|e| format!("{:.0}–{:.0} s {}", e.start_s, e.end_s, e.latency_s.map_or("MISSED".to_string(), |l| format!("flagged after {l:.1} s")))).collect();
            let damping = match (r.damping_median_after_20_s, r.true_damping) {
                (Some(z), Some(t)) => format!("; ζ {z:.3} (model {t:.3})"),
                _ => String::new(),
            };
            println!("    {}: {}{}{damping}", r.flight.name, r.false_alarm_at_s.map_or(String::new(), |t| format!("FALSE ALARM at {t:.1} s; ")), if events.is_empty() { "no sustained oscillation".to_string() } else { events.join(", ") });
        }
    }
    Ok(())
}
