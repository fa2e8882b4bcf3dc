//! The node's parameters and services, apart from DDS: requests in the
//! terms of `rcl_interfaces` (and `std_srvs/Trigger` for a reset), answered
//! from the run's [`Tunables`] on the I/O thread. An accepted change or
//! reset goes to the real-time thread through a bounded queue and takes
//! effect at the next step boundary, where the driver records it as an
//! input event (so replay reproduces it). A refused one changes nothing and
//! says why.

use std::sync::atomic::Ordering;
use std::sync::mpsc::{SyncSender, TrySendError};
use std::sync::Arc;

use crate::node::rt::Shared;
use crate::step::settings::{Descriptor, Kind};
use crate::step::{Input, Setting, Tunables, Value};
use crate::surface::Validator;
use crate::view::{Answer, Asked};

/// A service request, decoded by the transport. A value of a type this
/// node has no parameter of (string, array, not set) is `None`.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    List { prefixes: Vec<String>, depth: u64 },
    Get(Vec<String>),
    Types(Vec<String>),
    Describe(Vec<String>),
    Set(Vec<(String, Option<Value>)>),
    SetAtomically(Vec<(String, Option<Value>)>),
    Reset(usize),
}

/// The answer, for the transport to encode. Unknown names answer `None`
/// (rclcpp answers NOT_SET).
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    List {
        names: Vec<String>,
        prefixes: Vec<String>,
    },
    Get(Vec<Option<Value>>),
    Types(Vec<Option<Kind>>),
    Describe(Vec<(String, Option<Descriptor>)>),
    Set(Vec<Result<(), String>>),
    SetAtomically(Result<(), String>),
    /// `Ok(message)` or `Err(reason)`.
    Reset(Result<String, String>),
}

/// Capacity of the queue of changes to the real-time thread.
pub const CHANGE_QUEUE: usize = 64;

/// Serves requests; owns the run's [`Tunables`] and the sending end of
/// the change queue.
pub struct Control {
    tunables: Tunables,
    queue: SyncSender<Input>,
    shared: Arc<Shared>,
    /// Accepted changes not yet announced on `/parameter_events`.
    pub changed: Vec<(String, Value)>,
    pub accepted: u64,
    pub refused: u64,
}

impl Control {
    pub fn new(tunables: Tunables, queue: SyncSender<Input>, shared: Arc<Shared>) -> Self {
        Self { tunables, queue, shared, changed: Vec::new(), accepted: 0, refused: 0 }
    }

    /// Whether `n` more changes fit the queue now (the I/O thread is its
    /// only sender, so what fits now still fits when sent).
    fn room_for(&self, n: usize) -> bool {
        self.shared.changes_in_flight.load(Ordering::Relaxed) as usize + n <= CHANGE_QUEUE
    }

    fn send(&mut self, input: Input) -> Result<(), String> {
        self.shared.changes_in_flight.fetch_add(1, Ordering::Relaxed);
        match self.queue.try_send(input) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.shared.changes_in_flight.fetch_sub(1, Ordering::Relaxed);
                Err("the node is busy applying earlier changes; try again".into())
            }
        }
    }

    fn accept(&mut self, full_name: &str, value: Value, setting: Setting, validator: &mut Validator) -> Result<(), String> {
        self.send(Input::Set(setting))?;
        // The input limits act before the real-time thread: here, now.
        validator.apply_change(&setting.change);
        self.changed.push((full_name.to_string(), value));
        eprintln!("freeplay: parameter {full_name} = {} (from the next step)", setting.value);
        Ok(())
    }

    fn count<T>(&mut self, result: &Result<T, String>, what: &str) {
        match result {
            Ok(_) => self.accepted += 1,
            Err(why) => {
                self.refused += 1;
                eprintln!("freeplay: warning: {what} refused: {why}");
            }
        }
    }

    fn set_one(&mut self, name: &str, value: Option<Value>, validator: &mut Validator) -> Result<(), String> {
        let value = value.ok_or_else(|| format!("{name}: this node has no parameter of that type"))?;
        // Validated on a copy: kept only once the change is on its way (a
        // full queue refuses it, and nothing has changed).
        let mut trial = self.tunables.clone();
        let setting = trial.set(name, value)?;
        self.accept(name, value, setting, validator)?;
        self.tunables = trial;
        Ok(())
    }

    /// Answers one request.
    pub fn handle(&mut self, request: Request, validator: &mut Validator) -> Reply {
        match request {
            Request::List { prefixes, depth } => {
                // depth counts the dots below a prefix (0: any depth), as rclcpp.
                let names = self
                    .tunables
                    .list()
                    .into_iter()
                    .filter(|n| {
                        let under = |p: &str| {
                            if p.is_empty() {
                                Some(n.as_str())
                            } else {
                                n.strip_prefix(p).and_then(|r| r.strip_prefix('.'))
                            }
                        };
                        let ok_depth = |rest: &str| depth == 0 || (rest.matches('.').count() as u64) < depth;
                        if prefixes.is_empty() {
                            ok_depth(n)
                        } else {
                            prefixes.iter().any(|p| under(p).is_some_and(ok_depth))
                        }
                    })
                    .collect::<Vec<_>>();
                let mut found: Vec<String> = names.iter().filter_map(|n| n.rsplit_once('.').map(|(p, _)| p.to_string())).collect();
                found.sort();
                found.dedup();
                Reply::List { names, prefixes: found }
            }
            Request::Get(names) => Reply::Get(names.iter().map(|n| self.tunables.get(n)).collect()),
            Request::Types(names) => Reply::Types(names.iter().map(|n| self.tunables.get(n).map(Value::kind)).collect()),
            Request::Describe(names) => Reply::Describe(
                names
                    .into_iter()
                    .map(|n| {
                        let d = self.tunables.describe(&n);
                        (n, d)
                    })
                    .collect(),
            ),
            Request::Set(params) => Reply::Set(
                params
                    .into_iter()
                    .map(|(name, value)| {
                        let r = self.set_one(&name, value, validator);
                        self.count(&r, &format!("setting {name}"));
                        r
                    })
                    .collect(),
            ),
            Request::SetAtomically(params) => {
                let r = self.set_atomically(params, validator);
                self.count(&r, "an atomic set");
                Reply::SetAtomically(r)
            }
            Request::Reset(surface) => {
                let name = self.tunables.surfaces().get(surface).cloned().unwrap_or_default();
                let r = self.send(Input::Reset { surface }).map(|()| format!("{name} goes back to its initial condition at the next step"));
                if r.is_ok() {
                    eprintln!("freeplay: {name} reset (from the next step)");
                }
                self.count(&r, &format!("resetting {name}"));
                Reply::Reset(r)
            }
        }
    }

    /// All or nothing: each change is validated on top of the ones before
    /// it, and none is sent unless all pass and all fit the queue.
    fn set_atomically(&mut self, params: Vec<(String, Option<Value>)>, validator: &mut Validator) -> Result<(), String> {
        if !self.room_for(params.len()) {
            return Err("the node is busy applying earlier changes; try again".into());
        }
        let mut trial = self.tunables.clone();
        let mut accepted = Vec::with_capacity(params.len());
        for (name, value) in params {
            let value = value.ok_or_else(|| format!("{name}: this node has no parameter of that type"))?;
            let setting = trial.set(&name, value).map_err(|why| format!("{name}: {why}"))?;
            accepted.push((name, value, setting));
        }
        for (name, value, setting) in accepted {
            self.accept(&name, value, setting, validator)?;
        }
        self.tunables = trial;
        Ok(())
    }
}

impl Control {
    /// A view client's question, answered as the ROS 2 services answer
    /// (the same checks, the same queue to the real-time thread, the same
    /// `/parameter_events`).
    pub fn answer_view(&mut self, validator: &mut Validator, asked: Asked) -> Answer {
        let get = |control: &mut Control, validator: &mut Validator, names: Vec<String>| match control.handle(Request::Get(names.clone()), validator) {
            Reply::Get(values) => names.into_iter().zip(values).filter_map(|(n, v)| v.map(|v| (n, v))).collect(),
            _ => Vec::new(),
        };
        match asked {
            Asked::Get(names) => {
                let names = match names.is_empty() {
                    true => self.parameter_names(validator),
                    false => names,
                };
                Answer::Values(get(self, validator, names))
            }
            Asked::Set(values) => {
                let names: Vec<String> = values.iter().map(|(n, _)| n.clone()).collect();
                let results = match self.handle(Request::Set(values.into_iter().map(|(n, v)| (n, Some(v))).collect()), validator) {
                    Reply::Set(results) => results,
                    _ => Vec::new(),
                };
                Answer::Set(names.iter().cloned().zip(results).collect(), get(self, validator, names))
            }
            Asked::Reset(surface) => match self.handle(Request::Reset(surface), validator) {
                Reply::Reset(result) => Answer::Reset(result),
                _ => Answer::Reset(Err("an unexpected answer".into())),
            },
        }
    }

    pub fn parameter_names(&mut self, validator: &mut Validator) -> Vec<String> {
        match self.handle(Request::List { prefixes: Vec::new(), depth: 0 }, validator) {
            Reply::List { names, .. } => names,
            _ => Vec::new(),
        }
    }

    /// Every parameter with its type, for the view's clients.
    pub fn parameter_kinds(&mut self, validator: &mut Validator) -> Vec<(String, Kind)> {
        let names = self.parameter_names(validator);
        match self.handle(Request::Types(names.clone()), validator) {
            Reply::Types(kinds) => names.into_iter().zip(kinds).filter_map(|(n, k)| k.map(|k| (n, k))).collect(),
            _ => Vec::new(),
        }
    }
}
