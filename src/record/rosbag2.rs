//! rosbag2's own metadata, so that `ros2 bag info` / `play` and rosbag2
//! readers (Humble and later) take a recording as one of theirs:
//! - in every MCAP part, a `rosbag2` metadata record whose
//!   `serialized_metadata` is that file's bag metadata, as rosbag2's MCAP
//!   storage plugin writes it when it closes a file;
//! - with `[record] bag_directory = true`, a bag directory: the parts as
//!   `<bag>_<n>.mcap` beside a `metadata.yaml`, rewritten after each
//!   complete part, so that a crash leaves a bag of every part it finished.
//!
//! Version 5 of the layout (`rosbag2_storage/yaml.hpp`): the newest that
//! Humble reads, and every later release reads it too. The QoS profiles
//! are rosbag2's YAML with enums as integers ([`crate::topics::Qos::yaml`]),
//! which Humble's parser needs.
//!
//! The YAML is written as JSON (`serde_json`): YAML 1.2 is a superset of
//! JSON, so yaml-cpp (rosbag2) and ruamel/PyYAML (rosbags) read it as is,
//! and no YAML emitter has to get the quoting of a multi-line QoS string
//! right. Pure: strings in, strings out; the recorder writes them.

use serde::Serialize;

use crate::topics::TopicSpec;

/// The rosbag2 layout version written (Humble's).
pub const VERSION: u32 = 5;
/// The MCAP metadata record rosbag2's storage plugin reads.
pub const RECORD_NAME: &str = "rosbag2";
/// Its one key.
pub const RECORD_KEY: &str = "serialized_metadata";
/// The bag directory's metadata file.
pub const METADATA_FILE: &str = "metadata.yaml";

/// What one MCAP file holds, in rosbag2's terms (log times, ns since the epoch).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FileStats {
    /// The file's name (relative to the bag directory).
    pub name: String,
    /// Messages per topic, in the order of the topic table.
    pub counts: Vec<u64>,
    pub first_log_ns: Option<u64>,
    pub last_log_ns: Option<u64>,
}

impl FileStats {
    pub fn new(name: String, topics: usize) -> Self {
        Self { name, counts: vec![0; topics], first_log_ns: None, last_log_ns: None }
    }

    /// Counts one message of topic `index` logged at `log_ns`.
    pub fn count(&mut self, index: usize, log_ns: u64) {
        self.counts[index] += 1;
        self.first_log_ns = Some(self.first_log_ns.map_or(log_ns, |t| t.min(log_ns)));
        self.last_log_ns = Some(self.last_log_ns.map_or(log_ns, |t| t.max(log_ns)));
    }

    fn messages(&self) -> u64 {
        self.counts.iter().sum()
    }
}

#[derive(Serialize)]
struct Nanoseconds {
    nanoseconds: u64,
}

#[derive(Serialize)]
struct SinceEpoch {
    nanoseconds_since_epoch: u64,
}

#[derive(Serialize)]
struct TopicMetadata<'a> {
    name: &'a str,
    #[serde(rename = "type")]
    type_name: &'a str,
    serialization_format: &'static str,
    offered_qos_profiles: String,
}

#[derive(Serialize)]
struct TopicInformation<'a> {
    topic_metadata: TopicMetadata<'a>,
    message_count: u64,
}

#[derive(Serialize)]
struct FileInformation<'a> {
    path: &'a str,
    starting_time: SinceEpoch,
    duration: Nanoseconds,
    message_count: u64,
}

#[derive(Serialize)]
struct BagMetadata<'a> {
    version: u32,
    storage_identifier: &'static str,
    duration: Nanoseconds,
    starting_time: SinceEpoch,
    message_count: u64,
    topics_with_message_count: Vec<TopicInformation<'a>>,
    compression_format: &'static str,
    compression_mode: &'static str,
    relative_file_paths: Vec<&'a str>,
    files: Vec<FileInformation<'a>>,
}

#[derive(Serialize)]
struct MetadataFile<'a> {
    rosbag2_bagfile_information: BagMetadata<'a>,
}

fn span(first: Option<u64>, last: Option<u64>) -> (u64, u64) {
    match (first, last) {
        (Some(a), Some(b)) => (a, b - a),
        _ => (0, 0),
    }
}

fn bag<'a>(topics: &'a [TopicSpec], files: &'a [FileStats]) -> BagMetadata<'a> {
    let first = files.iter().filter_map(|f| f.first_log_ns).min();
    let last = files.iter().filter_map(|f| f.last_log_ns).max();
    let (start, duration) = span(first, last);
    BagMetadata {
        version: VERSION,
        storage_identifier: "mcap",
        duration: Nanoseconds { nanoseconds: duration },
        starting_time: SinceEpoch { nanoseconds_since_epoch: start },
        message_count: files.iter().map(FileStats::messages).sum(),
        topics_with_message_count: topics
            .iter()
            .enumerate()
            .map(|(i, t)| TopicInformation {
                topic_metadata: TopicMetadata { name: &t.topic, type_name: t.type_name, serialization_format: "cdr", offered_qos_profiles: t.qos.yaml() },
                message_count: files.iter().map(|f| f.counts.get(i).copied().unwrap_or(0)).sum(),
            })
            .collect(),
        // The chunks are zstd inside MCAP; to rosbag2 the files are uncompressed.
        compression_format: "",
        compression_mode: "",
        relative_file_paths: files.iter().map(|f| f.name.as_str()).collect(),
        files: files
            .iter()
            .map(|f| {
                let (start, duration) = span(f.first_log_ns, f.last_log_ns);
                FileInformation { path: &f.name, starting_time: SinceEpoch { nanoseconds_since_epoch: start }, duration: Nanoseconds { nanoseconds: duration }, message_count: f.messages() }
            })
            .collect(),
    }
}

/// The `serialized_metadata` of one file's `rosbag2` record.
pub fn serialized_metadata(topics: &[TopicSpec], file: &FileStats) -> String {
    serde_json::to_string_pretty(&bag(topics, std::slice::from_ref(file))).expect("plain data serialises")
}

/// A bag directory's `metadata.yaml` over `files`, in order.
pub fn metadata_yaml(topics: &[TopicSpec], files: &[FileStats]) -> String {
    let mut text = serde_json::to_string_pretty(&MetadataFile { rosbag2_bagfile_information: bag(topics, files) }).expect("plain data serialises");
    text.push('\n');
    text
}

/// The parts of a bag directory (its `*.mcap`), in part order: rosbag2
/// names them `<bag>_<n>.mcap`, and `_10` sorts after `_9`, not `_1`.
pub fn bag_parts(dir: &std::path::Path) -> std::io::Result<Vec<std::path::PathBuf>> {
    let mut parts: Vec<std::path::PathBuf> = std::fs::read_dir(dir)?.flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|e| e == "mcap")).collect();
    let index = |p: &std::path::Path| -> (u64, String) {
        let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let n = stem.rsplit_once('_').and_then(|(_, n)| n.parse().ok()).unwrap_or(u64::MAX);
        (n, stem)
    };
    parts.sort_by_key(|p| index(p));
    Ok(parts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topics::TopicTable;

    #[test]
    fn the_metadata_counts_every_topic_and_file_and_reads_as_json() {
        let table = TopicTable::new(&["stabilator".to_string()], "/air_data/airspeed");
        let topics = table.specs();
        let mut a = FileStats::new("run_0.mcap".into(), topics.len());
        a.count(0, 1_000);
        a.count(3, 3_000);
        let mut b = FileStats::new("run_1.mcap".into(), topics.len());
        b.count(3, 5_000);
        let text = metadata_yaml(topics, &[a.clone(), b]);
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let m = &v["rosbag2_bagfile_information"];
        assert_eq!(m["version"], 5);
        assert_eq!(m["storage_identifier"], "mcap");
        assert_eq!(m["message_count"], 3);
        assert_eq!(m["starting_time"]["nanoseconds_since_epoch"], 1_000);
        assert_eq!(m["duration"]["nanoseconds"], 4_000);
        assert_eq!(m["relative_file_paths"], serde_json::json!(["run_0.mcap", "run_1.mcap"]));
        assert_eq!(m["files"][1]["message_count"], 1);
        let t = &m["topics_with_message_count"];
        assert_eq!(t.as_array().unwrap().len(), topics.len());
        assert_eq!(t[3]["message_count"], 2);
        assert_eq!(t[3]["topic_metadata"]["name"], topics[3].topic.as_str());
        assert!(t[0]["topic_metadata"]["offered_qos_profiles"].as_str().unwrap().contains("reliability: 2"), "enums as integers");
        let one: serde_json::Value = serde_json::from_str(&serialized_metadata(topics, &a)).unwrap();
        assert_eq!(one["relative_file_paths"], serde_json::json!(["run_0.mcap"]));
        assert_eq!(one["message_count"], 2);
    }

    #[test]
    fn bag_parts_come_in_part_order() {
        let dir = std::env::temp_dir().join(format!("freeplay-bag-parts-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for n in [10, 2, 0, 1] {
            std::fs::write(dir.join(format!("run_{n}.mcap")), b"").unwrap();
        }
        std::fs::write(dir.join(METADATA_FILE), b"{}").unwrap();
        let names: Vec<String> = bag_parts(&dir).unwrap().iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
        assert_eq!(names, ["run_0.mcap", "run_1.mcap", "run_2.mcap", "run_10.mcap"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
