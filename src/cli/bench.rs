//! `freeplay bench`: the model benchmarks, printed as figures (never asserted).
//!
//! - ns per right-hand-side evaluation and per RK4 step (N = 9), both for the
//!   node's matrix form of the step and the generic four-stage form;
//! - one thesis-length run (τ = 3e5, DP45, RelTol 1e-7, AbsTol 1e-6, cubic
//!   C₁ = 0.01, C₃ = 50, V = 1.3) and the same run in SciPy's `solve_ivp`
//!   (RK45, same tolerances, same equations), measured in this invocation
//!   and reported as a ratio.
//!
//! `--quick` shortens every measurement (the CI smoke).

use std::hint::black_box;
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use serde_json::{json, Value};

use super::print_json;
use freeplay::analysis::history::{simulate, SimulationSpec};
use freeplay::integrate::{NoObserver, Rk4, SemiLinearRk4};
use freeplay::model::{SectionParams, Section, StiffnessLaw};

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Short runs only (a smoke test of the benchmark, figures not meaningful).
    #[arg(long)]
    pub quick: bool,
    /// Python with SciPy for the peer measurement (default: $FREEPLAY_PYTHON,
    /// then .venv/bin/python, then python3).
    #[arg(long, value_name = "PATH")]
    pub python: Option<PathBuf>,
    /// Skip the SciPy peer.
    #[arg(long)]
    pub no_scipy: bool,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Only measure the machine: spin on the last CPU for SECONDS reading the
    /// clock, and report every gap (the thread not running) longer than
    /// 100 µs and 1 ms. The floor under the node's loop timing: a stall seen
    /// here is the host's, not the node's. Prints JSON.
    #[arg(long, value_name = "SECONDS")]
    pub stall_probe: Option<f64>,
    /// With --stall-probe: probe every CPU at once (a thread pinned to each),
    /// not only the step loop's. The totals are over all of them, with each
    /// CPU's own under `per_cpu`. A peer and the node's I/O threads live on
    /// the other CPUs, and their stalls are the latency's tail.
    #[arg(long, requires = "stall_probe")]
    pub all_cpus: bool,
    /// Only measure a running node's latency: publish N distinct airspeeds
    /// at 100 Hz and time the first state carrying each, from a ros2-client
    /// participant (node `freeplay_bench`), secured when the ROS 2
    /// security variables say so: the cost of SROS2 (bench-security.sh).
    /// Prints JSON.
    #[arg(long, value_name = "N")]
    pub latency_peer: Option<usize>,
    /// The surface --latency-peer flies.
    #[arg(long, value_name = "NAME", default_value = "stabilator", requires = "latency_peer")]
    pub latency_surface: String,
    /// Only the soak: the live node (`freeplay run`, a child process) for
    /// MINUTES under load: --soak-surfaces at 1 kHz, every input stream at
    /// --soak-input-rate-hz with one message in ten out of range or NaN,
    /// recording rotated every --soak-rotate-s. Reports the node's RSS growth
    /// after warm-up, drops, overruns, refused inputs, and replays every part
    /// bit for bit (an error if they differ). 30 minutes in bench-all.sh.
    #[arg(long, value_name = "MINUTES")]
    pub soak: Option<f64>,
    #[arg(long, value_name = "N", default_value_t = 100, requires = "soak")]
    pub soak_surfaces: usize,
    #[arg(long, value_name = "SECONDS", default_value_t = 300.0, requires = "soak")]
    pub soak_rotate_s: f64,
    #[arg(long, value_name = "HZ", default_value_t = 50.0, requires = "soak")]
    pub soak_input_rate_hz: f64,
    /// Keep the soak's configuration, log and recording here (default: a
    /// temporary directory, removed at the end).
    #[arg(long, value_name = "DIR", requires = "soak")]
    pub soak_dir: Option<PathBuf>,
}

/// See `BenchArgs::stall_probe` and `BenchArgs::all_cpus`.
fn stall_probe(seconds: f64, all_cpus: bool) -> anyhow::Result<()> {
    anyhow::ensure!(seconds.is_finite() && seconds > 0.0 && seconds <= 3600.0, "--stall-probe takes 0 < SECONDS <= 3600");
    if !all_cpus {
        return print_json(&probe_cpu(freeplay::node::default_rt_cpu(), seconds)?);
    }
    let cpus = freeplay::node::cpu_count();
    let per_cpu = std::thread::scope(|scope| {
        let probes: Vec<_> = (0..cpus).map(|cpu| scope.spawn(move || probe_cpu(cpu, seconds))).collect();
        probes.into_iter().map(|p| p.join().expect("a probe thread")).collect::<anyhow::Result<Vec<_>>>()
    })?;
    let sum = |key: &str| per_cpu.iter().map(|p| p[key].as_u64().unwrap_or(0)).sum::<u64>();
    let worst = per_cpu.iter().map(|p| p["worst_gap_us"].as_f64().unwrap_or(0.0)).fold(0.0, f64::max);
    let stalled = per_cpu.iter().map(|p| p["stalled_fraction"].as_f64().unwrap_or(0.0)).sum::<f64>() / cpus as f64;
    print_json(&json!({
        "seconds": seconds,
        "cpus": cpus,
        "gaps_over_100us": sum("gaps_over_100us"),
        "gaps_over_1ms": sum("gaps_over_1ms"),
        "worst_gap_us": worst,
        "stalled_fraction": stalled,
        "per_cpu": per_cpu,
    }))
}

/// Spins on `cpu` for `seconds`, reading the clock; every gap is a time
/// the thread did not run.
fn probe_cpu(cpu: usize, seconds: f64) -> anyhow::Result<serde_json::Value> {
    freeplay::node::pin_current_thread(cpu).map_err(|e| anyhow::anyhow!("pinning the probe to CPU {cpu}: {e}"))?;
    let start = Instant::now();
    let end = std::time::Duration::from_secs_f64(seconds);
    let (mut over_100us, mut over_1ms, mut worst_ns, mut stalled_ns) = (0u64, 0u64, 0u128, 0u128);
    let mut previous = start;
    loop {
        let now = Instant::now();
        let gap = (now - previous).as_nanos();
        if gap > 100_000 {
            over_100us += 1;
            stalled_ns += gap;
        }
        if gap > 1_000_000 {
            over_1ms += 1;
        }
        worst_ns = worst_ns.max(gap);
        previous = now;
        if now - start >= end {
            break;
        }
    }
    Ok(json!({
        "seconds": seconds,
        "cpu": cpu,
        "gaps_over_100us": over_100us,
        "gaps_over_1ms": over_1ms,
        "worst_gap_us": worst_ns as f64 / 1e3,
        "stalled_fraction": stalled_ns as f64 / (seconds * 1e9),
    }))
}

fn best_of<T>(repeats: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..repeats {
        let start = Instant::now();
        let out = f();
        best = best.min(start.elapsed().as_secs_f64());
        last = Some(out);
    }
    (best, last.expect("at least one repeat"))
}

fn python_path(args: &BenchArgs) -> PathBuf {
    if let Some(p) = &args.python {
        return p.clone();
    }
    if let Some(p) = std::env::var_os("FREEPLAY_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = PathBuf::from(".venv/bin/python");
    if venv.exists() {
        return venv;
    }
    PathBuf::from("python3")
}

/// The SciPy peer script, embedded so the benchmark runs from any directory.
const SCIPY_PEER: &str = include_str!("../../launch-scripts/bench_scipy.py");

pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    if let Some(seconds) = args.stall_probe {
        return stall_probe(seconds, args.all_cpus);
    }
    if let Some(samples) = args.latency_peer {
        println!("{}", serde_json::to_string_pretty(&super::latency::run(samples, &args.latency_surface)?)?);
        return Ok(());
    }
    if let Some(minutes) = args.soak {
        anyhow::ensure!(args.soak_input_rate_hz.is_finite() && args.soak_input_rate_hz > 0.0 && args.soak_input_rate_hz <= 1000.0, "--soak-input-rate-hz takes 0 < HZ <= 1000");
        return super::soak::run(&super::soak::SoakSpec {
            minutes,
            surfaces: args.soak_surfaces,
            rotate_s: args.soak_rotate_s,
            input_rate_hz: args.soak_input_rate_hz,
            dir: args.soak_dir.clone(),
            json: args.json,
        });
    }
    let params = SectionParams::default();
    let cubic: StiffnessLaw = "cubic:0.01,50".parse()?;
    let mut section = Section::<13>::new(&params, cubic.compile()?, 1.3)?;
    let mut x = section.initial_state((-3.0f64).to_radians());
    section.reset_branch(&x);

    // Right-hand side: evaluate on a state that changes, so nothing folds.
    let rhs_evals: u64 = if args.quick { 200_000 } else { 20_000_000 };
    let (rhs_s, _) = best_of(3, || {
        let mut y = x;
        let mut dy = y;
        for _ in 0..rhs_evals {
            section.derivative(black_box(&y), &mut dy);
            y[1] += black_box(dy[4]) * 1e-300;
        }
        y
    });
    let rhs_ns = rhs_s * 1e9 / rhs_evals as f64;

    let rk4_steps: u64 = if args.quick { 100_000 } else { 10_000_000 };
    let rk4 = Rk4 { substeps: 1 };
    let (rk4_s, _) = best_of(3, || {
        let mut y = x;
        for _ in 0..rk4_steps {
            rk4.advance(&mut section, black_box(&mut y), 0.01);
        }
        y
    });
    let rk4_ns = rk4_s * 1e9 / rk4_steps as f64;
    // The node's RK4: the same step as one matrix–vector product and four
    // spring evaluations (integrate::semilinear).
    let semilinear = SemiLinearRk4::new(&section, 0.01, 1);
    let (semilinear_s, _) = best_of(3, || {
        let mut y = x;
        for _ in 0..rk4_steps {
            semilinear.advance(&mut section, black_box(&mut y));
        }
        y
    });
    let semilinear_ns = semilinear_s * 1e9 / rk4_steps as f64;
    x[0] = 0.0;
    let turbulence = surface_step_bench(args.quick)?;

    let duration = if args.quick { 3e3 } else { 3e5 };
    // Integration and fixed points only, like the SciPy peer: no classifier or detector.
    let spec = SimulationSpec { analyse: false, ..SimulationSpec::thesis(cubic, 1.3, duration) };
    let (run_s, report) = best_of(if args.quick { 1 } else { 3 }, || simulate::<13, _>(&spec, &mut NoObserver));
    let report = report?;

    let scipy: Value = if args.no_scipy {
        json!({"skipped": "--no-scipy"})
    } else {
        let python = python_path(args);
        let script = std::env::temp_dir().join(format!("freeplay-bench-scipy-{}.py", std::process::id()));
        std::fs::write(&script, SCIPY_PEER).with_context(|| format!("writing {}", script.display()))?;
        let output = Command::new(&python)
            .arg(&script)
            .args(["--speed", "1.3", "--duration", &duration.to_string(), "--rtol", "1e-7", "--atol", "1e-6"])
            .output();
        let _ = std::fs::remove_file(&script);
        match output {
            Ok(o) if o.status.success() => serde_json::from_slice(&o.stdout).context("parsing the SciPy peer's JSON")?,
            Ok(o) => json!({"skipped": format!("{} failed: {}", python.display(), String::from_utf8_lossy(&o.stderr).trim())}),
            Err(e) => json!({"skipped": format!("cannot run {}: {e}", python.display())}),
        }
    };
    let ratio = scipy.get("elapsed_s").and_then(Value::as_f64).map(|t| t / run_s);
    let replay = replay_bench(args.quick)?;
    let result = json!({
        "quick": args.quick,
        "rhs_ns": rhs_ns,
        "rk4_step_ns": semilinear_ns,
        "rk4_generic_step_ns": rk4_ns,
        "surface_step": turbulence,
        "thesis_run": {
            "case": "cubic C1=0.01 C3=50, V=1.3, DP45 rtol 1e-7 atol 1e-6",
            "duration_tau": duration,
            "elapsed_s": run_s,
            "steps": report.stats.accepted_steps,
            "rejected": report.stats.rejected_steps,
            "rhs_evaluations": report.stats.derivative_evaluations,
            "amplitude_rad": report.steady.amplitude,
        },
        "scipy": scipy,
        "speedup_vs_scipy": ratio,
        "replay": replay,
    });
    if args.json {
        return print_json(&result);
    }
    println!("freeplay model benchmarks{}", if args.quick { " (quick smoke: figures not meaningful)" } else { "" });
    println!(
        "  replay --check, 1 surface at 1 kHz: {:.0} s of flight in {:.3} s → {:.0}× real time ({} messages; recording {:.1} MB = {:.0} MB per surface-hour)",
        replay["flight_s"].as_f64().unwrap_or(0.0),
        replay["check_s"].as_f64().unwrap_or(0.0),
        replay["speed_vs_real_time"].as_f64().unwrap_or(0.0),
        replay["messages_compared"],
        replay["bytes"].as_f64().unwrap_or(0.0) / 1e6,
        replay["bytes_per_surface_hour"].as_f64().unwrap_or(0.0) / 1e6,
    );
    println!("  right-hand side, N = 9          {rhs_ns:8.1} ns/evaluation");
    println!("  RK4 step, N = 9 (node's form)   {semilinear_ns:8.1} ns/step  (matrix form of the step: integrate::semilinear)");
    println!("  RK4 step, N = 9 (generic)       {rk4_ns:8.1} ns/step  (four right-hand sides: integrate::rk4)");
    for row in turbulence.as_array().into_iter().flatten() {
        let ns = |key: &str| row[key].as_f64().unwrap_or(f64::NAN);
        println!(
            "  the node's step per surface, {:>3} surface(s) (RK4, detector, sample; linear law at 50 m/s): calm {:.1} ns, Dryden turbulence {:.1} ns ({:+.1} %), von Kármán {:.1} ns ({:+.1} %); the gust's machinery alone (σ_w 1 µm/s) {:.1} ns ({:+.1} %) (fastest rounds; median round ratio)",
            row["surfaces"], ns("calm_ns"), ns("dryden_ns"), 100.0 * (ns("dryden_ratio_median") - 1.0), ns("von_karman_ns"), 100.0 * (ns("von_karman_ratio_median") - 1.0),
            ns("machinery_ns"), 100.0 * (ns("machinery_ratio_median") - 1.0)
        );
    }
    println!("  thesis-length run (τ = {duration:e})  {run_s:8.3} s  ({} steps, {} rejected, amplitude {:.6} rad)",
        report.stats.accepted_steps, report.stats.rejected_steps, report.steady.amplitude);
    match (scipy.get("elapsed_s").and_then(Value::as_f64), ratio) {
        (Some(t), Some(r)) => println!("  same run in SciPy solve_ivp RK45 {t:8.3} s  (amplitude {:.6} rad)  → freeplay is {r:.0}× faster",
            scipy.get("amplitude_rad").and_then(Value::as_f64).unwrap_or(f64::NAN)),
        _ => println!("  SciPy peer skipped: {}", scipy.get("skipped").and_then(Value::as_str).unwrap_or("unknown")),
    }
    Ok(())
}

/// The node's step per surface (`Fleet::step`: RK4, detector, trend,
/// sample) in calm air and in Dryden and von Kármán turbulence: the cost
/// of the gust (filter, noise, the gust's terms in the step), for a node of
/// one surface and for a fleet of 100 that fly one atmosphere (its gust
/// made once a step for all). The linear law at 50 m/s, so that the gust
/// changes no switching work. The configurations are measured in turn,
/// many short rounds, and the fastest round of each kept, so a slow spell
/// of the host does not land on one of them.
fn surface_step_bench(quick: bool) -> anyhow::Result<Value> {
    use freeplay::excitation::turbulence::{TurbulenceModel, TurbulenceSpec};
    use freeplay::surface::{Fleet, FleetSpec, SurfaceSpec};
    let fleet_of = |surfaces: usize, turbulence: Option<(TurbulenceModel, f64)>| -> anyhow::Result<Fleet> {
        let spec = FleetSpec {
            initial_airspeed_m_s: 50.0,
            turbulence: match turbulence {
                Some((model, sigma_w_m_s)) => TurbulenceSpec { enabled: true, model, sigma_w_m_s, ..TurbulenceSpec::default() },
                None => TurbulenceSpec::default(),
            },
            surfaces: (0..surfaces).map(|i| SurfaceSpec { name: format!("s{i}"), stiffness: freeplay::model::StiffnessLaw::Linear, ..SurfaceSpec::default() }).collect(),
            ..FleetSpec::default()
        };
        Ok(Fleet::new(spec)?)
    };
    let mut rows = Vec::new();
    for surfaces in [1usize, 100] {
        let steps: u64 = if quick { 100 } else { (20_000 / surfaces as u64).max(200) };
        // The fourth: Dryden at 1 µm/s, the gust's machinery (noise, filter,
        // the gust's terms in the step) on a section the detector sees at
        // rest, which parts the cost of making the gust from the detector's
        // work on the motion it causes.
        let mut fleets = [
            fleet_of(surfaces, None)?,
            fleet_of(surfaces, Some((TurbulenceModel::Dryden, 2.0)))?,
            fleet_of(surfaces, Some((TurbulenceModel::VonKarman, 2.0)))?,
            fleet_of(surfaces, Some((TurbulenceModel::Dryden, 1e-6)))?,
        ];
        let mut best = [f64::INFINITY; 4];
        let mut ratios: [Vec<f64>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        let mut k = [0u64; 4];
        // Past the start's transient first (the detector's first cycles).
        for (i, fleet) in fleets.iter_mut().enumerate() {
            for _ in 0..(if quick { 100 } else { 5_000 }) {
                fleet.step(k[i], |s| {
                    black_box(s.pitch_rad);
                });
                k[i] += 1;
            }
        }
        for _ in 0..if quick { 1 } else { 41 } {
            let mut round = [0.0; 4];
            for (i, fleet) in fleets.iter_mut().enumerate() {
                let started = Instant::now();
                let mut sink = 0.0;
                for _ in 0..steps {
                    fleet.step(k[i], |s| sink += s.pitch_rad);
                    k[i] += 1;
                }
                black_box(sink);
                round[i] = started.elapsed().as_secs_f64() * 1e9 / (steps * surfaces as u64) as f64;
                best[i] = best[i].min(round[i]);
            }
            ratios[0].push(round[1] / round[0]);
            ratios[1].push(round[2] / round[0]);
            ratios[2].push(round[3] / round[0]);
        }
        // The ratio of each round (its three runs back to back, so under
        // the same load), their median: steadier than a ratio of minima.
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        rows.push(json!({
            "surfaces": surfaces, "steps_per_round": steps, "calm_ns": best[0], "dryden_ns": best[1], "von_karman_ns": best[2],
            "dryden_ratio_median": median(&mut ratios[0]), "von_karman_ratio_median": median(&mut ratios[1]),
            "machinery_ns": best[3], "machinery_ratio_median": median(&mut ratios[2]),
        }));
    }
    Ok(json!(rows))
}

/// Replay speed: a recording of the default surface at 1 kHz (an hour; two
/// minutes with --quick) with a flight-test airspeed ramp sent at 50 Hz,
/// written by [`freeplay::record::synthesize`] (the node's own fleet, output
/// stage and recorder, without DDS or real time), then checked by
/// `replay --check`'s code. Timed: reading, rebuilding the fleet, stepping and
/// comparing every message.
fn replay_bench(quick: bool) -> anyhow::Result<Value> {
    use freeplay::record::replay::{check, Recording};
    let flight_s: f64 = if quick { 120.0 } else { 3600.0 };
    let dir = std::env::temp_dir().join(format!("freeplay-bench-replay-{}", std::process::id()));
    let mut config = freeplay::config::Config::default();
    config.record.dir = dir.clone();
    let steps = (flight_s * config.fleet.step_rate_hz) as u64;
    // 30 → 80 → 30 m/s, a sawtooth of 10 minutes, sent at 50 Hz.
    let airspeed = |k: u64| (k % 20 == 0).then(|| {
        let t = (k as f64 * 1e-3) % 600.0;
        30.0 + 50.0 * (1.0 - (t / 300.0 - 1.0).abs())
    });
    let written = Instant::now();
    let report = freeplay::record::synthesize(&config, steps, airspeed, 1_797_000_000_000_000_000)?;
    let write_s = written.elapsed().as_secs_f64();
    let started = Instant::now();
    let recording = Recording::open(&report.files)?;
    let result = check(&recording)?;
    let check_s = started.elapsed().as_secs_f64();
    // FREEPLAY_BENCH_KEEP=1 keeps the synthetic recording (for profiling replay).
    if std::env::var_os("FREEPLAY_BENCH_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    } else {
        eprintln!("freeplay bench: kept {}", report.files[0].display());
    }
    anyhow::ensure!(result.identical, "the synthetic recording does not replay: {:?}", result.first_mismatch);
    Ok(json!({
        "flight_s": flight_s,
        "check_s": check_s,
        "speed_vs_real_time": flight_s / check_s,
        "messages_compared": result.messages_compared,
        "bytes": report.bytes,
        "bytes_per_surface_hour": report.bytes as f64 * 3600.0 / flight_s,
        "write_s": write_s,
    }))
}
