//! What the node's I/O thread speaks through ([`Transport`]): DDS in the
//! node (`node::DdsTransport`), Zenoh (`node::rmw_zenoh`), a test double in
//! tests.

use std::time::Duration;

use crate::msgs::{Airspeed, DiagnosticArray, Gust, SurfaceCommand, Time};
use crate::node::control::{Reply, Request};
use crate::step::{Output, Value};

/// What the I/O thread speaks through: inputs in, outputs out.
pub trait Transport {
    /// The next airspeed message: `Some(Err(reason))` for a sample that
    /// arrived but does not decode (the wrong layout under the type name).
    fn take_air(&mut self) -> Option<Result<Airspeed, String>>;
    fn take_command(&mut self, surface: usize) -> Option<Result<SurfaceCommand, String>>;
    /// The next measured gust (transports without the topic have none).
    fn take_gust(&mut self) -> Option<Result<Gust, String>> {
        None
    }
    /// Publishes one output (input events are recorded only, never sent).
    fn publish(&mut self, output: Output) -> Result<(), String>;
    fn publish_diagnostics(&mut self, array: DiagnosticArray) -> Result<(), String>;
    /// Publishes simulated time on `/clock` (transports without one ignore it).
    fn publish_clock(&mut self, _time: Time) -> Result<(), String> {
        Ok(())
    }
    /// Waits up to `timeout` for an input to arrive (the DDS transport wakes
    /// on the first sample; others just sleep).
    fn wait_for_input(&mut self, timeout: Duration) {
        std::thread::sleep(timeout);
    }
    /// Whether [`Self::wait_for_input`] ends when an input arrives. If not,
    /// the loop's waits stay short polls (an input must not wait for the
    /// next step's events).
    fn wakes_on_input(&self) -> bool {
        false
    }
    /// Input samples received but dropped before the I/O thread could take
    /// them (a transport's own buffer full), since the start.
    fn input_drops(&self) -> u64 {
        0
    }
    /// Answers the service requests that have arrived (parameters, resets)
    /// with `handle`. Transports without services have none.
    fn serve(&mut self, _handle: &mut dyn FnMut(Request) -> Reply) {}
    /// Announces accepted parameter changes on `/parameter_events`.
    fn publish_parameter_event(&mut self, _changed: &[(String, Value)], _stamp: Time) -> Result<(), String> {
        Ok(())
    }
}

/// A transport chosen at run time (DDS or Zenoh) is a boxed one.
impl<T: Transport + ?Sized> Transport for Box<T> {
    fn take_air(&mut self) -> Option<Result<Airspeed, String>> {
        (**self).take_air()
    }
    fn take_command(&mut self, surface: usize) -> Option<Result<SurfaceCommand, String>> {
        (**self).take_command(surface)
    }
    fn take_gust(&mut self) -> Option<Result<Gust, String>> {
        (**self).take_gust()
    }
    fn publish(&mut self, output: Output) -> Result<(), String> {
        (**self).publish(output)
    }
    fn publish_diagnostics(&mut self, array: DiagnosticArray) -> Result<(), String> {
        (**self).publish_diagnostics(array)
    }
    fn publish_clock(&mut self, time: Time) -> Result<(), String> {
        (**self).publish_clock(time)
    }
    fn wait_for_input(&mut self, timeout: Duration) {
        (**self).wait_for_input(timeout)
    }
    fn wakes_on_input(&self) -> bool {
        (**self).wakes_on_input()
    }
    fn input_drops(&self) -> u64 {
        (**self).input_drops()
    }
    fn serve(&mut self, handle: &mut dyn FnMut(Request) -> Reply) {
        (**self).serve(handle)
    }
    fn publish_parameter_event(&mut self, changed: &[(String, Value)], stamp: Time) -> Result<(), String> {
        (**self).publish_parameter_event(changed, stamp)
    }
}
