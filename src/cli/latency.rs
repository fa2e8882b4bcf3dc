//! `freeplay bench --latency-peer N`: the airspeed → state latency seen by
//! a peer made the way freeplay makes every participant (ros2-client over
//! RustDDS, through `node::dds::context`), so that it is secured when the
//! ROS 2 security variables say so. That is what measures the cost of
//! SROS2: the Cyclone DDS peer of `bench-node.sh` has no security plugins.
//! Its enclave is `/freeplay_bench` (make it with the `peer` role).
//!
//! Like `launch-scripts/latency_peer.py`: distinct airspeeds at 100 Hz, and
//! the time until the first state carrying each one comes back, woken by
//! the state reader's readiness (no polling).

use std::time::{Duration, Instant};

use serde_json::{json, Value};

use freeplay::config::NodeSettings;
use freeplay::msgs::{AeroelasticState, Airspeed, Header};
use freeplay::node::dds;
use freeplay::topics::Role;

pub fn run(samples: usize, surface: &str) -> anyhow::Result<Value> {
    use rustdds::mio1::{Events, Interest, Poll, Token};
    let settings = NodeSettings { name: "freeplay_bench".into(), ..NodeSettings::default() };
    let ctx = dds::context(&settings)?;
    let mut node = dds::node(&ctx, &settings.name, false)?;
    let table = settings.topics(&[surface.to_string()]);
    let air = dds::publisher::<Airspeed>(&ctx, &mut node, table.spec(Role::AirData))?;
    let mut state = dds::subscription::<AeroelasticState>(&mut node, table.spec(Role::State(0)))?;
    let mut poll = Poll::new()?;
    poll.registry().register(&mut state, Token(0), Interest::READABLE)?;
    let mut events = Events::with_capacity(8);
    // Discovery: the first state, then a moment for the other direction.
    let found = Instant::now();
    while !matches!(state.take(), Ok(Some(_))) {
        anyhow::ensure!(found.elapsed() < Duration::from_secs(30), "no state from /{surface} within 30 s (is the node running, on this domain, with matching security?)");
        let _ = poll.poll(&mut events, Some(Duration::from_millis(20)));
    }
    std::thread::sleep(Duration::from_secs(1));
    while let Ok(Some(_)) = state.take() {}
    let period = Duration::from_millis(10);
    let start = Instant::now();
    let mut latencies_us: Vec<f64> = Vec::with_capacity(samples);
    for i in 0..samples {
        let value = 30.0 + 0.001 * (i + 1) as f64;
        let sent = Instant::now();
        air.publish(Airspeed { header: Header::default(), true_airspeed_m_s: value, air_density_kg_m3: 0.0 }).map_err(|e| anyhow::anyhow!("publishing: {e:?}"))?;
        'wait: while sent.elapsed() < Duration::from_secs(1) {
            let _ = poll.poll(&mut events, Some(Duration::from_millis(50)));
            while let Ok(Some((m, _))) = state.take() {
                if m.true_airspeed_m_s == value {
                    latencies_us.push(sent.elapsed().as_secs_f64() * 1e6);
                    break 'wait;
                }
            }
        }
        if let Some(left) = (start + period * (i as u32 + 1)).checked_duration_since(Instant::now()) {
            std::thread::sleep(left);
        }
    }
    let measured = latencies_us.len();
    latencies_us.sort_by(f64::total_cmp);
    let q = |p: f64| if measured == 0 { f64::NAN } else { latencies_us[((p * (measured - 1) as f64).round() as usize).min(measured - 1)] / 1000.0 };
    Ok(json!({ "samples": samples, "measured": measured, "p50_ms": q(0.5), "p99_ms": q(0.99), "max_ms": q(1.0), "secured": std::env::var("ROS_SECURITY_ENABLE").as_deref() == Ok("true") }))
}
