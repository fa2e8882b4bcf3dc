//! `replay --check` without files: the sans-I/O [`Checker`] fed message
//! streams made by the step driver, faithful and altered.

use std::rc::Rc;

use freeplay::config::Config;
use freeplay::msgs::InputEvent;
use freeplay::msgs::{AeroelasticState, FlutterStatus};
use freeplay::record::replay::{CheckReport, Checker, InvalidRecording};
use freeplay::record::{decode, encode};
use freeplay::step::{Input, Output, OutputRouter, Pipeline, Sink, StepDriver, Value};
use freeplay::surface::Fleet;
use freeplay::topics::{Role, TopicTable, INPUT_EVENTS_TOPIC};

/// What a recording of `steps` steps holds, made without files: every
/// output and input event, as (topic, publish_time, CDR bytes), in the
/// node's order.
struct Recorded {
    table: TopicTable,
    messages: Vec<(Rc<str>, u64, Vec<u8>)>,
}

impl Sink for Recorded {
    fn emit(&mut self, output: Output) {
        let mut bytes = Vec::new();
        let role = match &output {
            Output::InputEvent(m) => {
                encode(m, &mut bytes).unwrap();
                Role::InputEvents
            }
            Output::State(i, m) => {
                encode(m, &mut bytes).unwrap();
                Role::State(*i)
            }
            Output::Status(i, m) => {
                encode(m, &mut bytes).unwrap();
                Role::Status(*i)
            }
            Output::Flag(i, m, _) => {
                encode(m, &mut bytes).unwrap();
                Role::Flag(*i)
            }
        };
        self.messages.push((Rc::from(self.table.spec(role).topic.as_str()), output.stamp().to_nanos() as u64, bytes));
    }
}

const START: i64 = 1_700_000_000_000_000_000;

fn record(config: &Config, steps: u64) -> Vec<(Rc<str>, u64, Vec<u8>)> {
    record_with(config, steps, true)
}

fn record_with(config: &Config, steps: u64, inputs: bool) -> Vec<(Rc<str>, u64, Vec<u8>)> {
    let fleet = Fleet::new(config.fleet.clone()).unwrap();
    let names = fleet.names();
    let step_s = config.step_s();
    let router = OutputRouter::new(names.clone(), START, step_s, 1, config.node.status_every(step_s));
    let mut pipeline = Pipeline::new(StepDriver::new(fleet), router);
    let mut sink = Recorded { table: TopicTable::new(&names, &config.node.airspeed_topic), messages: Vec::new() };
    for k in 0..steps {
        if k == 100 && inputs {
            pipeline.apply(Input::AirData { airspeed_m_s: 50.0, density_kg_m3: 1.225 }, &mut sink);
        }
        if k == 150 && inputs {
            pipeline.apply(Input::Command { surface: 0, deflection_rad: 0.01 }, &mut sink);
        }
        pipeline.step(&mut sink);
    }
    sink.messages
}

/// A run with parameter changes and a reset (issue 17 §2), through the
/// node's validation ([`freeplay::step::Tunables`]); `changes` are
/// (step, name, value), a name of "reset" resetting the first surface.
fn record_changes(config: &Config, steps: u64, changes: &[(u64, &str, Value)]) -> Vec<(Rc<str>, u64, Vec<u8>)> {
    let fleet = Fleet::new(config.fleet.clone()).unwrap();
    let mut tunables = config.tunables(&fleet, false);
    let names = fleet.names();
    let step_s = config.step_s();
    let router = OutputRouter::new(names.clone(), START, step_s, config.node.state_decimation as u64, config.node.status_every(step_s));
    let mut pipeline = Pipeline::new(StepDriver::new(fleet), router);
    let mut sink = Recorded { table: TopicTable::new(&names, &config.node.airspeed_topic), messages: Vec::new() };
    for k in 0..steps {
        for (_, name, value) in changes.iter().filter(|(at, ..)| *at == k) {
            let input = if *name == "reset" { Input::Reset { surface: 0 } } else { Input::Set(tunables.set(name, *value).unwrap()) };
            pipeline.apply(input, &mut sink);
        }
        pipeline.step(&mut sink);
    }
    sink.messages
}

fn run(config: &Config, messages: &[(Rc<str>, u64, Vec<u8>)]) -> Result<CheckReport, InvalidRecording> {
    let mut checker = Checker::new(config, START)?;
    for (topic, t, data) in messages {
        if !checker.message(topic, *t, data)? {
            break;
        }
    }
    Ok(checker.finish(None, "test".into()))
}

#[test]
fn a_faithful_stream_is_identical() {
    let config = Config::default();
    let messages = record(&config, 400);
    let report = run(&config, &messages).unwrap();
    assert!(report.identical, "{:?}", report.first_mismatch);
    assert_eq!(report.steps, 400);
    assert_eq!(report.input_events, 2);
    assert_eq!(report.messages_compared as usize, messages.len() - 2);
}

#[test]
fn a_changed_field_is_named_with_its_topic_and_step() {
    let config = Config::default();
    let mut messages = record(&config, 400);
    let (i, _) = messages.iter().enumerate().filter(|(_, m)| &*m.0 == "/stabilator/state").nth(250).unwrap();
    let mut state: AeroelasticState = decode(&messages[i].2).unwrap();
    state.pitch_rad = f64::from_bits(state.pitch_rad.to_bits() ^ 1);
    encode(&state, &mut messages[i].2).unwrap();
    let m = run(&config, &messages).unwrap().first_mismatch.expect("a mismatch");
    assert_eq!((m.topic.as_str(), m.step, m.field.as_str()), ("/stabilator/state", state.step, "pitch_rad"));
    // A status' margin, likewise.
    let mut messages = record(&config, 400);
    let (i, _) = messages.iter().enumerate().filter(|(_, m)| &*m.0 == "/stabilator/flutter_status").nth(2).unwrap();
    let mut status: FlutterStatus = decode(&messages[i].2).unwrap();
    status.flutter_margin += 1e-9;
    encode(&status, &mut messages[i].2).unwrap();
    let m = run(&config, &messages).unwrap().first_mismatch.expect("a mismatch");
    assert_eq!((m.step, m.field.as_str()), (status.step, "flutter_margin"));
}

#[test]
fn a_gap_an_early_end_and_a_moved_input_are_each_reported() {
    let config = Config::default();
    let messages = record(&config, 400);
    // A state missing in the middle: a gap.
    let mut gap = messages.clone();
    let (i, _) = gap.iter().enumerate().filter(|(_, m)| &*m.0 == "/stabilator/state").nth(200).unwrap();
    gap.remove(i);
    let m = run(&config, &gap).unwrap().first_mismatch.expect("a gap");
    assert_eq!((m.step, m.field.as_str()), (200, "message"));
    assert!(m.recorded.contains("gap"), "{m:?}");
    // The last flutter status missing, nothing after it to show a gap:
    // the recording ends early.
    let mut short = messages.clone();
    let (i, _) = short.iter().enumerate().rfind(|(_, m)| &*m.0 == "/stabilator/flutter_status").unwrap();
    let status: FlutterStatus = decode(&short[i].2).unwrap();
    short.remove(i);
    let m = run(&config, &short).unwrap().first_mismatch.expect("an early end");
    assert_eq!((m.topic.as_str(), m.step), ("/stabilator/flutter_status", status.step));
    assert!(m.recorded.contains("ends early"), "{m:?}");
    // An input event moved after outputs of its step: either refused as
    // reordered or, if an output of the step is compared first, a
    // mismatch at that step; never identical.
    let mut moved = messages.clone();
    let (i, _) = moved.iter().enumerate().find(|(_, m)| &*m.0 == INPUT_EVENTS_TOPIC).unwrap();
    let event = moved.remove(i);
    moved.insert(i + 10, event.clone());
    match run(&config, &moved) {
        Err(e) => assert!(e.0.contains("reordered"), "{e}"),
        Ok(report) => assert_eq!(report.first_mismatch.map(|m| (m.step, m.field)), Some((100, "true_airspeed_m_s".to_string()))),
    }
    // After outputs of later steps (that agree, made without it): the
    // step it names was simulated already.
    let mut stream: Vec<_> = record_with(&config, 400, false).into_iter().filter(|m| m.1 <= START as u64 + 110_000_000).collect();
    stream.push(event);
    let e = run(&config, &stream).unwrap_err();
    assert!(e.0.contains("reordered"), "{e}");
}

#[test]
fn another_input_history_gives_a_mismatch_not_silence() {
    // Drop the command event: from step 150 on the replay flies another
    // surface than the one recorded.
    let config = Config::default();
    let mut messages = record(&config, 400);
    let (i, _) = messages.iter().enumerate().filter(|(_, m)| &*m.0 == INPUT_EVENTS_TOPIC).nth(1).unwrap();
    messages.remove(i);
    let m = run(&config, &messages).unwrap().first_mismatch.expect("a mismatch");
    assert_eq!(m.step, 150);
    assert_eq!(m.field, "commanded_deflection_rad");
}

#[test]
fn parameter_changes_and_resets_replay_and_change_what_they_name() {
    let mut config = Config::default();
    config.fleet.initial_airspeed_m_s = 80.0;
    let changes = [
        (300, "state_decimation", Value::Integer(5)),
        (500, "stabilator.stiffness.delta_deg", Value::Double(0.6)),
        (700, "stabilator.detector.hysteresis_rad", Value::Double(2e-3)),
        (900, "reset", Value::Bool(true)),
        (1000, "divergence_limit_rad", Value::Double(0.8)),
        (1100, "status_rate_hz", Value::Double(50.0)),
    ];
    let messages = record_changes(&config, 1500, &changes);
    let report = run(&config, &messages).unwrap();
    assert!(report.identical, "{:?}", report.first_mismatch);
    assert_eq!(report.input_events, changes.len() as u64);
    // Each is recorded at its step, with its name and value.
    let events: Vec<InputEvent> = messages.iter().filter(|m| &*m.0 == INPUT_EVENTS_TOPIC).map(|m| decode(&m.2).unwrap()).collect();
    assert_eq!(events.iter().map(|e| e.step).collect::<Vec<_>>(), changes.iter().map(|c| c.0).collect::<Vec<_>>());
    assert_eq!((events[1].kind, events[1].header.frame_id.as_str(), events[1].parameter.as_str(), events[1].value), (InputEvent::SETTING, "stabilator", "stiffness.delta_deg", 0.6));
    assert_eq!((events[3].kind, events[3].header.frame_id.as_str()), (InputEvent::RESET, "stabilator"));
    let states: Vec<AeroelasticState> = messages.iter().filter(|m| &*m.0 == "/stabilator/state").map(|m| decode(&m.2).unwrap()).collect();
    // The decimation holds from its step on.
    assert!(states.iter().filter(|s| s.step >= 300).all(|s| s.step % 5 == 0));
    assert!(states.iter().any(|s| s.step == 299));
    // The reset puts the section back at its initial pitch (1°), at its step.
    let at_reset = states.iter().find(|s| s.step == 900).unwrap();
    assert_eq!(at_reset.pitch_rad, 1f64.to_radians(), "the state at the reset step is the initial condition");
    let before = states.iter().find(|s| s.step == 895).unwrap();
    assert!((before.pitch_rad - 1f64.to_radians()).abs() > 1e-6, "and it was not there before");
    // Status at 50 Hz from step 1100: every 20 steps.
    let statuses: Vec<FlutterStatus> = messages.iter().filter(|m| &*m.0 == "/stabilator/flutter_status").map(|m| decode(&m.2).unwrap()).collect();
    assert!(statuses.iter().filter(|s| s.step >= 1100).count() >= 400 / 20, "the status rate rose");

    // A replay without the change differs from the step of the change on:
    // the free play change mattered.
    let without: Vec<_> = messages.iter().filter(|m| !(&*m.0 == INPUT_EVENTS_TOPIC && decode::<InputEvent>(&m.2).unwrap().step == 500)).cloned().collect();
    let m = run(&config, &without).unwrap().first_mismatch.expect("the stiffness change is needed to replay");
    assert!(m.step >= 500, "{m}");
    // A recorded value this freeplay refuses is an invalid recording, not a replay.
    let mut bad = messages.clone();
    let i = bad.iter().position(|m| &*m.0 == INPUT_EVENTS_TOPIC && decode::<InputEvent>(&m.2).unwrap().step == 700).unwrap();
    let mut e: InputEvent = decode(&bad[i].2).unwrap();
    e.value = -1.0;
    encode(&e, &mut bad[i].2).unwrap();
    let err = run(&config, &bad).unwrap_err();
    assert!(err.0.contains("must be finite and > 0"), "{err}");
}

#[test]
fn input_events_of_recordings_before_settings_still_decode() {
    // The layout before `parameter` and `value`: the CDR ends at deflection_rad.
    #[derive(serde::Serialize)]
    struct Before {
        header: freeplay::msgs::Header,
        step: u64,
        kind: u8,
        true_airspeed_m_s: f64,
        air_density_kg_m3: f64,
        deflection_rad: f64,
    }
    let mut bytes = Vec::new();
    let header = freeplay::msgs::Header { stamp: freeplay::msgs::Time { sec: 1, nanosec: 2 }, frame_id: "stabilator".into() };
    encode(&Before { header: header.clone(), step: 42, kind: InputEvent::COMMAND, true_airspeed_m_s: 0.0, air_density_kg_m3: 0.0, deflection_rad: 0.01 }, &mut bytes).unwrap();
    assert!(decode::<InputEvent>(&bytes).is_none(), "the new layout alone does not read it");
    let e = freeplay::record::decode_input_event(&bytes).expect("the fallback reads it");
    assert_eq!((e.step, e.kind, e.deflection_rad, e.parameter.as_str(), e.header), (42, InputEvent::COMMAND, 0.01, "", header));
}
