//! Fuzzed decoders of outside bytes (issue 18, part 4): the CDR decode of
//! every message type, the foreign-log reader and field reader, the replay
//! reader and checker on mutated recordings, the configuration parser, and,
//! through the binary, `replay --check` and `analyze` on mutated files. No
//! input may panic; the binary exits 0, 1 or 2 only (101 is a panic).
//!
//! A smoke in CI (the default case counts); the benchmark script runs
//! ≥ 10,000 mutated recordings with `FREEPLAY_FUZZ_CASES=10000` (and
//! `FREEPLAY_FUZZ_BIN_CASES` runs of the binary) and prints the counts
//! (`-- --nocapture`). Found so far: `analyze` spinning forever in
//! nalgebra's SVD on a damaged CSV, and the foreign-log reader allocating
//! what a damaged MCAP length said.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicU64, Ordering};

use freeplay::msgs::{AeroelasticState, Airspeed, DiagnosticArray, FlutterStatus, Float64, Imu, InputEvent, SurfaceCommand};
use freeplay::record::foreign::{read_log, to_value, FieldReader, LogMessage};
use freeplay::record::replay::{check, Recording};
use proptest::prelude::*;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Cases per property: `FREEPLAY_FUZZ_CASES`, else `default`.
fn cases(default: u32) -> u32 {
    cases_from("FREEPLAY_FUZZ_CASES", default)
}

fn cases_from(variable: &str, default: u32) -> u32 {
    std::env::var(variable).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// Runs the binary, at most 120 s (a hang is a failure too).
fn run_bounded(args: &[&str]) -> std::process::Output {
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_freeplay")).args(args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let started = std::time::Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if started.elapsed() > std::time::Duration::from_secs(120) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{args:?} did not finish within 120 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("freeplay-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// The smallest committed recording, read once.
fn recording_bytes() -> &'static [u8] {
    static BYTES: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    BYTES.get_or_init(|| std::fs::read(root().join("recordings/cubic-v1.0.mcap")).unwrap())
}

/// A mutation of a file: bit flips, overwritten runs, a cut, a splice.
#[derive(Debug, Clone)]
enum Mutation {
    Flip { at: usize, bit: u8 },
    Overwrite { at: usize, bytes: Vec<u8> },
    Cut { at: usize },
    Duplicate { from: usize, len: usize, to: usize },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        4 => (any::<usize>(), 0u8..8).prop_map(|(at, bit)| Mutation::Flip { at, bit }),
        2 => (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..16)).prop_map(|(at, bytes)| Mutation::Overwrite { at, bytes }),
        1 => any::<usize>().prop_map(|at| Mutation::Cut { at }),
        1 => (any::<usize>(), 1usize..4096, any::<usize>()).prop_map(|(from, len, to)| Mutation::Duplicate { from, len, to }),
    ]
}

fn mutate(bytes: &[u8], mutations: &[Mutation]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    for m in mutations {
        if out.is_empty() {
            break;
        }
        let n = out.len();
        match m {
            Mutation::Flip { at, bit } => out[at % n] ^= 1 << bit,
            Mutation::Overwrite { at, bytes } => {
                for (i, b) in bytes.iter().enumerate() {
                    let k = (at % n + i) % n;
                    out[k] = *b;
                }
            }
            Mutation::Cut { at } => out.truncate(at % n),
            Mutation::Duplicate { from, len, to } => {
                let from = from % n;
                let piece: Vec<u8> = out[from..(from + len).min(n)].to_vec();
                let to = to % n;
                out.splice(to..to, piece);
            }
        }
    }
    out
}

/// Opens and checks a recording the way `replay --check` does; returns
/// 0 identical, 1 different, 2 refused.
fn replay_outcome(path: &Path) -> usize {
    match Recording::open(&[path.to_path_buf()]).and_then(|r| check(&r)) {
        Ok(report) if report.identical => 0,
        Ok(_) => 1,
        Err(_) => 2,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(256), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn cdr_decoders_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512), header in 0u8..4) {
        let mut data = bytes;
        // Mostly with a valid encapsulation header, so the decoders proper run.
        if header > 0 && data.len() >= 4 {
            data[..4].copy_from_slice(&[0, if header == 1 { 0 } else { 1 }, 0, 0]);
        }
        let _ = freeplay::record::decode::<Airspeed>(&data);
        let _ = freeplay::record::decode::<SurfaceCommand>(&data);
        let _ = freeplay::record::decode::<AeroelasticState>(&data);
        let _ = freeplay::record::decode::<FlutterStatus>(&data);
        let _ = freeplay::record::decode::<InputEvent>(&data);
        let _ = freeplay::record::decode::<Float64>(&data);
        let _ = freeplay::record::decode::<Imu>(&data);
        let _ = freeplay::record::decode::<DiagnosticArray>(&data);
        for schema in freeplay::record::foreign::SUPPORTED {
            let _ = to_value(schema, &data);
            let field = freeplay::record::foreign::default_field(schema).unwrap_or("header.stamp.sec");
            if let Ok(reader) = FieldReader::new("/t", schema, field) {
                let _ = reader.read(&LogMessage { topic: "/t".into(), schema: schema.to_string(), log_time_ns: 1, data: data.clone() });
            }
        }
    }

    #[test]
    fn the_configuration_parser_never_panics(text in "\\PC{0,400}", keep in 0usize..2000, junk in "[\\[\\]=\"a-z_0-9. \\n-]{0,40}") {
        let _ = freeplay::config::Config::from_toml(&text);
        // A real configuration with a tail cut and junk spliced in.
        let real = include_str!("../launch-scripts/freeplay.toml");
        let cut = real.char_indices().map(|(i, _)| i).take_while(|&i| i <= keep.min(real.len())).last().unwrap_or(0);
        let _ = freeplay::config::Config::from_toml(&format!("{}{}{}", &real[..cut], junk, &real[cut..]));
    }
}

#[test]
fn replay_of_a_mutated_recording_never_panics() {
    // The runner by hand (not the proptest! macro) so that the outcomes
    // can be counted and printed at the end.
    let config = ProptestConfig { cases: cases(48), failure_persistence: None, ..ProptestConfig::default() };
    let mut runner = proptest::test_runner::TestRunner::new(config);
    let outcomes: [AtomicU64; 3] = Default::default();
    let count = AtomicU64::new(0);
    runner
        .run(&proptest::collection::vec(mutation(), 1..4), |mutations| {
            let bytes = mutate(recording_bytes(), &mutations);
            let path = temp(&format!("replay-{}.mcap", count.fetch_add(1, Ordering::Relaxed)));
            std::fs::write(&path, &bytes).unwrap();
            let outcome = replay_outcome(&path);
            outcomes[outcome].fetch_add(1, Ordering::Relaxed);
            // The foreign-log reader (analyze, resim) on the same bytes.
            let _ = read_log(&path);
            std::fs::remove_file(&path).unwrap();
            // Every mutation that changes bytes the check reads is caught
            // as corruption: only a cut (a crash) may still replay identical.
            if outcome == 0 {
                prop_assert!(bytes.len() < recording_bytes().len() || bytes == recording_bytes(), "a mutated file passed: {mutations:?}");
            }
            Ok(())
        })
        .unwrap();
    println!(
        "fuzz: replay of {} mutated recordings: {} identical (cut short before any damage), {} different, {} refused as corrupt or unreadable; none panicked",
        count.load(Ordering::Relaxed),
        outcomes[0].load(Ordering::Relaxed),
        outcomes[1].load(Ordering::Relaxed),
        outcomes[2].load(Ordering::Relaxed)
    );
}

/// The binary on mutated files: exit 0, 1 or 2, never a panic (101) or a
/// signal.
#[test]
fn the_binary_exits_0_1_or_2_on_mutated_inputs() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(18);
    let runs = cases_from("FREEPLAY_FUZZ_BIN_CASES", 12) as usize;
    let csv: String = {
        let mut s = String::from("time_s,airspeed_m_s,pitch_rad\n");
        for k in 0..6000 {
            let t = k as f64 * 1e-3;
            let u = if t < 3.0 { 50.0 } else { 60.0 };
            s += &format!("{t},{u},{}\n", 0.01 * (-(t % 3.0) * 2.0).exp() * (2.0 * std::f64::consts::PI * 5.0 * t).sin());
        }
        s
    };
    let mut codes = [0usize; 3];
    for i in 0..runs {
        let mutations: Vec<Mutation> = (0..rng.gen_range(1..4))
            .map(|_| match rng.gen_range(0..4) {
                0 | 1 => Mutation::Flip { at: rng.gen(), bit: rng.gen_range(0..8) },
                2 => Mutation::Overwrite { at: rng.gen(), bytes: (0..rng.gen_range(1..8)).map(|_| rng.gen()).collect() },
                _ => Mutation::Cut { at: rng.gen() },
            })
            .collect();
        let rec = temp(&format!("bin-{i}.mcap"));
        std::fs::write(&rec, mutate(recording_bytes(), &mutations)).unwrap();
        let text = temp(&format!("bin-{i}.csv"));
        std::fs::write(&text, mutate(csv.as_bytes(), &mutations)).unwrap();
        for args in [
            vec!["replay", "--check", rec.to_str().unwrap()],
            vec!["replay", "--summary", rec.to_str().unwrap()],
            vec!["analyze", rec.to_str().unwrap()],
            vec!["analyze", text.to_str().unwrap(), "--signal", "pitch_rad"],
        ] {
            let out = run_bounded(&args);
            let code = out.status.code();
            assert!(matches!(code, Some(0..=2)), "{args:?} after {mutations:?}: exit {code:?}\n{}", String::from_utf8_lossy(&out.stderr));
            codes[code.unwrap() as usize] += 1;
        }
        std::fs::remove_file(&rec).unwrap();
        std::fs::remove_file(&text).unwrap();
    }
    println!("fuzz: the binary on {runs} mutated recordings and CSVs: exit 0 ×{}, 1 ×{}, 2 ×{}", codes[0], codes[1], codes[2]);
}
