//! The `freeplay` command line. This is the one place that turns an outcome
//! into a process exit code: 0 success, 1 failure, 2 usage error (a malformed
//! or out-of-range flag).

// `!(x > 0.0)` is how a NaN flag value fails validation (see the library root).
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod cli;

use clap::{Parser, Subcommand};

/// freeplay: a nonlinear aeroelastic wing section (pitch/plunge, control-surface
/// free play, Peters finite-state inflow) and the thesis' analyses.
///
/// Speeds are reduced velocities V = U/(b ω_θ), times τ = ω_θ t; angles in
/// degrees on flags whose names say so, radians elsewhere.
#[derive(Debug, Parser)]
#[command(name = "freeplay", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The live ROS 2 node: steps the surfaces in real time over DDS.
    Run(cli::node::RunArgs),
    /// Flight-test driver: publishes airspeed profiles and command excitations.
    Drive(cli::drive::DriveArgs),
    /// Live terminal view of every surface on this machine (iceoryx2).
    Monitor(cli::monitor::MonitorArgs),
    /// Check a recording bit for bit, summarise it, or play it back over DDS.
    Replay(cli::replay::ReplayArgs),
    /// Linear flutter and divergence speeds of the linearised section.
    Flutter(cli::flutter::FlutterArgs),
    /// One time history; summarises the steady state by its fixed points.
    Simulate(cli::simulate::SimulateArgs),
    /// The offline classifier on one time history, with its evidence (text, JSON or a plot).
    Classify(cli::classify::ClassifyArgs),
    /// Bifurcation diagram over airspeed (and free play), with a PNG plot.
    Sweep(cli::sweep::SweepArgs),
    /// The linear section's response to a vertical gust: frequency response, static twist, turbulence spectrum and RMS.
    GustResponse(cli::gust::GustResponseArgs),
    /// Best-fit cubic of a free play (thesis Table 4.3).
    FitCubic(cli::simulate::FitCubicArgs),
    /// Probability of flutter versus flight hours since maintenance.
    Risk(cli::risk::RiskArgs),
    /// The LCO/flutter detector on a measured signal over ROS 2 (Float64, Imu, AeroelasticState).
    Watch(cli::watch::WatchArgs),
    /// Modes at each test point and a predicted flutter airspeed, from a recording, a rosbag2 MCAP or a CSV.
    Analyze(cli::analyze::AnalyzeArgs),
    /// Fly the fleet through the airspeed and commands of any rosbag2 MCAP; writes a freeplay recording.
    Resim(cli::resim::ResimArgs),
    /// Score the online detector against the offline classifier.
    DetectorEval(cli::eval::EvalArgs),
    /// Model and replay benchmarks (ns per evaluation, thesis-length run vs SciPy, replay speed); all: launch-scripts/bench-all.sh.
    Bench(cli::bench::BenchArgs),
}

fn main() {
    // Exit quietly when stdout is a closed pipe (`freeplay … | head`), as
    // Unix tools do, instead of panicking in println!.
    #[cfg(unix)]
    // SAFETY: restoring the default action of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    // RustDDS reports through the `log` crate: its security plugins' refusals
    // (an unauthenticated peer, a handshake that fails, a topic outside the
    // permissions) are warnings, shown by default; RUST_LOG widens or narrows it.
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("rustdds::security=warn")).format_target(true).init();
    let cli = Cli::parse();
    let outcome = match &cli.command {
        Command::Run(args) => cli::node::run(args),
        Command::Drive(args) => cli::drive::drive(args),
        Command::Replay(args) => cli::replay::run(args),
        Command::Monitor(args) => cli::monitor::run(args),
        Command::Flutter(args) => cli::flutter::run(args),
        Command::Simulate(args) => cli::simulate::run(args),
        Command::Classify(args) => cli::classify::run(args),
        Command::Sweep(args) => cli::sweep::run(args),
        Command::FitCubic(args) => cli::simulate::fit_cubic(args),
        Command::GustResponse(args) => cli::gust::run(args),
        Command::Risk(args) => cli::risk::run(args),
        Command::DetectorEval(args) => cli::eval::run(args),
        Command::Analyze(args) => cli::analyze::run(args),
        Command::Watch(args) => cli::watch::run(args),
        Command::Resim(args) => cli::resim::run(args),
        Command::Bench(args) => cli::bench::run(args),
    };
    let code = match outcome {
        Ok(()) => 0,
        Err(error) => {
            eprintln!("freeplay: error: {error:#}");
            if error.downcast_ref::<cli::UsageError>().is_some() {
                2
            } else {
                1
            }
        }
    };
    std::process::exit(code);
}
