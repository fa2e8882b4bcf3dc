//! `freeplay detector-eval`: the online detector scored against the offline classifier.

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;

use super::{print_json, UsageError};
use freeplay::analysis::evaluate::{evaluate, held_out_set, labelled_set};

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Length of each time history, τ.
    #[arg(long, default_value_t = 1e5)]
    pub duration: f64,
    /// Cubic-section speeds as START:END:STEP.
    #[arg(long, default_value = "0.5:4.2:0.05")]
    pub speeds: String,
    /// Which cases: `labelled` (what the defaults were tuned on) or
    /// `held-out` (other free plays, release pitches, raps, and three times
    /// the sensor noise; `--speeds` does not apply).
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
    };
    let bar = if !args.json && std::io::stderr().is_terminal() {
        let bar = ProgressBar::new(cases.len() as u64);
        bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} cases, {eta} left").expect("valid template"));
        bar
    } else {
        ProgressBar::hidden()
    };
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
