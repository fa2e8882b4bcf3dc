//! `freeplay resim`: flies the configured fleet through the airspeed and
//! commands of any rosbag2 MCAP (a real flight's `ros2 bag record`, a rig's
//! log), writing a freeplay recording that replays bit for bit.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;
use serde_json::json;

use super::{load_config, print_json, UsageError};
use freeplay::record::foreign::{self, FieldReader, LogMessage};
use freeplay::record::{synthesize_inputs, InputMessage};

#[derive(Debug, Args)]
#[command(after_long_help = "\
Each input message takes effect at the start of the step in which its time falls: the header \
stamp where the type has one, else the log time; step 0 is the first input message's time, and \
the output recording starts there. Airspeed topics may be freeplay_msgs/msg/Airspeed (with its \
density) or std_msgs/msg/Float64 (m/s); command topics freeplay_msgs/msg/SurfaceCommand or \
std_msgs/msg/Float64 (radians). An input the live node would refuse (NaN, negative or absurd \
airspeed, out-of-range deflection) is refused here too, counted and reported; it is still recorded \
as received, as the node records it.

Examples:
  freeplay resim flight.mcap --airspeed-topic /adc/tas --command-topic stabilator=/fcs/stab_cmd --out resim.mcap
  freeplay replay --check resim.mcap && freeplay analyze resim.mcap --plot vg.png")]
pub struct ResimArgs {
    /// The log to take the inputs from (any rosbag2 MCAP).
    pub log: PathBuf,
    /// TOML configuration of the fleet (default: the built-in surface).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The airspeed topic in the log (default: the configuration's airspeed topic).
    #[arg(long)]
    pub airspeed_topic: Option<String>,
    /// The log topic of a measured vertical gust (freeplay_msgs/msg/Gust, or
    /// std_msgs/msg/Float64 in m/s, positive down), flown by every surface;
    /// default: the configuration's gust topic where the log has it.
    #[arg(long)]
    pub gust_topic: Option<String>,
    /// SURFACE=TOPIC: the log topic whose values command SURFACE (repeatable; default:
    /// /<surface>/command where the log has it).
    #[arg(long, value_name = "SURFACE=TOPIC")]
    pub command_topic: Vec<String>,
    /// Keep stepping this long after the last input, seconds.
    #[arg(long, default_value_t = 1.0)]
    pub tail_s: f64,
    /// The freeplay recording to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// How one log topic feeds the fleet.
enum Feed {
    Airspeed { value: FieldReader, density: Option<FieldReader> },
    Command { surface: usize, value: FieldReader },
    Gust { value: FieldReader },
}

pub fn run(args: &ResimArgs) -> anyhow::Result<()> {
    let mut config = load_config(args.config.as_deref())?;
    if !(args.tail_s >= 0.0 && args.tail_s.is_finite()) {
        return Err(UsageError(format!("--tail-s must be a non-negative number, got {}", args.tail_s)).into());
    }
    let names = config.fleet.surface_names();
    let (messages, truncated) = foreign::read_log(&args.log)?;
    if let Some(reason) = &truncated {
        eprintln!("warning: {reason}");
    }
    let topics = foreign::LogTopics::of(&messages);

    let mut feeds: Vec<(String, Feed)> = Vec::new();
    let air_topic = args.airspeed_topic.clone().unwrap_or_else(|| config.node.airspeed_topic.clone());
    let air_schema = topics.schema(&air_topic).ok_or_else(|| UsageError(format!("{}: no airspeed topic {air_topic} (topics: {}); name it with --airspeed-topic", args.log.display(), topics.listing())))?;
    let value = FieldReader::new(&air_topic, air_schema, foreign::default_field(air_schema).unwrap_or("data"))?;
    let density = FieldReader::new(&air_topic, air_schema, "air_density_kg_m3").ok();
    feeds.push((air_topic.clone(), Feed::Airspeed { value, density }));
    let gust_topic = args.gust_topic.clone().unwrap_or_else(|| config.node.gust_topic.clone());
    match topics.schema(&gust_topic) {
        Some(schema) => feeds.push((gust_topic.clone(), Feed::Gust { value: FieldReader::new(&gust_topic, schema, foreign::default_field(schema).unwrap_or("data"))? })),
        None if args.gust_topic.is_some() => return Err(UsageError(format!("{}: no gust topic {gust_topic} (topics: {})", args.log.display(), topics.listing())).into()),
        None => {}
    }
    let mut explicit: Vec<(usize, String)> = Vec::new();
    for pair in &args.command_topic {
        let (surface, topic) = pair.split_once('=').ok_or_else(|| UsageError(format!("--command-topic {pair}: expected SURFACE=TOPIC")))?;
        let index = names.iter().position(|n| n == surface).ok_or_else(|| UsageError(format!("--command-topic {pair}: no surface {surface} (surfaces: {})", names.join(", "))))?;
        explicit.push((index, topic.to_string()));
    }
    if explicit.is_empty() {
        explicit = names.iter().enumerate().map(|(i, n)| (i, freeplay::topics::surface_topic(n, "command"))).filter(|(_, t)| topics.schema(t).is_some()).collect();
    }
    for (surface, topic) in explicit {
        let schema = topics.schema(&topic).ok_or_else(|| UsageError(format!("{}: no command topic {topic} (topics: {})", args.log.display(), topics.listing())))?;
        let value = FieldReader::new(&topic, schema, foreign::default_field(schema).unwrap_or("data"))?;
        feeds.push((topic, Feed::Command { surface, value }));
    }

    // The inputs in time order, as (time ns, message); undecodable ones counted.
    let mut inputs: Vec<(i64, InputMessage)> = Vec::new();
    let mut undecodable = 0u64;
    for m in &messages {
        for (topic, feed) in &feeds {
            if *topic != m.topic {
                continue;
            }
            match read(feed, m) {
                Some(input) => inputs.push(input),
                None => undecodable += 1,
            }
        }
    }
    if inputs.is_empty() {
        bail!("{}: no input messages on {}", args.log.display(), feeds.iter().map(|f| f.0.as_str()).collect::<Vec<_>>().join(", "));
    }
    inputs.sort_by_key(|i| i.0);
    let t0 = inputs[0].0;
    let step_s = config.step_s();
    let step_of = |t: i64| ((t - t0) as f64 * 1e-9 / step_s).floor() as u64;
    let last = step_of(inputs.last().expect("non-empty").0);
    let steps = last + 1 + (args.tail_s / step_s).ceil() as u64;

    let out_dir = args.out.parent().filter(|p| !p.as_os_str().is_empty()).map(PathBuf::from).unwrap_or_else(|| PathBuf::from("."));
    let staging = tempdir_in(&out_dir)?;
    config.record.dir = staging.clone();
    let mut next = 0;
    let result = synthesize_inputs(
        &config,
        steps,
        |k, out| {
            while next < inputs.len() && step_of(inputs[next].0) == k {
                out.push(inputs[next].1);
                next += 1;
            }
        },
        t0,
    );
    let (report, refusals) = match result {
        Ok(r) => r,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            return Err(e.into());
        }
    };
    if report.files.len() != 1 {
        let _ = std::fs::remove_dir_all(&staging);
        bail!("the recording split into {} parts; raise [record] max_part_bytes for resim", report.files.len());
    }
    std::fs::rename(&report.files[0], &args.out).with_context(|| format!("writing {}", args.out.display()))?;
    let _ = std::fs::remove_dir_all(&staging);
    let seconds = steps as f64 * step_s;
    if args.json {
        return print_json(&json!({
            "out": args.out,
            "steps": steps,
            "seconds": seconds,
            "inputs": inputs.len(),
            "undecodable": undecodable,
            "refused_airspeed": refusals.airspeed,
            "refused_command": refusals.command,
            "refused_gust": refusals.gust,
            "refusals": refusals.reasons,
            "messages_written": report.messages,
        }));
    }
    println!("{}: {} inputs flown over {seconds:.2} s ({steps} steps) into {}", args.log.display(), inputs.len(), args.out.display());
    if refusals.airspeed + refusals.command + refusals.gust + undecodable > 0 {
        println!("  refused as the node would: {} air data, {} commands, {} gusts; {undecodable} messages did not decode", refusals.airspeed, refusals.command, refusals.gust);
        for r in &refusals.reasons {
            println!("    {r}");
        }
    }
    Ok(())
}

fn read(feed: &Feed, m: &LogMessage) -> Option<(i64, InputMessage)> {
    match feed {
        Feed::Airspeed { value, density } => {
            let r = value.read(m)?;
            let rho = density.as_ref().and_then(|d| d.read(m)).map_or(0.0, |d| d.value);
            Some((r.stamp_ns, InputMessage::Airspeed { airspeed_m_s: r.value, density_kg_m3: rho }))
        }
        Feed::Command { surface, value } => {
            let r = value.read(m)?;
            Some((r.stamp_ns, InputMessage::Command { surface: *surface, deflection_rad: r.value }))
        }
        Feed::Gust { value } => {
            let r = value.read(m)?;
            Some((r.stamp_ns, InputMessage::Gust { gust_velocity_m_s: r.value }))
        }
    }
}

/// A fresh directory next to the output (so the final rename stays on one
/// file system).
fn tempdir_in(dir: &std::path::Path) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for i in 0..1000 {
        let p = dir.join(format!(".freeplay-resim-{}-{i}", std::process::id()));
        if std::fs::create_dir(&p).is_ok() {
            return Ok(p);
        }
    }
    bail!("cannot create a staging directory in {}", dir.display())
}
