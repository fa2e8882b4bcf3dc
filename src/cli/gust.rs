//! `freeplay gust-response`: the linear section's response to a vertical
//! gust, in physical units. The frequency response to pitch and plunge (and
//! its static limit, the aeroelastic twist of a steady gust), and with
//! `--turbulence` the gust spectrum, the pitch response spectrum
//! |H(iω)|²·Φ_w(ω) and the RMS pitch it predicts: what a random-response
//! analysis of the linear section gives, to set beside a turbulent run.

use clap::Args;
use serde_json::json;

use super::{print_json, ModelArgs, TurbulenceArgs, UsageError};
use freeplay::model::gust::gust_frequency_response;

#[derive(Debug, Args)]
#[command(
    allow_negative_numbers = true,
    after_help = "Examples:\n  freeplay gust-response --airspeed-m-s 60 --turbulence dryden:1.69\n  freeplay gust-response --speed 2.2 --frequencies-hz 0:30:0.1 --json"
)]
pub struct GustResponseArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Reduced velocity V = U/(b ω_θ) (or give --airspeed-m-s).
    #[arg(long, conflicts_with = "airspeed_m_s")]
    pub speed: Option<f64>,
    /// Airspeed U, m/s, at the physical scale below.
    #[arg(long)]
    pub airspeed_m_s: Option<f64>,
    #[command(flatten)]
    pub turbulence: TurbulenceArgs,
    /// Frequencies as START:END:STEP, Hz.
    #[arg(long, default_value = "0:25:0.25")]
    pub frequencies_hz: String,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &GustResponseArgs) -> anyhow::Result<()> {
    let params = args.model.params()?;
    let scaling = args.turbulence.scaling()?;
    let scale = scaling.velocity_scale_m_s();
    let omega_theta = scaling.omega_theta_rad_s();
    let v = match (args.speed, args.airspeed_m_s) {
        (Some(v), _) => v,
        (None, Some(u)) => u / scale,
        (None, None) => return Err(UsageError("give --speed or --airspeed-m-s".into()).into()),
    };
    if !(v.is_finite() && v > 0.0) {
        return Err(UsageError(format!("the airspeed must be positive, got V = {v}")).into());
    }
    let frequencies = super::eval::parse_range(&args.frequencies_hz)?;
    let slope = args.model.stiffness.compile().map_err(|e| UsageError(e.to_string()))?.linearisation_slope();
    let u = v * scale;
    // Per frequency: H to pitch (rad per m/s) and to plunge (m per m/s).
    let mut rows = Vec::with_capacity(frequencies.len());
    for &f in &frequencies {
        let (theta, h) = gust_frequency_response(&params, v, slope, 2.0 * std::f64::consts::PI * f / omega_theta)?;
        rows.push((f, theta / scale, h * scaling.semi_chord_m / scale));
    }
    let turbulence = args.turbulence.turbulence;
    // One-sided spectra per rad/s; the RMS by the trapezoid over the grid.
    let spectra: Option<Vec<(f64, f64)>> = turbulence.map(|t| {
        rows.iter()
            .map(|(f, theta, _)| {
                let phi_w = t.model.spectrum(t.sigma_w_m_s, t.scale_length_m, u, 2.0 * std::f64::consts::PI * f);
                (phi_w, theta.norm_sqr() * phi_w)
            })
            .collect()
    });
    // The RMS from a grid of its own (the printed one is too coarse where
    // the gust's power is, below U/L): 3000 points log-spaced from 1e-4 to
    // 10³·ω_θ rad/s, by the trapezoid in ln ω.
    let rms = match turbulence {
        Some(t) => {
            let (lo, hi, n) = (1e-4f64.ln(), (1e3 * omega_theta).ln(), 3000);
            let mut sum = 0.0;
            let mut previous: Option<(f64, f64)> = None;
            for i in 0..=n {
                let ln_w = lo + (hi - lo) * i as f64 / n as f64;
                let w = ln_w.exp();
                let (theta, _) = gust_frequency_response(&params, v, slope, w / omega_theta)?;
                let density = (theta / scale).norm_sqr() * t.model.spectrum(t.sigma_w_m_s, t.scale_length_m, u, w) * w;
                if let Some((ln_prev, d_prev)) = previous {
                    sum += 0.5 * (density + d_prev) * (ln_w - ln_prev);
                }
                previous = Some((ln_w, density));
            }
            Some(sum.sqrt())
        }
        None => None,
    };
    let (static_theta, _) = gust_frequency_response(&params, v, slope, 0.0)?;
    if args.json {
        return print_json(&json!({
            "speed": v,
            "airspeed_m_s": u,
            "stiffness": args.model.stiffness.to_string(),
            "spring_slope": slope,
            "static_pitch_rad_per_m_s": static_theta.re / scale,
            "turbulence": turbulence,
            "pitch_rms_rad": rms,
            "frequencies_hz": frequencies,
            "pitch_re": rows.iter().map(|r| r.1.re).collect::<Vec<_>>(),
            "pitch_im": rows.iter().map(|r| r.1.im).collect::<Vec<_>>(),
            "plunge_re": rows.iter().map(|r| r.2.re).collect::<Vec<_>>(),
            "plunge_im": rows.iter().map(|r| r.2.im).collect::<Vec<_>>(),
            "gust_spectrum": spectra.as_ref().map(|s| s.iter().map(|x| x.0).collect::<Vec<_>>()),
            "pitch_spectrum": spectra.as_ref().map(|s| s.iter().map(|x| x.1).collect::<Vec<_>>()),
        }));
    }
    println!("Gust response at V = {v:.4} ({u:.2} m/s; {}), linear law slope {slope}", args.model.describe());
    println!("  a steady gust of 1 m/s (down) pitches the section {:+.5}° (the static aeroelastic twist)", static_theta.re.to_degrees() / scale);
    match (&spectra, turbulence) {
        (Some(s), Some(t)) => {
            println!("  in {t}: predicted pitch RMS {:.4}° (the spectrum integrated over all frequencies)", rms.unwrap_or(f64::NAN).to_degrees());
            println!("  {:>7}  {:>12}  {:>9}  {:>12}  {:>13}  {:>14}", "f Hz", "|θ/w| deg/(m/s)", "phase °", "|h/w| mm/(m/s)", "Φ_w (m/s)²s/rad", "Φ_θ rad²s/rad");
            for ((f, theta, h), (phi_w, phi_theta)) in rows.iter().zip(s) {
                println!("  {f:>7.2}  {:>15.6}  {:>9.2}  {:>14.4}  {phi_w:>15.4e}  {phi_theta:>14.4e}", theta.norm().to_degrees(), theta.arg().to_degrees(), h.norm() * 1e3);
            }
        }
        _ => {
            println!("  {:>7}  {:>15}  {:>9}  {:>14}", "f Hz", "|θ/w| deg/(m/s)", "phase °", "|h/w| mm/(m/s)");
            for (f, theta, h) in &rows {
                println!("  {f:>7.2}  {:>15.6}  {:>9.2}  {:>14.4}", theta.norm().to_degrees(), theta.arg().to_degrees(), h.norm() * 1e3);
            }
        }
    }
    Ok(())
}
