//! `freeplay simulate` (one time history) and `freeplay fit-cubic`.

use std::io::Write;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, ValueEnum};
use nalgebra::SVector;
use serde_json::json;

use super::{print_json, ModelArgs, TurbulenceArgs, UsageError};
use freeplay::analysis::history::{simulate, Method, SimulationReport, SimulationSpec};
use freeplay::excitation::{CommandSchedule, Excitation};
use freeplay::integrate::{expadams, DenseStep, Observer, Tolerances};
use freeplay::model::{best_fit_cubic, ModalBasis, PetersInflow, STRUCTURAL_STATES};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodName {
    /// Adaptive Dormand–Prince 5(4) (the thesis' ode45 baseline).
    Dp45,
    /// Classic fixed-step RK4.
    Rk4,
    /// Exponential Adams–Bashforth–Moulton, order 8: the linear part exact, so not held to short steps by the fast inflow modes; smooth laws only. Its error is what its tolerance asks, so it defaults to 1e-10 (matches dp45 at RelTol 1e-7, which stability holds to steps far shorter than its tolerance asks).
    ExpAdams,
}

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Reduced velocity V = U/(b ω_θ).
    #[arg(long)]
    pub speed: f64,
    /// Length of the run in τ = ω_θ t (the thesis ran 3e5).
    #[arg(long, default_value_t = 3e5)]
    pub duration: f64,
    /// Start of the steady-state window in τ (default: the last half).
    #[arg(long, value_name = "TAU")]
    pub transient: Option<f64>,
    /// Integrator.
    #[arg(long, value_enum, default_value_t = MethodName::Dp45)]
    pub method: MethodName,
    /// Relative tolerance (dp45: default 1e-7, the thesis; exp-adams: 1e-10).
    #[arg(long)]
    pub rtol: Option<f64>,
    /// Absolute tolerance (dp45: default 1e-6, the thesis; exp-adams: 1e-10).
    #[arg(long)]
    pub atol: Option<f64>,
    /// Largest step in τ (dp45, exp-adams).
    #[arg(long, default_value_t = f64::INFINITY)]
    pub max_step: f64,
    /// Fixed step in τ (rk4; the thesis needed 0.01 at V = 1.17).
    #[arg(long, default_value_t = 0.01)]
    pub step: f64,
    /// Write τ, h̄, θ, h̄′, θ′, λ̄₀ and the gust (m/s) sampled every `--csv-interval` to FILE.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Sampling interval of the CSV in τ.
    #[arg(long, default_value_t = 0.1)]
    pub csv_interval: f64,
    /// Gaussian noise σ (rad) added to the pitch the online detector sees
    /// (not to the dynamics; seeded by --seed).
    #[arg(long, default_value_t = 0.0)]
    pub sensor_noise_rad: f64,
    #[command(flatten)]
    pub turbulence: TurbulenceArgs,
    /// Stop once the detector's verdict has held for --steady-hold τ (capped at --duration).
    #[arg(long)]
    pub until_steady: bool,
    /// How long the verdict must hold for --until-steady, τ.
    #[arg(long, default_value_t = 4000.0)]
    pub steady_hold: f64,
    /// Command excitations, as `freeplay drive` takes them (repeatable):
    /// step:T_S:DEG, pulse:T_S:WIDTH_S:DEG (a stick rap) or
    /// chirp:T0_S:T1_S:F0_HZ:F1_HZ:AMP_DEG. Times are seconds at the default
    /// physical scale (ω_θ = 20π rad/s, so 1 s = 62.83 τ); angles degrees.
    /// The run integrates piecewise between the command's changes (a chirp
    /// is re-applied at the detector's 1 ms samples).
    #[arg(long = "command", value_name = "EXCITATION")]
    pub commands: Vec<String>,
    /// Skip the classifier and the detector.
    #[arg(long)]
    pub no_analysis: bool,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
}

/// Writes samples on a fixed τ grid from the dense output.
struct CsvSampler<const S: usize, W: Write> {
    out: W,
    interval: f64,
    next_tau: f64,
    lambda0_weight: SVector<f64, S>,
    /// G = wᵀg: the state's tracked λ̄₀ less G w̄ is the induced flow (model::gust).
    gust_lambda0: f64,
    velocity_scale_m_s: f64,
    gust_m_s: f64,
    error: Option<std::io::Error>,
}

impl<const S: usize, W: Write> Observer<S> for CsvSampler<S, W> {
    fn observe(&mut self, step: &DenseStep<S>) -> ControlFlow<()> {
        while self.error.is_none() && self.next_tau <= step.t_end() {
            let s = ((self.next_tau - step.t0) / step.h).clamp(0.0, step.s_end);
            let x = step.state_at(s);
            let lambda0 = self.lambda0_weight.dot(&x) - self.gust_lambda0 * self.gust_m_s / self.velocity_scale_m_s;
            if let Err(e) = writeln!(self.out, "{},{},{},{},{},{},{}", self.next_tau, x[0], x[1], x[2], x[3], lambda0, self.gust_m_s) {
                self.error = Some(e);
            }
            self.next_tau += self.interval;
        }
        if self.error.is_some() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
    fn gust(&mut self, gust_m_s: f64) {
        self.gust_m_s = gust_m_s;
    }
}

fn run_sized<const S: usize>(spec: &SimulationSpec, csv: Option<(&PathBuf, f64)>) -> anyhow::Result<SimulationReport> {
    match csv {
        None => Ok(simulate::<S, _>(spec, &mut freeplay::integrate::NoObserver)?),
        Some((path, interval)) => {
            let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
            let mut out = std::io::BufWriter::new(file);
            writeln!(out, "tau,plunge,pitch_rad,plunge_rate,pitch_rate,induced_flow,gust_m_s")?;
            let basis = ModalBasis::new(&PetersInflow::new(spec.params.inflow_states)?)?;
            let mut weight = SVector::<f64, S>::zeros();
            let mut gust_lambda0 = 0.0;
            for j in 0..(S - STRUCTURAL_STATES) {
                weight[STRUCTURAL_STATES + j] = basis.lambda0_weight[j];
                gust_lambda0 += basis.lambda0_weight[j] * basis.input[j];
            }
            let mut sampler =
                CsvSampler { out, interval, next_tau: 0.0, lambda0_weight: weight, gust_lambda0, velocity_scale_m_s: spec.velocity_scale_m_s, gust_m_s: 0.0, error: None };
            let report = simulate::<S, _>(spec, &mut sampler)?;
            if let Some(e) = sampler.error {
                return Err(e).with_context(|| format!("writing {}", path.display()));
            }
            sampler.out.flush().with_context(|| format!("writing {}", path.display()))?;
            Ok(report)
        }
    }
}

pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    let params = args.model.params()?;
    if !(args.csv_interval > 0.0) {
        return Err(UsageError("--csv-interval must be positive".into()).into());
    }
    let method = match args.method {
        MethodName::Dp45 => {
            let t = Tolerances::default();
            Method::Dp45 { rtol: args.rtol.unwrap_or(t.rtol), atol: args.atol.unwrap_or(t.atol), max_step: args.max_step }
        }
        MethodName::Rk4 => Method::Rk4 { step: args.step },
        MethodName::ExpAdams => {
            let t = expadams::DEFAULT_TOLERANCES;
            Method::ExpAdams { rtol: args.rtol.unwrap_or(t.rtol), atol: args.atol.unwrap_or(t.atol), max_step: args.max_step }
        }
    };
    let commands = args
        .commands
        .iter()
        .map(|c| c.parse::<Excitation>())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| UsageError(format!("--command {e}")))?;
    let mut spec = SimulationSpec {
        commands: CommandSchedule::new(commands),
        params,
        law: args.model.stiffness,
        speed: args.speed,
        theta0_rad: args.model.theta0_deg.to_radians(),
        duration_tau: args.duration,
        transient_tau: args.transient,
        method,
        analyse: !args.no_analysis,
        sensor_noise_rad: args.sensor_noise_rad,
        until_steady: args.until_steady,
        steady_hold_tau: args.steady_hold,
        ..SimulationSpec::thesis(args.model.stiffness, args.speed, args.duration)
    };
    args.turbulence.apply(&mut spec)?;
    if spec.turbulence.is_some() {
        spec.method = Method::Rk4 { step: spec.detector_step_tau / SimulationSpec::TURBULENCE_SUBSTEPS as f64 };
    }
    let started = Instant::now();
    let csv = args.csv.as_ref().map(|p| (p, args.csv_interval));
    let report = freeplay::dispatch_state_size!(params.inflow_states, run_sized(&spec, csv),
        else Err(UsageError(format!("unsupported N = {}", params.inflow_states)).into()))
    .map_err(super::flag_errors_as_usage)?;
    let elapsed_s = started.elapsed().as_secs_f64();
    if args.json {
        return print_json(&json!({
            "speed": report.speed,
            "stiffness": args.model.stiffness.to_string(),
            "params": params,
            "theta0_deg": args.model.theta0_deg,
            "method": spec.method,
            "duration": spec.duration_tau,
            "tau_end": report.tau_end,
            "termination": report.termination,
            "final_state": report.final_state,
            "steady": report.steady,
            "stats": report.stats,
            "classification": report.classification,
            "detector": report.detector,
            "turbulence": spec.turbulence,
            "seed": args.turbulence.seed,
            "airspeed_m_s": spec.speed * spec.velocity_scale_m_s,
            "response": report.response,
            "elapsed_s": elapsed_s,
        }));
    }
    let s = &report.steady;
    println!("Time history at V = {} ({})", report.speed, args.model.describe());
    println!("  integrated to τ = {} ({:?}) in {:.3} s: {} steps, {} rejected, {} switches",
        report.tau_end, report.termination, elapsed_s, report.stats.accepted_steps, report.stats.rejected_steps, report.stats.switches);
    println!("  steady window τ ∈ [{}, {}]: pitch {:.6} … {:.6} rad, amplitude {:.6} rad ({:.4}°)",
        s.window_tau[0], s.window_tau[1], s.pitch_min, s.pitch_max, s.amplitude, s.amplitude.to_degrees());
    let shown: Vec<String> = s.pitch_peaks.iter().take(8).map(|p| format!("{p:.8}")).collect();
    println!("  fixed points: {} distinct of {} extrema{}: {}{}", s.pitch_peaks.len(), s.extrema_count,
        if s.extrema_count == 0 { " (no extremum: final pitch)" } else { "" },
        shown.join(", "), if s.pitch_peaks.len() > 8 { ", …" } else { "" });
    if let Some(c) = &report.classification {
        let class = match c.class {
            freeplay::analysis::classify::ResponseClass::Periodic => format!("periodic({})", c.period),
            other => format!("{other:?}").to_lowercase(),
        };
        println!("  classification: {class} (by {}; λ = {:.2e}/τ, {} Poincaré points, ω = {:.4})",
            c.decided_by, c.lyapunov, c.poincare_points, c.dominant_frequency);
    }
    if let Some(d) = &report.detector {
        println!("  online detector: {}{} (flag {}), amplitude {:.5} rad, reached at τ = {:.1} ({:.1} cycles), {} changes",
            d.state.name(), if d.period > 0 { format!(" period {}", d.period) } else { String::new() },
            d.flag, d.amplitude_rad, d.first_reached_tau, d.first_reached_cycles, d.state_changes);
    }
    if let Some(t) = &spec.turbulence {
        let r = &report.response;
        println!("  turbulence {t} (seed {}) at {:.2} m/s: gust RMS {:.3} m/s; pitch mean {:+.4}°, RMS {:.4}°; half-range per {:.2} s window p10 {:.4}°, p50 {:.4}°, p90 {:.4}°, max {:.4}°",
            args.turbulence.seed, spec.speed * spec.velocity_scale_m_s, r.gust_rms_m_s, r.pitch_mean_rad.to_degrees(), r.pitch_rms_rad.to_degrees(), r.window_tau / spec.tau_per_s,
            r.window_amplitude_rad.p10.to_degrees(), r.window_amplitude_rad.p50.to_degrees(), r.window_amplitude_rad.p90.to_degrees(), r.window_amplitude_rad.max.to_degrees());
    }
    if let Some(path) = &args.csv {
        println!("  samples written to {}", path.display());
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct FitCubicArgs {
    /// Free play δ (half-width of the dead band), degrees.
    #[arg(long)]
    pub freeplay_deg: f64,
    /// Fit over −R ≤ x ≤ R degrees (the thesis used 3).
    #[arg(long, default_value_t = 3.0)]
    pub range_deg: f64,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
}

pub fn fit_cubic(args: &FitCubicArgs) -> anyhow::Result<()> {
    let (c1, c3_per_deg2) = best_fit_cubic(args.freeplay_deg, args.range_deg).map_err(|e| UsageError(e.to_string()))?;
    let deg_per_rad = 180.0 / std::f64::consts::PI;
    let c3_per_rad2 = c3_per_deg2 * deg_per_rad * deg_per_rad;
    if args.json {
        return print_json(&json!({
            "freeplay_deg": args.freeplay_deg,
            "range_deg": args.range_deg,
            "c1": c1,
            "c3_per_deg2": c3_per_deg2,
            "c3_per_rad2": c3_per_rad2,
            "stiffness": format!("cubic:{c1},{c3_per_rad2}"),
        }));
    }
    println!("Best-fit cubic of a {}° dead band over ±{}° (continuous least squares):", args.freeplay_deg, args.range_deg);
    println!("  M(x) ≈ C1 x + C3 x³ with C1 = {c1:.5}, C3 = {c3_per_deg2:.5} per deg² = {c3_per_rad2:.4} per rad²");
    println!("  as a stiffness law: --stiffness cubic:{c1},{c3_per_rad2}  (or --stiffness bestfit:{})", args.freeplay_deg);
    Ok(())
}
