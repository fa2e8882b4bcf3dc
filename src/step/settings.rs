//! Settings that may change while a run flies: the node's ROS 2
//! parameters, and how a change reaches the core.
//!
//! [`Tunables`] holds the value of every such setting and is the one place
//! a change is validated, by the configuration's own rules, so a value the
//! file would refuse is refused here with the same reason, and nothing
//! changes. An accepted change becomes a [`Setting`]: plain data, carried as
//! an [`Input::Set`](super::Input) to the step boundary like any other input,
//! recorded as an input event (kind SETTING: the name and the value), and fed
//! back by `replay --check` through the same [`Tunables::set`], so a replay
//! reproduces it bit for bit.
//!
//! Which settings, and why only these:
//! - per surface, every detector threshold (`<surface>.detector.<field>`)
//!   and the fields of its stiffness law (`<surface>.stiffness.<field>`:
//!   free play grows between maintenance checks). A law change must keep
//!   the law's linearisation slope: the linear flutter table was computed
//!   for it at start (an eigen-analysis, which the step never runs);
//! - `divergence_limit_rad`, `state_decimation`, `status_rate_hz`;
//! - `limits.max_airspeed_m_s` and `limits.max_deflection_deg`. The
//!   density limits are not: they bound the flutter table's range of μ;
//! - `use_sim_time`, read only (as rclcpp declares it; the run's clock is
//!   chosen at start: `--sim-time`, `--real-time-factor`);
//! - the turbulence, for every surface (`turbulence.<field>`) or one
//!   (`<surface>.turbulence.<field>`): `enabled`, `sigma_w_m_s`,
//!   `scale_length_m`, `seed`. The spectrum (`model`) is fixed at start.
//!
//! Pure: no middleware, no clock; the node adapter maps [`Value`] to
//! `rcl_interfaces/ParameterValue`.

use crate::detect::{DetectorConfig, DETECTOR_FIELDS};
use crate::model::StiffnessLaw;
pub use crate::surface::Change;
use crate::excitation::turbulence::TurbulenceSpec;
use crate::surface::{check_divergence_limit, check_max_airspeed, check_max_deflection, FleetSpec, TurbulenceField};

/// A parameter's value (the ROS 2 types this node uses).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    Bool(bool),
    Integer(i64),
    Double(f64),
}

impl Value {
    pub fn kind(self) -> Kind {
        match self {
            Value::Bool(_) => Kind::Bool,
            Value::Integer(_) => Kind::Integer,
            Value::Double(_) => Kind::Double,
        }
    }

    /// As recorded (an input event's `value` is a float64).
    pub fn as_f64(self) -> f64 {
        match self {
            Value::Bool(b) => f64::from(u8::from(b)),
            Value::Integer(i) => i as f64,
            Value::Double(d) => d,
        }
    }

    fn of_kind(kind: Kind, v: f64) -> Value {
        match kind {
            Kind::Bool => Value::Bool(v != 0.0),
            Kind::Integer => Value::Integer(v as i64),
            Kind::Double => Value::Double(v),
        }
    }
}

/// A parameter's type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Bool,
    Integer,
    Double,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Bool => "bool",
            Kind::Integer => "integer",
            Kind::Double => "double",
        }
    }
}

/// An accepted change: its parameter (the surface, if it is a surface's,
/// and the name relative to it), the value, and what it does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setting {
    pub surface: Option<usize>,
    pub name: &'static str,
    pub value: f64,
    pub change: Change,
}

fn kind_of(field: &crate::detect::DetectorField) -> Kind {
    if field.integer {
        Kind::Integer
    } else {
        Kind::Double
    }
}

/// The fields of a stiffness law, by the names of the configuration's
/// syntax (`freeplay:DELTA_DEG` has `stiffness.delta_deg`).
fn law_fields(law: &StiffnessLaw) -> Vec<(&'static str, f64)> {
    match *law {
        StiffnessLaw::Linear => vec![],
        StiffnessLaw::Cubic { c1, c3_per_rad2 } => {
            vec![("stiffness.c1", c1), ("stiffness.c3_per_rad2", c3_per_rad2)]
        }
        StiffnessLaw::FreePlay { delta_deg } => vec![("stiffness.delta_deg", delta_deg)],
        StiffnessLaw::Smooth { delta_deg, sharpness_per_rad } => vec![("stiffness.delta_deg", delta_deg), ("stiffness.sharpness_per_rad", sharpness_per_rad)],
        StiffnessLaw::Preload { preload_deg, start_deg, delta_deg, inner_slope } => {
            vec![("stiffness.preload_deg", preload_deg), ("stiffness.start_deg", start_deg), ("stiffness.delta_deg", delta_deg), ("stiffness.inner_slope", inner_slope)]
        }
        StiffnessLaw::Hysteresis { delta_deg, offset_deg, preload_deg } => {
            vec![("stiffness.delta_deg", delta_deg), ("stiffness.offset_deg", offset_deg), ("stiffness.preload_deg", preload_deg)]
        }
        StiffnessLaw::BestFit { delta_deg, range_deg } => vec![("stiffness.delta_deg", delta_deg), ("stiffness.range_deg", range_deg)],
    }
}

/// The law with field `name` set to `v` (None: the law has no such field).
fn law_with(law: &StiffnessLaw, name: &str, v: f64) -> Option<StiffnessLaw> {
    let mut law = *law;
    let slot: &mut f64 = match (&mut law, name) {
        (StiffnessLaw::Cubic { c1, .. }, "stiffness.c1") => c1,
        (StiffnessLaw::Cubic { c3_per_rad2, .. }, "stiffness.c3_per_rad2") => c3_per_rad2,
        (StiffnessLaw::FreePlay { delta_deg }, "stiffness.delta_deg") => delta_deg,
        (StiffnessLaw::Smooth { delta_deg, .. }, "stiffness.delta_deg") => delta_deg,
        (StiffnessLaw::Smooth { sharpness_per_rad, .. }, "stiffness.sharpness_per_rad") => sharpness_per_rad,
        (StiffnessLaw::Preload { preload_deg, .. }, "stiffness.preload_deg") => preload_deg,
        (StiffnessLaw::Preload { start_deg, .. }, "stiffness.start_deg") => start_deg,
        (StiffnessLaw::Preload { delta_deg, .. }, "stiffness.delta_deg") => delta_deg,
        (StiffnessLaw::Preload { inner_slope, .. }, "stiffness.inner_slope") => inner_slope,
        (StiffnessLaw::Hysteresis { delta_deg, .. }, "stiffness.delta_deg") => delta_deg,
        (StiffnessLaw::Hysteresis { offset_deg, .. }, "stiffness.offset_deg") => offset_deg,
        (StiffnessLaw::Hysteresis { preload_deg, .. }, "stiffness.preload_deg") => preload_deg,
        (StiffnessLaw::BestFit { delta_deg, .. }, "stiffness.delta_deg") => delta_deg,
        (StiffnessLaw::BestFit { range_deg, .. }, "stiffness.range_deg") => range_deg,
        _ => return None,
    };
    *slot = v;
    Some(law)
}

/// The node-level parameters: name, type, description.
const NODE_PARAMS: [(&str, Kind, &str); 6] = [
    ("use_sim_time", Kind::Bool, "Whether the run's time is simulated (stamps and /clock). Chosen at start (--sim-time, --real-time-factor): read only."),
    ("divergence_limit_rad", Kind::Double, "|pitch| beyond which a surface is reset to its initial condition and reported DIVERGENT, rad (> 0)."),
    ("state_decimation", Kind::Integer, "Publish the state every n-th step (>= 1)."),
    ("status_rate_hz", Kind::Double, "Flutter status and LCO flag rate, besides every change, Hz (> 0)."),
    ("limits.max_airspeed_m_s", Kind::Double, "Highest airspeed accepted; faster inputs are refused and counted, m/s (> 0)."),
    ("limits.max_deflection_deg", Kind::Double, "Largest |command| accepted, degrees (0 to 90]."),
];

/// How a parameter is described (`describe_parameters`).
#[derive(Debug, Clone, PartialEq)]
pub struct Descriptor {
    pub name: String,
    pub kind: Kind,
    pub description: String,
    pub read_only: bool,
}

/// Every run-time setting of a node, with its current value.
#[derive(Debug, Clone)]
pub struct Tunables {
    names: Vec<String>,
    detectors: Vec<DetectorConfig>,
    laws: Vec<StiffnessLaw>,
    /// Each law's linearisation slope at start (a change must keep it).
    slopes: Vec<f64>,
    divergence_limit_rad: f64,
    state_decimation: u64,
    status_rate_hz: f64,
    max_airspeed_m_s: f64,
    max_deflection_deg: f64,
    use_sim_time: bool,
    /// The fleet's turbulence and each surface's.
    fleet_turbulence: TurbulenceSpec,
    turbulence: Vec<TurbulenceSpec>,
}

/// A parameter, resolved from its full name.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Target<'a> {
    Node(usize),
    Detector(usize, usize),
    Stiffness(usize, &'a str),
    /// A turbulence field of one surface, or of every surface (None).
    Turbulence(Option<usize>, TurbulenceField),
}

fn turbulence_kind(field: TurbulenceField) -> Kind {
    match field {
        TurbulenceField::Enabled => Kind::Bool,
        TurbulenceField::Seed => Kind::Integer,
        TurbulenceField::SigmaW | TurbulenceField::ScaleLength => Kind::Double,
    }
}

fn turbulence_description(field: TurbulenceField) -> &'static str {
    match field {
        TurbulenceField::Enabled => "Whether the turbulence flies (off: the gust is zero from the next step).",
        TurbulenceField::SigmaW => "Turbulence intensity sigma_w, m/s (0 to 30; MIL-F-8785C light 2.04, moderate 3.08, severe 7.19).",
        TurbulenceField::ScaleLength => "Turbulence scale length L_w, m (1 to 100000; MIL-F-8785C: 533.4 above 2000 ft).",
        TurbulenceField::Seed => "Seed of the turbulence noise (the noise of step k is a function of the seed and k alone).",
    }
}

impl Tunables {
    /// From the run's fleet and node settings. `max_airspeed_m_s` is the
    /// limit in force (the configured one, or 3 × the flutter airspeed).
    pub fn new(spec: &FleetSpec, max_airspeed_m_s: f64, state_decimation: u64, status_rate_hz: f64, use_sim_time: bool) -> Self {
        let laws: Vec<StiffnessLaw> = spec.surfaces.iter().map(|s| s.stiffness).collect();
        Self {
            names: spec.surface_names(),
            detectors: spec.surfaces.iter().map(|s| s.detector).collect(),
            slopes: laws.iter().map(|l| l.compile().map_or(f64::NAN, |s| s.linearisation_slope())).collect(),
            laws,
            divergence_limit_rad: spec.divergence_limit_rad,
            state_decimation,
            status_rate_hz,
            max_airspeed_m_s,
            max_deflection_deg: spec.limits.max_deflection_deg,
            use_sim_time,
            fleet_turbulence: spec.turbulence,
            turbulence: spec.surfaces.iter().map(|s| s.turbulence(spec.turbulence)).collect(),
        }
    }

    pub fn surfaces(&self) -> &[String] {
        &self.names
    }

    /// Every parameter's full name: the node's, then each surface's.
    pub fn list(&self) -> Vec<String> {
        let mut out: Vec<String> = NODE_PARAMS.iter().map(|(n, ..)| n.to_string()).collect();
        out.extend(TurbulenceField::ALL.iter().map(|f| f.name().to_string()));
        for (i, s) in self.names.iter().enumerate() {
            out.extend(DETECTOR_FIELDS.iter().map(|f| format!("{s}.{}", f.name)));
            out.extend(law_fields(&self.laws[i]).into_iter().map(|(f, _)| format!("{s}.{f}")));
            out.extend(TurbulenceField::ALL.iter().map(|f| format!("{s}.{}", f.name())));
        }
        out
    }

    fn resolve<'a>(&self, name: &'a str) -> Option<Target<'a>> {
        if let Some(i) = NODE_PARAMS.iter().position(|(n, ..)| *n == name) {
            return Some(Target::Node(i));
        }
        if let Some(f) = TurbulenceField::ALL.into_iter().find(|f| f.name() == name) {
            return Some(Target::Turbulence(None, f));
        }
        let (surface, rest) = name.split_once('.')?;
        let i = self.names.iter().position(|n| n == surface)?;
        if let Some(f) = DETECTOR_FIELDS.iter().position(|f| f.name == rest) {
            return Some(Target::Detector(i, f));
        }
        if let Some(f) = TurbulenceField::ALL.into_iter().find(|f| f.name() == rest) {
            return Some(Target::Turbulence(Some(i), f));
        }
        law_fields(&self.laws[i]).iter().any(|(f, _)| *f == rest).then_some(Target::Stiffness(i, rest))
    }

    /// The value of `name`, or None for a parameter this node does not have.
    pub fn get(&self, name: &str) -> Option<Value> {
        Some(match self.resolve(name)? {
            Target::Node(0) => Value::Bool(self.use_sim_time),
            Target::Node(1) => Value::Double(self.divergence_limit_rad),
            Target::Node(2) => Value::Integer(self.state_decimation as i64),
            Target::Node(3) => Value::Double(self.status_rate_hz),
            Target::Node(4) => Value::Double(self.max_airspeed_m_s),
            Target::Node(_) => Value::Double(self.max_deflection_deg),
            Target::Detector(i, f) => Value::of_kind(kind_of(&DETECTOR_FIELDS[f]), (DETECTOR_FIELDS[f].get)(&self.detectors[i])),
            Target::Stiffness(i, f) => Value::Double(law_fields(&self.laws[i]).into_iter().find(|(n, _)| *n == f).map_or(f64::NAN, |(_, v)| v)),
            Target::Turbulence(surface, f) => {
                let spec = surface.map_or(&self.fleet_turbulence, |i| &self.turbulence[i]);
                Value::of_kind(turbulence_kind(f), f.get(spec))
            }
        })
    }

    pub fn describe(&self, name: &str) -> Option<Descriptor> {
        let (kind, description, read_only) = match self.resolve(name)? {
            Target::Node(i) => (NODE_PARAMS[i].1, NODE_PARAMS[i].2.to_string(), i == 0),
            Target::Detector(i, f) => {
                let field = &DETECTOR_FIELDS[f];
                (kind_of(field), format!("Detector threshold {} of surface {} (the configuration's [[fleet.surfaces]] detector table; docs/detector.md).", &field.name[9..], self.names[i]), false)
            }
            Target::Stiffness(i, f) => (Kind::Double, format!("Field {} of surface {}'s stiffness law {} (a change must keep the law's linear slope).", &f[10..], self.names[i], self.laws[i]), false),
            Target::Turbulence(None, f) => (turbulence_kind(f), format!("{} Every surface's ({} spectrum).", turbulence_description(f), self.fleet_turbulence.model.name()), false),
            Target::Turbulence(Some(i), f) => (turbulence_kind(f), format!("{} Surface {}'s ({} spectrum).", turbulence_description(f), self.names[i], self.turbulence[i].model.name()), false),
        };
        Some(Descriptor { name: name.to_string(), kind, description, read_only })
    }

    /// Validates a change of `name` to `value` by the configuration's rules.
    /// Accepted: the new value is in force here and the returned setting
    /// carries it to the core. Refused: the reason, and nothing changed.
    pub fn set(&mut self, name: &str, value: Value) -> Result<Setting, String> {
        let target = self.resolve(name).ok_or_else(|| format!("no parameter {name} on this node"))?;
        let kind = match target {
            Target::Node(i) => NODE_PARAMS[i].1,
            Target::Detector(_, f) => kind_of(&DETECTOR_FIELDS[f]),
            Target::Stiffness(..) => Kind::Double,
            Target::Turbulence(_, f) => turbulence_kind(f),
        };
        if value.kind() != kind {
            return Err(format!("wrong parameter type: {name} is of type {}, setting it to {} is not allowed", kind.name(), value.kind().name()));
        }
        let v = value.as_f64();
        let static_name = |i: usize| NODE_PARAMS[i].0;
        let err = |e: crate::error::Error| e.to_string();
        Ok(match target {
            Target::Node(0) => return Err("use_sim_time is read only: the run's clock is chosen at start (--sim-time, --real-time-factor)".into()),
            Target::Node(1) => {
                check_divergence_limit(v).map_err(err)?;
                self.divergence_limit_rad = v;
                Setting { surface: None, name: static_name(1), value: v, change: Change::DivergenceLimit(v) }
            }
            Target::Node(2) => {
                if !(1..=1_000_000).contains(&(v as i64)) {
                    return Err(format!("state_decimation = {v}: must be from 1 to 1000000"));
                }
                self.state_decimation = v as u64;
                Setting { surface: None, name: static_name(2), value: v, change: Change::StateDecimation(v as u64) }
            }
            Target::Node(3) => {
                if !(v.is_finite() && v > 0.0) {
                    return Err(format!("status_rate_hz = {v}: must be finite and > 0"));
                }
                self.status_rate_hz = v;
                Setting { surface: None, name: static_name(3), value: v, change: Change::StatusRate(v) }
            }
            Target::Node(4) => {
                check_max_airspeed(v).map_err(err)?;
                self.max_airspeed_m_s = v;
                Setting { surface: None, name: static_name(4), value: v, change: Change::MaxAirspeed(v) }
            }
            Target::Node(_) => {
                check_max_deflection(v).map_err(err)?;
                self.max_deflection_deg = v;
                Setting { surface: None, name: static_name(5), value: v, change: Change::MaxDeflectionDeg(v) }
            }
            Target::Detector(i, f) => {
                let field = &DETECTOR_FIELDS[f];
                let mut config = self.detectors[i];
                if field.integer && !(0.0..=u32::MAX as f64).contains(&v) {
                    return Err(format!("{name} = {v}: must be from 0 to {}", u32::MAX));
                }
                (field.set)(&mut config, v);
                config.validate().map_err(err)?;
                self.detectors[i] = config;
                Setting { surface: Some(i), name: field.name, value: v, change: Change::Detector { surface: i, field: f as u8, value: v } }
            }
            Target::Stiffness(i, f) => {
                let law = law_with(&self.laws[i], f, v).ok_or_else(|| format!("no parameter {name} on this node"))?;
                let stiffness = law.compile().map_err(err)?;
                if stiffness.linearisation_slope() != self.slopes[i] {
                    return Err(format!(
                        "{name} = {v} changes the linear slope of {}'s law ({} to {}), and with it the linear flutter airspeed; that needs a restart with the new configuration",
                        self.names[i],
                        self.slopes[i],
                        stiffness.linearisation_slope()
                    ));
                }
                self.laws[i] = law;
                let name = law_fields(&law).into_iter().find(|(n, _)| *n == f).map(|(n, _)| n).expect("the field was resolved");
                Setting { surface: Some(i), name, value: v, change: Change::Stiffness { surface: i, stiffness } }
            }
            Target::Turbulence(surface, f) => {
                // Every surface the change reaches must take it.
                let targets: Vec<usize> = surface.map_or_else(|| (0..self.names.len()).collect(), |i| vec![i]);
                let mut next = Vec::with_capacity(targets.len());
                for &i in &targets {
                    next.push(f.with(self.turbulence[i], v).map_err(err)?);
                }
                if surface.is_none() {
                    self.fleet_turbulence = f.with(self.fleet_turbulence, v).map_err(err)?;
                }
                for (i, spec) in targets.into_iter().zip(next) {
                    self.turbulence[i] = spec;
                }
                Setting { surface, name: f.name(), value: v, change: Change::Turbulence { surface, field: f, value: v } }
            }
        })
    }

    /// A change as recorded (surface name or "", relative name, value):
    /// through [`Self::set`], so replay takes the node's path.
    pub fn set_recorded(&mut self, surface: &str, name: &str, value: f64) -> Result<Setting, String> {
        let full = if surface.is_empty() { name.to_string() } else { format!("{surface}.{name}") };
        let kind = self.describe(&full).ok_or_else(|| format!("no parameter {full} on this node"))?.kind;
        self.set(&full, Value::of_kind(kind, value))
    }

    /// Every value.
    #[cfg(test)]
    fn values(&self) -> Vec<(String, Value)> {
        self.list().into_iter().filter_map(|n| self.get(&n).map(|v| (n, v))).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Stiffness;
    use crate::surface::{FleetSpec, SurfaceSpec};

    fn tunables() -> Tunables {
        let mut spec = FleetSpec::default();
        spec.surfaces.push(SurfaceSpec { name: "rudder".into(), stiffness: StiffnessLaw::Cubic { c1: 1.0, c3_per_rad2: 100.0 }, ..SurfaceSpec::default() });
        Tunables::new(&spec, 150.0, 1, 10.0, false)
    }

    #[test]
    fn every_listed_parameter_has_a_value_and_a_description() {
        let t = tunables();
        let names = t.list();
        assert_eq!(names.len(), 6 + 4 + 2 * (22 + 4) + 1 + 2);
        for n in &names {
            let d = t.describe(n).unwrap_or_else(|| panic!("{n} has no description"));
            assert_eq!(t.get(n).map(Value::kind), Some(d.kind), "{n}");
        }
        assert!(names.contains(&"stabilator.stiffness.delta_deg".to_string()));
        assert!(names.contains(&"rudder.stiffness.c3_per_rad2".to_string()));
        assert_eq!(t.get("stabilator.detector.max_period"), Some(Value::Integer(8)));
        assert_eq!(t.get("stabilator.stiffness.delta_deg"), Some(Value::Double(0.3)));
        assert_eq!(t.get("rudder.stiffness.delta_deg"), None, "a cubic has no free play");
        assert_eq!(t.get("nosuch"), None);
    }

    #[test]
    fn the_detector_table_names_every_field_of_the_config_and_reaches_it() {
        let json = serde_json::to_value(DetectorConfig::default()).unwrap();
        let keys: Vec<String> = json.as_object().unwrap().keys().map(|k| format!("detector.{k}")).collect();
        let mut names: Vec<String> = DETECTOR_FIELDS.iter().map(|f| f.name.to_string()).collect();
        names.sort();
        let mut keys = keys;
        keys.sort();
        assert_eq!(names, keys);
        for (i, f) in DETECTOR_FIELDS.iter().enumerate() {
            let mut c = DetectorConfig::default();
            (f.set)(&mut c, 1000.0 + i as f64);
            assert_eq!((f.get)(&c), 1000.0 + i as f64, "{}", f.name);
            let changed = serde_json::to_value(c).unwrap();
            assert_eq!(changed[&f.name[9..]].as_f64(), Some(1000.0 + i as f64), "{} sets its own field", f.name);
        }
    }

    #[test]
    fn an_accepted_set_is_in_force_and_carries_its_change() {
        let mut t = tunables();
        let s = t.set("rudder.detector.hysteresis_rad", Value::Double(1e-3)).unwrap();
        assert_eq!((s.surface, s.name, s.value), (Some(1), "detector.hysteresis_rad", 1e-3));
        assert_eq!(s.change, Change::Detector { surface: 1, field: 0, value: 1e-3 });
        assert_eq!(t.get("rudder.detector.hysteresis_rad"), Some(Value::Double(1e-3)));
        assert_eq!(t.get("stabilator.detector.hysteresis_rad"), Some(Value::Double(5e-4)), "the other surface keeps its own");
        let s = t.set("stabilator.stiffness.delta_deg", Value::Double(0.6)).unwrap();
        assert_eq!(s.change, Change::Stiffness { surface: 0, stiffness: Stiffness::DeadBand { delta: 0.6f64.to_radians() } });
        let s = t.set("rudder.stiffness.c3_per_rad2", Value::Double(50.0)).unwrap();
        assert_eq!(s.change, Change::Stiffness { surface: 1, stiffness: Stiffness::Cubic { c1: 1.0, c3: 50.0 } });
        assert_eq!(t.set("state_decimation", Value::Integer(10)).unwrap().change, Change::StateDecimation(10));
        assert_eq!(t.get("state_decimation"), Some(Value::Integer(10)));
    }

    #[test]
    fn what_the_configuration_refuses_is_refused_and_changes_nothing() {
        let mut t = tunables();
        let before = t.values();
        for (name, value, says) in [
            ("stabilator.detector.hysteresis_rad", Value::Double(-1.0), "must be finite and > 0"),
            ("stabilator.detector.hysteresis_rad", Value::Double(f64::NAN), "must be finite"),
            ("stabilator.detector.max_period", Value::Integer(50), "from 1 to 10"),
            ("stabilator.detector.max_period", Value::Integer(-3), "must be from 0"),
            ("stabilator.detector.noise_floor_rad", Value::Double(0.9), "below amplitude_limit_rad"),
            ("stabilator.detector.max_period", Value::Double(4.0), "is of type integer"),
            ("stabilator.stiffness.delta_deg", Value::Double(-0.1), ">= 0"),
            ("rudder.stiffness.c1", Value::Double(0.8), "linear slope"),
            ("divergence_limit_rad", Value::Double(0.0), "divergence_limit_rad"),
            ("state_decimation", Value::Integer(0), "from 1"),
            ("status_rate_hz", Value::Double(f64::INFINITY), "finite and > 0"),
            ("limits.max_airspeed_m_s", Value::Double(-5.0), "max_airspeed_m_s"),
            ("limits.max_deflection_deg", Value::Double(120.0), "max_deflection_deg"),
            ("use_sim_time", Value::Bool(true), "read only"),
            ("rudder.detector.nosuch", Value::Double(1.0), "no parameter"),
            ("turbulence.sigma_w_m_s", Value::Double(-1.0), "[0, 30]"),
            ("rudder.turbulence.scale_length_m", Value::Double(0.0), "[1, 100000]"),
            ("turbulence.seed", Value::Integer(-2), "whole number"),
            ("turbulence.enabled", Value::Double(1.0), "is of type bool"),
        ] {
            let e = t.set(name, value).expect_err(name);
            assert!(e.contains(says), "{name}: {e}");
        }
        assert_eq!(format!("{:?}", t.values()), format!("{before:?}"), "a refused set changed something");
    }

    #[test]
    fn turbulence_is_set_for_every_surface_or_one() {
        let mut t = tunables();
        let s = t.set("turbulence.sigma_w_m_s", Value::Double(3.0)).unwrap();
        assert_eq!(s.change, Change::Turbulence { surface: None, field: TurbulenceField::SigmaW, value: 3.0 });
        assert_eq!(t.get("rudder.turbulence.sigma_w_m_s"), Some(Value::Double(3.0)));
        let s = t.set("rudder.turbulence.enabled", Value::Bool(true)).unwrap();
        assert_eq!(s.change, Change::Turbulence { surface: Some(1), field: TurbulenceField::Enabled, value: 1.0 });
        assert_eq!(t.get("stabilator.turbulence.enabled"), Some(Value::Bool(false)));
        assert_eq!(t.get("turbulence.enabled"), Some(Value::Bool(false)));
        assert_eq!(t.get("rudder.turbulence.seed"), Some(Value::Integer(1)));
    }

    #[test]
    fn a_recorded_setting_takes_the_same_path() {
        let mut node = tunables();
        let mut replay = tunables();
        for (name, value) in [("stabilator.stiffness.delta_deg", Value::Double(0.45)), ("rudder.detector.confirm_cycles", Value::Integer(3)), ("status_rate_hz", Value::Double(2.5))] {
            let s = node.set(name, value).unwrap();
            let surface = s.surface.map_or("", |i| node.surfaces()[i].as_str()).to_string();
            assert_eq!(replay.set_recorded(&surface, s.name, s.value).unwrap(), s);
        }
        assert_eq!(format!("{:?}", node.values()), format!("{:?}", replay.values()));
    }
}
