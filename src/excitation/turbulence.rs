//! Atmospheric turbulence: the vertical gust w_g(t) of MIL-F-8785C /
//! MIL-HDBK-1797, as a shaping filter driven by seeded white noise. Pure:
//! the gust of step k is a function of the seed, the step index and the
//! airspeeds flown, so a run replays bit for bit and anyone with the seed
//! can regenerate it (docs/model.md, "Turbulence").
//!
//! **Spectra** (one-sided, (m/s)² per rad/s, Ω = ω/U the spatial frequency):
//!
//! ```text
//! Dryden      Φ_w(ω) = σ² (L/πU) (1 + 3(Lω/U)²) / (1 + (Lω/U)²)²
//! von Kármán  Φ_w(ω) = σ² (L/πU) (1 + 8/3 (1.339 Lω/U)²) / (1 + (1.339 Lω/U)²)^(11/6)
//! ```
//!
//! Both integrate to σ² over ω ∈ [0, ∞). L_w is the MIL-F-8785C scale
//! (1750 ft = 533.4 m above 2000 ft; MIL-HDBK-1797 writes the same spectra
//! with 2L_w and half the length).
//!
//! **Filters.** In normalised time θ = Ut/L (distance flown, in scale
//! lengths: the frozen field) the filters are fixed:
//! w = (σ/√π) H̃(p) ν, ν white of intensity π, so |H̃|² is the spectrum's shape.
//! Dryden: H̃(p) = (1 + √3 p)/(1 + p)², exact. von Kármán: its irrational
//! shape is approximated by the exact factor (1 + √(8/3)·a p)/(1 + a p),
//! a = 1.339, times a rational fit of (1 + (a|p|)²)^(−5/12): six zero–pole
//! pairs and one closing pole, fitted in log magnitude over
//! a|p| ∈ [10⁻², 3·10⁴] by `launch-scripts/vonkarman_fit.py`. Its spectrum
//! is within 1.3 % of the exact one there (a unit test checks 1.5 %): that
//! span covers 0.1–50 Hz from 20 to 260 m/s at L_w = 533 m. The usual
//! third-order approximation (MATLAB's von Kármán block) rolls off as ω⁻²
//! from a few times U/L on, which at 2–20 Hz is several times too little
//! gust for an aeroelastic mode; the fit keeps the ω^(−5/3) of the
//! inertial subrange. Beyond its span it rolls off as ω⁻², so w_g has
//! finite variance.
//!
//! **Discretisation**, exact for noise held over each step: the step moves
//! the air Δθ = UΔt/L scale lengths, and the filter state advances by the
//! matrix exponential of the augmented system [[A, B], [0, 0]]·Δθ (a zero-
//! order hold). The held noise has variance π/Δθ, so the gain of the unit
//! normal n_k is Γ/√Δθ times σ: at U = 0 the air stands still (Φ = I, no
//! noise), and a change of σ changes the noise that enters, not the gust
//! already in the filter (w_g stays continuous, as air entering a patch of
//! other intensity). The exponential depends on U, Δt and L alone, so a
//! fleet shares it ([`GustFilter`]) and rebuilds it when the airspeed
//! changes (a few microseconds, allocation-free).
//!
//! **Noise.** n_k is a standard normal from outputs 64k, 64k + 1, … of
//! SplitMix64 seeded with the seed (Steele, Lea & Flood 2014: output j is
//! the mix of seed + (j + 1)·0x9E3779B97F4A7C15), through a 128-layer
//! ziggurat (Marsaglia & Tsang 2000; Doornik 2005), with Wichura's AS 241
//! Φ⁻¹ as its last resort ([`unit_normal`]). They are written here, not
//! taken from a crate: the stream is part of the recordings' replay
//! contract, and a dependency's update must not change it.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Most states of a shaping filter (the von Kármán fit has eight).
pub const MAX_FILTER_STATES: usize = 8;

/// The MIL-F-8785C vertical scale length above 2000 ft: 1750 ft.
pub const DEFAULT_SCALE_LENGTH_M: f64 = 533.4;

/// von Kármán's 1.339 (= √π Γ(5/6)/Γ(1/3)).
const VON_KARMAN_A: f64 = 1.339;
/// The fit's zeros and poles in a|p| (launch-scripts/vonkarman_fit.py).
const VON_KARMAN_ZEROS: [f64; 6] = [3.0345651110161627, 15.663954598812799, 83.74625683962616, 448.47728801042047, 2407.450745439088, 13683.21242516618];
const VON_KARMAN_POLES: [f64; 6] = [1.0813348313897855, 3.9524750921068126, 20.70437245245845, 110.76802091889854, 593.2420390584812, 3189.984990236736];
const VON_KARMAN_CLOSING_POLE: f64 = 18941.31503865097;

/// The syntax of a turbulence specification, for `--help` and errors.
pub const TURBULENCE_SYNTAX: &str = "dryden:SIGMA_W[,L_W] or vonkarman:SIGMA_W[,L_W] (SIGMA_W in m/s, or light | moderate | severe; L_W in m, default 533.4)";

/// The spectrum.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TurbulenceModel {
    #[default]
    Dryden,
    VonKarman,
}

impl TurbulenceModel {
    pub fn name(self) -> &'static str {
        match self {
            TurbulenceModel::Dryden => "dryden",
            TurbulenceModel::VonKarman => "vonkarman",
        }
    }

    /// The one-sided spectrum Φ_w(ω) of intensity `sigma_w_m_s`, scale
    /// `scale_length_m`, at airspeed `airspeed_m_s`, (m/s)² per rad/s.
    pub fn spectrum(self, sigma_w_m_s: f64, scale_length_m: f64, airspeed_m_s: f64, omega_rad_s: f64) -> f64 {
        let scale = sigma_w_m_s * sigma_w_m_s * scale_length_m / (std::f64::consts::PI * airspeed_m_s);
        let x = scale_length_m * omega_rad_s / airspeed_m_s;
        scale * self.shape(x)
    }

    /// |H̃(ix)|², the spectrum's shape in normalised frequency x = Lω/U.
    pub fn shape(self, x: f64) -> f64 {
        match self {
            TurbulenceModel::Dryden => (1.0 + 3.0 * x * x) / (1.0 + x * x).powi(2),
            TurbulenceModel::VonKarman => {
                let y = VON_KARMAN_A * x;
                (1.0 + 8.0 / 3.0 * y * y) / (1.0 + y * y).powf(11.0 / 6.0)
            }
        }
    }

    /// The filter's first-order sections: (zero time constant or 0, pole
    /// time constant), in normalised time, the last one zero-less.
    fn sections(self) -> Vec<(f64, f64)> {
        match self {
            TurbulenceModel::Dryden => vec![(3f64.sqrt(), 1.0), (0.0, 1.0)],
            TurbulenceModel::VonKarman => {
                let a = VON_KARMAN_A;
                let mut s = vec![((8.0f64 / 3.0).sqrt() * a, a)];
                s.extend(VON_KARMAN_ZEROS.iter().zip(VON_KARMAN_POLES).map(|(z, p)| (a / z, a / p)));
                s.push((0.0, a / VON_KARMAN_CLOSING_POLE));
                s
            }
        }
    }
}

/// MIL-F-8785C's named intensities: σ_w at its probabilities of
/// exceedance 10⁻² (light), 10⁻³ (moderate) and 10⁻⁵ (severe), read at
/// 7500 ft (a medium-altitude test point), where the high-altitude model
/// and L_w = 1750 ft apply: 6.7, 10.1 and 23.6 ft/s.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Intensity {
    Light,
    Moderate,
    Severe,
}

impl Intensity {
    pub const ALL: [Intensity; 3] = [Intensity::Light, Intensity::Moderate, Intensity::Severe];

    pub fn sigma_w_m_s(self) -> f64 {
        let ft_s = match self {
            Intensity::Light => 6.7,
            Intensity::Moderate => 10.1,
            Intensity::Severe => 23.6,
        };
        ft_s * 0.3048
    }

    pub fn name(self) -> &'static str {
        match self {
            Intensity::Light => "light",
            Intensity::Moderate => "moderate",
            Intensity::Severe => "severe",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|i| i.name() == name)
    }
}

/// Why a turbulence specification is refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TurbulenceError {
    #[error("`{text}`: {reason} (use {TURBULENCE_SYNTAX})")]
    Syntax { text: String, reason: &'static str },
    #[error("turbulence {name} {value}: {reason}")]
    OutOfRange { name: &'static str, value: f64, reason: &'static str },
}

/// Largest σ_w accepted: well above severe (7.2 m/s); a gust this size at
/// a flight-test airspeed is already far outside the linear aerodynamics.
pub const MAX_SIGMA_W_M_S: f64 = 30.0;

/// `sigma_w_m_s`: finite, in [0, 30] m/s.
pub fn check_sigma_w(v: f64) -> Result<(), TurbulenceError> {
    if v.is_finite() && (0.0..=MAX_SIGMA_W_M_S).contains(&v) {
        Ok(())
    } else {
        Err(TurbulenceError::OutOfRange { name: "sigma_w_m_s", value: v, reason: "must be in [0, 30] m/s" })
    }
}

/// `scale_length_m`: finite, in [1, 100000] m.
pub fn check_scale_length(v: f64) -> Result<(), TurbulenceError> {
    if v.is_finite() && (1.0..=1e5).contains(&v) {
        Ok(())
    } else {
        Err(TurbulenceError::OutOfRange { name: "scale_length_m", value: v, reason: "must be in [1, 100000] m" })
    }
}

/// The turbulence a surface flies: on or off, the spectrum, its intensity
/// and scale, and the seed of its noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TurbulenceSpec {
    pub enabled: bool,
    pub model: TurbulenceModel,
    /// σ_w, m/s (a number, or "light", "moderate", "severe" in a file).
    #[serde(deserialize_with = "sigma_from_number_or_name")]
    pub sigma_w_m_s: f64,
    pub scale_length_m: f64,
    pub seed: u64,
}

impl Default for TurbulenceSpec {
    fn default() -> Self {
        Self { enabled: false, model: TurbulenceModel::Dryden, sigma_w_m_s: Intensity::Light.sigma_w_m_s(), scale_length_m: DEFAULT_SCALE_LENGTH_M, seed: 1 }
    }
}

fn sigma_from_number_or_name<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<f64, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Repr {
        Number(f64),
        Name(String),
    }
    match Repr::deserialize(deserializer)? {
        Repr::Number(v) => Ok(v),
        Repr::Name(n) => Intensity::from_name(&n)
            .map(Intensity::sigma_w_m_s)
            .ok_or_else(|| serde::de::Error::custom(format!("sigma_w_m_s `{n}`: a number (m/s) or light, moderate, severe"))),
    }
}

/// [`sigma_from_number_or_name`] for an optional field (a surface's override).
pub fn optional_sigma_from_number_or_name<'de, D: serde::Deserializer<'de>>(deserializer: D) -> Result<Option<f64>, D::Error> {
    sigma_from_number_or_name(deserializer).map(Some)
}

impl TurbulenceSpec {
    pub fn validate(&self) -> Result<(), TurbulenceError> {
        check_sigma_w(self.sigma_w_m_s)?;
        check_scale_length(self.scale_length_m)
    }

    /// Whether any gust comes of it.
    pub fn is_active(&self) -> bool {
        self.enabled && self.sigma_w_m_s > 0.0
    }
}

impl std::fmt::Display for TurbulenceSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{},{}", self.model.name(), self.sigma_w_m_s, self.scale_length_m)
    }
}

impl std::str::FromStr for TurbulenceSpec {
    type Err = TurbulenceError;

    /// `dryden:SIGMA_W[,L_W]` or `vonkarman:…` (enabled, seed 1: the
    /// caller sets its own).
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let syntax = |reason| TurbulenceError::Syntax { text: text.to_string(), reason };
        let (model, rest) = text.trim().split_once(':').ok_or_else(|| syntax("expected MODEL:SIGMA_W"))?;
        let model = match model {
            "dryden" => TurbulenceModel::Dryden,
            "vonkarman" | "von_karman" | "von-karman" => TurbulenceModel::VonKarman,
            _ => return Err(syntax("the model is dryden or vonkarman")),
        };
        let mut parts = rest.split(',').map(str::trim);
        let sigma = parts.next().unwrap_or("");
        let sigma_w_m_s = match Intensity::from_name(sigma) {
            Some(i) => i.sigma_w_m_s(),
            None => sigma.parse::<f64>().map_err(|_| syntax("SIGMA_W is a number (m/s) or light, moderate, severe"))?,
        };
        let scale_length_m = match parts.next() {
            Some(l) => l.parse::<f64>().map_err(|_| syntax("L_W is a number (m)"))?,
            None => DEFAULT_SCALE_LENGTH_M,
        };
        if parts.next().is_some() {
            return Err(syntax("too many fields"));
        }
        let spec = TurbulenceSpec { enabled: true, model, sigma_w_m_s, scale_length_m, seed: 1 };
        spec.validate()?;
        Ok(spec)
    }
}

/// A shaping filter in normalised time: ds/dθ = A s + B ν, w̃ = C s
/// (w = σ/√π · w̃). Dryden's (a double pole) is a cascade of first-order
/// sections, A lower triangular. von Kármán's fit has eight distinct real
/// poles, and is realised in its modal form (A diagonal, C the residues):
/// its exponential is then the exponentials of the poles, and a step costs
/// eight multiply-adds rather than sixty-four.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapingFilter {
    pub states: usize,
    /// A is diagonal (the modal form).
    pub diagonal: bool,
    pub a: [[f64; MAX_FILTER_STATES]; MAX_FILTER_STATES],
    pub b: [f64; MAX_FILTER_STATES],
    pub c: [f64; MAX_FILTER_STATES],
}

impl ShapingFilter {
    /// The filter of `model`: [`Self::cascade`] for Dryden, [`Self::modal`]
    /// for von Kármán.
    pub fn new(model: TurbulenceModel) -> Self {
        match model {
            TurbulenceModel::Dryden => Self::cascade(model),
            TurbulenceModel::VonKarman => Self::modal(model),
        }
    }

    /// The modal form of a filter whose poles are distinct: ds_k/dθ =
    /// (ν − s_k)/τ_k, w̃ = Σ r_k s_k, with r_k the residue of the pole
    /// −1/τ_k: N(−1/τ_k) / Π_{i≠k}(1 − τ_i/τ_k), N the product of the zero
    /// factors (1 + τ_z p). The closest two poles of the von Kármán fit are
    /// 8 % apart, so the residues cost about one digit.
    pub fn modal(model: TurbulenceModel) -> Self {
        let sections = model.sections();
        let n = sections.len();
        let poles: Vec<f64> = sections.iter().map(|s| s.1).collect();
        let zeros: Vec<f64> = sections.iter().map(|s| s.0).filter(|z| *z > 0.0).collect();
        let mut f = Self { states: n, diagonal: true, a: [[0.0; MAX_FILTER_STATES]; MAX_FILTER_STATES], b: [0.0; MAX_FILTER_STATES], c: [0.0; MAX_FILTER_STATES] };
        for (k, &tau) in poles.iter().enumerate() {
            let p = -1.0 / tau;
            let numerator: f64 = zeros.iter().map(|z| 1.0 + z * p).product();
            let others: f64 = poles.iter().enumerate().filter(|(i, _)| *i != k).map(|(_, t)| 1.0 - t / tau).product();
            f.a[k][k] = -1.0 / tau;
            f.b[k] = 1.0 / tau;
            f.c[k] = numerator / others;
        }
        f
    }

    /// The cascade: section i, (τ_z, τ_p): τ_p ds_i/dθ = −s_i + u_i,
    /// y_i = (τ_z/τ_p) u_i + (1 − τ_z/τ_p) s_i, u_{i+1} = y_i, u_1 = ν, w̃ = y_n.
    pub fn cascade(model: TurbulenceModel) -> Self {
        let sections = model.sections();
        let n = sections.len();
        debug_assert!(n <= MAX_FILTER_STATES);
        let mut f = Self { states: n, diagonal: false, a: [[0.0; MAX_FILTER_STATES]; MAX_FILTER_STATES], b: [0.0; MAX_FILTER_STATES], c: [0.0; MAX_FILTER_STATES] };
        // u_i = alpha·ν + Σ_j beta[j]·s_j, carried section to section.
        let (mut alpha, mut beta) = (1.0, [0.0; MAX_FILTER_STATES]);
        for (i, &(tau_z, tau_p)) in sections.iter().enumerate() {
            f.b[i] = alpha / tau_p;
            for (a, &b) in f.a[i].iter_mut().zip(&beta).take(i) {
                *a = b / tau_p;
            }
            f.a[i][i] = -1.0 / tau_p;
            let d = tau_z / tau_p;
            alpha *= d;
            for v in beta.iter_mut().take(i) {
                *v *= d;
            }
            beta[i] = 1.0 - d;
        }
        f.c[..n].copy_from_slice(&beta[..n]);
        f
    }

    /// H̃(iΩ), for tests and for `freeplay gust-response`.
    pub fn response(&self, omega: f64) -> nalgebra::Complex<f64> {
        use nalgebra::{Complex, DMatrix, DVector};
        let n = self.states;
        let m = DMatrix::from_fn(n, n, |i, j| if i == j { Complex::new(0.0, omega) } else { Complex::new(0.0, 0.0) } - Complex::new(self.a[i][j], 0.0));
        let b = DVector::from_fn(n, |i, _| Complex::new(self.b[i], 0.0));
        let Some(x) = m.lu().solve(&b) else { return Complex::new(f64::NAN, f64::NAN) };
        (0..n).map(|i| x[i] * self.c[i]).sum()
    }
}

/// A filter discretised for one step: s⁺ = Φ s + σ n g, w = C s, with the
/// normalised step Δθ = UΔt/L it was built for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GustFilter {
    pub model: TurbulenceModel,
    pub scale_length_m: f64,
    step_s: f64,
    airspeed_m_s: f64,
    states: usize,
    /// Φ is diagonal (a modal filter): only its diagonal is used.
    diagonal: bool,
    phi: [[f64; MAX_FILTER_STATES]; MAX_FILTER_STATES],
    /// Γ/√Δθ: the gain of σ·n_k (see [`GustFilter::new`]).
    noise_gain: [f64; MAX_FILTER_STATES],
    c: [f64; MAX_FILTER_STATES],
}

impl GustFilter {
    /// The filter of `model` and scale `scale_length_m` for steps of
    /// `step_s` at `airspeed_m_s`.
    pub fn new(model: TurbulenceModel, scale_length_m: f64, step_s: f64, airspeed_m_s: f64) -> Self {
        let f = ShapingFilter::new_static(model);
        let mut g = Self {
            model,
            scale_length_m,
            step_s,
            airspeed_m_s: f64::NAN,
            states: f.states,
            diagonal: f.diagonal,
            phi: [[0.0; MAX_FILTER_STATES]; MAX_FILTER_STATES],
            noise_gain: [0.0; MAX_FILTER_STATES],
            c: [0.0; MAX_FILTER_STATES],
        };
        // w = σ/√π · C s with the held ν of variance π/Δθ: σ/√π · √(π/Δθ) =
        // σ/√Δθ, all of it in the noise gain (Γ/√Δθ) times σ n_k, so C is the filter's.
        g.c[..f.states].copy_from_slice(&f.c[..f.states]);
        g.set_airspeed(&f, airspeed_m_s);
        g
    }

    pub fn airspeed_m_s(&self) -> f64 {
        self.airspeed_m_s
    }

    /// Rebuilds Φ and the noise gain for a new airspeed (the matrix
    /// exponential of a static (n+1)² matrix: no allocation).
    pub fn set_airspeed_of(&mut self, airspeed_m_s: f64) {
        if airspeed_m_s.to_bits() == self.airspeed_m_s.to_bits() {
            return;
        }
        let f = ShapingFilter::new_static(self.model);
        self.set_airspeed(&f, airspeed_m_s);
    }

    fn set_airspeed(&mut self, f: &ShapingFilter, airspeed_m_s: f64) {
        const M: usize = MAX_FILTER_STATES + 1;
        self.airspeed_m_s = airspeed_m_s;
        let dtheta = (airspeed_m_s.max(0.0) * self.step_s / self.scale_length_m).max(0.0);
        let n = f.states;
        if dtheta == 0.0 {
            // The air stands still relative to the surface.
            for i in 0..MAX_FILTER_STATES {
                for j in 0..MAX_FILTER_STATES {
                    self.phi[i][j] = if i == j && i < n { 1.0 } else { 0.0 };
                }
                self.noise_gain[i] = 0.0;
            }
            return;
        }
        if f.diagonal {
            // exp of a diagonal A: the poles' own; Γ_k = b_k τ_k (1 − e^{−Δθ/τ_k}).
            let root = dtheta.sqrt();
            for k in 0..MAX_FILTER_STATES {
                self.phi[k] = [0.0; MAX_FILTER_STATES];
                self.noise_gain[k] = 0.0;
                if k < n {
                    let x = f.a[k][k] * dtheta;
                    self.phi[k][k] = x.exp();
                    self.noise_gain[k] = -x.exp_m1() * (f.b[k] / -f.a[k][k]) / root;
                }
            }
            return;
        }
        let mut aug = nalgebra::SMatrix::<f64, M, M>::zeros();
        for i in 0..n {
            for j in 0..n {
                aug[(i, j)] = f.a[i][j] * dtheta;
            }
            aug[(i, n)] = f.b[i] * dtheta;
        }
        // Unused rows and columns stay zero: their block of exp is I, and
        // nothing couples them to the filter.
        let e = aug.exp();
        let root = dtheta.sqrt();
        for i in 0..MAX_FILTER_STATES {
            for j in 0..MAX_FILTER_STATES {
                self.phi[i][j] = if i < n && j < n { e[(i, j)] } else { 0.0 };
            }
            self.noise_gain[i] = if i < n { e[(i, n)] / root } else { 0.0 };
        }
    }

    /// w = σ C s, m/s (σ is applied at the input: see [`Gust::advance`]).
    #[inline]
    pub fn output(&self, state: &[f64; MAX_FILTER_STATES]) -> f64 {
        let mut w = 0.0;
        for (c, s) in self.c.iter().zip(state).take(self.states) {
            w = c.mul_add(*s, w);
        }
        w
    }

    /// s ← Φ s + (σ n) g.
    #[inline]
    pub fn advance(&self, state: &mut [f64; MAX_FILTER_STATES], sigma_noise: f64) {
        let n = self.states;
        if self.diagonal {
            for (k, s) in state.iter_mut().enumerate().take(n) {
                *s = self.phi[k][k].mul_add(*s, self.noise_gain[k] * sigma_noise);
            }
            return;
        }
        let mut next = [0.0; MAX_FILTER_STATES];
        for (i, out) in next.iter_mut().enumerate().take(n) {
            let mut v = self.noise_gain[i] * sigma_noise;
            for (p, s) in self.phi[i].iter().zip(state.iter()).take(n) {
                v = p.mul_add(*s, v);
            }
            *out = v;
        }
        *state = next;
    }
}

impl ShapingFilter {
    /// [`ShapingFilter::new`] without the section list's allocation (the
    /// real-time path rebuilds a filter's exponential on an airspeed change).
    fn new_static(model: TurbulenceModel) -> Self {
        // The section list is small and built once per model per process.
        static DRYDEN: std::sync::OnceLock<ShapingFilter> = std::sync::OnceLock::new();
        static VON_KARMAN: std::sync::OnceLock<ShapingFilter> = std::sync::OnceLock::new();
        let cell = match model {
            TurbulenceModel::Dryden => &DRYDEN,
            TurbulenceModel::VonKarman => &VON_KARMAN,
        };
        *cell.get_or_init(|| ShapingFilter::new(model))
    }
}

/// The seeded noise and the filter state of one surface's turbulence.
/// Plain data; the step index is the only time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gust {
    pub spec: TurbulenceSpec,
    state: [f64; MAX_FILTER_STATES],
}

impl Gust {
    pub fn new(spec: TurbulenceSpec) -> Self {
        Self { spec, state: [0.0; MAX_FILTER_STATES] }
    }

    /// The gust of the current step, m/s (positive in the sense of the
    /// plunge h: down). Zero when off.
    #[inline]
    pub fn velocity_m_s(&self, filter: &GustFilter) -> f64 {
        if self.spec.enabled {
            filter.output(&self.state)
        } else {
            0.0
        }
    }

    /// Advances over step `step` (the noise n_step enters).
    #[inline]
    pub fn advance(&mut self, filter: &GustFilter, step: u64) {
        if !self.spec.enabled {
            return;
        }
        let sigma_noise = if self.spec.sigma_w_m_s > 0.0 { self.spec.sigma_w_m_s * unit_normal(self.spec.seed, step) } else { 0.0 };
        filter.advance(&mut self.state, sigma_noise);
    }

    /// Takes a new specification at run time: σ_w, L_w or the seed change
    /// the noise from the next step on; switching off clears the filter
    /// (the gust is zero from the next step: a sharp edge).
    pub fn set_spec(&mut self, spec: TurbulenceSpec) {
        if !spec.enabled || spec.model != self.spec.model {
            self.state = [0.0; MAX_FILTER_STATES];
        }
        self.spec = spec;
    }

    /// Back to calm air (a surface reset keeps the turbulence on).
    pub fn clear(&mut self) {
        self.state = [0.0; MAX_FILTER_STATES];
    }
}

/// Output `index` of SplitMix64 seeded with `seed`: a counter-based
/// generator (the value depends on the seed and the index alone).
#[inline]
pub fn splitmix64(seed: u64, index: u64) -> u64 {
    let mut z = seed.wrapping_add(index.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Draws of the counter stream a step may use (step k owns outputs
/// 64k … 64k + 63 of SplitMix64): a ziggurat needs one draw 98.8 % of the time.
const DRAWS_PER_STEP: u64 = 64;

/// The uniform in (0, 1) of a draw: its top 53 bits plus half a unit.
#[inline(always)]
fn uniform(bits: u64) -> f64 {
    ((bits >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

/// The 128-layer ziggurat of the standard normal (Marsaglia & Tsang 2000,
/// in Doornik's 2005 form, which takes the layer and the abscissa from one
/// draw): x[i] the layers' right edges, ratio[i] = x[i+1]/x[i].
struct Ziggurat {
    x: [f64; 129],
    ratio: [f64; 128],
}

const ZIGGURAT_R: f64 = 3.442619855899;
const ZIGGURAT_V: f64 = 9.91256303526217e-3;

fn ziggurat() -> &'static Ziggurat {
    static TABLE: std::sync::OnceLock<Ziggurat> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut x = [0.0; 129];
        let mut f = (-0.5 * ZIGGURAT_R * ZIGGURAT_R).exp();
        x[0] = ZIGGURAT_V / f;
        x[1] = ZIGGURAT_R;
        for i in 2..128 {
            x[i] = (-2.0 * (ZIGGURAT_V / x[i - 1] + f).ln()).sqrt();
            f = (-0.5 * x[i] * x[i]).exp();
        }
        let mut ratio = [0.0; 128];
        for i in 0..128 {
            ratio[i] = x[i + 1] / x[i];
        }
        Ziggurat { x, ratio }
    })
}

/// The standard normal n_k of step `index` for `seed`, a function of the
/// two alone: the ziggurat on draws 64k, 64k + 1, … of SplitMix64 seeded
/// with `seed` (a rejected draw takes the next; in the astronomically rare
/// case of 64 rejections, Φ⁻¹ of the last draw's uniform by AS 241).
/// About 5 ns, a quarter of Φ⁻¹'s: the node draws one per surface per step.
#[inline]
pub fn unit_normal(seed: u64, index: u64) -> f64 {
    let z = ziggurat();
    let base = index.wrapping_mul(DRAWS_PER_STEP);
    let mut draw = 0u64;
    let next = |draw: &mut u64| {
        let bits = splitmix64(seed, base.wrapping_add(*draw));
        *draw += 1;
        bits
    };
    let mut last = 0u64;
    while draw < DRAWS_PER_STEP - 3 {
        let bits = next(&mut draw);
        last = bits;
        let layer = (bits & 0x7F) as usize;
        let u = 2.0 * uniform(bits) - 1.0;
        if u.abs() < z.ratio[layer] {
            return u * z.x[layer];
        }
        if layer == 0 {
            // The tail beyond R (Marsaglia 1964).
            while draw < DRAWS_PER_STEP - 1 {
                let t = uniform(next(&mut draw)).ln() / ZIGGURAT_R;
                let y = uniform(next(&mut draw)).ln();
                if -2.0 * y >= t * t {
                    return if u < 0.0 { t - ZIGGURAT_R } else { ZIGGURAT_R - t };
                }
            }
            break;
        }
        let x = u * z.x[layer];
        let f0 = (-0.5 * (z.x[layer] * z.x[layer] - x * x)).exp();
        let f1 = (-0.5 * (z.x[layer + 1] * z.x[layer + 1] - x * x)).exp();
        if f1 + uniform(next(&mut draw)) * (f0 - f1) < 1.0 {
            return x;
        }
    }
    inverse_normal_cdf(uniform(last))
}

#[inline(always)]
fn horner(c: &[f64; 8], x: f64) -> f64 {
    let mut v = c[7];
    for k in (0..7).rev() {
        v = v.mul_add(x, c[k]);
    }
    v
}

/// Φ⁻¹(p) for 0 < p < 1 by Wichura's AS 241 (PPND16, about 1e-16
/// relative; Applied Statistics 37(3), 1988).
pub fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 8] = [3.387_132_872_796_366_6, 133.141_667_891_784_38, 1_971.590_950_306_551_4, 13_731.693_765_509_46, 45_921.953_931_549_87, 67_265.770_927_008_7, 33_430.575_583_588_13, 2_509.080_928_730_122_7];
    const B: [f64; 8] = [1.0, 42.313_330_701_600_91, 687.187_007_492_057_9, 5_394.196_021_424_751, 21_213.794_301_586_597, 39_307.895_800_092_71, 28_729.085_735_721_943, 5_226.495_278_852_854];
    const C: [f64; 8] = [1.423_437_110_749_683_6, 4.630_337_846_156_545, 5.769_497_221_460_691, 3.647_848_324_763_204_6, 1.270_458_252_452_368_4, 0.241_780_725_177_450_6, 0.022_723_844_989_269_184, 7.745_450_142_783_414e-4];
    const D: [f64; 8] = [1.0, 2.053_191_626_637_759, 1.676_384_830_183_803_8, 0.689_767_334_985_1, 0.148_103_976_427_480_07, 0.015_198_666_563_616_457, 5.475_938_084_995_345e-4, 1.050_750_071_644_416_8e-9];
    const E: [f64; 8] = [6.657_904_643_501_103, 5.463_784_911_164_114, 1.784_826_539_917_291_3, 0.296_560_571_828_504_9, 0.026_532_189_526_576_124, 0.001_242_660_947_388_078_4, 2.711_555_568_743_487_6e-5, 2.010_334_399_292_288_1e-7];
    const F: [f64; 8] = [1.0, 0.599_832_206_555_887_9, 0.136_929_880_922_735_8, 0.014_875_361_290_850_615, 7.868_691_311_456_133e-4, 1.846_318_317_510_054_8e-5, 1.421_511_758_316_446e-7, 2.044_263_103_389_939_7e-15];
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180625 - q * q;
        return q * horner(&A, r) / horner(&B, r);
    }
    let tail = if q < 0.0 { p } else { 1.0 - p };
    let mut r = (-tail.ln()).sqrt();
    let value = if r <= 5.0 {
        r -= 1.6;
        horner(&C, r) / horner(&D, r)
    } else {
        r -= 5.0;
        horner(&E, r) / horner(&F, r)
    };
    if q < 0.0 {
        -value
    } else {
        value
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_inverse_normal_matches_known_quantiles() {
        for (p, z) in [(0.5, 0.0), (0.975, 1.959_963_984_540_054), (0.8413447460685429, 1.0), (1e-10, -6.361_340_902_404_056), (1.0 - 1e-7, 5.199_337_582_192_817)] {
            let got = inverse_normal_cdf(p);
            assert!((got - z).abs() <= 1e-9 * z.abs().max(1.0), "Φ⁻¹({p}) = {got}, expected {z}");
        }
    }

    /// The ziggurat's draws are standard normal: the fractions below
    /// −3 … 3 and beyond ±3.5 are Φ's within 4 binomial standard deviations.
    #[test]
    fn the_ziggurat_draws_are_standard_normal() {
        let n = 2_000_000u64;
        let levels = [-3.0, -2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 3.0];
        let phi = |x: f64| 0.5 * statrs::function::erf::erfc(-x / std::f64::consts::SQRT_2);
        let mut below = [0u64; 9];
        let mut beyond = 0u64;
        let mut fourth = 0.0;
        for k in 0..n {
            let z = unit_normal(42, k);
            for (i, l) in levels.iter().enumerate() {
                below[i] += u64::from(z < *l);
            }
            beyond += u64::from(z.abs() > 3.5);
            fourth += z.powi(4);
        }
        for (i, l) in levels.iter().enumerate() {
            let p = phi(*l);
            let sd = (p * (1.0 - p) / n as f64).sqrt();
            let got = below[i] as f64 / n as f64;
            assert!((got - p).abs() < 4.0 * sd, "P(z < {l}) = {got}, Φ = {p}");
        }
        let p = 2.0 * phi(-3.5);
        let got = beyond as f64 / n as f64;
        assert!((got - p).abs() < 4.0 * (p / n as f64).sqrt(), "P(|z| > 3.5) = {got}, expected {p}");
        assert!((fourth / n as f64 - 3.0).abs() < 0.03, "kurtosis {}", fourth / n as f64);
    }

    #[test]
    fn the_noise_is_a_function_of_seed_and_step_with_unit_moments() {
        assert_eq!(unit_normal(7, 12345), unit_normal(7, 12345));
        assert_ne!(unit_normal(7, 12345), unit_normal(8, 12345));
        let n = 200_000u64;
        let (mut sum, mut sum2, mut lag1) = (0.0, 0.0, 0.0);
        let mut previous = 0.0;
        for k in 0..n {
            let z = unit_normal(3, k);
            sum += z;
            sum2 += z * z;
            lag1 += z * previous;
            previous = z;
        }
        let (mean, var) = (sum / n as f64, sum2 / n as f64);
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.01 && (lag1 / n as f64).abs() < 0.01, "mean {mean}, variance {var}, lag-1 {lag1}");
    }

    /// The cascade realises the shape: |H̃(iΩ)|² is the Dryden spectrum
    /// exactly, and the von Kármán fit is within 1.5 % over its span.
    #[test]
    fn the_filters_realise_their_spectra() {
        let dryden = ShapingFilter::new(TurbulenceModel::Dryden);
        let vk = ShapingFilter::new(TurbulenceModel::VonKarman);
        assert_eq!(vk.states, 8);
        let mut worst = 0.0f64;
        for i in 0..=600 {
            let x = 10f64.powf(-3.0 + 7.0 * i as f64 / 600.0);
            let d = dryden.response(x).norm_sqr() / TurbulenceModel::Dryden.shape(x);
            assert!((d - 1.0).abs() < 1e-9, "Dryden at {x}: ratio {d}");
            if VON_KARMAN_A * x <= 3e4 {
                worst = worst.max((vk.response(x).norm_sqr() / TurbulenceModel::VonKarman.shape(x) - 1.0).abs());
            }
        }
        assert!(worst < 0.015, "von Kármán fit off by {:.2} %", worst * 100.0);
    }

    /// The spectra integrate to σ², and the discretised filter's variance
    /// is σ² (the held noise's variance is the exact discretisation's).
    #[test]
    fn a_long_run_has_the_intensity_asked_for() {
        for model in [TurbulenceModel::Dryden, TurbulenceModel::VonKarman] {
            let (sigma, l, u, dt) = (2.0, 533.4, 60.0, 1e-3);
            // Trapezoid in log ω of the spectrum: σ².
            let mut area = 0.0;
            let m = 20_000;
            let (lo, hi) = (1e-6f64.ln(), 1e6f64.ln());
            for i in 0..m {
                let (a, b) = (lo + (hi - lo) * i as f64 / m as f64, lo + (hi - lo) * (i + 1) as f64 / m as f64);
                let f = |t: f64| model.spectrum(sigma, l, u, t.exp()) * t.exp();
                area += 0.5 * (f(a) + f(b)) * (b - a);
            }
            assert!((area / (sigma * sigma) - 1.0).abs() < 0.02, "{model:?}: ∫Φ = {area}");
            let filter = GustFilter::new(model, l, dt, u);
            let mut gust = Gust::new(TurbulenceSpec { enabled: true, model, sigma_w_m_s: sigma, scale_length_m: l, seed: 11 });
            // 3000 s of flight (about 340 scale lengths): the variance's
            // own scatter is about 8 % at that length.
            let (mut sum2, steps) = (0.0, 3_000_000u64);
            for k in 0..steps {
                let w = gust.velocity_m_s(&filter);
                sum2 += w * w;
                gust.advance(&filter, k);
            }
            let rms = (sum2 / steps as f64).sqrt();
            assert!((rms / sigma - 1.0).abs() < 0.15, "{model:?}: RMS {rms} for σ {sigma}");
        }
    }

    /// The modal form is the cascade's transfer function, and its closed-form
    /// exponential is the matrix exponential of its augmented system.
    #[test]
    fn the_modal_form_is_the_cascade_and_its_exponential_exact() {
        let (modal, cascade) = (ShapingFilter::modal(TurbulenceModel::VonKarman), ShapingFilter::cascade(TurbulenceModel::VonKarman));
        for i in 0..=200 {
            let x = 10f64.powf(-3.0 + 8.0 * i as f64 / 200.0);
            let (a, b) = (modal.response(x), cascade.response(x));
            assert!((a - b).norm() <= 1e-12 * b.norm(), "at {x}: {a} against {b}");
        }
        let mut diagonal = GustFilter::new(TurbulenceModel::VonKarman, 533.4, 1e-3, 60.0);
        diagonal.diagonal = false; // the same Φ used in full: compare with expm
        let general = {
            let mut g = diagonal;
            let mut f = modal;
            f.diagonal = false;
            g.airspeed_m_s = f64::NAN;
            g.set_airspeed(&f, 60.0);
            g
        };
        for i in 0..8 {
            for j in 0..8 {
                assert!((diagonal.phi[i][j] - general.phi[i][j]).abs() <= 1e-14, "Φ[{i}][{j}]");
            }
            assert!((diagonal.noise_gain[i] - general.noise_gain[i]).abs() <= 1e-12 * general.noise_gain[i].abs().max(1e-300), "gain {i}: {} against {}", diagonal.noise_gain[i], general.noise_gain[i]);
        }
    }

    #[test]
    fn still_air_freezes_the_gust_and_off_clears_it() {
        let mut filter = GustFilter::new(TurbulenceModel::Dryden, 533.4, 1e-3, 50.0);
        let mut gust = Gust::new(TurbulenceSpec { enabled: true, ..TurbulenceSpec::default() });
        for k in 0..5000 {
            gust.advance(&filter, k);
        }
        let w = gust.velocity_m_s(&filter);
        assert!(w != 0.0);
        filter.set_airspeed_of(0.0);
        for k in 5000..6000 {
            gust.advance(&filter, k);
        }
        assert_eq!(gust.velocity_m_s(&filter), w, "at U = 0 the air does not move past the surface");
        gust.set_spec(TurbulenceSpec { enabled: false, ..gust.spec });
        assert_eq!(gust.velocity_m_s(&filter), 0.0);
        gust.set_spec(TurbulenceSpec { enabled: true, ..gust.spec });
        assert_eq!(gust.velocity_m_s(&filter), 0.0, "switching off cleared the filter");
    }

    #[test]
    fn parses_and_refuses_specifications() {
        let s: TurbulenceSpec = "dryden:1.7".parse().unwrap();
        assert_eq!((s.model, s.sigma_w_m_s, s.scale_length_m, s.enabled), (TurbulenceModel::Dryden, 1.7, DEFAULT_SCALE_LENGTH_M, true));
        let s: TurbulenceSpec = "vonkarman:moderate,300".parse().unwrap();
        assert_eq!((s.model, s.sigma_w_m_s, s.scale_length_m), (TurbulenceModel::VonKarman, 10.1 * 0.3048, 300.0));
        for bad in ["dryden", "karman:1", "dryden:x", "dryden:-1", "dryden:NaN", "dryden:1,0", "dryden:1,2,3", "dryden:31"] {
            assert!(bad.parse::<TurbulenceSpec>().is_err(), "{bad} was taken");
        }
    }
}
