//! The record-level reading of a recording: every MCAP record with its byte offset, chunk
//! CRCs checked, and the first damage located (docs/design.md, "Recording and replay").
//!
//! The recorder writes uncompressed chunks (record.rs), so the scanner needs no decompressor:
//! it walks the top-level records, opens each chunk, checks its CRC (MCAP spec: the CRC-32 of
//! the uncompressed records, 0 = not computed) and the data and summary sections' CRCs, and
//! collects schemas, channels, metadata and
//! messages. It never stops silently: a file cut short (a killed coupler: an open chunk with
//! its placeholder length, or no footer), a flipped byte (a CRC that does not match), or a file
//! that is not MCAP at all ends the scan with [`Damage`], naming the offset and the cause, and
//! everything before it kept. Strict readers turn that into an error; `coupler recover`
//! writes what was kept into a valid file.

use mcap::records::{self, Record, op};
use std::collections::BTreeMap;

/// A message as stored: its channel, header fields and bytes (borrowed from the file).
#[derive(Debug, Clone)]
pub struct Message<'a> {
    pub channel_id: u16,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: &'a [u8],
}

/// The first thing wrong with a file, where it starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    /// Byte offset of the record (or of the file position) where the damage starts.
    pub offset: u64,
    pub cause: String,
}

/// Everything a scan read, up to the end or to the first damage.
#[derive(Debug, Default)]
pub struct Scan<'a> {
    /// Schema id → (name, encoding, data).
    pub schemas: BTreeMap<u16, (String, String, Vec<u8>)>,
    pub channels: BTreeMap<u16, records::Channel>,
    pub metadata: Vec<records::Metadata>,
    pub messages: Vec<Message<'a>>,
    /// Bytes in the file.
    pub len: u64,
    /// `None` when the file ends with its footer and magic, every chunk intact.
    pub damage: Option<Damage>,
}

impl Scan<'_> {
    /// The topic of a message's channel.
    pub fn topic(&self, m: &Message) -> &str {
        self.channels.get(&m.channel_id).map_or("?", |c| c.topic.as_str())
    }
}

/// Length of the opcode and length prefix of every record.
const PREFIX: usize = 9;

/// Scans `bytes` (a whole file).
pub fn scan(bytes: &[u8]) -> Scan<'_> {
    let mut s = Scan { len: bytes.len() as u64, ..Default::default() };
    let magic = mcap::MAGIC.len();
    if bytes.is_empty() {
        s.damage = Some(Damage { offset: 0, cause: "the file is empty".into() });
        return s;
    }
    if bytes.len() < magic || &bytes[..magic] != mcap::MAGIC {
        s.damage = Some(Damage { offset: 0, cause: "not an MCAP file (no MCAP magic at the start)".into() });
        return s;
    }
    s.damage = walk(bytes, magic, &mut s);
    s
}

/// Walks the top-level records from `pos`; returns the damage, or `None` at a valid end.
fn walk<'a>(bytes: &'a [u8], mut pos: usize, s: &mut Scan<'a>) -> Option<Damage> {
    let damage = |offset: usize, cause: String| Some(Damage { offset: offset as u64, cause });
    // where the summary section starts (after the data end record), once it is reached
    let mut summary_from = None;
    loop {
        let (opcode, body) = match record_at(bytes, pos) {
            Ok(Some(r)) => r,
            Ok(None) => return damage(pos, format!("the file ends after {pos} bytes without a footer (cut short)")),
            Err(cause) => return damage(pos, cause),
        };
        let body_at = pos + PREFIX;
        match opcode {
            op::FOOTER => {
                // MCAP spec: the CRC-32 of the summary section through the footer's
                // summary_offset_start field (0 = not computed)
                if body.len() != 20 {
                    return damage(pos, format!("a footer of {} bytes (20 expected)", body.len()));
                }
                let saved = u32::from_le_bytes(body[16..20].try_into().expect("4 bytes"));
                let from = summary_from.unwrap_or(pos);
                if let Some(d) = crc_mismatch("summary section", saved, &bytes[from..body_at + 16], from) {
                    return Some(d);
                }
                let end = body_at + body.len();
                let rest = &bytes[end..];
                return match rest == mcap::MAGIC {
                    true => None,
                    false if rest.len() < mcap::MAGIC.len() => damage(end, "the closing magic is cut short".into()),
                    false => damage(end, "no MCAP magic after the footer".into()),
                };
            }
            op::DATA_END => {
                // MCAP spec: the CRC-32 of every byte before this record (0 = not computed)
                let Ok(b4) = <[u8; 4]>::try_from(body) else {
                    return damage(pos, format!("a data end record of {} bytes (4 expected)", body.len()));
                };
                if let Some(d) = crc_mismatch("data section", u32::from_le_bytes(b4), &bytes[..pos], 0) {
                    return Some(d);
                }
                summary_from = Some(body_at + body.len());
            }
            // the summary repeats schemas and channels and indexes the data: nothing new
            _ if summary_from.is_some() => {}
            op::CHUNK => {
                if let Some(d) = chunk(pos, body, s) {
                    return Some(d);
                }
            }
            _ => {
                if let Err(cause) = take(opcode, body, s) {
                    return damage(pos, cause);
                }
            }
        }
        pos = body_at + body.len();
    }
}

/// The damage when `saved` (non-zero) is not the CRC-32 of `covered`, which starts at `from`.
fn crc_mismatch(what: &str, saved: u32, covered: &[u8], from: usize) -> Option<Damage> {
    let got = crc32fast::hash(covered);
    (saved != 0 && got != saved).then(|| Damage {
        offset: from as u64,
        cause: format!("{what} CRC mismatch (saved {saved:#010x}, computed {got:#010x})"),
    })
}

/// The record at `pos`: `Ok(None)` at the end of the data, an error when its length runs past
/// the end of `bytes`.
fn record_at(bytes: &[u8], pos: usize) -> Result<Option<(u8, &[u8])>, String> {
    if pos == bytes.len() {
        return Ok(None);
    }
    if bytes.len() - pos < PREFIX {
        return Err(format!("a record prefix cut short ({} of {PREFIX} bytes)", bytes.len() - pos));
    }
    let opcode = bytes[pos];
    let len = u64::from_le_bytes(bytes[pos + 1..pos + PREFIX].try_into().expect("8 bytes"));
    let left = (bytes.len() - pos - PREFIX) as u64;
    if len == u64::MAX {
        return Err(format!(
            "an unfinished record (opcode {opcode:#04x}, length still the writer's placeholder): the writer \
             stopped before closing it"
        ));
    }
    if len > left {
        return Err(format!(
            "a record (opcode {opcode:#04x}) of {len} bytes where {left} are left: the file is cut short or \
             the length is corrupted"
        ));
    }
    Ok(Some((opcode, &bytes[pos + PREFIX..pos + PREFIX + len as usize])))
}

/// Opens the chunk whose record starts at `pos`, checks its CRC and takes its records.
fn chunk<'a>(pos: usize, body: &'a [u8], s: &mut Scan<'a>) -> Option<Damage> {
    let at = |offset: usize, cause: String| Some(Damage { offset: offset as u64, cause });
    let (header, data) = match mcap::parse_record(op::CHUNK, body) {
        Ok(Record::Chunk { header, data }) => (header, data),
        Ok(_) => unreachable!("a chunk opcode parses as a chunk"),
        Err(e) => return at(pos, format!("a chunk that does not parse: {e}")),
    };
    if !header.compression.is_empty() {
        return at(
            pos,
            format!("a {} compressed chunk: bedload reads the uncompressed chunks it writes", header.compression),
        );
    }
    let std::borrow::Cow::Borrowed(data) = data else { unreachable!("parse_record borrows") };
    if data.len() as u64 != header.uncompressed_size {
        return at(pos, format!("a chunk of {} bytes that says {}", data.len(), header.uncompressed_size));
    }
    if header.uncompressed_crc != 0 {
        let crc = crc32fast::hash(data);
        if crc != header.uncompressed_crc {
            return at(
                pos,
                format!("chunk CRC mismatch (saved {:#010x}, computed {crc:#010x})", header.uncompressed_crc),
            );
        }
    }
    // the chunk's records start at the end of its body's header
    let base = pos + PREFIX + (body.len() - data.len());
    let mut p = 0;
    while p < data.len() {
        let (opcode, rec) = match record_at(data, p) {
            Ok(Some(r)) => r,
            Ok(None) => break,
            Err(cause) => return at(base + p, format!("inside the chunk at {pos}: {cause}")),
        };
        if let Err(cause) = take(opcode, rec, s) {
            return at(base + p, cause);
        }
        p += PREFIX + rec.len();
    }
    None
}

/// Takes a schema, channel, metadata or message record; other records are skipped.
fn take<'a>(opcode: u8, body: &'a [u8], s: &mut Scan<'a>) -> Result<(), String> {
    if !matches!(opcode, op::SCHEMA | op::CHANNEL | op::METADATA | op::MESSAGE) {
        return Ok(());
    }
    let rec = mcap::parse_record(opcode, body)
        .map_err(|e| format!("a record (opcode {opcode:#04x}) that does not parse: {e}"))?;
    match rec {
        Record::Schema { header, data } => {
            s.schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
        }
        Record::Channel(c) => {
            if c.schema_id != 0 && !s.schemas.contains_key(&c.schema_id) {
                return Err(format!(
                    "channel {} ({}) names schema {}, not defined before it",
                    c.id, c.topic, c.schema_id
                ));
            }
            s.channels.insert(c.id, c);
        }
        Record::Metadata(m) => s.metadata.push(m),
        Record::Message { header, data } => {
            if !s.channels.contains_key(&header.channel_id) {
                return Err(format!("a message on channel {}, not defined before it", header.channel_id));
            }
            let std::borrow::Cow::Borrowed(data) = data else { unreachable!("parse_record borrows") };
            s.messages.push(Message {
                channel_id: header.channel_id,
                sequence: header.sequence,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data,
            });
        }
        _ => {}
    }
    Ok(())
}
