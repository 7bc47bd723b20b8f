//! Recording benchmark (not a timed test): the recorder's cost per step with a chunk closed
//! at every step boundary, and the CRC-checked scan's read rate, on the default scene's
//! message mix (per step: two controls, two statuses; bed statistics every 20 steps; state
//! every 200; fields and feedback every 1000: the sizes its recording holds). Run:
//! `cargo bench -p coupler --bench recording`. Prints markdown rows for BENCHMARKS.md.

use coupler::record::{Entry, Recorder, field_bytes};
use coupler::scan::scan;
use schemas::wire::FieldHeader;
use std::collections::BTreeMap;
use std::time::Instant;

const TOPICS: [&str; 8] = [
    "control",
    "status/fluid",
    "status/particle",
    "fluid/fields",
    "particle/feedback",
    "particle/state",
    "bed/stats",
    "bed/fluid",
];

fn main() {
    let steps = 8800u64;
    let dir = std::env::temp_dir().join(format!("bedload-bench-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("t.mcap");
    let rec = Recorder::start(&path, BTreeMap::new(), &TOPICS).unwrap();
    let sample = |topic: &'static str, step: u64, values: usize| Entry {
        topic,
        sim_time: step as f64,
        data: field_bytes(&FieldHeader { step, ..Default::default() }, &vec![0.25; values]),
    };
    let json = |topic: &'static str, step: u64, pad: usize| Entry {
        topic,
        sim_time: step as f64,
        data: format!("{{\"command\":\"advance\",\"step\":{step},\"targets\":1,\"pad\":\"{}\"}}", "x".repeat(pad))
            .into_bytes(),
    };
    let t0 = Instant::now();
    for step in 0..steps {
        for (ctl, status) in [("control", "status/particle"), ("control", "status/fluid")] {
            rec.record(json(ctl, step, 40)).unwrap();
            rec.record(json(status, step, 120)).unwrap();
        }
        if step % 20 == 0 {
            rec.record(sample("bed/stats", step, 800)).unwrap();
            rec.record(sample("bed/fluid", step, 800)).unwrap();
        }
        if step % 200 == 0 {
            rec.record(sample("particle/state", step, 7938)).unwrap();
        }
        if step % 1000 == 0 {
            rec.record(sample("fluid/fields", step, 62400)).unwrap();
            rec.record(sample("particle/feedback", step, 20800)).unwrap();
        }
    }
    let stats = rec.finish().unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let bytes = std::fs::read(&path).unwrap();
    let t1 = Instant::now();
    let reps = 20;
    for _ in 0..reps {
        let s = scan(&bytes);
        assert!(s.damage.is_none());
        std::hint::black_box(s.messages.len());
    }
    let per_scan = t1.elapsed().as_secs_f64() / reps as f64;
    println!("| quantity | value |");
    println!("|---|---|");
    println!(
        "| recorder, {steps} steps, {} messages, {:.1} MB, {} chunks closed | {:.2} µs written per step ({:.2} µs wall per step, producer side) |",
        stats.messages,
        bytes.len() as f64 / 1e6,
        stats.chunks_closed,
        1e6 * stats.write_seconds / steps as f64,
        1e6 * wall / steps as f64
    );
    println!(
        "| scan with every CRC (chunks, data section, summary) | {:.2} ms per file, {:.2} GB/s |",
        1e3 * per_scan,
        bytes.len() as f64 / per_scan / 1e9
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
