//! `freeplay sweep`: bifurcation diagrams over airspeed (and free play).

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;
use serde_json::json;

use super::eval::parse_range;
use super::{print_json, AdaptiveMethod, ModelArgs, TurbulenceArgs, UsageError};
use freeplay::analysis::classify::ResponseClass;
use freeplay::analysis::history::SimulationSpec;
use freeplay::analysis::sweep::{nonlinear_flutter_speed, sweep, SweepInit, SweepPoint, SweepSeries};
use freeplay::model::StiffnessLaw;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum InitChoice {
    /// The thesis' initial condition at every airspeed (parallel).
    Fixed,
    /// From the previous airspeed's final state, up then down (sequential).
    Continue,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum UntilChoice {
    /// Stop each run once the detector's verdict has held (capped at --duration).
    Steady,
    /// Always integrate to --duration (the thesis).
    Duration,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FreeplayLaw {
    /// The best-fit cubic of each free play (the thesis' 3-D diagram).
    Bestfit,
    /// The dead band itself.
    Deadband,
}

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct SweepArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Airspeeds as START:END:STEP (reduced velocity).
    #[arg(long, default_value = "0.5:4.2:0.01")]
    pub speeds: String,
    /// Free plays (degrees) for one diagram each, with the law --freeplay-law;
    /// without it, one diagram of --stiffness.
    #[arg(long, value_delimiter = ',')]
    pub freeplay_deg: Option<Vec<f64>>,
    /// Law used for each --freeplay-deg.
    #[arg(long, value_enum, default_value_t = FreeplayLaw::Bestfit)]
    pub freeplay_law: FreeplayLaw,
    /// Length of each run, τ (the thesis: 3e5).
    #[arg(long, default_value_t = 3e5)]
    pub duration: f64,
    #[arg(long, value_enum, default_value_t = InitChoice::Fixed)]
    pub init: InitChoice,
    #[arg(long, value_enum, default_value_t = UntilChoice::Duration)]
    pub until: UntilChoice,
    /// Integrator.
    #[arg(long, value_enum, default_value_t = AdaptiveMethod::Auto)]
    pub method: AdaptiveMethod,
    /// Relative tolerance. Default: the thesis' 1e-7 for dp45; 1e-10 for
    /// exp-adams, whose error is what its tolerance asks (dp45 at 1e-7 is held
    /// by stability to steps far shorter than its tolerance asks, so it is
    /// more accurate than 1e-7: exp-adams at 1e-10 matches or beats it).
    #[arg(long)]
    pub rtol: Option<f64>,
    /// Absolute tolerance. Default: 1e-6 for dp45 (the thesis), 1e-10 for exp-adams.
    #[arg(long)]
    pub atol: Option<f64>,
    /// Relative tolerance at and above the linear flutter speed (the thesis
    /// used MATLAB's default 1e-3 there); default: --rtol.
    #[arg(long)]
    pub rtol_above_flutter: Option<f64>,
    #[command(flatten)]
    pub turbulence: TurbulenceArgs,
    /// With --turbulence: the window over which each amplitude (half the
    /// pitch range) is taken, seconds of the physical section.
    #[arg(long, default_value_t = 0.5, help_heading = "Turbulence")]
    pub window_s: f64,
    /// Write the JSON to FILE as well.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Draw the bifurcation diagram(s) to a PNG.
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &SweepArgs) -> anyhow::Result<()> {
    let params = args.model.params()?;
    let speeds = parse_range(&args.speeds)?;
    if !(args.duration > 0.0) {
        return Err(UsageError("--duration must be positive".into()).into());
    }
    if !(args.window_s > 0.0 && args.window_s.is_finite()) {
        return Err(UsageError("--window-s must be positive".into()).into());
    }
    let laws: Vec<(Option<f64>, StiffnessLaw)> = match &args.freeplay_deg {
        None => vec![(None, args.model.stiffness)],
        Some(list) => list
            .iter()
            .map(|&d| {
                let law = match args.freeplay_law {
                    FreeplayLaw::Bestfit => StiffnessLaw::BestFit { delta_deg: d, range_deg: 3.0 },
                    FreeplayLaw::Deadband => StiffnessLaw::FreePlay { delta_deg: d },
                };
                law.compile().map_err(|e| UsageError(e.to_string()))?;
                Ok((Some(d), law))
            })
            .collect::<Result<_, UsageError>>()?,
    };
    let v_f = freeplay::analysis::flutter_analysis(&params, 1.0, &Default::default())?.flutter_speed.unwrap_or(f64::INFINITY);
    let per_run = if args.init == InitChoice::Continue { 2 * speeds.len() - 1 } else { speeds.len() };
    // Under turbulence each diagram is flown twice: in calm air and in the gusts.
    let airs: Vec<Option<freeplay::excitation::turbulence::TurbulenceSpec>> = match args.turbulence.turbulence {
        Some(t) => vec![None, Some(freeplay::excitation::turbulence::TurbulenceSpec { seed: args.turbulence.seed, ..t })],
        None => vec![None],
    };
    let bar = if !args.json && std::io::stderr().is_terminal() {
        let bar = ProgressBar::new((per_run * laws.len() * airs.len()) as u64);
        bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} airspeeds, {elapsed} elapsed, {eta} left").expect("valid template"));
        bar
    } else {
        ProgressBar::hidden()
    };
    // The first law that switches, if any (the laws compiled above).
    let switching = laws.iter().map(|(_, law)| law).find(|law| !law.compile().is_ok_and(|s| s.is_smooth()));
    let chosen = args.method.resolve(switching)?;
    let defaults = chosen.default_tolerances();
    let (rtol, atol) = (args.rtol.unwrap_or(defaults.rtol), args.atol.unwrap_or(defaults.atol));
    let method = |rtol: f64| chosen.method(rtol, atol);
    let started = std::time::Instant::now();
    let mut series = Vec::new();
    for ((delta, law), air) in laws.iter().flat_map(|l| airs.iter().map(move |a| (l, a))) {
        let mut base = SimulationSpec {
            params,
            theta0_rad: args.model.theta0_deg.to_radians(),
            until_steady: args.until == UntilChoice::Steady,
            method: method(rtol),
            ..SimulationSpec::thesis(*law, 1.0, args.duration)
        };
        args.turbulence.apply(&mut base)?;
        base.response_window_tau = args.turbulence.scaling()?.tau(args.window_s);
        if let Some(t) = args.turbulence.turbulence {
            // Calm and gusty runs alike integrate the node's way (the calm
            // one with σ_w = 0: the gust is exactly zero), so the two
            // differ by the gusts alone.
            let seeded = freeplay::excitation::turbulence::TurbulenceSpec { seed: args.turbulence.seed, ..t };
            base.turbulence = Some(air.unwrap_or(freeplay::excitation::turbulence::TurbulenceSpec { sigma_w_m_s: 0.0, ..seeded }));
        }
        let init = if args.init == InitChoice::Continue { SweepInit::Continue } else { SweepInit::Fixed };
        // Below V_f with --rtol, above with --rtol-above-flutter.
        let (below, above): (Vec<f64>, Vec<f64>) = speeds.iter().partition(|&&v| v < v_f);
        let mut points = Vec::new();
        match (args.rtol_above_flutter, init) {
            (Some(loose), SweepInit::Fixed) if !above.is_empty() => {
                points.extend(sweep(&base, *law, &below, init, &|| bar.inc(1))?);
                let base_above = SimulationSpec { method: method(loose), ..base.clone() };
                points.extend(sweep(&base_above, *law, &above, init, &|| bar.inc(1))?);
            }
            _ => points.extend(sweep(&base, *law, &speeds, init, &|| bar.inc(1))?),
        }
        series.push(SweepSeries {
            freeplay_deg: *delta,
            stiffness: law.to_string(),
            nonlinear_flutter_speed: nonlinear_flutter_speed(&points),
            turbulence: *air,
            points,
        });
    }
    bar.finish_and_clear();
    let elapsed_s = started.elapsed().as_secs_f64();
    let document = json!({
        "params": params,
        "duration": args.duration,
        "init": args.init == InitChoice::Continue,
        "until_steady": args.until == UntilChoice::Steady,
        "method": if chosen == AdaptiveMethod::ExpAdams { "exp_adams" } else { "dp45" },
        "rtol": rtol, "atol": atol, "rtol_above_flutter": args.rtol_above_flutter,
        "elapsed_s": elapsed_s,
        "series": series,
    });
    if let Some(path) = &args.out {
        std::fs::write(path, serde_json::to_string(&document)?).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.plot {
        let scale = args.turbulence.scaling()?.velocity_scale_m_s();
        if args.turbulence.turbulence.is_some() {
            plot_turbulent(&series, scale, args.window_s, path).with_context(|| format!("drawing {}", path.display()))?;
        } else {
            plot(&series, path).with_context(|| format!("drawing {}", path.display()))?;
        }
    }
    if args.json {
        return print_json(&document);
    }
    println!("Bifurcation sweep: {} airspeeds × {} diagram(s) in {elapsed_s:.1} s", speeds.len(), series.len());
    if args.turbulence.turbulence.is_some() {
        let scale = args.turbulence.scaling()?.velocity_scale_m_s();
        print_turbulent(&series, scale, args.window_s);
        if let Some(path) = &args.plot {
            println!("  diagram written to {}", path.display());
        }
        return Ok(());
    }
    for s in &series {
        let mut counts = [0usize; 5];
        for p in &s.points {
            if let Some(c) = &p.classification {
                counts[c.class as usize] += 1;
            }
        }
        println!("  {:<24} nonlinear flutter speed {:<10} rest {} periodic {} quasi-periodic {} chaotic {} divergent {}",
            s.stiffness, s.nonlinear_flutter_speed.map(|v| format!("{v}")).unwrap_or("none".into()), counts[0], counts[1], counts[2], counts[3], counts[4]);
    }
    if let Some(path) = &args.plot {
        println!("  diagram written to {}", path.display());
    }
    Ok(())
}

fn class_colour(c: Option<ResponseClass>) -> RGBColor {
    match c {
        Some(ResponseClass::Rest) => RGBColor(120, 120, 120),
        Some(ResponseClass::Periodic) => RGBColor(31, 119, 180),
        Some(ResponseClass::QuasiPeriodic) => RGBColor(44, 160, 44),
        Some(ResponseClass::Chaotic) => RGBColor(214, 39, 40),
        Some(ResponseClass::Divergent) | None => BLACK,
    }
}

fn plot(series: &[SweepSeries], path: &PathBuf) -> anyhow::Result<()> {
    let panels = series.len() + usize::from(series.len() > 1);
    let columns = panels.min(3);
    let rows = panels.div_ceil(columns);
    let root = BitMapBackend::new(path, (560 * columns as u32, 440 * rows as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((rows, columns));
    for (s, area) in series.iter().zip(&areas) {
        let v_lo = s.points.iter().map(|p| p.speed).fold(f64::INFINITY, f64::min);
        let v_hi = s.points.iter().map(|p| p.speed).fold(f64::NEG_INFINITY, f64::max).max(v_lo + 1e-3);
        let bounded: Vec<f64> = s.points.iter().filter(|p| !p.diverged).flat_map(|p| p.fixed_points.iter().copied()).collect();
        let y = bounded.iter().fold(0.01f64, |m, v| m.max(v.abs())).to_degrees() * 1.05;
        let title = match s.freeplay_deg {
            Some(d) => format!("{} (δ = {d}°)", s.stiffness),
            None => s.stiffness.clone(),
        };
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(v_lo..v_hi, -y..y)?;
        chart.configure_mesh().x_desc("reduced velocity V").y_desc("pitch fixed points, degrees").draw()?;
        for p in &s.points {
            let colour = class_colour(p.classification.as_ref().map(|c| c.class));
            if p.diverged {
                chart.draw_series(std::iter::once(TriangleMarker::new((p.speed, 0.0), 4, BLACK.filled())))?;
                continue;
            }
            chart.draw_series(p.fixed_points.iter().map(|v| Circle::new((p.speed, v.to_degrees()), 1, colour.filled())))?;
        }
        for (name, class) in [("rest", ResponseClass::Rest), ("periodic", ResponseClass::Periodic), ("quasi-periodic", ResponseClass::QuasiPeriodic), ("chaotic", ResponseClass::Chaotic)] {
            let colour = class_colour(Some(class));
            chart.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?.label(name).legend(move |(x, y)| Circle::new((x + 8, y), 4, colour.filled()));
        }
        if let Some(v) = s.nonlinear_flutter_speed {
            chart.draw_series(LineSeries::new([(v, -y), (v, y)], BLACK.mix(0.4)))?.label(format!("onset V = {v}")).legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK));
        }
        chart.configure_series_labels().position(SeriesLabelPosition::UpperLeft).border_style(BLACK).background_style(WHITE.mix(0.85)).draw()?;
    }
    if series.len() > 1 {
        let points: Vec<(f64, f64)> = series.iter().filter_map(|s| Some((s.freeplay_deg?, s.nonlinear_flutter_speed?))).collect();
        let d_hi = points.iter().map(|p| p.0).fold(0.1, f64::max) * 1.1;
        let v_hi = points.iter().map(|p| p.1).fold(1.0, f64::max) * 1.1;
        let mut chart = ChartBuilder::on(&areas[series.len()])
            .caption("Nonlinear flutter speed vs free play", ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..d_hi, 0.0..v_hi)?;
        chart.configure_mesh().x_desc("free play δ, degrees").y_desc("V_nf").draw()?;
        chart.draw_series(LineSeries::new([(0.0, 2.7829), (1.0, 2.7829 - 1.5983)], BLACK.mix(0.5)))?.label("thesis: 2.7829 − 1.5983 δ").legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK));
        chart.draw_series(points.iter().map(|&p| Circle::new(p, 5, BLUE.filled())))?.label("this sweep").legend(|(x, y)| Circle::new((x + 8, y), 4, BLUE.filled()));
        chart.configure_series_labels().border_style(BLACK).background_style(WHITE.mix(0.85)).draw()?;
    }
    root.present()?;
    Ok(())
}

/// The turbulent sweep as a table: per airspeed, calm and gusty amplitude
/// distributions side by side (degrees).
fn print_turbulent(series: &[SweepSeries], velocity_scale_m_s: f64, window_s: f64) {
    for pair in series.chunks(2) {
        let [calm, gusty] = pair else { continue };
        let t = gusty.turbulence.expect("the second of a pair flies turbulence");
        println!("  {} in {} (seed {}): half the pitch range per {window_s} s window, degrees", gusty.stiffness, t, t.seed);
        println!("    {:>6} {:>7}  {:>9} {:>9}  {:>9} {:>9} {:>9} {:>9}  {:>9}  {:>12}", "V", "U m/s", "calm p50", "calm max", "gust p10", "gust p50", "gust p90", "gust max", "pitch RMS", "< ½ calm p50");
        for (c, g) in calm.points.iter().zip(&gusty.points) {
            let (cw, gw) = (&c.response.window_amplitude_rad, &g.response.window_amplitude_rad);
            let below = g.response.fraction_below(0.5 * cw.p50);
            println!(
                "    {:>6.3} {:>7.2}  {:>9.4} {:>9.4}  {:>9.4} {:>9.4} {:>9.4} {:>9.4}  {:>9.4}  {:>11.1}%{}",
                g.speed,
                g.speed * velocity_scale_m_s,
                cw.p50.to_degrees(),
                cw.max.to_degrees(),
                gw.p10.to_degrees(),
                gw.p50.to_degrees(),
                gw.p90.to_degrees(),
                gw.max.to_degrees(),
                g.response.pitch_rms_rad.to_degrees(),
                100.0 * below,
                if g.diverged || c.diverged { "  diverged" } else { "" }
            );
        }
    }
}

/// The bifurcation diagram of a noisy system: per airspeed, the window
/// amplitudes' 10–90 % band, median and largest, in calm air (grey) and in
/// the gusts (colour), one panel per law.
fn plot_turbulent(series: &[SweepSeries], velocity_scale_m_s: f64, window_s: f64, path: &PathBuf) -> anyhow::Result<()> {
    let pairs: Vec<&[SweepSeries]> = series.chunks(2).filter(|p| p.len() == 2).collect();
    let columns = pairs.len().clamp(1, 2);
    let rows = pairs.len().div_ceil(columns).max(1);
    let root = BitMapBackend::new(path, (720 * columns as u32, 480 * rows as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((rows, columns));
    for (pair, area) in pairs.iter().zip(&areas) {
        let (calm, gusty) = (&pair[0], &pair[1]);
        let t = gusty.turbulence.expect("a turbulent pair");
        let u = |v: f64| v * velocity_scale_m_s;
        let lo = gusty.points.iter().map(|p| u(p.speed)).fold(f64::INFINITY, f64::min);
        let hi = gusty.points.iter().map(|p| u(p.speed)).fold(f64::NEG_INFINITY, f64::max).max(lo + 1e-3);
        let pad = 0.02 * (hi - lo);
        let finite = |p: &SweepPoint| !p.diverged && p.response.window_amplitude_rad.max.is_finite();
        let y = calm.points.iter().chain(&gusty.points).filter(|p| finite(p)).map(|p| p.response.window_amplitude_rad.max.to_degrees()).fold(0.01, f64::max) * 1.1;
        let title = format!("{}: calm and {} ({}: σ_w {:.2} m/s, L_w {} m, seed {})", gusty.stiffness, t.model.name(), "turbulence", t.sigma_w_m_s, t.scale_length_m, t.seed);
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 17))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((lo - pad)..(hi + pad), 0.0..y)?;
        chart.configure_mesh().x_desc("airspeed, m/s").y_desc(format!("half pitch range per {window_s} s window, deg")).draw()?;
        let offset = 0.25 * (hi - lo) / gusty.points.len().max(1) as f64;
        for (points, colour, dx) in [(&calm.points, RGBColor(120, 120, 120), -offset), (&gusty.points, RGBColor(31, 119, 180), offset)] {
            for p in points.iter().filter(|p| finite(p)) {
                let x = u(p.speed) + dx;
                let a = &p.response.window_amplitude_rad;
                chart.draw_series(std::iter::once(PathElement::new(vec![(x, a.p10.to_degrees()), (x, a.p90.to_degrees())], colour.stroke_width(3))))?;
                chart.draw_series(std::iter::once(Circle::new((x, a.p50.to_degrees()), 3, colour.filled())))?;
                chart.draw_series(std::iter::once(Cross::new((x, a.max.to_degrees()), 3, colour.stroke_width(1))))?;
            }
            for p in points.iter().filter(|p| p.diverged) {
                chart.draw_series(std::iter::once(TriangleMarker::new((u(p.speed) + dx, 0.97 * y), 5, colour.filled())))?;
            }
        }
        let grey = RGBColor(120, 120, 120);
        let blue = RGBColor(31, 119, 180);
        chart.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?.label("calm air: 10-90 % band, median, largest").legend(move |(x, y)| Circle::new((x + 8, y), 4, grey.filled()));
        chart.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?.label("in the gusts").legend(move |(x, y)| Circle::new((x + 8, y), 4, blue.filled()));
        chart.configure_series_labels().position(SeriesLabelPosition::UpperLeft).border_style(BLACK).background_style(WHITE.mix(0.85)).draw()?;
    }
    root.present()?;
    Ok(())
}
