//! The MCAP container walked record by record with the `mcap` crate's sans-I/O reader, within
//! bounds: every chunk's announced decompressed size is checked against [`MAX_CHUNK_BYTES`]
//! before anything is decompressed (an uncompressed chunk's records against its length), every record's length against the larger of the file's
//! length and the largest chunk's (a record can be longer than neither), and chunk CRCs are
//! checked. Schemas and channels are linked as they come; a message on a channel not yet
//! defined is corrupt.

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::path::Path;

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::{Error, Result};

/// The largest chunk, decompressed, a recording may hold (512 MiB: a chunk holds one message at
/// least, and the largest image [`crate::io::Limits`] allows takes 256 MiB in `rgba8`).
pub const MAX_CHUNK_BYTES: u64 = 512 << 20;

/// A channel as its messages need it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChannelInfo {
    pub topic: String,
    pub schema: String,
    pub encoding: String,
}

/// One message: its channel's id, log time, payload.
pub struct RawMessage<'a> {
    pub channel_id: u16,
    pub log_time: u64,
    pub data: &'a [u8],
}

/// The container's error as the library's: a file cut short is [`Error::Truncated`].
pub fn mcap_error(path: &Path, len: usize, e: mcap::McapError) -> Error {
    match e {
        mcap::McapError::UnexpectedEof | mcap::McapError::UnexpectedEoc => Error::Truncated {
            path: path.to_path_buf(),
            offset: len as u64,
            what: "the MCAP file ends inside a record (cut short?)".into(),
        },
        e => Error::Corrupt { path: path.to_path_buf(), offset: 0, what: format!("MCAP: {e}") },
    }
}

/// Whether `data` (an uncompressed chunk's records) is a run of whole records, each `opcode`,
/// `u64` length and that many bytes: the `mcap` crate's reader trusts an uncompressed chunk's
/// record lengths (one past the chunk's end underflows its count of the bytes left; found by
/// fuzzing), so they are checked here first.
fn records_fit(data: &[u8]) -> bool {
    let mut rest = data;
    while !rest.is_empty() {
        let Some(len) = rest.get(1..9).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
        else {
            return false;
        };
        if len > (rest.len() - 9) as u64 {
            return false;
        }
        rest = &rest[9 + len as usize..];
    }
    true
}

/// Feeds `bytes` to a sans-I/O reader with `options`, calling `f` on each record's opcode and
/// body, until `f` breaks.
fn walk(
    path: &Path,
    bytes: &[u8],
    options: LinearReaderOptions,
    mut f: impl FnMut(u8, &[u8]) -> Result<ControlFlow<()>>,
) -> Result<()> {
    let err = |e| mcap_error(path, bytes.len(), e);
    let mut reader = LinearReader::new_with_options(options);
    let mut rest = bytes;
    while let Some(event) = reader.next_event() {
        match event.map_err(err)? {
            LinearReadEvent::ReadRequest(need) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            LinearReadEvent::Record { opcode, data } => {
                if f(opcode, data)?.is_break() {
                    return Ok(());
                }
            }
        }
    }
    Ok(())
}

// The records the walks parse; every other one (attachments, indexes, metadata...) is skipped
// unparsed: `mcap::parse_record` panics on an attachment record shorter than its header says
// (found by fuzzing), and vp2p needs none of them.
const SCHEMA: u8 = 0x03;
const CHANNEL: u8 = 0x04;
const MESSAGE: u8 = 0x05;
const CHUNK: u8 = 0x06;

/// The largest chunk's decompressed size, each checked against [`MAX_CHUNK_BYTES`] (and an
/// uncompressed chunk's records against its length), walking the top-level records only.
fn largest_chunk(path: &Path, bytes: &[u8]) -> Result<u64> {
    let err = |e| mcap_error(path, bytes.len(), e);
    let mut largest = 0;
    let options =
        LinearReaderOptions::default().with_record_length_limit(bytes.len()).with_emit_chunks(true);
    walk(path, bytes, options, |opcode, body| {
        if opcode != CHUNK {
            return Ok(ControlFlow::Continue(()));
        }
        let Record::Chunk { header, data } = mcap::parse_record(opcode, body).map_err(err)? else {
            unreachable!("a chunk's opcode parses as a chunk or fails");
        };
        let n = header.uncompressed_size;
        let plain_mismatch =
            header.compression.is_empty() && (n != data.len() as u64 || !records_fit(&data));
        if n > MAX_CHUNK_BYTES || plain_mismatch {
            return Err(Error::Corrupt {
                path: path.to_path_buf(),
                offset: 0,
                what: format!(
                    "an MCAP chunk announces {n} bytes decompressed ({} stored, compression '{}'): more than the {MAX_CHUNK_BYTES} a chunk may hold, or not its size",
                    data.len(),
                    header.compression
                ),
            });
        }
        largest = largest.max(n);
        Ok(ControlFlow::Continue(()))
    })?;
    Ok(largest)
}

/// Calls `f` on every message in file order, with its channel, until `f` breaks.
pub fn for_each_message(
    path: &Path,
    bytes: &[u8],
    mut f: impl FnMut(&ChannelInfo, RawMessage) -> Result<ControlFlow<()>>,
) -> Result<()> {
    let limit = largest_chunk(path, bytes)?.max(bytes.len() as u64) as usize;
    let err = |e| mcap_error(path, bytes.len(), e);
    let corrupt = |what: String| Error::Corrupt { path: path.to_path_buf(), offset: 0, what };
    let options = LinearReaderOptions::default()
        .with_record_length_limit(limit)
        .with_validate_chunk_crcs(true);
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, ChannelInfo> = HashMap::new();
    walk(path, bytes, options, |opcode, body| {
        if !matches!(opcode, SCHEMA | CHANNEL | MESSAGE) {
            return Ok(ControlFlow::Continue(()));
        }
        match mcap::parse_record(opcode, body).map_err(err)? {
            Record::Schema { header, .. } => {
                if header.id == 0 {
                    return Err(corrupt("MCAP: a schema with id 0".into()));
                }
                schemas.insert(header.id, header.name);
            }
            Record::Channel(c) => {
                let schema = match c.schema_id {
                    0 => String::new(),
                    id => schemas.get(&id).cloned().ok_or_else(|| {
                        corrupt(format!(
                            "MCAP: channel '{}' names schema {id}, not defined before it",
                            c.topic
                        ))
                    })?,
                };
                channels.insert(
                    c.id,
                    ChannelInfo { topic: c.topic, schema, encoding: c.message_encoding },
                );
            }
            Record::Message { header, data } => {
                let Some(c) = channels.get(&header.channel_id) else {
                    return Err(corrupt(format!(
                        "MCAP: a message on channel {}, not defined before it",
                        header.channel_id
                    )));
                };
                let m = RawMessage {
                    channel_id: header.channel_id,
                    log_time: header.log_time,
                    data: &data,
                };
                return f(c, m);
            }
            _ => {}
        }
        Ok(ControlFlow::Continue(()))
    })
}
