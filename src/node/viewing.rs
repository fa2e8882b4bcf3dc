//! Starting the live view for a run (see [`crate::view`]): on unless
//! `[view] enabled = false` or `--no-view`; under SROS2 Enforce, only if
//! enabled explicitly (an unauthenticated socket beside an authenticated
//! middleware). A port it cannot have is a note, not a failed run: the node
//! is the product, the view a window on it.

use crate::config::Config;
use crate::node::control::Control;
use crate::node::security::{self, Security};
use crate::surface::Validator;
use crate::topics::TopicTable;
use crate::view::{View, ViewSetup};

/// Whether SROS2 enforces security for this run.
fn enforced(config: &Config) -> bool {
    match security::resolve(&config.node, &|k| std::env::var(k).ok()) {
        Ok((Security::On { enforce, .. }, _)) => enforce,
        Ok(_) => false,
        Err(_) => true,
    }
}

/// The view for this run, if it runs.
pub fn start(config: &Config, names: &[String], table: &TopicTable, control: &mut Control, validator: &mut Validator, sim_time: bool) -> Option<View> {
    let enforced = enforced(config);
    if !config.view.runs(enforced) {
        if enforced && config.view.enabled.is_none() {
            eprintln!("freeplay: note: the view is off under SROS2 Enforce (its WebSocket has no authentication); `[view] enabled = true` turns it on");
        }
        return None;
    }
    let setup = ViewSetup {
        name: config.node.name.clone(),
        settings: config.view.clone(),
        table: table.clone(),
        surfaces: names.to_vec(),
        parameters: control.parameter_kinds(validator),
        live: true,
        time: sim_time,
        metadata: vec![("mode", "live".into()), ("step_rate_hz", config.fleet.step_rate_hz.to_string())],
    };
    match View::start(setup) {
        Ok(view) => {
            let addr = view.addr();
            eprintln!("freeplay: view on http://{addr}/ (Foxglove, Lichtblick: ws://{addr})");
            Some(view)
        }
        Err(e) => {
            eprintln!("freeplay: note: the view is off: {e} (another node has the port? set `[view] listen`, or port 0 for any)");
            None
        }
    }
}
