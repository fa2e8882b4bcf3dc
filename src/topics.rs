//! The topic table, once: every topic a run speaks or records, its type, its
//! QoS and its role. The node creates its DDS endpoints from it, the
//! recorder its MCAP channels (in this order), replay decides from it what
//! each recorded message is, and playback what to publish.
//!
//! Channel order (the recorder's, kept since the first recording format):
//! air data, input events, diagnostics, then per surface command, state,
//! flutter status, LCO flag; then the gust input (added later, so last).

/// The record-only topic of inputs as they took effect.
pub const INPUT_EVENTS_TOPIC: &str = "/freeplay/input_events";
/// Simulated time (`rosgraph_msgs/msg/Clock`), published with sim time on.
pub const CLOCK_TOPIC: &str = "/clock";
/// The ROS 2 diagnostics topic.
pub const DIAGNOSTICS_TOPIC: &str = "/diagnostics";
/// The measured gust in (`freeplay_msgs/msg/Gust`), by default.
pub const GUST_TOPIC: &str = "/air_data/gust";

/// The QoS a topic is offered with (docs/design.md, ROS 2 interface).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Qos {
    /// Best effort, volatile, keep last 10 (inputs and state).
    BestEffort,
    /// Reliable, transient local, depth 1 (flutter status, LCO flag).
    Latched,
    /// Reliable, volatile, keep last 10 (diagnostics, input events).
    Reliable,
    /// Best effort, volatile, keep last 1: rclcpp's `ClockQoS`, which
    /// `use_sim_time` nodes subscribe to `/clock` with (and rosbag2 plays it).
    Clock,
    /// Reliable, volatile, keep last 1000: rclcpp's
    /// `rmw_qos_profile_parameter_events`, for `/parameter_events`.
    ParameterEvents,
}

impl Qos {
    /// The history depth (keep last N).
    pub fn depth(self) -> usize {
        match self {
            Qos::BestEffort | Qos::Reliable => 10,
            Qos::Latched | Qos::Clock => 1,
            Qos::ParameterEvents => 1000,
        }
    }

    /// rosbag2's `offered_qos_profiles` YAML (Jazzy layout; enums as numbers:
    /// history 1 = keep last, reliability 1 = reliable / 2 = best effort,
    /// durability 1 = transient local / 2 = volatile).
    pub fn yaml(self) -> String {
        let (reliability, durability) = match self {
            Qos::BestEffort => (2, 2),
            Qos::Latched => (1, 1),
            Qos::Reliable | Qos::ParameterEvents => (1, 2),
            Qos::Clock => (2, 2),
        };
        let depth = self.depth();
        let infinite = "\n    sec: 2147483647\n    nsec: 4294967295";
        format!(
            "- history: 1\n  depth: {depth}\n  reliability: {reliability}\n  durability: {durability}\n  deadline:{infinite}\n  lifespan:{infinite}\n  liveliness: 1\n  liveliness_lease_duration:{infinite}\n  avoid_ros_namespace_conventions: false\n"
        )
    }
}

/// What a topic is to the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// Air data in (the node subscribes).
    AirData,
    /// The measured gust in (the node subscribes).
    Gust,
    /// Inputs as they took effect (recorded only).
    InputEvents,
    Diagnostics,
    /// A surface's command in (the node subscribes).
    Command(usize),
    /// A surface's outputs (the node publishes; replay compares them).
    State(usize),
    Status(usize),
    Flag(usize),
}

impl Role {
    /// Whether the node takes this topic in (playback leaves inputs out
    /// unless asked, so that it cannot fly a live node).
    pub fn is_input(self) -> bool {
        matches!(self, Role::AirData | Role::Gust | Role::Command(_) | Role::InputEvents)
    }
}

/// One topic: name, type (`pkg/msg/Type`), QoS, role.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicSpec {
    pub topic: String,
    pub type_name: &'static str,
    pub qos: Qos,
    pub role: Role,
}

impl TopicSpec {
    /// `("freeplay_msgs", "Airspeed")` of `freeplay_msgs/msg/Airspeed`.
    pub fn package_and_type(&self) -> (&'static str, &'static str) {
        self.type_name.split_once("/msg/").unwrap_or(("", self.type_name))
    }
}

/// The per-surface topic `/<surface>/<suffix>`.
pub fn surface_topic(surface: &str, suffix: &str) -> String {
    format!("/{surface}/{suffix}")
}

/// Every topic of a run with these surfaces, in channel order.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicTable {
    specs: Vec<TopicSpec>,
}

/// Topics before the first surface's.
const SHARED: usize = 3;
/// Topics per surface.
const PER_SURFACE: usize = 4;

impl TopicTable {
    /// The table with the default gust topic.
    pub fn new(surfaces: &[String], airspeed_topic: &str) -> Self {
        Self::with_gust(surfaces, airspeed_topic, GUST_TOPIC)
    }

    pub fn with_gust(surfaces: &[String], airspeed_topic: &str, gust_topic: &str) -> Self {
        let mut specs = vec![
            TopicSpec { topic: airspeed_topic.to_string(), type_name: "freeplay_msgs/msg/Airspeed", qos: Qos::BestEffort, role: Role::AirData },
            TopicSpec { topic: INPUT_EVENTS_TOPIC.to_string(), type_name: "freeplay_msgs/msg/InputEvent", qos: Qos::Reliable, role: Role::InputEvents },
            TopicSpec { topic: DIAGNOSTICS_TOPIC.to_string(), type_name: "diagnostic_msgs/msg/DiagnosticArray", qos: Qos::Reliable, role: Role::Diagnostics },
        ];
        for (i, name) in surfaces.iter().enumerate() {
            specs.push(TopicSpec { topic: surface_topic(name, "command"), type_name: "freeplay_msgs/msg/SurfaceCommand", qos: Qos::BestEffort, role: Role::Command(i) });
            specs.push(TopicSpec { topic: surface_topic(name, "state"), type_name: "freeplay_msgs/msg/AeroelasticState", qos: Qos::BestEffort, role: Role::State(i) });
            specs.push(TopicSpec { topic: surface_topic(name, "flutter_status"), type_name: "freeplay_msgs/msg/FlutterStatus", qos: Qos::Latched, role: Role::Status(i) });
            specs.push(TopicSpec { topic: surface_topic(name, "lco_flag"), type_name: "std_msgs/msg/Bool", qos: Qos::Latched, role: Role::Flag(i) });
        }
        specs.push(TopicSpec { topic: gust_topic.to_string(), type_name: "freeplay_msgs/msg/Gust", qos: Qos::BestEffort, role: Role::Gust });
        Self { specs }
    }

    /// Every topic, in channel order.
    pub fn specs(&self) -> &[TopicSpec] {
        &self.specs
    }

    /// Number of surfaces the table was made for.
    pub fn surfaces(&self) -> usize {
        (self.specs.len() - SHARED - 1) / PER_SURFACE
    }

    /// Position of a role in [`Self::specs`] (the recorder's channel index).
    pub fn index(&self, role: Role) -> usize {
        match role {
            Role::AirData => 0,
            Role::InputEvents => 1,
            Role::Diagnostics => 2,
            Role::Command(i) => SHARED + PER_SURFACE * i,
            Role::State(i) => SHARED + PER_SURFACE * i + 1,
            Role::Status(i) => SHARED + PER_SURFACE * i + 2,
            Role::Flag(i) => SHARED + PER_SURFACE * i + 3,
            Role::Gust => self.specs.len() - 1,
        }
    }

    pub fn spec(&self, role: Role) -> &TopicSpec {
        &self.specs[self.index(role)]
    }

    /// The role of a topic name, if it is one of this run's.
    pub fn role_of(&self, topic: &str) -> Option<Role> {
        self.specs.iter().find(|s| s.topic == topic).map(|s| s.role)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> TopicTable {
        TopicTable::new(&["stabilator".into(), "rudder".into()], "/air_data/airspeed")
    }

    #[test]
    fn index_and_role_agree_for_every_topic() {
        let t = table();
        assert_eq!(t.specs().len(), 3 + 4 * 2 + 1);
        assert_eq!(t.surfaces(), 2);
        for (i, spec) in t.specs().iter().enumerate() {
            assert_eq!(t.index(spec.role), i, "{}", spec.topic);
            assert_eq!(t.role_of(&spec.topic), Some(spec.role));
        }
        assert_eq!(t.role_of("/elevator/state"), None);
    }

    #[test]
    fn names_types_and_qos_follow_the_design() {
        let t = table();
        assert_eq!(t.spec(Role::State(1)).topic, "/rudder/state");
        assert_eq!(t.spec(Role::Flag(0)).topic, "/stabilator/lco_flag");
        assert_eq!(t.spec(Role::Flag(0)).package_and_type(), ("std_msgs", "Bool"));
        assert_eq!(t.spec(Role::Status(0)).qos, Qos::Latched);
        assert_eq!(t.spec(Role::Command(1)).qos, Qos::BestEffort);
        assert_eq!(t.spec(Role::Diagnostics).topic, "/diagnostics");
        assert!(Role::Command(0).is_input() && Role::AirData.is_input() && Role::Gust.is_input() && !Role::State(0).is_input());
        assert_eq!(t.spec(Role::Gust).topic, GUST_TOPIC);
        assert_eq!(t.spec(Role::Gust).qos, Qos::BestEffort);
        assert!(Qos::Latched.yaml().contains("durability: 1") && Qos::BestEffort.yaml().contains("reliability: 2"));
    }
}
