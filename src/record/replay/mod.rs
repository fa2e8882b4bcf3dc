//! Reading recordings back: [`reader`] (files, metadata, messages in
//! order), [`integrity`] (the CRCs, before anything is read), [`summary`] (`replay --summary`), [`check`] (`replay --check`,
//! sans-I/O, on the same step driver as the node) and [`fields`] (naming
//! the first differing field).

pub mod check;
pub mod fields;
pub mod integrity;
pub mod reader;
pub mod summary;

pub use check::{check, check_ignoring, check_messages, check_messages_ignoring, CheckReport, Checker, InvalidRecording, Mismatch};
pub use reader::{read_part, Messages, PartFile, Read, RecordedMessage, Recording, ReplayError};
pub use summary::{summarize, ChannelSummary, RecordingSummary};
