//! The node's I/O loop without DDS or real time: a fake transport and a
//! clock that moves only when the test says.

use std::cell::Cell;
use std::collections::VecDeque;
use std::rc::Rc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::sync_channel;
use std::sync::Arc;
use std::time::Duration;

use freeplay::msgs::{Airspeed, DiagnosticArray, Header, SurfaceCommand};
use freeplay::node::control::{Control, Reply, Request, CHANGE_QUEUE};
use freeplay::node::io::{Clock, IoLoop, SystemClock, Transport};
use freeplay::node::rt::Shared;
use freeplay::step::{Change, Input, Output, OutputRouter, StepDriver, Value};
use freeplay::surface::{Fleet, FleetSpec, InputError};

/// Time moves only when the test says.
#[derive(Clone, Default)]
struct ManualClock(Rc<Cell<Duration>>);

impl Clock for ManualClock {
    fn monotonic(&self) -> Duration {
        self.0.get()
    }
    fn unix_ns(&self) -> i64 {
        1_000_000_000_000 + self.0.get().as_nanos() as i64
    }
}

#[derive(Default)]
struct FakeTransport {
    air: VecDeque<Result<Airspeed, String>>,
    commands: VecDeque<Result<SurfaceCommand, String>>,
    published: Vec<Output>,
    diagnostics: Vec<DiagnosticArray>,
    requests: VecDeque<Request>,
    replies: Vec<Reply>,
    parameter_events: Vec<Vec<(String, Value)>>,
    input_drops: u64,
}

impl Transport for FakeTransport {
    fn take_air(&mut self) -> Option<Result<Airspeed, String>> {
        self.air.pop_front()
    }
    fn take_command(&mut self, _surface: usize) -> Option<Result<SurfaceCommand, String>> {
        self.commands.pop_front()
    }
    fn publish(&mut self, output: Output) -> Result<(), String> {
        self.published.push(output);
        Ok(())
    }
    fn publish_diagnostics(&mut self, array: DiagnosticArray) -> Result<(), String> {
        self.diagnostics.push(array);
        Ok(())
    }
    fn serve(&mut self, handle: &mut dyn FnMut(Request) -> Reply) {
        while let Some(r) = self.requests.pop_front() {
            self.replies.push(handle(r));
        }
    }
    fn publish_parameter_event(&mut self, changed: &[(String, Value)], _stamp: freeplay::msgs::Time) -> Result<(), String> {
        self.parameter_events.push(changed.to_vec());
        Ok(())
    }
    fn input_drops(&self) -> u64 {
        self.input_drops
    }
}

fn air(v: f64) -> Airspeed {
    Airspeed { header: Header::default(), true_airspeed_m_s: v, air_density_kg_m3: 0.0 }
}

fn value<'a>(array: &'a DiagnosticArray, key: &str) -> &'a str {
    array.status[0].values.iter().find(|kv| kv.key == key).map(|kv| kv.value.as_str()).unwrap_or_else(|| panic!("no {key}"))
}

#[test]
fn bad_inputs_are_counted_and_never_reach_the_slots() {
    let fleet = Fleet::new(FleetSpec::default()).unwrap();
    let clock = ManualClock::default();
    let shared = Arc::new(Shared::new(1));
    let (_tx, rx) = sync_channel(16);
    let router = OutputRouter::new(fleet.names(), 0, 1e-3, 1, 100);
    let mut transport = FakeTransport::default();
    // A sample that does not decode sits between the good airspeed and the
    // end: it changes nothing (41 stays in force) and is counted.
    transport.air.extend([Ok(air(f64::NAN)), Ok(air(-3.0)), Ok(air(1e9)), Ok(air(41.0)), Err("deserialization: too short".into())]);
    transport.commands.push_back(Ok(SurfaceCommand { header: Header::default(), deflection_rad: 2.0 }));
    transport.commands.push_back(Err("deserialization: trailing bytes".into()));
    let mut io = IoLoop::new(clock.clone(), transport, shared.clone(), rx, router, None, fleet.validator(), "freeplay".into(), 1.0).quiet();
    io.poll();
    assert_eq!(io.inputs().accepted, 1);
    assert_eq!(io.inputs().rejected.iter().sum::<u64>(), 4);
    assert_eq!(io.inputs().rejected[InputError::AirspeedNotFinite(0.0).cause()], 1);
    assert_eq!(io.inputs().malformed, 2, "the undecodable air data and command samples");
    let (version, airspeed, density) = shared.air.get().unwrap();
    assert_eq!((version, airspeed), (1, 41.0), "only the good airspeed is in the slot");
    assert_eq!(density, FleetSpec::default().scaling.reference_density_kg_m3);
    assert_eq!(shared.commands[0].get().unwrap().0, 0, "the out-of-range command never reached its slot");
    // Diagnostics went out at once, with the counts, and come again a
    // second later by this clock, not before.
    let d = &io.transport().diagnostics;
    assert_eq!(d.len(), 1);
    assert_eq!(value(&d[0], "inputs_rejected"), "4");
    assert_eq!(value(&d[0], "rejected_deflection_out_of_range"), "1");
    assert_eq!(value(&d[0], "inputs_malformed"), "2");
    assert_eq!(value(&d[0], "inputs_dropped"), "0");
    assert_eq!(d[0].status[0].level, 1, "refused inputs raise the level to WARN");
    clock.0.set(Duration::from_millis(999));
    io.poll();
    assert_eq!(io.transport().diagnostics.len(), 1);
    // Samples the transport itself dropped show in the next diagnostics.
    io.transport_mut().input_drops = 7;
    clock.0.set(Duration::from_millis(1000));
    io.poll();
    assert_eq!(io.transport().diagnostics.len(), 2);
    assert_eq!(value(&io.transport().diagnostics[1], "inputs_dropped"), "7");
}

#[test]
fn warnings_are_logged_at_most_once_a_second_per_cause() {
    let fleet = Fleet::new(FleetSpec::default()).unwrap();
    let clock = ManualClock::default();
    let shared = Arc::new(Shared::new(1));
    let (_tx, rx) = sync_channel(16);
    let router = OutputRouter::new(fleet.names(), 0, 1e-3, 1, 100);
    let mut io = IoLoop::new(clock.clone(), FakeTransport::default(), shared, rx, router, None, fleet.validator(), "freeplay".into(), 1.0).quiet();
    for ms in 0..3000u64 {
        clock.0.set(Duration::from_millis(ms));
        io.transport_mut().air.push_back(Ok(air(-1.0)));
        io.poll();
    }
    assert_eq!(io.inputs().rejected[InputError::AirspeedNegative(0.0).cause()], 3000);
    assert_eq!(io.inputs().warnings_logged, 3, "one warning per second of refusals");
}

#[test]
fn step_events_become_published_messages_and_final_states() {
    let fleet = Fleet::new(FleetSpec::default()).unwrap();
    let names = fleet.names();
    let validator = fleet.validator();
    let mut driver = StepDriver::new(fleet);
    let shared = Arc::new(Shared::new(1));
    let (tx, rx) = sync_channel(1 << 12);
    driver.apply(Input::AirData { airspeed_m_s: 30.0, density_kg_m3: 1.225 }, |e| tx.try_send(e).unwrap());
    for _ in 0..250 {
        driver.step(|e| tx.try_send(e).unwrap());
    }
    shared.done.store(true, Ordering::Release);
    let router = OutputRouter::new(names, 0, 1e-3, 1, 100);
    let io = IoLoop::new(SystemClock::default(), FakeTransport::default(), shared, rx, router, None, validator, "freeplay".into(), 1.0).quiet();
    let states = |t: &FakeTransport| t.published.iter().filter(|o| matches!(o, Output::State(..))).count();
    let (_, report) = {
        let mut io = io;
        io.poll();
        assert_eq!(states(io.transport()), 250);
        assert!(!io.transport().published.iter().any(|o| matches!(o, Output::InputEvent(_))), "input events are recorded, not published");
        assert_eq!(io.transport().published.iter().filter(|o| matches!(o, Output::Status(..))).count(), 3, "steps 0, 100, 200");
        io.run()
    };
    assert_eq!(report.final_states, vec![("stabilator".to_string(), "STABLE")]);
}

/// Parameters and resets (issue 17 §2) through the loop: answered from the
/// run's settings, accepted changes queued for the step boundary and
/// announced, refused ones answered with the reason and changing nothing.
#[test]
fn parameter_requests_are_answered_and_only_valid_changes_go_through() {
    let fleet = Fleet::new(FleetSpec::default()).unwrap();
    let config = freeplay::config::Config::default();
    let shared = Arc::new(Shared::new(1));
    let (_tx, rx) = sync_channel(16);
    let (changes_tx, changes_rx) = sync_channel(CHANGE_QUEUE);
    let control = Control::new(config.tunables(&fleet, false), changes_tx, shared.clone());
    let router = OutputRouter::new(fleet.names(), 0, 1e-3, 1, 100);
    let mut io = IoLoop::new(ManualClock::default(), FakeTransport::default(), shared.clone(), rx, router, None, fleet.validator(), "freeplay".into(), 1.0).quiet().with_control(control);
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    io.transport_mut().requests.extend([
        Request::List { prefixes: names(&["stabilator.stiffness"]), depth: 0 },
        Request::Get(names(&["stabilator.detector.max_period", "nosuch", "use_sim_time"])),
        Request::Set(vec![
            ("stabilator.detector.max_period".into(), Some(Value::Integer(50))),
            ("limits.max_airspeed_m_s".into(), Some(Value::Double(40.0))),
            ("stabilator.detector.hysteresis_rad".into(), None),
        ]),
        Request::SetAtomically(vec![("state_decimation".into(), Some(Value::Integer(4))), ("status_rate_hz".into(), Some(Value::Double(-1.0)))]),
        Request::Reset(0),
        Request::Get(names(&["stabilator.detector.max_period", "limits.max_airspeed_m_s", "state_decimation"])),
    ]);
    io.poll();
    let replies = io.transport().replies.clone();
    assert_eq!(replies[0], Reply::List { names: names(&["stabilator.stiffness.delta_deg"]), prefixes: names(&["stabilator.stiffness"]) });
    assert_eq!(replies[1], Reply::Get(vec![Some(Value::Integer(8)), None, Some(Value::Bool(false))]));
    let Reply::Set(results) = &replies[2] else { panic!("{:?}", replies[2]) };
    assert!(results[0].as_ref().unwrap_err().contains("from 1 to 10"), "{results:?}");
    assert!(results[1].is_ok());
    assert!(results[2].as_ref().unwrap_err().contains("no parameter of that type"));
    let Reply::SetAtomically(Err(why)) = &replies[3] else { panic!("{:?}", replies[3]) };
    assert!(why.starts_with("status_rate_hz"), "{why}");
    assert!(matches!(&replies[4], Reply::Reset(Ok(_))));
    assert_eq!(replies[5], Reply::Get(vec![Some(Value::Integer(8)), Some(Value::Double(40.0)), Some(Value::Integer(1))]), "only the valid change took");
    // Queued for the real-time thread: the airspeed limit, then the reset.
    let queued: Vec<Input> = changes_rx.try_iter().collect();
    assert_eq!(queued.len(), 2, "{queued:?}");
    assert!(matches!(queued[0], Input::Set(s) if s.change == Change::MaxAirspeed(40.0)));
    assert_eq!(queued[1], Input::Reset { surface: 0 });
    assert_eq!(shared.changes_in_flight.load(Ordering::Relaxed), 2);
    assert_eq!(io.transport().parameter_events, vec![vec![("limits.max_airspeed_m_s".to_string(), Value::Double(40.0))]]);
    assert_eq!((io.control().unwrap().accepted, io.control().unwrap().refused), (2, 3));
    // The limit acts on inputs from now on.
    io.transport_mut().air.extend([Ok(air(45.0)), Ok(air(39.0))]);
    io.poll();
    assert_eq!(io.inputs().rejected[InputError::AirspeedTooHigh { value: 0.0, limit: 0.0 }.cause()], 1);
    assert_eq!(shared.air.get().unwrap().1, 39.0);
}
