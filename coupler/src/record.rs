//! MCAP recording from its own thread with a bounded queue (docs/design.md, "Recording and
//! replay"; NOTES traps 12: chunked, field streams uncompressed, `finish()` for the summary).
//!
//! Topics are the service names. Control and status are JSON (readable in Foxglove); field
//! streams are `bedload.fields.v1`: the 32-byte [`FieldHeader`] then the f64 payload, both
//! little-endian. Log time is simulated time (ns), publish time wall clock (ns since epoch).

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

/// Topics with JSON messages.
pub const JSON_TOPICS: [&str; 3] = ["control", "status/fluid", "status/particle"];

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("recording {path}: {detail}")]
    Write { path: String, detail: String },
    #[error("the recorder thread is gone")]
    Gone,
}

/// One message to record.
#[derive(Debug)]
pub struct Entry {
    pub topic: &'static str,
    pub sim_time: f64,
    pub data: Vec<u8>,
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
    /// Chunks closed at step boundaries before the end ([`CHUNK_EVERY`]).
    pub chunks_closed: u64,
}

/// Handle on the writer thread.
#[derive(Debug)]
pub struct Recorder {
    tx: Option<SyncSender<Entry>>,
    handle: Option<JoinHandle<Result<RecordStats, RecordError>>>,
    path: PathBuf,
}

/// Queue depth: a few messages; beyond that the coupler waits for the disk (back-pressure,
/// measured as recording time).
const QUEUE: usize = 8;

/// The open chunk is closed and handed to the OS at the first step boundary (a `control`
/// message) after this much wall time: a coupler killed with SIGKILL leaves a file that a
/// streaming reader reads up to that point, so it loses at most this long plus one step.
const CHUNK_EVERY: std::time::Duration = std::time::Duration::from_millis(200);

impl Recorder {
    /// Starts the writer thread on `path`, with `metadata` as the `bedload` metadata record.
    pub fn start(
        path: &Path,
        metadata: BTreeMap<String, String>,
        topics: &[&'static str],
    ) -> Result<Self, RecordError> {
        let werr =
            |e: &dyn std::fmt::Display| RecordError::Write { path: path.display().to_string(), detail: e.to_string() };
        let file = File::create(path).map_err(|e| werr(&e))?;
        let options = mcap::WriteOptions::new().compression(None).chunk_size(Some(4 << 20)).profile("bedload");
        let mut writer = options.create(BufWriter::with_capacity(1 << 20, file)).map_err(|e| werr(&e))?;
        writer.write_metadata(&mcap::records::Metadata { name: "bedload".into(), metadata }).map_err(|e| werr(&e))?;
        let json_schema =
            writer.add_schema("bedload.Message", "jsonschema", br#"{"type":"object"}"#).map_err(|e| werr(&e))?;
        let mut channels = BTreeMap::new();
        for &t in topics {
            let id = if JSON_TOPICS.contains(&t) {
                writer.add_channel(json_schema, t, "json", &BTreeMap::new())
            } else {
                let meta = BTreeMap::from([("layout".to_string(), FIELDS_LAYOUT.to_string())]);
                writer.add_channel(0, t, FIELDS_ENCODING, &meta)
            }
            .map_err(|e| werr(&e))?;
            channels.insert(t, id);
        }
        let (tx, rx) = sync_channel::<Entry>(QUEUE);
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
        self.tx.as_ref().ok_or(RecordError::Gone)?.send(entry).map_err(|_| RecordError::Gone)
    }

    /// Drains the queue, writes the summary, closes the file.
    pub fn finish(mut self) -> Result<RecordStats, RecordError> {
        self.close()
    }

    fn close(&mut self) -> Result<RecordStats, RecordError> {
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

fn write_loop(
    mut writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, u16>,
    rx: Receiver<Entry>,
    path: String,
) -> Result<RecordStats, RecordError> {
    let werr = |e: mcap::McapError| RecordError::Write { path: path.clone(), detail: e.to_string() };
    let mut stats = RecordStats::default();
    let mut sequence: BTreeMap<u16, u32> = BTreeMap::new();
    let mut closed = Instant::now();
    for entry in rx {
        let t0 = Instant::now();
        if entry.topic == "control" && t0.duration_since(closed) >= CHUNK_EVERY {
            writer.flush().map_err(werr)?;
            closed = t0;
            stats.chunks_closed += 1;
        }
        let Some(&channel_id) = channels.get(entry.topic) else {
            return Err(RecordError::Write { path, detail: format!("unknown topic {}", entry.topic) });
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

/// Reads every message of a recording (also one cut short: no summary needed).
pub fn read_all(path: &Path) -> Result<Vec<(String, u64, Vec<u8>)>, RecordError> {
    let rerr =
        |e: &dyn std::fmt::Display| RecordError::Write { path: path.display().to_string(), detail: e.to_string() };
    let bytes = std::fs::read(path).map_err(|e| rerr(&e))?;
    let mut out = Vec::new();
    let stream = mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
        .map_err(|e| rerr(&e))?;
    for m in stream {
        match m {
            Ok(m) => out.push((m.channel.topic.clone(), m.log_time, m.data.into_owned())),
            // A file cut short ends in a partial record: everything before it is kept.
            Err(_) if !out.is_empty() => break,
            Err(e) => return Err(rerr(&e)),
        }
    }
    Ok(out)
}

/// The `bedload` metadata record of a recording.
pub fn read_metadata(path: &Path) -> Result<BTreeMap<String, String>, RecordError> {
    let rerr =
        |e: &dyn std::fmt::Display| RecordError::Write { path: path.display().to_string(), detail: e.to_string() };
    let bytes = std::fs::read(path).map_err(|e| rerr(&e))?;
    for rec in mcap::read::LinearReader::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
        .map_err(|e| rerr(&e))?
    {
        match rec {
            Ok(mcap::records::Record::Metadata(m)) if m.name == "bedload" => return Ok(m.metadata),
            Ok(_) => {}
            Err(e) => return Err(rerr(&e)),
        }
    }
    Err(rerr(&"no `bedload` metadata record"))
}

#[cfg(test)]
mod tests {
    use super::*;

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
    /// open. Steps whose next `control` came after [`CHUNK_EVERY`] are in closed chunks and
    /// read back; only the open chunk's messages are missing.
    #[test]
    fn a_recording_cut_while_open_reads_up_to_the_last_step_boundary() {
        let dir = std::env::temp_dir().join(format!("bedload-open-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.mcap");
        let rec = Recorder::start(&path, BTreeMap::new(), &["control", "fluid/fields"]).unwrap();
        for step in 0..4u64 {
            if step > 0 {
                std::thread::sleep(CHUNK_EVERY + std::time::Duration::from_millis(20));
            }
            let data = format!("{{\"step\":{step}}}").into_bytes();
            rec.record(Entry { topic: "control", sim_time: step as f64, data }).unwrap();
            let h = FieldHeader { step, ..Default::default() };
            rec.record(Entry { topic: "fluid/fields", sim_time: step as f64, data: field_bytes(&h, &[1.0; 64]) })
                .unwrap();
        }
        // the writer has taken the last control message (closing the chunk of step 2) once
        // the queue is empty; give it a moment, then take the file as a kill would leave it
        std::thread::sleep(std::time::Duration::from_millis(100));
        let open = std::fs::read(&path).unwrap();
        let stats = rec.finish().unwrap();
        assert_eq!(stats.chunks_closed, 3);
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &open).unwrap();
        let got = read_all(&cut).unwrap();
        // steps 0-2 (control and fields each) are in closed chunks; step 3's are in the open one
        assert_eq!(got.len(), 6, "{:?}", got.iter().map(|m| &m.0).collect::<Vec<_>>());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn recording_reads_back_with_metadata_and_survives_truncation() {
        let dir = std::env::temp_dir().join(format!("bedload-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.mcap");
        let meta = BTreeMap::from([("scene".to_string(), "x = 1".to_string())]);
        let rec = Recorder::start(&path, meta, &["control", "fluid/fields"]).unwrap();
        for step in 0..5u64 {
            rec.record(Entry {
                topic: "control",
                sim_time: step as f64,
                data: format!("{{\"step\":{step}}}").into_bytes(),
            })
            .unwrap();
            let h = FieldHeader { step, ..Default::default() };
            rec.record(Entry {
                topic: "fluid/fields",
                sim_time: step as f64,
                data: field_bytes(&h, &[step as f64; 100]),
            })
            .unwrap();
        }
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
        assert!(read_metadata(&cut).is_ok());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
