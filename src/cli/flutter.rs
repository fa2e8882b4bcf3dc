//! `freeplay flutter`: linear flutter and divergence speeds.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde_json::json;

use super::{print_json, ModelArgs, UsageError};
use freeplay::analysis::{eigenvalues, flutter_analysis, FlutterSearch};

#[derive(Debug, Args)]
pub struct FlutterArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Highest reduced velocity searched.
    #[arg(long, default_value_t = 10.0)]
    pub max_speed: f64,
    /// Sweep step before bisection.
    #[arg(long, default_value_t = 1e-3)]
    pub sweep_step: f64,
    /// Bisection tolerance on V.
    #[arg(long, default_value_t = 1e-10)]
    pub tolerance: f64,
    /// Also write every eigenvalue over V (speed, re, im per row) to this CSV,
    /// sampled at `--sweep-step`·10.
    #[arg(long, value_name = "FILE")]
    pub eigenvalues_csv: Option<PathBuf>,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &FlutterArgs) -> anyhow::Result<()> {
    let params = args.model.params()?;
    let stiffness = args.model.stiffness.compile().map_err(|e| UsageError(e.to_string()))?;
    let slope = stiffness.linearisation_slope();
    let search = FlutterSearch { max_speed: args.max_speed, step: args.sweep_step, tolerance: args.tolerance };
    if !(search.step > 0.0 && search.max_speed > search.step && search.tolerance > 0.0) {
        return Err(UsageError("need 0 < --sweep-step < --max-speed and --tolerance > 0".into()).into());
    }
    let result = flutter_analysis(&params, slope, &search)?;
    let at_flutter = match result.flutter_speed {
        Some(v) => eigenvalues(&params, v, slope)?,
        None => Vec::new(),
    };
    if let Some(path) = &args.eigenvalues_csv {
        let mut out = std::io::BufWriter::new(std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?);
        writeln!(out, "speed,re,im")?;
        let step = 10.0 * args.sweep_step;
        let n = (args.max_speed / step).round() as usize;
        for i in 1..=n {
            let v = i as f64 * step;
            for z in eigenvalues(&params, v, slope)? {
                writeln!(out, "{v},{},{}", z.re, z.im)?;
            }
        }
        out.flush().with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        return print_json(&json!({
            "flutter_speed": result.flutter_speed,
            "flutter_frequency": result.flutter_frequency,
            "divergence_speed": result.divergence_speed,
            "spring_slope": result.spring_slope,
            "stiffness": args.model.stiffness.to_string(),
            "params": params,
            "search": result.search,
            "eigenvalues_at_flutter": at_flutter.iter().map(|z| [z.re, z.im]).collect::<Vec<_>>(),
        }));
    }
    println!("Linear flutter analysis ({})", args.model.describe());
    println!("  linearised with spring slope {} (the law's slope {})", slope,
        if stiffness.is_smooth() { "at zero deflection" } else { "outside the gap" });
    match (result.flutter_speed, result.flutter_frequency) {
        (Some(v), Some(w)) => println!("  flutter speed     V_f = {v:.7}   (frequency ω/ω_θ = {w:.5})"),
        _ => println!("  flutter speed     none below V = {}", args.max_speed),
    }
    match result.divergence_speed {
        Some(v) => println!("  divergence speed  V_d = {v:.7}"),
        None => println!("  divergence speed  none below V = {}", args.max_speed),
    }
    if args.eigenvalues_csv.is_some() {
        println!("  eigenvalues written to {}", args.eigenvalues_csv.as_ref().map(|p| p.display().to_string()).unwrap_or_default());
    }
    Ok(())
}
