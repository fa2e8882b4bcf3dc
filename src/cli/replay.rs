//! `freeplay replay`: check a recording bit for bit, summarise it, or play it
//! back over DDS.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use super::{print_json, UsageError};
use freeplay::config::NodeSettings;
use freeplay::record::replay::{check_ignoring, summarize, Recording};

#[derive(Debug, Args)]
#[command(after_help = "Exit status of --check: 0 identical, 1 a difference (the first is named: topic, step, field), 2 an unreadable, foreign or corrupt file (a CRC mismatch, named by record and byte offset). Every file is checked either way; 2 wins over 1.\n\
Examples:\n  freeplay replay --check recordings/*.mcap      (each file on its own; parts of a rotated run are given together with --parts)\n  freeplay replay --check --junit report.xml recordings/*.mcap   (a JUnit XML report for CI dashboards)\n  freeplay replay --summary recordings/stabilator-20261212T094512Z.mcap\n  freeplay replay --check recordings/stabilator-20261212T094512Z/   (a bag directory: its parts, as one run)\n  freeplay replay --publish --rate 2 FILE        (twice real time over DDS, on loopback)\n  freeplay replay --view FILE                    (the page at http://127.0.0.1:8765/, and Foxglove on ws://127.0.0.1:8765)")]
pub struct ReplayArgs {
    /// Recording(s). With --parts, the parts of one rotated run (any order);
    /// otherwise each file is a recording of its own. A directory is a
    /// rosbag2 bag (`[record] bag_directory`): its parts, as one run.
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// Re-simulate from the recorded configuration and inputs and compare every recorded output bit for bit.
    #[arg(long, group = "mode")]
    pub check: bool,
    /// List channels, counts, duration, surfaces and the configuration.
    #[arg(long, group = "mode")]
    pub summary: bool,
    /// Re-publish the recorded outputs over DDS with their original spacing
    /// (in the run's time: a simulated run's stamps, not the host's pace).
    #[arg(long, group = "mode")]
    pub publish: bool,
    /// Serve the recording to the live view's page (http://ADDR/) and to
    /// Foxglove or Lichtblick (ws://ADDR), with play, pause and speed, in
    /// the run's time; then keep serving until Ctrl-C (or --exit-at-end).
    #[arg(long, group = "mode")]
    pub view: bool,
    /// Where --view listens (port 0: any free one, printed at start).
    #[arg(long, value_name = "ADDR:PORT", default_value = "127.0.0.1:8765", requires = "view")]
    pub view_listen: String,
    /// With --view: exit at the recording's end.
    #[arg(long, requires = "view")]
    pub exit_at_end: bool,
    /// Playback speed for --publish and --view (2 = twice real time).
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// With --publish, also publish the recorded inputs (air data, commands): careful, a live node would fly them.
    #[arg(long, requires = "publish")]
    pub with_inputs: bool,
    /// The files are the parts of one rotated run.
    #[arg(long)]
    pub parts: bool,
    /// One JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// With --check, also write a JUnit XML report: one test case per
    /// recording (or rotated run), failing with the topic, step and field of
    /// the first difference, or the corruption.
    #[arg(long, value_name = "FILE", requires = "check")]
    pub junit: Option<PathBuf>,
    /// With --check, leave this field out of the comparison (repeatable),
    /// e.g. `linear_flutter_airspeed_m_s` and `flutter_margin` for a
    /// recording made before a release corrected that figure. Every other
    /// field is still compared bit for bit; the report names what was left out.
    /// `detector` leaves out the detector's outputs whole (the flutter status
    /// and flag topics), for a recording made before the detector changed:
    /// the states are still compared.
    #[arg(long = "ignore-field", value_name = "FIELD", requires = "check")]
    pub ignore_fields: Vec<String>,
}

/// `--view`: the recording served to the page and to Foxglove.
fn view(args: &ReplayArgs, groups: &[Vec<PathBuf>]) -> anyhow::Result<()> {
    if groups.len() != 1 {
        return Err(UsageError("--view serves one recording (use --parts for the parts of one run)".into()).into());
    }
    let recording = open(&groups[0], false)?;
    let settings = freeplay::config::ViewSettings { listen: args.view_listen.clone(), ..Default::default() };
    settings.validate().map_err(|e| UsageError(e.to_string()))?;
    let stop = super::node::stop_flag();
    let file = groups[0][0].display().to_string();
    let rate = args.rate;
    let report = freeplay::view::replay::serve(&recording, settings, rate, !args.exit_at_end, stop, |addr| {
        eprintln!("freeplay replay: serving {file} at {rate}× on http://{addr}/ (Foxglove, Lichtblick: ws://{addr}); Ctrl-C ends it");
    })
    .map_err(|e| match e {
        freeplay::view::replay::ReplayViewError::Read(e) => anyhow::Error::new(e),
        other => UsageError(other.to_string()).into(),
    })?;
    if args.json {
        print_json(&serde_json::to_value(&report)?)?;
    } else {
        println!("served {} messages, {:.1} s of the run{}", report.served, report.played_s, if report.ended { "" } else { " (stopped before its end)" });
    }
    Ok(())
}

fn open(files: &[PathBuf], from_start: bool) -> anyhow::Result<Recording> {
    Recording::open_parts(files, from_start).map_err(|e| UsageError(e.to_string()).into())
}

pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    // A bag directory stands for its parts, in part order.
    let bag = |f: &PathBuf| -> anyhow::Result<Vec<PathBuf>> {
        match f.is_dir() {
            true => {
                let parts = freeplay::record::rosbag2::bag_parts(f).map_err(|e| UsageError(format!("{}: {e}", f.display())))?;
                if parts.is_empty() {
                    return Err(UsageError(format!("{}: a directory without .mcap files (a bag directory holds its parts)", f.display())).into());
                }
                Ok(parts)
            }
            false => Ok(vec![f.clone()]),
        }
    };
    let groups: Vec<Vec<PathBuf>> = if args.parts {
        vec![args.files.iter().map(bag).collect::<anyhow::Result<Vec<_>>>()?.concat()]
    } else {
        args.files.iter().map(bag).collect::<anyhow::Result<_>>()?
    };
    if args.publish {
        if groups.len() != 1 {
            return Err(UsageError("--publish plays one recording (use --parts for the parts of one run)".into()).into());
        }
        let recording = open(&groups[0], false)?;
        let stop = super::node::stop_flag();
        let settings = NodeSettings::default();
        let over = match settings.rmw() {
            freeplay::config::Rmw::Zenoh => "Zenoh (to the router in zenoh_connect / ZENOH_CONFIG_OVERRIDE)",
            freeplay::config::Rmw::Dds => "DDS (loopback unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise)",
        };
        eprintln!("freeplay replay: publishing {} at {}× over {over}", groups[0][0].display(), args.rate);
        let report = freeplay::playback::play(&recording, &settings, args.rate, args.with_inputs, stop)?;
        if args.json {
            print_json(&serde_json::to_value(&report)?)?;
        } else {
            println!("published {} messages in {:.1} s ({} input messages left out)", report.published, report.wall_s, report.skipped_inputs);
        }
        return Ok(());
    }
    if args.view {
        return view(args, &groups);
    }
    if !args.check && !args.summary {
        return Err(UsageError("say what to do: --check, --summary, --publish or --view".into()).into());
    }
    let mut reports = Vec::new();
    let mut failed = Vec::new();
    let mut invalid = Vec::new();
    let mut cases = Vec::new();
    for files in &groups {
        let name = files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(" ");
        if args.summary {
            let recording = open(files, false)?;
            let s = summarize(&recording).map_err(|e| UsageError(e.to_string()))?;
            if args.json {
                reports.push(serde_json::to_value(&s)?);
                continue;
            }
            println!("{name}");
            let time = if s.time == "simulated" { format!(" of simulated time (recorded in {:.3} s)", s.log_duration_s) } else { String::new() };
            println!("  {} ({}), {} messages over {:.3} s{time}, {} steps at {} Hz", s.software_version, if s.truncated.is_some() { "TRUNCATED" } else { "complete" }, s.messages, s.duration_s, s.steps, s.step_rate_hz);
            if let Some(t) = &s.truncated {
                println!("  {t}");
            }
            println!("  surfaces: {}", s.surfaces.join(", "));
            println!("  {:<32} {:>9}", "channel", "messages");
            for c in &s.channels {
                println!("  {:<32} {:>9}", c.topic, c.messages);
            }
            println!("  configuration:");
            for line in recording.config_toml.lines() {
                println!("    {line}");
            }
            continue;
        }
        let started = Instant::now();
        // An unreadable, foreign or corrupt file is reported and the others
        // are still checked (exit 2 at the end).
        let outcome = Recording::open_parts(files, true).and_then(|recording| check_ignoring(&recording, args.ignore_fields.clone()).map(|report| (recording, report)));
        let (recording, report) = match outcome {
            Ok(done) => done,
            Err(e) => {
                eprintln!("freeplay: error: {e}");
                if args.json {
                    reports.push(serde_json::json!({ "file": name, "identical": false, "error": e.to_string() }));
                }
                cases.push(junit::Case { name: name.clone(), seconds: started.elapsed().as_secs_f64(), failure: Some(("corrupt or unreadable".into(), e.to_string())) });
                invalid.push(name);
                continue;
            }
        };
        let wall_s = started.elapsed().as_secs_f64();
        let simulated_s = report.steps as f64 / recording.config.fleet.step_rate_hz;
        let failure = report.first_mismatch.as_ref().map(|m| {
            ("different".to_string(), format!("first at {} step {}, field {}: recorded {}, replayed {}", m.topic, m.step, m.field, m.recorded, m.replayed))
        });
        cases.push(junit::Case { name: name.clone(), seconds: wall_s, failure });
        if args.json {
            let mut v = serde_json::to_value(&report)?;
            v["file"] = serde_json::json!(name);
            v["wall_s"] = serde_json::json!(wall_s);
            v["speed_vs_real_time"] = serde_json::json!(simulated_s / wall_s);
            reports.push(v);
        } else {
            match &report.first_mismatch {
                None => println!(
                    "{name}: identical: {} messages compared over {} steps of {} surface(s), {} input events ({:.0}× real time){}",
                    report.messages_compared,
                    report.steps,
                    report.surfaces.len(),
                    report.input_events,
                    simulated_s / wall_s,
                    report.truncated.as_ref().map_or(String::new(), |t| format!("; {t}"))
                        + &if report.ignored_fields.is_empty() { String::new() } else { format!("; not compared: {}", report.ignored_fields.join(", ")) }
                ),
                Some(m) => {
                    println!("{name}: DIFFERENT: first at {} step {}, field {}: recorded {}, replayed {}", m.topic, m.step, m.field, m.recorded, m.replayed);
                    for note in build_differences(&recording) {
                        println!("  note: {note}");
                    }
                }
            }
        }
        if !report.identical {
            failed.push(name);
        }
    }
    if let Some(path) = &args.junit {
        std::fs::write(path, junit::report("freeplay replay --check", &cases)).map_err(|e| anyhow::anyhow!("{}: cannot write the JUnit report: {e}", path.display()))?;
    }
    if args.json {
        print_json(&if reports.len() == 1 { reports.remove(0) } else { serde_json::json!({ "recordings": reports }) })?;
    }
    if !invalid.is_empty() {
        return Err(UsageError(format!("not checked (unreadable, foreign or corrupt): {}", invalid.join(", "))).into());
    }
    if !failed.is_empty() {
        anyhow::bail!("replay differs from the recording: {}", failed.join(", "));
    }
    Ok(())
}

/// JUnit XML, the report format CI dashboards read (the Ant schema's
/// `testsuite` / `testcase` / `failure` subset that Jenkins, GitLab and
/// GitHub reporters take).
mod junit {
    pub struct Case {
        pub name: String,
        pub seconds: f64,
        /// (type, message) of a failure.
        pub failure: Option<(String, String)>,
    }

    fn escape(text: &str) -> String {
        let mut out = String::with_capacity(text.len());
        for c in text.chars() {
            match c {
                '&' => out.push_str("&amp;"),
                '<' => out.push_str("&lt;"),
                '>' => out.push_str("&gt;"),
                '"' => out.push_str("&quot;"),
                '\'' => out.push_str("&apos;"),
                // XML 1.0 allows no other control characters.
                c if (c as u32) < 0x20 && !matches!(c, '\t' | '\n' | '\r') => out.push_str(&format!("\\x{:02x}", c as u32)),
                c => out.push(c),
            }
        }
        out
    }

    pub fn report(suite: &str, cases: &[Case]) -> String {
        let failures = cases.iter().filter(|c| c.failure.is_some()).count();
        let total: f64 = cases.iter().map(|c| c.seconds).sum();
        let mut xml = format!(
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuites>\n  <testsuite name=\"{}\" tests=\"{}\" failures=\"{failures}\" errors=\"0\" time=\"{total:.3}\">\n",
            escape(suite),
            cases.len()
        );
        for case in cases {
            xml.push_str(&format!("    <testcase classname=\"replay.check\" name=\"{}\" time=\"{:.3}\"", escape(&case.name), case.seconds));
            match &case.failure {
                None => xml.push_str("/>\n"),
                Some((kind, message)) => xml.push_str(&format!(
                    ">\n      <failure type=\"{}\" message=\"{}\">{}</failure>\n    </testcase>\n",
                    escape(kind),
                    escape(message),
                    escape(message)
                )),
            }
        }
        xml.push_str("  </testsuite>\n</testsuites>\n");
        xml
    }
}

/// What this build would record differently from `recording` (integrator,
/// model constants, version): the usual reason for a mismatch after an
/// upgrade, said beside it so nobody hunts for a bug that is a re-record.
fn build_differences(recording: &freeplay::record::replay::Recording) -> Vec<String> {
    let Ok(fleet) = freeplay::surface::Fleet::new(recording.config.fleet.clone()) else { return Vec::new() };
    let Ok(now) = recording.config.run_metadata(&fleet) else { return Vec::new() };
    let mut notes: Vec<String> = ["integrator", "model", "software_version"]
        .iter()
        .filter_map(|key| {
            let (then, here) = (recording.metadata.get(*key)?, now.get(*key)?);
            (then != here).then(|| format!("recorded with {key} `{then}`; this build has `{here}`"))
        })
        .collect();
    if !notes.is_empty() {
        notes.push("a recording replays bit for bit on the build that made it; re-record after such a change (launch-scripts/make-recordings.sh for the committed ones)".into());
    }
    notes
}
