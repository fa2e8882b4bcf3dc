//! `freeplay analyze`: modes at each test point and a predicted flutter
//! airspeed, from a recording, any rosbag2 MCAP, or a CSV of measured data.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::Args;
use plotters::prelude::*;
use serde_json::json;

use super::{print_json, UsageError};
use freeplay::analysis::correlation::{identify_modes_from_response, merge_methods};
use freeplay::analysis::modal::{self, find_free_decays, find_test_points, identify_modes, predict_flutter, ModalOptions, Prediction, TestPoint};
use freeplay::record::foreign::{self, FieldReader};
use freeplay::record::replay::Recording;

#[derive(Debug, Args)]
#[command(after_long_help = "\
Test points are spans where the airspeed holds within ±--hold-tolerance-m-s of its median for at \
least --min-hold-s (or the values of a test_point column, when the CSV has one: negative = none). \
In each, every burst of response above 8 noise levels is a free decay, taken from its largest \
excursion to where it sinks back into the noise; where the excitation was measured (a recording's \
commanded deflection, a CSV's --excitation column), only where it is at rest. The eigensystem realization algorithm (ERA) fits \
each at model orders 4 to 16, and a mode is kept when it is stable across the orders. Uncertainties \
are the scatter over orders and decays. The flutter airspeed is predicted from the damping trend of \
each mode (extrapolated to zero damping), and where two modes coalesce from the \
Zimmerman–Weissenburger flutter margin (quadratic in dynamic pressure); intervals are 5–95 % over \
Monte Carlo draws of the modal estimates.

Examples:
  freeplay analyze recordings/flight-test-points.mcap --plot vg.png
  freeplay analyze rig.csv --signal accel_z --json
  freeplay analyze rosbag.mcap --topic /imu --field angular_velocity.y --airspeed-topic /air_data")]
pub struct AnalyzeArgs {
    /// A freeplay recording, a rosbag2 MCAP, or a CSV with a header.
    pub file: PathBuf,
    /// Recording: the surface to analyse (default: the first).
    #[arg(long)]
    pub surface: Option<String>,
    /// MCAP: the topic of the measured signal (Float64, Imu, AeroelasticState).
    #[arg(long)]
    pub topic: Option<String>,
    /// MCAP: the field(s) of the signal, dotted (repeatable; default: pitch_rad and plunge_m of a
    /// recording's surface, data of a Float64, angular_velocity.y of an Imu).
    #[arg(long)]
    pub field: Vec<String>,
    /// MCAP with --topic: where the airspeed comes from (its first numeric field that names an
    /// airspeed: true_airspeed_m_s of freeplay's Airspeed, data of a Float64).
    #[arg(long, default_value = "/airspeed")]
    pub airspeed_topic: String,
    /// CSV: the signal column(s) (repeatable; several are fitted together).
    #[arg(long)]
    pub signal: Vec<String>,
    /// CSV: the airspeed column.
    #[arg(long, default_value = "airspeed_m_s")]
    pub airspeed: String,
    /// CSV: the excitation column (commanded deflection, stick or surface
    /// position): decays are taken only where it is at rest. Default:
    /// commanded_deflection_rad when the CSV has one; a freeplay recording
    /// uses its commanded deflection.
    #[arg(long)]
    pub excitation: Option<String>,
    /// CSV: the time column, seconds.
    #[arg(long, default_value = "time_s")]
    pub time: String,
    /// CSV: an explicit test-point column (integers; negative = between points).
    #[arg(long, default_value = "test_point")]
    pub test_point: String,
    /// Air density for dynamic pressure when the data carry none.
    #[arg(long, default_value_t = 1.225)]
    pub density_kg_m3: f64,
    /// A test point holds the airspeed within ± this of its median.
    #[arg(long, default_value_t = 1.0)]
    pub hold_tolerance_m_s: f64,
    /// Shortest test point, seconds.
    #[arg(long, default_value_t = 2.0)]
    pub min_hold_s: f64,
    /// Largest number of modes a fit may hold.
    #[arg(long, default_value_t = 8)]
    pub max_modes: usize,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Write the V–g / V–f plot (damping and frequency of each mode against airspeed).
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
}

/// The data analysed: uniformly sampled channels, airspeed and density.
struct Series {
    source: String,
    time_s: Vec<f64>,
    airspeed_m_s: Vec<f64>,
    density_kg_m3: Vec<f64>,
    channels: Vec<(String, Vec<f64>)>,
    /// The excitation, when it was measured (see [`find_free_decays`]).
    excitation: Option<(String, Vec<f64>)>,
    test_point: Option<Vec<i64>>,
    /// Samples that were not finite (held over) or gaps filled by interpolation.
    repaired: usize,
    /// The model, for a recording of freeplay's own surface.
    model: Option<ModelInfo>,
}

struct ModelInfo {
    params: freeplay::model::SectionParams,
    slope: f64,
    scaling: freeplay::model::PhysicalScaling,
    linear_flutter_airspeed_m_s: f64,
}

/// A decay in a random response must start this many of the response's
/// standard deviations out ([`modal::decays_above_the_response`]).
const RAP_SIGMAS: f64 = 5.0;

pub fn run(args: &AnalyzeArgs) -> anyhow::Result<()> {
    if !(args.hold_tolerance_m_s > 0.0 && args.min_hold_s > 0.0 && args.density_kg_m3 > 0.0 && args.max_modes >= 2) {
        return Err(UsageError("--hold-tolerance-m-s, --min-hold-s and --density-kg-m3 must be positive, --max-modes at least 2".into()).into());
    }
    let series = load(args)?;
    let options = ModalOptions { airspeed_tolerance_m_s: args.hold_tolerance_m_s, min_hold_s: args.min_hold_s, max_modes: args.max_modes, ..ModalOptions::default() };
    let dt = series.time_s.get(1).map_or(0.0, |t1| t1 - series.time_s[0]);
    if series.time_s.len() < 64 || !(dt > 0.0) {
        bail!("{}: too few samples to analyse ({})", series.source, series.time_s.len());
    }
    let spans = match &series.test_point {
        Some(ids) => explicit_spans(ids),
        None => find_test_points(&series.time_s, &series.airspeed_m_s, &options),
    };
    if spans.is_empty() {
        bail!(
            "{}: no test point found (no span holds the airspeed within ±{} m/s for {} s); try --hold-tolerance-m-s or --min-hold-s",
            series.source,
            args.hold_tolerance_m_s,
            args.min_hold_s
        );
    }
    let mut points = Vec::new();
    for span in spans {
        let slices: Vec<&[f64]> = series.channels.iter().map(|(_, c)| &c[span.clone()]).collect();
        let excitation = series.excitation.as_ref().map(|(_, e)| &e[span.clone()]);
        let from_response = identify_modes_from_response(&slices, dt, &options);
        // A burst of random response is not a decay (see the function);
        // on a point too short for its correlations, such bursts gave modes
        // at 0.2–2 Hz and a confident wrong prediction.
        let ranges = modal::decays_above_the_response(find_free_decays(&slices, excitation, dt, &options), &slices, RAP_SIGMAS);
        let decays: Vec<Vec<Vec<f64>>> = ranges.into_iter().map(|r| slices.iter().map(|c| c[r.clone()].to_vec()).collect()).collect();
        let mut airspeeds: Vec<f64> = series.airspeed_m_s[span.clone()].to_vec();
        airspeeds.sort_by(f64::total_cmp);
        let density = series.density_kg_m3[span.start + span.len() / 2];
        let from_decays = identify_modes(&decays, dt, &options);
        let (modes, method) = merge_methods(from_decays, from_response);
        points.push(TestPoint {
            airspeed_m_s: airspeeds[airspeeds.len() / 2],
            density_kg_m3: if density > 0.0 { density } else { args.density_kg_m3 },
            start_s: series.time_s[span.start],
            end_s: series.time_s[span.end - 1],
            decays: decays.len(),
            method,
            modes,
        });
    }
    let predictions = predict_flutter(&points, 0x5eed);
    let model_modes: Vec<Option<[(f64, f64); 2]>> = points
        .iter()
        .map(|p| series.model.as_ref().and_then(|m| modal::model_modes(&m.params, m.slope, &m.scaling, p.airspeed_m_s, p.density_kg_m3).ok()))
        .collect();
    if let Some(path) = &args.plot {
        plot(&points, &predictions, &model_modes, series.model.as_ref().map(|m| m.linear_flutter_airspeed_m_s), path).with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        return print_json(&json!({
            "source": series.source,
            "signals": series.channels.iter().map(|c| c.0.clone()).collect::<Vec<_>>(),
            "excitation": series.excitation.as_ref().map(|e| e.0.clone()),
            "samples": series.time_s.len(),
            "sample_rate_hz": 1.0 / dt,
            "repaired_samples": series.repaired,
            "options": options,
            "test_points": points.iter().zip(&model_modes).map(|(p, m)| json!({
                "airspeed_m_s": p.airspeed_m_s,
                "density_kg_m3": p.density_kg_m3,
                "start_s": p.start_s,
                "end_s": p.end_s,
                "decays": p.decays,
                "method": p.method,
                "modes": p.modes,
                "model_modes": m.map(|m| m.iter().map(|(f, z)| json!({"frequency_hz": f, "damping_ratio": z})).collect::<Vec<_>>()),
            })).collect::<Vec<_>>(),
            "flutter_prediction": predictions.first(),
            "predictions": predictions,
            "model_linear_flutter_airspeed_m_s": series.model.as_ref().map(|m| m.linear_flutter_airspeed_m_s),
        }));
    }
    print_text(&series, &points, &predictions, &model_modes, 1.0 / dt);
    Ok(())
}

fn explicit_spans(ids: &[i64]) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=ids.len() {
        if i == ids.len() || ids[i] != ids[start] {
            if ids[start] >= 0 && i - start >= 64 {
                out.push(start..i);
            }
            start = i;
        }
    }
    out
}

fn print_text(series: &Series, points: &[TestPoint], predictions: &[Prediction], model: &[Option<[(f64, f64); 2]>], rate_hz: f64) {
    let names: Vec<&str> = series.channels.iter().map(|c| c.0.as_str()).collect();
    println!("{}: {} samples at {:.1} Hz of {}", series.source, series.time_s.len(), rate_hz, names.join(", "));
    match &series.excitation {
        Some((name, _)) => println!("  decays taken where the excitation ({name}) is at rest"),
        None => println!("  no excitation signal (--excitation): decays found from the response alone"),
    }
    if series.repaired > 0 {
        println!("  {} samples repaired (not finite, or gaps filled by interpolation)", series.repaired);
    }
    println!("{} test points (ERA, model orders 4–16, stable modes kept):", points.len());
    for (p, m) in points.iter().zip(model) {
        println!("  {:6.1} m/s  {:7.2}–{:7.2} s  {} decays; modes from {}", p.airspeed_m_s, p.start_s, p.end_s, p.decays, p.method);
        if p.modes.is_empty() {
            println!("      no mode identified (no decay above the noise, and no stable mode in the response's correlations)");
        }
        for mode in &p.modes {
            let nearest = m.and_then(|m| m.iter().copied().min_by(|a, b| (a.0 - mode.frequency_hz).abs().total_cmp(&(b.0 - mode.frequency_hz).abs())));
            let model_text = nearest.map_or(String::new(), |(f, z)| format!("   model {f:6.3} Hz, ζ {z:.4}"));
            println!(
                "      {:7.3} ± {:.3} Hz   ζ = {:.4} ± {:.4}   (stable in {:.0} % of fits, share {:.2}){model_text}",
                mode.frequency_hz,
                mode.frequency_sd_hz,
                mode.damping_ratio,
                mode.damping_ratio_sd,
                100.0 * mode.stability,
                mode.participation
            );
        }
    }
    if predictions.is_empty() {
        println!("flutter prediction: none (the data do not support one: it needs two modes at two or more test points, and a margin or damping trend that reaches zero in at least half the draws within the modes' uncertainties)");
    }
    for (i, p) in predictions.iter().enumerate() {
        let upper = if p.interval_m_s[1].is_finite() { format!("{:.1} m/s", p.interval_m_s[1]) } else { "no upper bound".to_string() };
        println!(
            "{} {:.1} m/s  (90 % interval {:.1} m/s – {upper}; {}{}, {} points, {:.0} % of draws reach flutter)",
            if i == 0 { "flutter prediction:" } else { "              also:" },
            p.airspeed_m_s,
            p.interval_m_s[0],
            p.method,
            p.mode.map_or(String::new(), |m| format!(" of mode {}", m + 1)),
            p.points,
            100.0 * p.confidence
        );
    }
    if let Some(m) = &series.model {
        println!("model's linear flutter airspeed: {:.1} m/s (this recording's surface)", m.linear_flutter_airspeed_m_s);
    }
}

fn load(args: &AnalyzeArgs) -> anyhow::Result<Series> {
    let path = &args.file;
    let head = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if head.starts_with(b"\x89MCAP") {
        if args.topic.is_none() {
            if let Ok(recording) = Recording::open(std::slice::from_ref(path)) {
                return from_recording(args, &recording);
            }
            return Err(UsageError(format!("{}: not a freeplay recording; name the signal with --topic (and --field)", path.display())).into());
        }
        return from_log(args, path);
    }
    from_csv(args, path, &String::from_utf8_lossy(&head))
}

fn from_recording(args: &AnalyzeArgs, recording: &Recording) -> anyhow::Result<Series> {
    let fleet = recording.config.validate().context("the recording's configuration")?;
    let names = fleet.names();
    let index = match &args.surface {
        Some(name) => names.iter().position(|n| n == name).ok_or_else(|| UsageError(format!("no surface {name} in this recording (surfaces: {})", names.join(", "))))?,
        None => 0,
    };
    let spec = &recording.config.fleet;
    let surface_spec = &spec.surfaces[index];
    let topic = freeplay::topics::surface_topic(&names[index], "state");
    let fields: Vec<String> = if args.field.is_empty() { vec!["pitch_rad".into(), "plunge_m".into()] } else { args.field.clone() };
    let readers = fields.iter().map(|f| FieldReader::new(&topic, "freeplay_msgs/msg/AeroelasticState", f)).collect::<Result<Vec<_>, _>>()?;
    let airspeed = FieldReader::new(&topic, "freeplay_msgs/msg/AeroelasticState", "true_airspeed_m_s")?;
    let density = FieldReader::new(&topic, "freeplay_msgs/msg/AeroelasticState", "air_density_kg_m3")?;
    let time = FieldReader::new(&topic, "freeplay_msgs/msg/AeroelasticState", "sim_time_s")?;
    let command = FieldReader::new(&topic, "freeplay_msgs/msg/AeroelasticState", "commanded_deflection_rad")?;
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let truncated = recording.for_each_message(|m| {
        if *m.topic == *topic {
            let message = foreign::LogMessage { topic: topic.clone(), schema: "freeplay_msgs/msg/AeroelasticState".into(), log_time_ns: m.log_time_ns, data: m.data.to_vec() };
            let mut row = vec![time.read(&message).map_or(f64::NAN, |r| r.value), airspeed.read(&message).map_or(f64::NAN, |r| r.value), density.read(&message).map_or(f64::NAN, |r| r.value)];
            row.extend(readers.iter().map(|r| r.read(&message).map_or(f64::NAN, |r| r.value)));
            row.push(command.read(&message).map_or(f64::NAN, |r| r.value));
            rows.push(row);
        }
        true
    })?;
    if let Some(reason) = truncated {
        eprintln!("warning: {reason}");
    }
    let stiffness = surface_spec.stiffness.compile()?;
    let model = ModelInfo {
        params: spec.section,
        slope: stiffness.linearisation_slope(),
        scaling: spec.scaling,
        linear_flutter_airspeed_m_s: fleet.surfaces()[index].linear_flutter_airspeed_m_s(spec.scaling.reference_density_kg_m3),
    };
    let mut series = uniform(format!("{} ({})", recording.parts[0].path.display(), names[index]), rows, fields)?;
    series.excitation = series.channels.pop().map(|(_, c)| ("commanded_deflection_rad".to_string(), c));
    series.model = Some(model);
    Ok(series)
}

fn from_log(args: &AnalyzeArgs, path: &Path) -> anyhow::Result<Series> {
    let topic = args.topic.as_deref().expect("checked by the caller");
    let (messages, truncated) = foreign::read_log(path)?;
    if let Some(reason) = truncated {
        eprintln!("warning: {reason}");
    }
    let topics = foreign::LogTopics::of(&messages);
    let schema = topics.schema(topic).ok_or_else(|| UsageError(format!("{}: no topic {topic} (topics: {})", path.display(), topics.listing())))?;
    let fields: Vec<String> = if args.field.is_empty() { vec![foreign::default_field(schema).unwrap_or("data").to_string()] } else { args.field.clone() };
    let readers = fields.iter().map(|f| FieldReader::new(topic, schema, f)).collect::<Result<Vec<_>, _>>()?;
    let air_schema = topics.schema(&args.airspeed_topic).ok_or_else(|| UsageError(format!("{}: no airspeed topic {} (topics: {}); name it with --airspeed-topic", path.display(), args.airspeed_topic, topics.listing())))?;
    let air = FieldReader::new(&args.airspeed_topic, air_schema, foreign::default_field(air_schema).unwrap_or("data"))?;
    let air_density = FieldReader::new(&args.airspeed_topic, air_schema, "air_density_kg_m3").ok();
    let (mut u, mut rho) = (f64::NAN, 0.0);
    let mut rows = Vec::new();
    let mut t0 = None;
    for m in &messages {
        if m.topic == args.airspeed_topic {
            if let Some(r) = air.read(m) {
                u = r.value;
            }
            if let Some(r) = air_density.as_ref().and_then(|d| d.read(m)) {
                rho = r.value;
            }
        }
        if m.topic == topic {
            let Some(first) = readers[0].read(m) else { continue };
            let t0 = *t0.get_or_insert(first.stamp_ns);
            let mut row = vec![(first.stamp_ns - t0) as f64 * 1e-9, u, rho];
            row.extend(readers.iter().map(|r| r.read(m).map_or(f64::NAN, |r| r.value)));
            rows.push(row);
        }
    }
    uniform(format!("{} ({topic})", path.display()), rows, fields)
}

fn from_csv(args: &AnalyzeArgs, path: &Path, text: &str) -> anyhow::Result<Series> {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty() && !l.starts_with('#'));
    let header: Vec<String> = lines.next().context("empty CSV")?.split(',').map(|h| h.trim().to_string()).collect();
    let column = |name: &str| header.iter().position(|h| h == name);
    let need = |name: &str, flag: &str| column(name).ok_or_else(|| UsageError(format!("{}: no column {name:?} (columns: {}); name it with {flag}", path.display(), header.join(", "))));
    let t = need(&args.time, "--time")?;
    let u = need(&args.airspeed, "--airspeed")?;
    if args.signal.is_empty() {
        return Err(UsageError(format!("{}: name the signal column(s) with --signal (columns: {})", path.display(), header.join(", "))).into());
    }
    let signals = args.signal.iter().map(|s| need(s, "--signal")).collect::<Result<Vec<_>, _>>()?;
    let tp = column(&args.test_point);
    let density = column("air_density_kg_m3");
    let excitation = match &args.excitation {
        Some(name) => Some(need(name, "--excitation")?),
        None => column("commanded_deflection_rad"),
    };
    let mut rows = Vec::new();
    let mut ids = Vec::new();
    for (n, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let value = |i: usize| cells.get(i).and_then(|c| c.parse::<f64>().ok()).unwrap_or(f64::NAN);
        if !value(t).is_finite() {
            bail!("{}: line {}: time {:?} is not a number", path.display(), n + 2, cells.get(t));
        }
        let mut row = vec![value(t), value(u), density.map_or(0.0, value)];
        row.extend(signals.iter().map(|&i| value(i)));
        row.extend(excitation.map(value));
        rows.push(row);
        if let Some(c) = tp {
            ids.push(cells.get(c).and_then(|v| v.parse::<i64>().ok()).unwrap_or(-1));
        }
    }
    let mut series = uniform(path.display().to_string(), rows, args.signal.clone())?;
    if let Some(i) = excitation {
        series.excitation = series.channels.pop().map(|(_, c)| (header[i].clone(), c));
    }
    if tp.is_some() {
        // The ids follow the samples; resampling kept the count when the
        // data were already uniform, else take the nearest.
        let n = series.time_s.len();
        series.test_point = Some((0..n).map(|k| ids[(k * ids.len() / n).min(ids.len() - 1)]).collect());
    }
    Ok(series)
}

/// Rows of (time, airspeed, density, channels…) onto a uniform grid at the
/// median interval: non-finite values are held over from the last good one
/// and gaps are filled by linear interpolation, both counted.
fn uniform(source: String, mut rows: Vec<Vec<f64>>, names: Vec<String>) -> anyhow::Result<Series> {
    rows.retain(|r| r[0].is_finite());
    rows.sort_by(|a, b| a[0].total_cmp(&b[0]));
    rows.dedup_by(|a, b| a[0] == b[0]);
    if rows.len() < 64 {
        bail!("{source}: too few samples ({})", rows.len());
    }
    let mut repaired = 0;
    let width = rows[0].len();
    for c in 1..width {
        let mut last = rows.iter().map(|r| r[c]).find(|v| v.is_finite()).unwrap_or(0.0);
        for r in rows.iter_mut() {
            if r[c].is_finite() {
                last = r[c];
            } else {
                r[c] = last;
                if c >= 3 {
                    repaired += 1;
                }
            }
        }
    }
    let mut dts: Vec<f64> = rows.windows(2).map(|w| w[1][0] - w[0][0]).collect();
    dts.sort_by(f64::total_cmp);
    let dt = dts[dts.len() / 2];
    let t0 = rows[0][0];
    let span_s = rows.last().expect("non-empty")[0] - t0;
    let n = (span_s / dt).floor() as usize + 1;
    // Gaps are filled, but a grid far larger than the samples read is a
    // wrong time column (a unit, a stray value), not gaps: refused before
    // it is allocated (fuzzing found a CSV asking for 7 TB).
    let most = 10 * rows.len() + 1_000_000;
    if n > most {
        bail!(
            "{source}: the times span {span_s:e} s at a median interval of {dt:e} s: {n} samples on a uniform grid for {} read (at most {most}); check the time column and its unit",
            rows.len()
        );
    }
    let mut grid = vec![vec![0.0; n]; width];
    let mut j = 0;
    for k in 0..n {
        let t = t0 + k as f64 * dt;
        while j + 1 < rows.len() && rows[j + 1][0] <= t + 1e-9 * dt {
            j += 1;
        }
        let (a, b) = (&rows[j], &rows[(j + 1).min(rows.len() - 1)]);
        let w = if b[0] > a[0] { ((t - a[0]) / (b[0] - a[0])).clamp(0.0, 1.0) } else { 0.0 };
        // A sample on the grid (to 1 % of the interval) is not repaired,
        // whichever neighbour it is (the grid drifts from the stamps by
        // rounding over a long record).
        if (a[0] - t).abs().min((b[0] - t).abs()) > 0.01 * dt {
            repaired += 1;
        }
        for (c, column) in grid.iter_mut().enumerate() {
            column[k] = a[c] + w * (b[c] - a[c]);
        }
    }
    grid[0] = (0..n).map(|k| t0 + k as f64 * dt).collect();
    let mut columns = grid.into_iter();
    let time_s = columns.next().expect("time");
    let airspeed_m_s = columns.next().expect("airspeed");
    let density_kg_m3 = columns.next().expect("density");
    // A trailing column past the names (the excitation) stays nameless.
    let channels = names.into_iter().chain(std::iter::repeat(String::new())).zip(columns).collect();
    Ok(Series { source, time_s, airspeed_m_s, density_kg_m3, channels, excitation: None, test_point: None, repaired, model: None })
}

fn plot(points: &[TestPoint], predictions: &[Prediction], model: &[Option<[(f64, f64); 2]>], linear_vf: Option<f64>, path: &Path) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (900, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(400);
    let v_max_data = points.iter().map(|p| p.airspeed_m_s).fold(0.0, f64::max);
    let v_hi = predictions.iter().flat_map(|p| [p.interval_m_s[1], p.airspeed_m_s * 1.1]).chain(linear_vf).filter(|v| v.is_finite()).fold(v_max_data, f64::max) * 1.08;
    let v_lo = points.iter().map(|p| p.airspeed_m_s).fold(f64::INFINITY, f64::min) * 0.9;
    let tracks = modal::track_modes(points);
    let colours = [BLUE, RED, GREEN, MAGENTA];
    let g_hi = points.iter().flat_map(|p| p.modes.iter().map(|m| m.damping_ratio + m.damping_ratio_sd)).fold(0.05, f64::max) * 1.1;
    let f_hi = points.iter().flat_map(|p| p.modes.iter().map(|m| m.frequency_hz)).fold(1.0, f64::max) * 1.15;
    let mut g = ChartBuilder::on(&top)
        .caption("V–g: damping ratio of each mode", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(v_lo..v_hi, -0.02..g_hi)?;
    g.configure_mesh().x_desc("airspeed, m/s").y_desc("damping ratio ζ").draw()?;
    g.draw_series(LineSeries::new([(v_lo, 0.0), (v_hi, 0.0)], BLACK.mix(0.6)))?;
    let mut f = ChartBuilder::on(&bottom)
        .caption("V–f: frequency of each mode", ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(v_lo..v_hi, 0.0..f_hi)?;
    f.configure_mesh().x_desc("airspeed, m/s").y_desc("frequency, Hz").draw()?;
    // Every identified mode as a point with its error bar, its marker the
    // method of its test point (circle: free decays; triangle: the
    // response's correlations; square: both); tracked modes joined.
    let c = BLACK.mix(0.35);
    macro_rules! mark {
        ($chart:expr, $method:expr, $at:expr) => {
            match $method {
                "response correlation" => {
                    $chart.draw_series(std::iter::once(TriangleMarker::new($at, 5, c.filled())))?;
                }
                "both" => {
                    $chart.draw_series(std::iter::once(EmptyElement::at($at) + Rectangle::new([(-3, -3), (3, 3)], c.filled())))?;
                }
                _ => {
                    $chart.draw_series(std::iter::once(Circle::new($at, 3, c.filled())))?;
                }
            }
        };
    }
    for p in points {
        for m in &p.modes {
            g.draw_series(LineSeries::new([(p.airspeed_m_s, m.damping_ratio - m.damping_ratio_sd), (p.airspeed_m_s, m.damping_ratio + m.damping_ratio_sd)], c.stroke_width(2)))?;
            mark!(g, p.method, (p.airspeed_m_s, m.damping_ratio));
            mark!(f, p.method, (p.airspeed_m_s, m.frequency_hz));
        }
    }
    let used = |method: &str| points.iter().any(|p| p.method == method);
    if used("free decays") {
        f.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?.label("modes from free decays").legend(move |(x, y)| Circle::new((x + 8, y), 3, c.filled()));
    }
    if used("response correlation") {
        f.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?.label("modes from the response's correlations").legend(move |(x, y)| TriangleMarker::new((x + 8, y), 5, c.filled()));
    }
    if used("both") {
        f.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?.label("modes from both").legend(move |(x, y)| Rectangle::new([(x + 5, y - 3), (x + 11, y + 3)], c.filled()));
    }
    f.configure_series_labels().position(SeriesLabelPosition::LowerLeft).border_style(BLACK).background_style(WHITE.mix(0.85)).draw()?;
    for (k, track) in tracks.iter().enumerate() {
        let colour = colours[k % colours.len()];
        g.draw_series(LineSeries::new(track.iter().map(|t| (t.0, t.2.damping_ratio)), colour.stroke_width(2)))?.label(format!("mode {}", k + 1)).legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], colour));
        g.draw_series(track.iter().map(|t| Circle::new((t.0, t.2.damping_ratio), 4, colour.filled())))?;
        f.draw_series(LineSeries::new(track.iter().map(|t| (t.0, t.2.frequency_hz)), colour.stroke_width(2)))?;
        f.draw_series(track.iter().map(|t| Circle::new((t.0, t.2.frequency_hz), 4, colour.filled())))?;
    }
    // The model's modes where known (a recording of freeplay's own surface).
    let model_points: Vec<(f64, [(f64, f64); 2])> = points.iter().zip(model).filter_map(|(p, m)| Some((p.airspeed_m_s, (*m)?))).collect();
    if !model_points.is_empty() {
        for k in 0..2 {
            g.draw_series(model_points.iter().map(|(v, m)| Cross::new((*v, m[k].1), 5, BLACK.stroke_width(1))))?;
            f.draw_series(model_points.iter().map(|(v, m)| Cross::new((*v, m[k].0), 5, BLACK.stroke_width(1))))?;
        }
        g.draw_series(std::iter::empty::<Cross<(f64, f64), i32>>())?.label("model eigenvalues").legend(|(x, y)| Cross::new((x + 8, y), 4, BLACK));
    }
    for (i, p) in predictions.iter().enumerate() {
        let colour = if i == 0 { RED.mix(0.9) } else { BLACK.mix(0.5) };
        g.draw_series(std::iter::once(Rectangle::new([(p.interval_m_s[0], -0.02), (p.interval_m_s[1].min(v_hi), g_hi)], colour.mix(0.12).filled())))?;
        g.draw_series(LineSeries::new([(p.airspeed_m_s, -0.02), (p.airspeed_m_s, g_hi)], colour.stroke_width(2)))?
            .label(format!("{}: {:.1} m/s", p.method, p.airspeed_m_s))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], colour.stroke_width(2)));
    }
    if let Some(v) = linear_vf {
        g.draw_series(LineSeries::new([(v, -0.02), (v, g_hi)], BLACK.stroke_width(1)))?.label(format!("model linear V_f {v:.1} m/s")).legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK));
    }
    g.configure_series_labels().position(SeriesLabelPosition::LowerLeft).border_style(BLACK).background_style(WHITE.mix(0.85)).draw()?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stray_time_is_refused_before_the_grid_is_allocated() {
        // 100 samples at 1 ms, then one at 3.6e9 s (a stamp in the wrong unit).
        let mut rows: Vec<Vec<f64>> = (0..100).map(|k| vec![k as f64 * 1e-3, 50.0, 0.0, (k as f64).sin()]).collect();
        rows.push(vec![3.6e9, 50.0, 0.0, 0.0]);
        let Err(e) = uniform("x.csv".into(), rows, vec!["pitch_rad".into()]) else { panic!("a 3.6e9 s span was resampled") };
        let e = e.to_string();
        assert!(e.contains("check the time column"), "{e}");
        // A real gap is filled: 200 samples, 3 s missing in the middle.
        let rows: Vec<Vec<f64>> = (0..200).map(|k| vec![k as f64 * 1e-3 + if k >= 100 { 3.0 } else { 0.0 }, 50.0, 0.0, 0.0]).collect();
        let series = uniform("gap.csv".into(), rows, vec!["pitch_rad".into()]).unwrap();
        assert!((3199..=3200).contains(&series.time_s.len()), "{}", series.time_s.len());
        assert!(series.repaired > 2900);
    }
}
