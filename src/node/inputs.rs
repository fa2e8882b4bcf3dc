//! The I/O thread's inputs: every message from the transport and the
//! view's clients is recorded as received, then validated (bad input is
//! refused, counted, logged at most once a second per cause, and never
//! reaches the core), and the good ones go to the real-time thread's slots.
//! Split from [`crate::node::io`] to keep each file readable.

use crate::msgs::Time;
use crate::node::clock::Clock;
use crate::node::io::IoLoop;
use crate::node::sink::ns;
use crate::node::transport::Transport;
use crate::record::{Entry, Payload};
use crate::surface::{InputError, Validator};
use crate::view::{View, ViewInput};

impl<C: Clock, T: Transport> IoLoop<C, T> {
    pub(super) fn record(&self, payload: Payload, publish_time: Time) {
        if let Some(r) = &self.recorder {
            r.record(Entry { log_time_ns: self.clock.unix_ns() as u64, publish_time_ns: ns(publish_time), payload });
        }
    }

    /// A sample that does not decode: counted, logged at most once a
    /// second, and nothing changes (the previous input stays in force).
    fn malformed(&mut self, topic: &str, reason: &str) {
        if self.inputs.malformed(self.clock.monotonic()) {
            eprintln!("freeplay: warning: malformed input on {topic} ({} so far): {reason}", self.inputs.malformed);
        }
    }

    fn refused(&mut self, error: InputError) {
        if self.inputs.refuse(error, self.clock.monotonic()) {
            let cause = error.cause();
            eprintln!("freeplay: warning: input refused ({}; {} so far): {error}", InputError::CAUSES[cause], self.inputs.rejected[cause]);
        }
    }

    /// One input message: recorded as received (accepted or not), then
    /// validated; `Some` is the accepted value(s) for the real-time slot.
    /// A sample that does not decode is counted and logged.
    fn take<M: Clone>(&mut self, msg: Result<M, String>, topic: &dyn Fn() -> String, record: impl Fn(M) -> (Payload, Time), validate: impl Fn(&Validator, &M) -> Result<(f64, f64), InputError>) -> Option<(f64, f64)> {
        let msg = match msg {
            Ok(msg) => msg,
            Err(reason) => {
                self.malformed(&topic(), &reason);
                return None;
            }
        };
        if self.recorder.is_some() {
            let (payload, stamp) = record(msg.clone());
            self.record(payload, stamp);
        }
        match validate(&self.validator, &msg) {
            Ok(values) => {
                self.inputs.accepted += 1;
                Some(values)
            }
            Err(e) => {
                self.refused(e);
                None
            }
        }
    }

    fn take_air(&mut self, msg: Result<crate::msgs::Airspeed, String>, from: &str) {
        let air = |m: crate::msgs::Airspeed| (Payload::Airspeed(m.clone()), m.header.stamp);
        if let Some((airspeed, density)) = self.take(msg, &|| format!("the airspeed topic{from}"), air, |v, m| v.validate_air_data(m.true_airspeed_m_s, m.air_density_kg_m3)) {
            self.shared.air.put(airspeed, density);
        }
    }

    fn take_gust(&mut self, msg: Result<crate::msgs::Gust, String>, from: &str) {
        let gust = |m: crate::msgs::Gust| (Payload::Gust(m.clone()), m.header.stamp);
        if let Some((w, _)) = self.take(msg, &|| format!("the gust topic{from}"), gust, |v, m| v.validate_gust(m.vertical_velocity_m_s).map(|w| (w, 0.0))) {
            self.shared.gust.put(w, 0.0);
        }
    }

    fn take_command(&mut self, i: usize, msg: Result<crate::msgs::SurfaceCommand, String>, from: &str) {
        let command = |m: crate::msgs::SurfaceCommand| (Payload::Command(i, m.clone()), m.header.stamp);
        if let Some((deflection, _)) = self.take(msg, &|| format!("surface {i}'s command topic{from}"), command, |v, m| v.validate_command(m.deflection_rad).map(|d| (d, 0.0))) {
            self.shared.commands[i].put(deflection, 0.0);
        }
    }

    /// Inputs: validate, then hand to the real-time thread. Every input is
    /// recorded as received, accepted or not. The view's clients' inputs
    /// take the same path; their questions wait for [`Self::serve`].
    pub(super) fn take_inputs(&mut self) {
        while let Some(msg) = self.transport.take_air() {
            self.take_air(msg, "");
        }
        while let Some(msg) = self.transport.take_gust() {
            self.take_gust(msg, "");
        }
        for i in 0..self.shared.commands.len() {
            while let Some(msg) = self.transport.take_command(i) {
                self.take_command(i, msg, "");
            }
        }
        const FROM_VIEW: &str = " (from the view)";
        while let Some(input) = self.view.as_ref().and_then(View::try_input) {
            match input {
                ViewInput::Air(msg) => self.take_air(msg, FROM_VIEW),
                ViewInput::Gust(msg) => self.take_gust(msg, FROM_VIEW),
                ViewInput::Command(i, msg) if i < self.shared.commands.len() => self.take_command(i, msg, FROM_VIEW),
                ViewInput::Command(..) => {}
                ViewInput::Ask(asked, replier) => self.view_asks.push((asked, replier)),
            }
        }
    }
}
