//! The live node's detector through the flight-test driver (issue 15, §1):
//! stick raps (`freeplay drive --command pulse:…`) at airspeeds where every
//! response of the dead band dies out raise no flag, and once the flag rises
//! inside the sustained LCO it never drops, raps inside the LCO included.
//!
//! Two nodes fly at once, each in its own ROS domain on loopback, with
//! different free play (0.3° and 1°: the LCO onset, V ≈ 1.26 or ≈ 40 m/s at
//! the default scale, does not depend on δ, its amplitude does) and raps of
//! different sizes and signs. What is asserted is read back from each node's
//! own recording: the flutter status at every step it was published, against
//! the airspeed in force (the recorded input events).
//!
//! Bounded in time; every process is ended by PID.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use byteorder::LittleEndian;
use freeplay::msgs::{FlutterStatus, InputEvent};

mod common;
use common::{wait_bounded, Guard};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("freeplay-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Airspeed below which every rap response of the dead band decays (V ≈ 1.22
/// is ≈ 38 m/s at the default scale; the onset is V ≈ 1.26).
const STABLE_BELOW_M_S: f64 = 38.0;
/// A sustained LCO at the last hold (V ≈ 1.9).
const LCO_HOLD_M_S: f64 = 60.0;

/// The profile: raps at 30 and 36 m/s (stable), a ramp through the onset,
/// raps inside the LCO at 60 m/s. Driver seconds; `(time, width, degrees)`.
const PROFILE: &str = "hold:30:4.5,hold:36:4.5,ramp:36:60:8,hold:60:7";
const RAPS: [(f64, f64, f64); 8] = [(0.5, 0.05, 1.0), (2.0, 0.05, -1.0), (3.3, 0.08, 2.0), (5.0, 0.05, 1.5), (6.5, 0.05, -2.0), (8.0, 0.03, 0.7), (13.0, 0.05, 1.0), (15.5, 0.05, -1.5)];

struct Flight {
    /// (step, state, flag, amplitude_rad) of every status published.
    statuses: Vec<(u64, u8, bool, f64)>,
    /// (step, airspeed_m_s) of every accepted airspeed.
    airspeeds: Vec<(u64, f64)>,
}

impl Flight {
    fn read(file: &Path, surface: &str) -> Self {
        let bytes = std::fs::read(file).unwrap();
        let (mut statuses, mut airspeeds) = (Vec::new(), Vec::new());
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            if m.channel.topic == format!("/{surface}/flutter_status") {
                let (s, _): (FlutterStatus, usize) = cdr_encoding::from_bytes::<FlutterStatus, LittleEndian>(&m.data[4..]).unwrap();
                statuses.push((s.step, s.state, s.flag, s.amplitude_rad));
            } else if m.channel.topic == "/freeplay/input_events" {
                let (e, _): (InputEvent, usize) = cdr_encoding::from_bytes::<InputEvent, LittleEndian>(&m.data[4..]).unwrap();
                if e.kind == InputEvent::AIR_DATA {
                    airspeeds.push((e.step, e.true_airspeed_m_s));
                }
            }
        }
        statuses.sort_by_key(|s| s.0);
        airspeeds.sort_by_key(|a| a.0);
        Flight { statuses, airspeeds }
    }

    fn airspeed_at(&self, step: u64, initial: f64) -> f64 {
        self.airspeeds.iter().take_while(|a| a.0 <= step).last().map_or(initial, |a| a.1)
    }
}

#[test]
fn raps_on_a_stable_surface_raise_no_flag_and_the_lco_keeps_it_up() {
    let dir = temp_dir("live-detection");
    let surfaces = [("narrow", "freeplay:0.3", 0u32), ("wide", "freeplay:1.0", 1u32)];
    let base_domain = 20 + (std::process::id() + 41) % 140;
    let mut runs = Vec::new();
    for (surface, law, k) in surfaces {
        let config = dir.join(format!("{surface}.toml"));
        std::fs::write(
            &config,
            format!(
                "[node]\nname = \"live_{surface}\"\n[fleet]\ninitial_airspeed_m_s = 30.0\n[[fleet.surfaces]]\nname = \"{surface}\"\nstiffness = \"{law}\"\ntheta0_deg = 0.0\n"
            ),
        )
        .unwrap();
        let record_dir = dir.join(surface);
        std::fs::create_dir_all(&record_dir).unwrap();
        let domain = (base_domain + k).to_string();
        let node = Command::new(env!("CARGO_BIN_EXE_freeplay"))
            .args(["run", "--duration", "27", "--config"])
            .arg(&config)
            .arg("--record-dir")
            .arg(&record_dir)
            .env("ROS_DOMAIN_ID", &domain)
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        runs.push((surface, record_dir, domain, Guard(node)));
    }
    std::thread::sleep(Duration::from_millis(1500));
    let mut drivers = Vec::new();
    for (surface, _, domain, _) in &runs {
        let mut args: Vec<String> = vec!["drive".into(), "--profile".into(), PROFILE.into(), "--surface".into(), surface.to_string()];
        for (t, w, deg) in RAPS {
            args.push("--command".into());
            args.push(format!("pulse:{t}:{w}:{deg}"));
        }
        let driver = Command::new(env!("CARGO_BIN_EXE_freeplay"))
            .args(&args)
            .env("ROS_DOMAIN_ID", domain)
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        drivers.push(Guard(driver));
    }
    for driver in &mut drivers {
        let status = wait_bounded(&mut driver.0, Duration::from_secs(60), "drive");
        assert!(status.success(), "drive failed: {status}");
    }
    for (surface, record_dir, _, node) in &mut runs {
        let status = wait_bounded(&mut node.0, Duration::from_secs(60), "the node");
        assert!(status.success(), "node of {surface} failed: {status}");
        let files: Vec<PathBuf> = std::fs::read_dir(&*record_dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "mcap")).collect();
        assert_eq!(files.len(), 1, "{files:?}");
        let flight = Flight::read(&files[0], surface);
        assert!(flight.statuses.len() > 100, "{surface}: {} statuses", flight.statuses.len());
        assert!(flight.airspeeds.iter().any(|a| (a.1 - LCO_HOLD_M_S).abs() < 1e-9), "{surface}: the driver's profile reached the node");

        // Stable part: up to the first airspeed past STABLE_BELOW_M_S.
        let stable_until = flight.airspeeds.iter().find(|a| a.1 > STABLE_BELOW_M_S).map(|a| a.0).expect("the ramp passes the onset");
        let stable: Vec<_> = flight.statuses.iter().filter(|s| s.0 < stable_until).collect();
        // The raps really excited the section (the detector saw cycles well
        // above its noise floor), so "no flag" is not vacuous.
        let largest = stable.iter().map(|s| s.3).fold(0.0, f64::max);
        assert!(largest > 2e-3, "{surface}: the raps made no measurable response ({largest} rad)");
        if let Some(raised) = stable.iter().find(|s| s.2) {
            panic!(
                "{surface}: the flag rose at step {} (airspeed {} m/s, state {}) on a rap response that decays",
                raised.0,
                flight.airspeed_at(raised.0, 30.0),
                raised.1
            );
        }

        // The LCO: the flag rises, and from then on never drops, through the
        // raps at 60 m/s.
        let first_up = flight.statuses.iter().position(|s| s.2).unwrap_or_else(|| panic!("{surface}: no flag in the LCO at {LCO_HOLD_M_S} m/s"));
        let first_up_airspeed = flight.airspeed_at(flight.statuses[first_up].0, 30.0);
        assert!(first_up_airspeed > STABLE_BELOW_M_S, "{surface}: flag first up at {first_up_airspeed} m/s");
        if let Some(dropped) = flight.statuses[first_up..].iter().find(|s| !s.2) {
            panic!("{surface}: the flag dropped at step {} inside the LCO (airspeed {} m/s)", dropped.0, flight.airspeed_at(dropped.0, 30.0));
        }
        let last = flight.statuses.last().unwrap();
        assert_eq!(last.1, 1, "{surface}: LCO at the end, state {}", last.1);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
