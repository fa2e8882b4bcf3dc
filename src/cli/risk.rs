//! `freeplay risk`: probability of flutter versus flight hours since maintenance.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};
use plotters::prelude::*;
use serde_json::json;

use super::{print_json, ModelArgs, UsageError};
use freeplay::analysis::risk::{model_vnf, RiskModel, RiskParams, VnfLaw};
use freeplay::analysis::{flutter_analysis, FlutterSearch};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum VnfChoice {
    /// The thesis' fitted line V_nf = 2.7829 − 1.5983 δ (0 ≤ δ ≤ 1°).
    Thesis,
    /// Computed here: the LCO onset of each δ's best-fit cubic.
    Model,
}

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct RiskArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Flight hours since maintenance at which to evaluate.
    #[arg(long, value_delimiter = ',', default_value = "500,1000,2000,5000")]
    pub hours: Vec<f64>,
    /// Nonlinear flutter speed law V_nf(δ).
    #[arg(long, value_enum, default_value_t = VnfChoice::Thesis)]
    pub vnf: VnfChoice,
    /// Largest free play of the --vnf model grid, degrees (step 0.05°).
    #[arg(long, default_value_t = 1.0)]
    pub vnf_max_deg: f64,
    /// Also answer: flight hours until the probability reaches P.
    #[arg(long, value_name = "P")]
    pub hours_to: Option<f64>,
    /// Monte Carlo samples per point (the thesis used 1e4; 0 skips).
    #[arg(long, default_value_t = 10_000)]
    pub samples: u64,
    /// Monte Carlo seed (printed with every estimate).
    #[arg(long, default_value_t = 2020)]
    pub seed: u64,
    /// V_D = V_f / margin.
    #[arg(long, default_value_t = 1.15)]
    pub dive_margin: f64,
    /// Cruise speed triangle [min, mode, max] as fractions of V_D.
    #[arg(long, value_delimiter = ',', num_args = 3, default_values_t = [0.7, 0.8, 0.85])]
    pub cruise_fractions: Vec<f64>,
    /// Gamma shape k of the free-play amplitude.
    #[arg(long, default_value_t = 0.136)]
    pub gamma_shape: f64,
    /// Gamma scale θ of the free-play amplitude, degrees.
    #[arg(long, default_value_t = 0.25)]
    pub gamma_scale_deg: f64,
    /// Growth time constant of the free play, flight hours (the maintenance interval).
    #[arg(long, default_value_t = 5000.0)]
    pub growth_hours: f64,
    /// Write a PNG: probability versus hours (log scale) and the density of
    /// (cruise speed, free play) at the largest --hours with the V_nf boundary.
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &RiskArgs) -> anyhow::Result<()> {
    let section = args.model.params()?;
    if args.hours.iter().any(|h| !(h.is_finite() && *h >= 0.0)) {
        return Err(UsageError("--hours must be finite and >= 0".into()).into());
    }
    if let Some(p) = args.hours_to {
        if !(p > 0.0 && p < 1.0) {
            return Err(UsageError(format!("--hours-to must be a probability in (0, 1), got {p}")).into());
        }
    }
    if !(args.vnf_max_deg > 0.0 && args.vnf_max_deg <= 3.0) {
        return Err(UsageError("--vnf-max-deg must be in (0, 3]".into()).into());
    }
    let flutter = flutter_analysis(&section, 1.0, &FlutterSearch::default())?;
    let v_f = flutter.flutter_speed.ok_or_else(|| UsageError("this section has no linear flutter speed below V = 10".into()))?;
    let params = RiskParams {
        linear_flutter_speed: v_f,
        dive_margin: args.dive_margin,
        cruise_fractions: [args.cruise_fractions[0], args.cruise_fractions[1], args.cruise_fractions[2]],
        gamma_shape: args.gamma_shape,
        gamma_scale_deg: args.gamma_scale_deg,
        growth_hours: args.growth_hours,
    };
    let vnf = match args.vnf {
        VnfChoice::Thesis => VnfLaw::thesis(),
        VnfChoice::Model => {
            let n = (args.vnf_max_deg / 0.05).round() as usize;
            let grid: Vec<f64> = (0..=n).map(|i| i as f64 * args.vnf_max_deg / n as f64).collect();
            cached_model_vnf(&section, &grid)?
        }
    };
    let model = RiskModel::new(params, vnf).map_err(|e| UsageError(e.to_string()))?;
    let mean_deg = args.gamma_shape * args.gamma_scale_deg;
    let checks = json!({
        "p_freeplay_le_mean": model.amplitude_cdf(mean_deg),
        "p_freeplay_gt_1deg": model.amplitude_sf(1.0),
        "mean_freeplay_deg_at_growth_hours": mean_deg,
    });
    let points: Vec<serde_json::Value> = args
        .hours
        .iter()
        .map(|&h| {
            let p = model.probability(h);
            let mc = (args.samples > 0).then(|| model.monte_carlo(h, args.samples, args.seed));
            json!({"hours": h, "probability": p, "growth_factor": model.growth_factor(h), "monte_carlo": mc})
        })
        .collect();
    let hours_to = args.hours_to.map(|p| (p, model.hours_to(p, 20.0 * args.growth_hours)));
    if let Some(path) = &args.plot {
        plot(&model, &args.hours, path).with_context(|| format!("drawing {}", path.display()))?;
    }
    let valid = model.vnf.valid_deg();
    let vnf_name = match args.vnf { VnfChoice::Thesis => "thesis", VnfChoice::Model => "model" };
    if args.json {
        return print_json(&json!({
            "vnf": vnf_name,
            "vnf_law": model.vnf,
            "vnf_valid_deg": valid,
            "params": model.params,
            "dive_speed": model.dive_speed(),
            "cruise_support": model.cruise_support(),
            "points": points,
            "checks": checks,
            "hours_to": hours_to.map(|(p, h)| json!({"probability": p, "hours": h})),
            "plot": args.plot,
        }));
    }
    println!("Probability of flutter after t flight hours since maintenance (thesis §4.9)");
    println!("  V_f = {v_f:.6}, V_D = V_f/{} = {:.4}; cruise X ~ triangular {:?} of V_D; free play Y = A (e^(t/{}) − 1)/(e − 1), A ~ gamma(k = {}, θ = {}°)",
        args.dive_margin, model.dive_speed(), args.cruise_fractions, args.growth_hours, args.gamma_shape, args.gamma_scale_deg);
    match &model.vnf {
        VnfLaw::Line { intercept, slope_per_deg, .. } => println!("  V_nf(δ) = {intercept} {slope_per_deg:+} δ (thesis fit), valid for {}° ≤ δ ≤ {}°", valid[0], valid[1]),
        VnfLaw::Table { speed, .. } => println!("  V_nf(δ) from this model's best-fit cubics: {:.4} at 0° … {:.4} at {}° (valid there; extrapolated beyond)", speed[0], speed[speed.len() - 1], valid[1]),
    }
    println!("  checks: P(Y ≤ {mean_deg}°) = {:.2} %, P(Y > 1°) = {:.4} % at t = {} h",
        100.0 * model.amplitude_cdf(mean_deg), 100.0 * model.amplitude_sf(1.0), args.growth_hours);
    println!();
    println!("  {:>8}  {:>14}  {:>34}", "hours", "P (integral)", "Monte Carlo (95 % Wilson interval)");
    for point in &points {
        let mc = &point["monte_carlo"];
        let mc_text = if mc.is_null() {
            "skipped".to_string()
        } else {
            let note = if mc["resolved"].as_bool() == Some(true) { "" } else { "  ← too few events: use the integral" };
            format!("{:.3e} [{:.2e}, {:.2e}] {}/{} seed {}{note}",
                mc["estimate"].as_f64().unwrap_or(f64::NAN), mc["ci95"][0].as_f64().unwrap_or(f64::NAN), mc["ci95"][1].as_f64().unwrap_or(f64::NAN),
                mc["events"], mc["samples"], mc["seed"])
        };
        println!("  {:>8}  {:>14.6e}  {mc_text}", point["hours"], point["probability"].as_f64().unwrap_or(f64::NAN));
    }
    if let Some((p, h)) = hours_to {
        match h {
            Some(h) => println!("\n  P(flutter) reaches {p:e} after {h:.0} flight hours"),
            None => println!("\n  P(flutter) stays below {p:e} for {} flight hours", 20.0 * args.growth_hours),
        }
    }
    if let Some(path) = &args.plot {
        println!("\n  plot written to {}", path.display());
    }
    Ok(())
}

fn plot(model: &RiskModel, hours: &[f64], path: &PathBuf) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (1400, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(700);
    let t_max = hours.iter().copied().fold(model.params.growth_hours, f64::max);
    let curve: Vec<(f64, f64)> = (1..=200).map(|i| t_max * i as f64 / 200.0).map(|t| (t, model.probability(t).max(1e-20))).collect();
    let p_min = curve.iter().map(|p| p.1).fold(1.0, f64::min).max(1e-20);
    let p_max = curve.iter().map(|p| p.1).fold(0.0, f64::max).max(p_min * 10.0);
    let mut chart = ChartBuilder::on(&left)
        .caption("Probability of flutter since maintenance", ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..t_max, (p_min..p_max * 2.0).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("flight hours since maintenance")
        .y_desc("P(X > V_nf(Y(t)))")
        .y_label_formatter(&|p| format!("{p:.0e}"))
        .x_label_formatter(&|h| format!("{h:.0}"))
        .draw()?;
    chart.draw_series(LineSeries::new(curve, BLUE.stroke_width(2)))?.label("integral").legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
    chart.draw_series(hours.iter().map(|&h| Circle::new((h, model.probability(h).max(p_min)), 5, RED.filled())))?
        .label("requested hours")
        .legend(|(x, y)| Circle::new((x + 10, y), 5, RED.filled()));
    chart.configure_series_labels().border_style(BLACK).background_style(WHITE.mix(0.8)).draw()?;

    let t = hours.iter().copied().fold(0.0, f64::max).max(1.0);
    let [x_lo, _, x_hi] = model.cruise_support();
    let y_hi = 1.5;
    let mut density = ChartBuilder::on(&right)
        .caption(format!("Density of (cruise speed, free play) at {t} h"), ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x_lo..x_hi, 0.0..y_hi)?;
    density.configure_mesh().x_desc("cruise speed X (reduced)").y_desc("free play Y(t), degrees").draw()?;
    let (nx, ny) = (90, 90);
    let cells: Vec<(f64, f64, f64)> = (0..nx)
        .flat_map(|i| (0..ny).map(move |j| (i, j)))
        .map(|(i, j)| {
            let x = x_lo + (i as f64 + 0.5) * (x_hi - x_lo) / nx as f64;
            let y = (j as f64 + 0.5) * y_hi / ny as f64;
            (x, y, model.cruise_density(x) * model.freeplay_density(t, y))
        })
        .collect();
    let log_max = cells.iter().map(|c| c.2).fold(f64::MIN_POSITIVE, f64::max).log10();
    density.draw_series(cells.iter().map(|&(x, y, d)| {
        let level = if d > 0.0 { ((d.log10() - log_max + 6.0) / 6.0).clamp(0.0, 1.0) } else { 0.0 };
        let colour = ViridisRGB::get_color(level);
        let (dx, dy) = ((x_hi - x_lo) / nx as f64 / 2.0, y_hi / ny as f64 / 2.0);
        Rectangle::new([(x - dx, y - dy), (x + dx, y + dy)], colour.filled())
    }))?;
    let boundary: Vec<(f64, f64)> = (0..=100).map(|i| x_lo + (x_hi - x_lo) * i as f64 / 100.0).map(|x| (x, model.vnf.inverse(x))).filter(|p| p.1 <= y_hi).collect();
    density.draw_series(LineSeries::new(boundary, WHITE.stroke_width(3)))?.label("V_nf(Y) = X: flutter above").legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
    density.configure_series_labels().border_style(BLACK).background_style(WHITE.mix(0.8)).draw()?;
    root.present()?;
    Ok(())
}

/// `model_vnf` through a small on-disk cache keyed by the model constants and
/// the grid ($XDG_CACHE_HOME/freeplay or ~/.cache/freeplay). A missing or
/// unreadable cache is recomputed; a failed write only costs the next run.
fn cached_model_vnf(section: &freeplay::model::SectionParams, grid: &[f64]) -> anyhow::Result<VnfLaw> {
    let key = serde_json::to_string(&json!({"params": section, "grid": grid, "range_deg": 3.0, "version": env!("CARGO_PKG_VERSION")}))?;
    let hash = key.bytes().fold(0xcbf29ce484222325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100000001b3));
    let dir = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .map(|d| d.join("freeplay"));
    let file = dir.as_ref().map(|d| d.join(format!("vnf-{hash:016x}.json")));
    if let Some(file) = &file {
        if let Ok(text) = std::fs::read_to_string(file) {
            if let Ok(cached) = serde_json::from_str::<serde_json::Value>(&text) {
                if cached["key"].as_str() == Some(key.as_str()) {
                    if let (Some(d), Some(v)) = (cached["freeplay_deg"].as_array(), cached["speed"].as_array()) {
                        let d: Vec<f64> = d.iter().filter_map(|x| x.as_f64()).collect();
                        let v: Vec<f64> = v.iter().filter_map(|x| x.as_f64()).collect();
                        if d.len() == grid.len() && v.len() == grid.len() {
                            return Ok(VnfLaw::Table { freeplay_deg: d, speed: v });
                        }
                    }
                }
            }
        }
    }
    let law = model_vnf(section, grid, 3.0)?;
    if let (Some(dir), Some(file), VnfLaw::Table { freeplay_deg, speed }) = (&dir, &file, &law) {
        let body = json!({"key": key, "freeplay_deg": freeplay_deg, "speed": speed});
        if std::fs::create_dir_all(dir).and_then(|_| std::fs::write(file, body.to_string())).is_err() {
            eprintln!("freeplay: note: could not write the V_nf cache {}", file.display());
        }
    }
    Ok(law)
}
