//! `freeplay classify`: the offline classifier on one time history, with
//! the evidence that decided it, in words, JSON or a plot (the thesis'
//! §4.5 panels: pitch over the window, spectrum, autocorrelation, Poincaré
//! section).

use std::path::PathBuf;

use clap::Args;
use plotters::prelude::*;
use serde_json::json;

use super::{print_json, AdaptiveMethod, ModelArgs, TurbulenceArgs, UsageError};
use freeplay::analysis::classify::{
    ClassifierObserver, Classification, Evidence, ResponseClass, LYAPUNOV_CHAOS_THRESHOLD, POINCARE_TOLERANCE,
};
use freeplay::analysis::history::{simulate, SimulationReport, SimulationSpec, FIXED_POINT_TOLERANCE};

#[derive(Debug, Args)]
#[command(
    allow_negative_numbers = true,
    after_help = "Examples:\n  freeplay classify --stiffness cubic:0.01,50 --speed 3.0 --plot chaos.png\n  freeplay classify --stiffness freeplay:0.5 --speed 1.4 --json"
)]
pub struct ClassifyArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Reduced velocity V = U/(b ω_θ).
    #[arg(long)]
    pub speed: f64,
    /// Length of the run in τ (the thesis ran 3e5).
    #[arg(long, default_value_t = 3e5)]
    pub duration: f64,
    /// Start of the steady window in τ (default: the last half).
    #[arg(long, value_name = "TAU")]
    pub transient: Option<f64>,
    /// Integrator.
    #[arg(long, value_enum, default_value_t = AdaptiveMethod::Auto)]
    pub method: AdaptiveMethod,
    /// Relative tolerance (default: the method's, as in `sweep`).
    #[arg(long)]
    pub rtol: Option<f64>,
    /// Absolute tolerance (default: the method's).
    #[arg(long)]
    pub atol: Option<f64>,
    #[command(flatten)]
    pub turbulence: TurbulenceArgs,
    /// Draw the evidence (pitch, spectrum, autocorrelation, Poincaré section) to FILE.png.
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// Print one JSON object instead of the report (with --plot, the plot is drawn too).
    #[arg(long)]
    pub json: bool,
}

fn class_name(c: &Classification) -> String {
    match c.class {
        ResponseClass::Periodic => format!("periodic({})", c.period),
        ResponseClass::QuasiPeriodic => "quasi_periodic".into(),
        other => format!("{other:?}").to_lowercase(),
    }
}

fn run_sized<const S: usize>(spec: &SimulationSpec) -> anyhow::Result<(SimulationReport, Evidence)> {
    // The same sampling as the classifier inside `simulate`, kept here for the plot.
    let mut evidence = ClassifierObserver::new(spec.steady_from_tau(), 0.25);
    let report = simulate::<S, _>(spec, &mut evidence)?;
    Ok((report, evidence.evidence()))
}

pub fn run(args: &ClassifyArgs) -> anyhow::Result<()> {
    let params = args.model.params()?;
    let smooth = args.model.stiffness.compile().map_err(|e| UsageError(e.to_string()))?.is_smooth();
    let chosen = args.method.resolve((!smooth).then_some(&args.model.stiffness))?;
    let defaults = chosen.default_tolerances();
    let method = chosen.method(args.rtol.unwrap_or(defaults.rtol), args.atol.unwrap_or(defaults.atol));
    if let Some(path) = &args.plot {
        if path.extension().and_then(|e| e.to_str()) != Some("png") {
            return Err(UsageError(format!("--plot {}: the plot is a PNG (FILE.png)", path.display())).into());
        }
    }
    let mut spec = SimulationSpec {
        params,
        theta0_rad: args.model.theta0_deg.to_radians(),
        transient_tau: args.transient,
        method,
        ..SimulationSpec::thesis(args.model.stiffness, args.speed, args.duration)
    };
    args.turbulence.apply(&mut spec)?;
    let (report, evidence) = freeplay::dispatch_state_size!(params.inflow_states, run_sized(&spec),
        else Err(UsageError(format!("unsupported N = {}", params.inflow_states)).into()))
    .map_err(super::flag_errors_as_usage)?;
    let c = report.classification.as_ref().expect("analysis is on");
    if let Some(path) = &args.plot {
        plot(&report, c, &evidence, &args.model.stiffness.to_string(), path)?;
    }
    if args.json {
        return print_json(&json!({
            "speed": report.speed,
            "stiffness": args.model.stiffness.to_string(),
            "method": spec.method,
            "window_tau": report.steady.window_tau,
            "fixed_points": report.steady.pitch_peaks,
            "classification": c,
            "detector": report.detector,
            "turbulence": spec.turbulence,
            "response": report.response,
            "poincare_points": evidence.poincare.len(),
            "plot": args.plot,
        }));
    }
    let s = &report.steady;
    println!("Classification at V = {} ({}), steady window τ ∈ [{}, {}]", report.speed, args.model.describe(), s.window_tau[0], s.window_tau[1]);
    println!("  class: {}   decided by: {}", class_name(c), c.decided_by);
    let shown: Vec<String> = s.pitch_peaks.iter().take(6).map(|p| format!("{p:.8}")).collect();
    println!("  fixed points     {} distinct pitch extrema (equal within {FIXED_POINT_TOLERANCE:e} rad) of {}: {}{}",
        c.fixed_points, s.extrema_count, shown.join(", "), if s.pitch_peaks.len() > 6 { ", …" } else { "" });
    println!("  Poincaré section {} distinct points (within {POINCARE_TOLERANCE:e} rad) of {} crossings of h̄′ = 0 with h̄″ > 0",
        c.poincare_points, evidence.poincare.len());
    println!("  spectrum         dominant ω = {:.4} ω_θ, {} peaks above 1 % of the largest", c.dominant_frequency, c.spectral_peaks);
    println!("  autocorrelation  first peak {:.4} at lag {:.3} τ (1 at the period of a periodic signal)", c.autocorrelation_peak, c.autocorrelation_lag_tau);
    if c.lyapunov.is_finite() {
        println!("  Lyapunov         λ = {:.3e} per τ (chaotic above {LYAPUNOV_CHAOS_THRESHOLD:e})", c.lyapunov);
    } else {
        println!("  Lyapunov         not needed (one fixed point, or the run diverged)");
    }
    if let Some(d) = &report.detector {
        println!("  online detector  {}{} at the end (first reached at τ = {:.1})", d.state.name(),
            if d.period > 0 { format!(" period {}", d.period) } else { String::new() }, d.first_reached_tau);
    }
    if let Some(path) = &args.plot {
        println!("  evidence plotted to {}", path.display());
    }
    Ok(())
}

/// The four panels a reader classifies by: pitch over (the end of) the
/// window, amplitude spectrum (log scale), autocorrelation, Poincaré section.
fn plot(report: &SimulationReport, c: &Classification, e: &Evidence, law: &str, path: &PathBuf) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (1200, 860)).into_drawing_area();
    root.fill(&WHITE)?;
    let (title, body) = root.split_vertically(40);
    title.titled(&format!("V = {}, {law}: {} (by {})", report.speed, class_name(c), c.decided_by), ("sans-serif", 24))?;
    let panels = body.split_evenly((2, 2));
    let range = |v: &mut dyn Iterator<Item = f64>| {
        let (lo, hi) = v.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(x), hi.max(x)));
        if lo.is_finite() && hi > lo { (lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo)) } else if lo.is_finite() { (lo - 1e-6, lo + 1e-6) } else { (-1.0, 1.0) }
    };

    // Pitch: the last 20 dominant periods of the window (or all of it).
    let shown = if c.dominant_frequency > 0.0 { ((20.0 * 2.0 * std::f64::consts::PI / c.dominant_frequency) / e.sample_tau) as usize } else { e.pitch.len() };
    let start = e.pitch.len().saturating_sub(shown.max(16));
    let series: Vec<(f64, f64)> = e.pitch[start..].iter().enumerate().map(|(i, &p)| (e.first_sample_tau + (start + i) as f64 * e.sample_tau, p)).collect();
    let (t0, t1) = (series.first().map_or(0.0, |p| p.0), series.last().map_or(1.0, |p| p.0.max(p.0 + 1e-9)));
    let (p0, p1) = range(&mut series.iter().map(|p| p.1));
    let mut chart = ChartBuilder::on(&panels[0]).caption("pitch θ (end of the steady window)", ("sans-serif", 18)).margin(12)
        .x_label_area_size(40).y_label_area_size(70).build_cartesian_2d(t0..t1, p0..p1)?;
    chart.configure_mesh().x_desc("τ").y_desc("θ, rad").draw()?;
    chart.draw_series(LineSeries::new(series, BLUE))?;
    // The fixed points, when few enough to read.
    for &peak in report.steady.pitch_peaks.iter().filter(|_| report.steady.pitch_peaks.len() <= 16) {
        if peak >= p0 && peak <= p1 {
            chart.draw_series(LineSeries::new([(t0, peak), (t1, peak)], RED.mix(0.35)))?;
        }
    }

    // Spectrum up to 4× the dominant frequency.
    let omega_max = if c.dominant_frequency > 0.0 { 4.0 * c.dominant_frequency } else { e.spectrum.last().map_or(1.0, |s| s.0) };
    let spectrum: Vec<(f64, f64)> = e.spectrum.iter().copied().filter(|s| s.0 > 0.0 && s.0 <= omega_max).collect();
    let a_max = spectrum.iter().map(|s| s.1).fold(f64::MIN_POSITIVE, f64::max);
    let floor = a_max * 1e-6;
    let mut chart = ChartBuilder::on(&panels[1]).caption(format!("amplitude spectrum ({} peaks above 1 %)", c.spectral_peaks), ("sans-serif", 18))
        .margin(12).x_label_area_size(40).y_label_area_size(70)
        .build_cartesian_2d(0.0..omega_max.max(1e-9), (floor..a_max * 2.0).log_scale())?;
    chart.configure_mesh().x_desc("ω/ω_θ").y_desc("|FFT|").y_label_formatter(&|v| format!("{v:.0e}")).draw()?;
    chart.draw_series(LineSeries::new(spectrum.into_iter().map(|(w, a)| (w, a.max(floor))), BLUE))?;

    // Autocorrelation over the first 20 periods of lag.
    let lag_max = if c.dominant_frequency > 0.0 { 20.0 * 2.0 * std::f64::consts::PI / c.dominant_frequency } else { e.autocorrelation.last().map_or(1.0, |r| r.0) };
    let curve: Vec<(f64, f64)> = e.autocorrelation.iter().copied().filter(|r| r.0 <= lag_max).collect();
    let mut chart = ChartBuilder::on(&panels[2]).caption(format!("autocorrelation (first peak {:.3})", c.autocorrelation_peak), ("sans-serif", 18))
        .margin(12).x_label_area_size(40).y_label_area_size(70).build_cartesian_2d(0.0..lag_max.max(1e-9), -1.05..1.05)?;
    chart.configure_mesh().x_desc("lag, τ").y_desc("r").draw()?;
    chart.draw_series(LineSeries::new(curve, BLUE))?;

    // Poincaré section: θ at successive crossings, θₖ₊₁ against θₖ (a return map).
    let points: Vec<(f64, f64)> = e.poincare.windows(2).map(|w| (w[0].1, w[1].1)).collect();
    // On the window's pitch range: a periodic orbit is then a dot, not rounding noise blown up.
    let (q0, q1) = range(&mut [report.steady.pitch_min, report.steady.pitch_max].into_iter().chain(points.iter().flat_map(|p| [p.0, p.1])));
    let mut chart = ChartBuilder::on(&panels[3]).caption(format!("Poincaré return map ({} distinct points)", c.poincare_points), ("sans-serif", 18))
        .margin(12).x_label_area_size(40).y_label_area_size(70).build_cartesian_2d(q0..q1, q0..q1)?;
    chart.configure_mesh().x_desc("θ at crossing k, rad").y_desc("θ at crossing k + 1").draw()?;
    chart.draw_series(points.iter().map(|&p| Circle::new(p, 2, BLUE.filled())))?;
    root.present()?;
    Ok(())
}
