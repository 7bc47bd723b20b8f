//! MCAP recording from its own thread with a bounded queue (docs/design.md, "Recording and
//! replay"; NOTES traps 12: chunked, field streams uncompressed, `finish()` for the summary).
//!
//! Topics are the service names. Control and status are JSON (readable in Foxglove); field
//! streams are `bedload.fields.v1`: the 32-byte [`FieldHeader`] then the f64 payload, both
//! little-endian. Log time is simulated time (ns), publish time wall clock (ns since epoch).

use crate::scan::{Damage, Scan, scan};
use schemas::wire::FieldHeader;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// Message encoding of the field streams.
pub const FIELDS_ENCODING: &str = "bedload.fields.v1";
pub const FIELDS_LAYOUT: &str = "FieldHeader {step: u64, time: f64, schema_version: u32, field_mask: u32, n_nodes: u64} \
     (32 bytes, little-endian) followed by f64 little-endian values: the fields of field_mask in bit order, \
     each component a contiguous array of n_nodes values, node (i,j,k) at i + nx (j + ny k)";

/// Topics with JSON messages. `control` has its schema from the start; a status channel is
/// opened when its solver has described its diagnostics ([`Recorder::describe`]), or with a
/// plain object schema at its first message if it has not.
pub const JSON_TOPICS: [&str; 3] = ["control", "status/fluid", "status/particle"];

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("recording {path}: {detail}")]
    Write { path: String, detail: String },
    #[error(
        "recording {path} is damaged at byte {offset} of {len}: {cause}; {intact} (`coupler recover {path}` \
         writes them to a valid file)"
    )]
    Damaged { path: String, offset: u64, len: u64, cause: String, intact: String },
    #[error("the recorder thread is gone")]
    Gone,
}

impl RecordError {
    /// A write error with its whole cause chain: mcap's I/O error says only "I/O error from
    /// writing", its source says why (e.g. "No space left on device").
    fn write(path: &str, e: &dyn std::error::Error) -> Self {
        let mut detail = e.to_string();
        let mut cause = e.source();
        while let Some(c) = cause {
            detail.push_str(": ");
            detail.push_str(&c.to_string());
            cause = c.source();
        }
        RecordError::Write { path: path.to_string(), detail }
    }
}

/// One message to record.
#[derive(Debug)]
pub struct Entry {
    pub topic: &'static str,
    pub sim_time: f64,
    pub data: Vec<u8>,
}

/// What the writer thread is asked to do.
#[derive(Debug)]
enum Job {
    Message(Entry),
    /// Open `topic`'s JSON channel with this JSON Schema.
    Describe {
        topic: &'static str,
        schema_name: String,
        schema: Vec<u8>,
    },
}

/// The bytes of a field sample as recorded.
pub fn field_bytes(header: &FieldHeader, payload: &[f64]) -> Vec<u8> {
    let mut v = Vec::with_capacity(32 + 8 * payload.len());
    v.extend_from_slice(&header.step.to_le_bytes());
    v.extend_from_slice(&header.time.to_le_bytes());
    v.extend_from_slice(&header.schema_version.to_le_bytes());
    v.extend_from_slice(&header.field_mask.to_le_bytes());
    v.extend_from_slice(&header.n_nodes.to_le_bytes());
    extend_le(&mut v, payload);
    v
}

/// Appends `payload` as little-endian bytes: one copy on little-endian machines.
fn extend_le(v: &mut Vec<u8>, payload: &[f64]) {
    #[cfg(target_endian = "little")]
    {
        // SAFETY: f64 has no padding and every byte pattern is a valid u8; the slice covers
        // exactly the payload's memory, which outlives this borrow.
        let bytes =
            unsafe { std::slice::from_raw_parts(payload.as_ptr().cast::<u8>(), std::mem::size_of_val(payload)) };
        v.extend_from_slice(bytes);
    }
    #[cfg(not(target_endian = "little"))]
    for x in payload {
        v.extend_from_slice(&x.to_le_bytes());
    }
}

/// Inverse of [`field_bytes`].
pub fn parse_field_bytes(b: &[u8]) -> Option<(FieldHeader, Vec<f64>)> {
    if b.len() < 32 || !(b.len() - 32).is_multiple_of(8) {
        return None;
    }
    let u64_at = |o: usize| u64::from_le_bytes(b[o..o + 8].try_into().unwrap());
    let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().unwrap());
    let header = FieldHeader {
        step: u64_at(0),
        time: f64::from_bits(u64_at(8)),
        schema_version: u32_at(16),
        field_mask: u32_at(20),
        n_nodes: u64_at(24),
    };
    let payload = b[32..].chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect();
    Some((header, payload))
}

/// What the recorder did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RecordStats {
    pub messages: u64,
    pub bytes: u64,
    /// Seconds the writer thread spent writing.
    pub write_seconds: f64,
    /// Chunks closed at step boundaries before the end (one per step: see [`write_loop`]).
    pub chunks_closed: u64,
}

/// Handle on the writer thread.
#[derive(Debug)]
pub struct Recorder {
    tx: Option<SyncSender<Job>>,
    handle: Option<JoinHandle<Result<RecordStats, RecordError>>>,
    path: PathBuf,
}

/// Queue depth: a few messages; beyond that the coupler waits for the disk (back-pressure,
/// measured as recording time).
const QUEUE: usize = 8;

/// How recordings are written: chunked, uncompressed (the field streams do not compress and
/// the scanner needs no decompressor), the `bedload` profile.
fn write_options() -> mcap::WriteOptions {
    mcap::WriteOptions::new().compression(None).chunk_size(Some(4 << 20)).profile("bedload")
}

impl Recorder {
    /// Starts the writer thread on `path`, with `metadata` as the `bedload` metadata record.
    pub fn start(
        path: &Path,
        metadata: BTreeMap<String, String>,
        topics: &[&'static str],
    ) -> Result<Self, RecordError> {
        let werr = |e: &dyn std::error::Error| RecordError::write(&path.display().to_string(), e);
        let file = File::create(path).map_err(|e| werr(&e))?;
        let mut writer = write_options().create(BufWriter::with_capacity(1 << 20, file)).map_err(|e| werr(&e))?;
        writer.write_metadata(&mcap::records::Metadata { name: "bedload".into(), metadata }).map_err(|e| werr(&e))?;
        let control = crate::json_schema::control().to_string().into_bytes();
        let control_schema =
            writer.add_schema(crate::json_schema::CONTROL, "jsonschema", &control).map_err(|e| werr(&e))?;
        let mut channels = BTreeMap::new();
        for &t in topics {
            let id = if t == "control" {
                writer.add_channel(control_schema, t, "json", &BTreeMap::new())
            } else if JSON_TOPICS.contains(&t) {
                continue; // opened by `describe`, or at its first message
            } else {
                let meta = BTreeMap::from([("layout".to_string(), FIELDS_LAYOUT.to_string())]);
                writer.add_channel(0, t, FIELDS_ENCODING, &meta)
            }
            .map_err(|e| werr(&e))?;
            channels.insert(t, id);
        }
        let (tx, rx) = sync_channel::<Job>(QUEUE);
        let p = path.display().to_string();
        let handle = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || write_loop(writer, channels, rx, p))
            .map_err(|e| werr(&e))?;
        Ok(Self { tx: Some(tx), handle: Some(handle), path: path.to_path_buf() })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Queues a message (blocks while the queue is full).
    pub fn record(&self, entry: Entry) -> Result<(), RecordError> {
        self.send(Job::Message(entry))
    }

    /// Opens the JSON channel `topic` (one of [`JSON_TOPICS`] but `control`) with the JSON
    /// Schema `schema`, before its first message.
    pub fn describe(&self, topic: &'static str, schema_name: String, schema: Vec<u8>) -> Result<(), RecordError> {
        self.send(Job::Describe { topic, schema_name, schema })
    }

    fn send(&self, job: Job) -> Result<(), RecordError> {
        self.tx.as_ref().ok_or(RecordError::Gone)?.send(job).map_err(|_| RecordError::Gone)
    }

    /// Drains the queue, writes the summary, closes the file.
    pub fn finish(mut self) -> Result<RecordStats, RecordError> {
        self.close()
    }

    /// [`Self::finish`] in place; a second call is an error ([`RecordError::Gone`]).
    pub fn close(&mut self) -> Result<RecordStats, RecordError> {
        drop(self.tx.take());
        match self.handle.take() {
            Some(h) => h.join().map_err(|_| RecordError::Gone)?,
            None => Err(RecordError::Gone),
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.handle.is_some() {
            let _ = self.close();
        }
    }
}

/// The writer thread: messages from the queue into the file, one chunk per step.
fn write_loop(
    mut writer: mcap::Writer<BufWriter<File>>,
    mut channels: BTreeMap<&'static str, u16>,
    rx: Receiver<Job>,
    path: String,
) -> Result<RecordStats, RecordError> {
    let werr = |e: mcap::McapError| RecordError::write(&path, &e);
    let mut stats = RecordStats::default();
    let mut sequence: BTreeMap<u16, u32> = BTreeMap::new();
    let mut open = false;
    for job in rx {
        let t0 = Instant::now();
        let entry = match job {
            Job::Describe { topic, schema_name, schema } => {
                if channels.contains_key(topic) {
                    return Err(RecordError::Write { path, detail: format!("{topic} described after it opened") });
                }
                let id = writer.add_schema(&schema_name, "jsonschema", &schema).map_err(werr)?;
                channels.insert(topic, writer.add_channel(id, topic, "json", &BTreeMap::new()).map_err(werr)?);
                continue;
            }
            Job::Message(entry) => entry,
        };
        // Every step boundary (a `control` message) closes the open chunk and hands it to the
        // OS: a coupler killed with SIGKILL leaves a file whose closed chunks hold every step
        // but the last, which `scan` reads and `coupler recover` turns into a valid file.
        if entry.topic == "control" && open {
            writer.flush().map_err(werr)?;
            stats.chunks_closed += 1;
        }
        open = true;
        let channel_id = match channels.get(entry.topic) {
            Some(&id) => id,
            None if JSON_TOPICS.contains(&entry.topic) => {
                let id = writer.add_schema("bedload.Message", "jsonschema", br#"{"type":"object"}"#).map_err(werr)?;
                let id = writer.add_channel(id, entry.topic, "json", &BTreeMap::new()).map_err(werr)?;
                channels.insert(entry.topic, id);
                id
            }
            None => return Err(RecordError::Write { path, detail: format!("unknown topic {}", entry.topic) }),
        };
        let seq = sequence.entry(channel_id).or_insert(0);
        *seq = seq.wrapping_add(1);
        let publish_time = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *seq,
            log_time: (entry.sim_time.max(0.0) * 1e9).round() as u64,
            publish_time,
        };
        writer.write_to_known_channel(&header, &entry.data).map_err(werr)?;
        stats.messages += 1;
        stats.bytes += entry.data.len() as u64;
        stats.write_seconds += t0.elapsed().as_secs_f64();
    }
    let t0 = Instant::now();
    writer.finish().map_err(werr)?;
    stats.write_seconds += t0.elapsed().as_secs_f64();
    Ok(stats)
}

/// Reads a whole recording file.
fn read_file(path: &Path) -> Result<Vec<u8>, RecordError> {
    std::fs::read(path).map_err(|e| RecordError::write(&path.display().to_string(), &e))
}

/// The error for a recording the scan found damaged: where, why, and what is intact before it.
fn damaged(path: &Path, s: &Scan, d: &Damage) -> RecordError {
    let last_step = s
        .messages
        .iter()
        .rev()
        .find(|m| s.topic(m) == "control")
        .and_then(|m| serde_json::from_slice::<serde_json::Value>(m.data).ok())
        .and_then(|v| v.get("step").and_then(|x| x.as_u64()));
    let intact = match last_step {
        Some(step) => format!("{} messages before it are intact (the last control is step {step})", s.messages.len()),
        None => format!("{} messages before it are intact", s.messages.len()),
    };
    RecordError::Damaged {
        path: path.display().to_string(),
        offset: d.offset,
        len: s.len,
        cause: d.cause.clone(),
        intact,
    }
}

/// Reads every message of a recording as (topic, log time, bytes), every chunk's CRC checked.
/// A recording that is cut short or damaged is an error naming the offset
/// ([`RecordError::Damaged`]; `coupler recover` keeps what is intact).
pub fn read_all(path: &Path) -> Result<Vec<(String, u64, Vec<u8>)>, RecordError> {
    let bytes = read_file(path)?;
    let s = scan(&bytes);
    if let Some(d) = &s.damage {
        return Err(damaged(path, &s, d));
    }
    Ok(s.messages.iter().map(|m| (s.topic(m).to_string(), m.log_time, m.data.to_vec())).collect())
}

/// The `bedload` metadata record of a recording (an error, like [`read_all`], when the
/// recording is damaged: a flipped byte may be in the metadata itself).
pub fn read_metadata(path: &Path) -> Result<BTreeMap<String, String>, RecordError> {
    let bytes = read_file(path)?;
    let s = scan(&bytes);
    if let Some(d) = &s.damage {
        return Err(damaged(path, &s, d));
    }
    match s.metadata.into_iter().find(|m| m.name == "bedload") {
        Some(m) => Ok(m.metadata),
        None => Err(RecordError::Write {
            path: path.display().to_string(),
            detail: "no `bedload` metadata record (not a bedload recording)".into(),
        }),
    }
}

/// What [`recover`] kept.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovered {
    pub messages: u64,
    /// The first and last step whose advance (of every role) was kept, if any.
    pub steps: Option<(u64, u64)>,
    /// Where the input was cut or damaged; `None` if it was intact (nothing written).
    pub damage: Option<Damage>,
}

/// Rewrites the intact part of a cut or damaged recording into `out` as a valid MCAP file
/// (footer, summary, indexes): the metadata, schemas and channels, and every message before
/// the damage, with their original ids, sequence numbers and times. An intact recording is
/// left alone (nothing is written).
pub fn recover(input: &Path, out: &Path) -> Result<Recovered, RecordError> {
    let bytes = read_file(input)?;
    let s = scan(&bytes);
    let Some(damage) = s.damage.clone() else {
        return Ok(Recovered { messages: s.messages.len() as u64, steps: None, damage: None });
    };
    if s.metadata.iter().all(|m| m.name != "bedload") {
        return Err(damaged(input, &s, &damage));
    }
    let werr = |e: &dyn std::error::Error| RecordError::write(&out.display().to_string(), e);
    let file = File::create(out).map_err(|e| werr(&e))?;
    let mut w = write_options().create(BufWriter::with_capacity(1 << 20, file)).map_err(|e| werr(&e))?;
    for m in &s.metadata {
        w.write_metadata(m).map_err(|e| werr(&e))?;
    }
    for (&id, (name, encoding, data)) in &s.schemas {
        w.add_schema_with_id(id, name, encoding, data).map_err(|e| werr(&e))?;
    }
    for (&id, c) in &s.channels {
        w.add_channel_with_id(id, c.schema_id, &c.topic, &c.message_encoding, &c.metadata).map_err(|e| werr(&e))?;
    }
    // a step is kept when every role's advance of it was (the sequential scheme sends one
    // control per role); its outputs follow its last control in the same chunk
    let mut roles = 0u64;
    let mut advanced: BTreeMap<u64, u64> = BTreeMap::new();
    for m in &s.messages {
        let header = mcap::records::MessageHeader {
            channel_id: m.channel_id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, m.data).map_err(|e| werr(&e))?;
        if s.topic(m) == "control"
            && let Ok(v) = serde_json::from_slice::<serde_json::Value>(m.data)
            && let (Some(step), Some(targets)) = (v["step"].as_u64(), v["targets"].as_u64())
        {
            roles |= targets;
            if v["command"] == "advance" {
                *advanced.entry(step).or_default() |= targets;
            }
        }
    }
    let mut complete = advanced.iter().filter(|&(_, &t)| t == roles).map(|(&step, _)| step);
    let steps = complete.next().map(|a| (a, complete.next_back().unwrap_or(a)));
    w.finish().map_err(|e| werr(&e))?;
    Ok(Recovered { messages: s.messages.len() as u64, steps, damage: Some(damage) })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scratch directory `name` and a recorder on `t.mcap` in it.
    fn scratch_recorder(name: &str, meta: &[(&str, &str)]) -> (PathBuf, PathBuf, Recorder) {
        let dir = std::env::temp_dir().join(format!("bedload-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.mcap");
        let meta = meta.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        let rec = Recorder::start(&path, meta, &["control", "fluid/fields"]).unwrap();
        (dir, path, rec)
    }

    /// Records `steps` as a run would: an advance control, then a field sample of `values`
    /// copies of the step number.
    fn record_steps(rec: &Recorder, steps: std::ops::Range<u64>, values: usize) {
        for step in steps {
            let data = format!("{{\"command\":\"advance\",\"step\":{step},\"targets\":1}}").into_bytes();
            rec.record(Entry { topic: "control", sim_time: step as f64, data }).unwrap();
            let h = FieldHeader { step, ..Default::default() };
            let data = field_bytes(&h, &vec![step as f64; values]);
            rec.record(Entry { topic: "fluid/fields", sim_time: step as f64, data }).unwrap();
        }
    }

    #[test]
    fn field_bytes_round_trip_bit_for_bit() {
        let h = FieldHeader { step: 7, time: 0.1 + 0.2, schema_version: 1, field_mask: 3, n_nodes: 2 };
        let p = [1.0, -0.0, f64::MIN_POSITIVE, 1e300, 3.5, 2.0];
        let (h2, p2) = parse_field_bytes(&field_bytes(&h, &p)).unwrap();
        assert_eq!(h, h2);
        assert!(p.iter().zip(&p2).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(parse_field_bytes(&[0u8; 31]).is_none());
    }

    /// What a SIGKILL of the coupler leaves: the file as it stands while the writer is still
    /// open. Every step but the last is in a closed chunk: the scan reads them and names the
    /// open chunk as the damage, strict reading refuses the file, `recover` rewrites it.
    #[test]
    fn a_recording_cut_while_open_is_recovered_up_to_its_last_step() {
        let (dir, path, rec) = scratch_recorder("open", &[("scene", "x = 1")]);
        record_steps(&rec, 0..4, 64);
        // the writer has taken the last control message (closing the chunk of step 2) once
        // the queue is empty; give it a moment, then take the file as a kill would leave it
        std::thread::sleep(std::time::Duration::from_millis(200));
        let open = std::fs::read(&path).unwrap();
        let stats = rec.finish().unwrap();
        assert_eq!(stats.chunks_closed, 3);
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &open).unwrap();
        // steps 0-2 (control and fields each) are in closed chunks; step 3's are in the open one
        let s = scan(&open);
        assert_eq!(s.messages.len(), 6, "{:?}", s.damage);
        let d = s.damage.clone().expect("an open chunk is damage");
        assert!(d.cause.contains("placeholder"), "{}", d.cause);
        let err = read_all(&cut).unwrap_err().to_string();
        assert!(err.contains(&format!("at byte {}", d.offset)) && err.contains("last control is step 2"), "{err}");
        assert!(read_metadata(&cut).is_err());
        let fixed = dir.join("fixed.mcap");
        let r = recover(&cut, &fixed).unwrap();
        assert_eq!((r.messages, r.steps), (6, Some((0, 2))));
        let all = read_all(&fixed).unwrap();
        assert_eq!(all.len(), 6);
        assert_eq!(all[5].0, "fluid/fields");
        assert_eq!(read_metadata(&fixed).unwrap()["scene"], "x = 1");
        // an intact recording is left alone
        assert_eq!(recover(&path, &dir.join("none.mcap")).unwrap().damage, None);
        assert!(!dir.join("none.mcap").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Flipped bytes in a chunk's data fail its CRC; cuts anywhere, an empty file and a file
    /// that is not MCAP are each damage at a named offset, never a short read that passes.
    #[test]
    fn damaged_recordings_are_errors_naming_the_offset() {
        let (dir, path, rec) = scratch_recorder("damage", &[]);
        record_steps(&rec, 0..6, 500);
        rec.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(scan(&bytes).damage.is_none());
        assert_eq!(scan(&bytes).messages.len(), 12);
        // a flipped bit in the middle of the field data of some chunk
        let mut flipped = bytes.clone();
        flipped[bytes.len() / 3] ^= 0x10;
        let s = scan(&flipped);
        let d = s.damage.expect("a flipped bit is found");
        assert!(d.cause.contains("CRC") || d.cause.contains("parse") || d.cause.contains("bytes"), "{}", d.cause);
        assert!(d.offset <= bytes.len() as u64 / 3, "the damage starts at or before the flip: {}", d.offset);
        // a flip anywhere is found: chunks, the records between them, the summary, the footer
        for i in (0..bytes.len()).step_by(7) {
            let mut f = bytes.clone();
            f[i] ^= 0x01;
            assert!(scan(&f).damage.is_some(), "a flip at byte {i} of {} passed", bytes.len());
        }
        // every cut is damage, never a complete file
        for cut in (0..bytes.len()).step_by(97) {
            assert!(scan(&bytes[..cut]).damage.is_some(), "a cut at {cut} of {} passed", bytes.len());
        }
        assert_eq!(scan(&[]).damage.unwrap().cause, "the file is empty");
        assert!(scan(b"not an mcap file").damage.unwrap().cause.contains("not an MCAP file"));
        std::fs::write(dir.join("flip.mcap"), &flipped).unwrap();
        assert!(matches!(read_all(&dir.join("flip.mcap")), Err(RecordError::Damaged { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn recording_reads_back_with_metadata_and_refuses_truncation() {
        let (dir, path, rec) = scratch_recorder("rec", &[("scene", "x = 1")]);
        record_steps(&rec, 0..5, 100);
        let stats = rec.finish().unwrap();
        assert_eq!(stats.messages, 10);
        let all = read_all(&path).unwrap();
        assert_eq!(all.len(), 10);
        assert_eq!(all[9].0, "fluid/fields");
        assert_eq!(parse_field_bytes(&all[9].2).unwrap().1[99], 4.0);
        assert_eq!(read_metadata(&path).unwrap()["scene"], "x = 1");
        // Cut the file in the middle of the last chunk's data: the streaming reader keeps what is complete.
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
        assert!(matches!(read_metadata(&cut), Err(RecordError::Damaged { .. })));
        assert!(matches!(read_all(&cut), Err(RecordError::Damaged { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
