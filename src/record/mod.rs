//! MCAP recordings, rosbag2-compatible: the recorder (its own thread, fed
//! through a bounded queue that counts drops), offline synthesis of what the
//! node would record, and, in [`replay`], the reader that turns a recording
//! back into the same outputs.
//!
//! Layout of a file (docs/recording.md):
//! - profile `ros2`; one `ros2msg` schema per type, the `.msg` text followed by
//!   its dependencies ([`crate::msgs::schema_text`]); `cdr` channels whose
//!   metadata carries rosbag2's `offered_qos_profiles` YAML, in the order of
//!   [`crate::topics::TopicTable`];
//! - `log_time` = when the node received (inputs) or handed out (outputs) the
//!   message, `publish_time` = the message stamp;
//! - every input as received (accepted or not), every input as it took effect
//!   ([`crate::msgs::InputEvent`] on [`crate::topics::INPUT_EVENTS_TOPIC`],
//!   with its step), every state / flutter status / LCO flag / diagnostics
//!   message;
//! - a `freeplay` metadata record: the whole configuration (TOML), the model
//!   constants, the integrator, the software version, the run's start time
//!   and the part number. That is all replay needs.
//! - zstd chunks, closed at least every `flush_interval_s` (so SIGKILL loses
//!   at most that much); rotation to a new part by size or duration;
//!   `finish()` on stop, its error returned, never dropped.
//!
//! - a `rosbag2` metadata record per file, and with `[record]
//!   bag_directory` a rosbag2 bag directory with its metadata.yaml
//!   ([`rosbag2`]).
//!
//! Files: [`format`] (constants, CDR, errors), [`writer`] (the recorder),
//! [`rosbag2`] (rosbag2's metadata), [`synth`] (synthesis), [`replay`]
//! (reading, summary, check).

pub mod foreign;
pub mod format;
pub mod replay;
pub mod rosbag2;
pub mod synth;
pub mod writer;

pub use format::{decode, decode_input_event, encode, RecordError, FORMAT, METADATA_NAME, STOPPED_NAME};
pub use synth::{synthesize, synthesize_inputs, InputMessage, Refusals};
pub use writer::{Entry, Payload, RecordReport, Recorder, RunInfo};
