//! Integrity of a recording file: its CRCs, checked before anything is
//! replayed, so that a corrupted file and a changed model never look alike.
//!
//! An MCAP file carries three kinds of CRC: one per chunk (of its
//! uncompressed records), one of the data section (every byte from the
//! magic to the Data End record) and one of the summary section (through
//! the footer). The data-section CRC covers every byte a replay reads, the
//! freeplay metadata (the recorded configuration) included, so a complete
//! file is checked against it first: one pass of CRC-32 over the mapped
//! file, cheap beside the replay. Only when it fails are the chunks
//! decompressed one by one to name the culprit. Chunk CRCs are checked again
//! as the messages are read (`reader`), which is all a file cut short by a
//! crash has.
//!
//! Pure: bytes in, a verdict out.

use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::McapError;

/// A corruption: what record, where, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Corruption {
    /// The MCAP record's kind ("chunk", "data end", "footer", …).
    pub record: &'static str,
    /// Byte offset of the record's start in the file.
    pub offset: u64,
    pub reason: String,
}

impl std::fmt::Display for Corruption {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} at byte {}: {}", self.record, self.offset, self.reason)
    }
}

/// The name of an MCAP opcode (specification, "Records").
pub fn record_name(opcode: u8) -> &'static str {
    match opcode {
        0x01 => "header",
        0x02 => "footer",
        0x03 => "schema",
        0x04 => "channel",
        0x05 => "message",
        0x06 => "chunk",
        0x07 => "message index",
        0x08 => "chunk index",
        0x09 => "attachment",
        0x0A => "attachment index",
        0x0B => "statistics",
        0x0C => "metadata",
        0x0D => "metadata index",
        0x0E => "summary offset",
        0x0F => "data end",
        0x80..=0xFF => "private record",
        _ => "record of unknown opcode",
    }
}

const MAGIC_LEN: usize = 8;
/// Footer: opcode, length, summary start, summary offset start, summary CRC.
const FOOTER_LEN: usize = 1 + 8 + 8 + 8 + 4;

fn u64_at(bytes: &[u8], at: usize) -> Option<u64> {
    bytes.get(at..at + 8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
}
fn u32_at(bytes: &[u8], at: usize) -> Option<u32> {
    bytes.get(at..at + 4).map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")))
}

/// The top-level records from the start magic on: (opcode, start, end).
/// Stops at the first record whose length runs past the end (returned as
/// the error, with its start and opcode).
fn records(bytes: &[u8], mut visit: impl FnMut(u8, usize, usize) -> bool) -> Result<(), (u8, usize)> {
    let mut at = MAGIC_LEN;
    while at + 9 <= bytes.len() {
        let opcode = bytes[at];
        let length = u64_at(bytes, at + 1).expect("checked above");
        let end = (at as u64 + 9).checked_add(length).filter(|&e| e <= bytes.len() as u64).ok_or((opcode, at))? as usize;
        if !visit(opcode, at, end) {
            return Ok(());
        }
        at = end;
    }
    Ok(())
}

/// Byte ranges of the top-level chunk records (from their opcode on), as
/// far as the framing can be read.
pub fn chunks(bytes: &[u8]) -> Vec<std::ops::Range<usize>> {
    let mut found = Vec::new();
    let _ = records(bytes, |opcode, start, end| {
        if opcode == 0x06 {
            found.push(start..end);
        }
        true
    });
    found
}

/// Whether the record starting at `start` runs past the end of the file:
/// the chunk a crash left half written (its length still the writer's
/// placeholder, or its bytes cut short).
pub fn runs_past_end(bytes: &[u8], start: usize) -> bool {
    u64_at(bytes, start + 1).map_or(true, |length| (start as u64 + 9).saturating_add(length) > bytes.len() as u64)
}

/// The top-level record that holds byte `position` (or the last one whose
/// framing could be read, if the framing breaks before it).
pub fn record_at(bytes: &[u8], position: usize) -> (&'static str, u64) {
    let mut found = ("file", 0u64);
    let walked = records(bytes, |opcode, start, end| {
        found = (record_name(opcode), start as u64);
        position >= end
    });
    if let Err((opcode, start)) = walked {
        if start <= position {
            found = (record_name(opcode), start as u64);
        }
    }
    found
}

/// Checks a complete file (ending in its footer and magic): the
/// data-section CRC, then the summary CRC. When the data section fails,
/// the chunk that fails its own CRC is named; if none does, the damage is
/// outside the chunks (a header, metadata or index record).
pub fn verify_complete(bytes: &[u8]) -> Result<(), Corruption> {
    if bytes.len() < 2 * MAGIC_LEN + FOOTER_LEN {
        return Err(Corruption { record: "file", offset: 0, reason: format!("{} bytes is too short for an MCAP file with a footer", bytes.len()) });
    }
    let footer_at = bytes.len() - MAGIC_LEN - FOOTER_LEN;
    if bytes[footer_at] != 0x02 || u64_at(bytes, footer_at + 1) != Some((FOOTER_LEN - 9) as u64) {
        return Err(Corruption { record: "footer", offset: footer_at as u64, reason: "no footer record before the end magic".into() });
    }
    let summary_start = u64_at(bytes, footer_at + 9).expect("in the footer") as usize;
    let summary_crc = u32_at(bytes, footer_at + 25).expect("in the footer");

    // The Data End record: the last top-level record before the summary
    // (or before the footer when there is none).
    let data_end_limit = if summary_start == 0 { footer_at } else { summary_start };
    if data_end_limit > footer_at {
        return Err(Corruption { record: "footer", offset: footer_at as u64, reason: format!("summary start {summary_start} lies past the footer") });
    }
    let mut data_end = None;
    let framing = records(&bytes[..data_end_limit], |opcode, start, _| {
        if opcode == 0x0F {
            data_end = Some(start);
        }
        true
    });
    if let Err((opcode, start)) = framing {
        return Err(Corruption { record: record_name(opcode), offset: start as u64, reason: "its length runs past the data section (a damaged record header)".into() });
    }
    let data_end = data_end.ok_or(Corruption { record: "file", offset: data_end_limit as u64, reason: "no data end record before the summary".into() })?;
    let saved = u32_at(bytes, data_end + 9).ok_or(Corruption { record: "data end", offset: data_end as u64, reason: "record too short".into() })?;
    if saved != 0 {
        let calculated = crc32fast::hash(&bytes[..data_end]);
        if calculated != saved {
            return Err(verify_chunks(bytes).err().unwrap_or(Corruption {
                record: "data end",
                offset: data_end as u64,
                reason: format!(
                    "data-section CRC mismatch (saved {saved:08x}, calculated {calculated:08x}); every chunk's own CRC holds, so the damage is in a record outside the chunks"
                ),
            }));
        }
    }
    if summary_crc != 0 {
        let from = if summary_start == 0 { footer_at } else { summary_start };
        let calculated = crc32fast::hash(&bytes[from..footer_at + 25]);
        if calculated != summary_crc {
            return Err(Corruption {
                record: "footer",
                offset: footer_at as u64,
                reason: format!("summary-section CRC mismatch (saved {summary_crc:08x}, calculated {calculated:08x}): the index or statistics are damaged"),
            });
        }
    }
    Ok(())
}

/// Reads every record of the file, decompressing the chunks and checking
/// each one's CRC before its records are used; the first failure is named
/// by the record it lies in. A file that simply ends (a crash) is not
/// corrupt here: the caller knows whether it should have ended.
pub fn verify_chunks(bytes: &[u8]) -> Result<(), Corruption> {
    let mut reader = Sans::new(bytes);
    while let Some(event) = reader.next() {
        if let Err(e) = event {
            if matches!(e, McapError::UnexpectedEof) {
                return Ok(());
            }
            return Err(reader.corruption(e));
        }
    }
    Ok(())
}

/// The sans-I/O linear reader over a mapped file, with every CRC check on,
/// that knows how far into the file it has read (to name a failing record).
pub struct Sans<'a> {
    bytes: &'a [u8],
    fed: usize,
    reader: LinearReader,
}

impl<'a> Sans<'a> {
    pub fn new(bytes: &'a [u8]) -> Self {
        // No record can be longer than the file, nor a chunk's records
        // decompress to more than 64 times it (1 GiB at most): a damaged
        // length field is an error, not an allocation of terabytes.
        let limit = (bytes.len().saturating_mul(64)).clamp(1 << 26, 1 << 30);
        let options = LinearReaderOptions::default()
            .with_record_length_limit(limit)
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true);
        Self { bytes, fed: 0, reader: LinearReader::new_with_options(options) }
    }

    /// The next record, or the reader's error.
    #[allow(clippy::should_implement_trait)] // borrows from self: not an Iterator
    pub fn next(&mut self) -> Option<Result<mcap::records::Record<'static>, McapError>> {
        while let Some(event) = self.reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let len = need.min(self.bytes.len() - self.fed);
                    self.reader.insert(len).copy_from_slice(&self.bytes[self.fed..self.fed + len]);
                    self.reader.notify_read(len);
                    self.fed += len;
                }
                Ok(LinearReadEvent::Record { data, opcode }) => return Some(mcap::parse_record(opcode, data).map(|r| r.into_owned())),
                Err(e) => return Some(Err(e)),
            }
        }
        None
    }

    /// Whether the reader stopped in the file's last record, one that runs
    /// past the end (what a crash leaves), rather than in the middle.
    pub fn stopped_in_cut_record(&self) -> bool {
        let (_, start) = record_at(self.bytes, self.fed.saturating_sub(1));
        runs_past_end(self.bytes, start as usize)
    }

    /// The corruption `error` says, at the record the reader was in.
    pub fn corruption(&self, error: McapError) -> Corruption {
        let (record, offset) = record_at(self.bytes, self.fed.saturating_sub(1));
        let reason = match &error {
            McapError::BadChunkCrc { saved, calculated } => format!("CRC mismatch (saved {saved:08x}, calculated {calculated:08x})"),
            McapError::BadDataCrc { saved, calculated } => format!("data-section CRC mismatch (saved {saved:08x}, calculated {calculated:08x})"),
            McapError::BadSummaryCrc { saved, calculated } => format!("summary-section CRC mismatch (saved {saved:08x}, calculated {calculated:08x})"),
            other => format!("damaged ({other})"),
        };
        Corruption { record, offset, reason }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_file() -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::WriteOptions::new().profile("ros2").chunk_size(Some(256)).create(&mut out).unwrap();
            let channel = w.add_channel(0, "/t", "cdr", &Default::default()).unwrap();
            for i in 0..200u64 {
                let data = i.to_le_bytes().repeat(4);
                w.write_to_known_channel(&mcap::records::MessageHeader { channel_id: channel, sequence: i as u32, log_time: i, publish_time: i }, &data).unwrap();
            }
            w.finish().unwrap();
        }
        out.into_inner()
    }

    #[test]
    fn a_whole_file_verifies_and_every_flipped_bit_is_found() {
        let bytes = small_file();
        verify_complete(&bytes).unwrap();
        let mut chunks = Vec::new();
        records(&bytes, |opcode, start, end| {
            if opcode == 0x06 {
                chunks.push((start, end));
            }
            true
        })
        .unwrap();
        assert!(chunks.len() > 3, "{} chunks", chunks.len());
        // Every bit of the data section, magic aside, sampled: each flip is
        // found, and a flip inside a chunk names that chunk.
        let data_len = bytes.len() - 8;
        for at in (8..data_len).step_by(7) {
            for bit in [0, 3, 7] {
                let mut bad = bytes.clone();
                bad[at] ^= 1 << bit;
                let found = verify_complete(&bad).expect_err(&format!("flip at byte {at} bit {bit} went unseen"));
                if let Some(&(start, _)) = chunks.iter().find(|(s, e)| *s + 9 <= at && at < *e) {
                    // The chunk's header fields outside its CRC (times,
                    // sizes) are caught by the data-section CRC instead.
                    assert!(found.offset == start as u64 || found.record == "data end", "flip at {at}: {found}");
                }
            }
        }
    }

    #[test]
    fn the_chunk_is_named_by_its_offset() {
        let bytes = small_file();
        let mut chunk = None;
        records(&bytes, |opcode, start, end| {
            if opcode == 0x06 && chunk.is_none() {
                chunk = Some((start, end));
            }
            true
        })
        .unwrap();
        let (start, end) = chunk.unwrap();
        let mut bad = bytes.clone();
        bad[end - 3] ^= 0x10; // inside the chunk's records
        let found = verify_complete(&bad).unwrap_err();
        assert_eq!((found.record, found.offset), ("chunk", start as u64), "{found}");
        assert!(found.to_string().starts_with(&format!("chunk at byte {start}: ")), "{found}");
    }
}
