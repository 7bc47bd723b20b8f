//! Fuzzing of the inputs a user hands the coupler (issue 17): scene files mutated structure-
//! aware from the shipped scenes into `Scene::parse` and `explain`, and cut or bit-flipped
//! recordings and checkpoints into the readers. The property: an error with a message that
//! names what is wrong, never a panic and never a false success. Bounded (proptest's case
//! counts below) so that CI runs it with the other tests.

use bedload_tests::scene_mutation::{leaves, parent, value};
use coupler::explain::explain;
use coupler::record::{Entry, Recorder, field_bytes, read_all, recover};
use coupler::scan::scan;
use coupler::scene::Scene;
use proptest::prelude::*;
use schemas::wire::FieldHeader;
use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};

const SCENES: [&str; 6] = [
    include_str!("../../scenes/default.toml"),
    include_str!("../../scenes/dry-bed.toml"),
    include_str!("../../scenes/dem-log-law.toml"),
    include_str!("../../scenes/channel-re180.toml"),
    include_str!("../../scenes/paper-el3.toml"),
    include_str!("../../scenes/scaled/el3-n7.toml"),
];

/// Hostile values: signs, zeros, extremes, non-finite, wrong types, out-of-range integers.
const VALUES: [&str; 20] = [
    "-1",
    "0",
    "1",
    "3",
    "0.5",
    "1e300",
    "-1e300",
    "1e-300",
    "nan",
    "inf",
    "-inf",
    "100000",
    "9223372036854775807",
    "\"x\"",
    "\"\"",
    "true",
    "[]",
    "[1, 2]",
    "{}",
    "-0.0",
];

#[derive(Debug, Clone)]
enum Mutation {
    /// Set the leaf `key` (index into the scene's leaves) to a value of [`VALUES`].
    Set(usize, usize),
    /// Remove it.
    Remove(usize),
    /// Add an unknown key beside it.
    Unknown(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        6 => (any::<usize>(), 0..VALUES.len()).prop_map(|(k, v)| Mutation::Set(k, v)),
        1 => any::<usize>().prop_map(Mutation::Remove),
        1 => any::<usize>().prop_map(Mutation::Unknown),
    ]
}

/// Applies the mutations to scene `base`; returns the text and the keys it touched.
fn mutate(base: usize, ms: &[Mutation]) -> (String, Vec<String>) {
    let mut t: toml::Table = SCENES[base].parse().expect("shipped scenes parse");
    let mut touched = Vec::new();
    for m in ms {
        let keys = leaves(&t);
        if keys.is_empty() {
            break;
        }
        let (i, path) = match m {
            Mutation::Set(k, _) | Mutation::Remove(k) | Mutation::Unknown(k) => {
                (*k % keys.len(), &keys[*k % keys.len()])
            }
        };
        let _ = i;
        let (table, leaf) = parent(&mut t, path);
        match m {
            Mutation::Set(_, v) => {
                table.insert(leaf, value(VALUES[*v]));
            }
            Mutation::Remove(_) => {
                table.remove(&leaf);
            }
            Mutation::Unknown(_) => {
                table.insert("zz_unknown".into(), toml::Value::Integer(1));
            }
        }
        touched.push(path.clone());
    }
    (toml::to_string(&t).expect("serialises"), touched)
}

/// No run of more than 40 digits (a float printed in full) and no u64::MAX as an index.
fn readable(msg: &str) -> Result<(), String> {
    let longest = msg.split(|c: char| !c.is_ascii_digit()).map(str::len).max().unwrap_or(0);
    if longest > 40 {
        return Err(format!("a {longest}-digit number in: {msg}"));
    }
    if msg.contains("18446744073709551615") {
        return Err(format!("u64::MAX printed in: {msg}"));
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, failure_persistence: None, ..ProptestConfig::default() })]

    /// A mutated scene either parses (and `explain` then runs) or fails with a message that
    /// names a key (`invalid \`key\` = value: allowed …`, or the TOML parser's own).
    #[test]
    fn mutated_scenes_fail_with_a_message_or_explain(base in 0..SCENES.len(), ms in prop::collection::vec(mutation(), 1..4)) {
        let (text, touched) = mutate(base, &ms);
        let parsed = catch_unwind(|| Scene::parse(&text, "fuzz"));
        let parsed = parsed.map_err(|_| TestCaseError::fail(format!("Scene::parse panicked on {touched:?}:\n{text}")))?;
        match parsed {
            Ok(scene) => {
                let e = catch_unwind(AssertUnwindSafe(|| explain(&scene)));
                prop_assert!(e.is_ok(), "explain panicked on {:?}", touched);
            }
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(msg.contains('`') || msg.contains("TOML parse error") || msg.contains("unknown field"),
                    "no key named for {:?}: {}", touched, msg);
                readable(&msg).map_err(TestCaseError::fail)?;
            }
        }
    }
}

/// A small recording of six steps (control, status-like JSON and a field stream).
fn recording() -> Vec<u8> {
    let dir = std::env::temp_dir().join(format!("bedload-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("t.mcap");
    let meta = BTreeMap::from([("scene".to_string(), SCENES[0].to_string())]);
    let rec = Recorder::start(&path, meta, &["control", "fluid/fields"]).unwrap();
    for step in 0..6u64 {
        let data = format!("{{\"command\":\"advance\",\"step\":{step},\"targets\":3}}").into_bytes();
        rec.record(Entry { topic: "control", sim_time: step as f64, data }).unwrap();
        let h = FieldHeader { step, ..Default::default() };
        rec.record(Entry { topic: "fluid/fields", sim_time: step as f64, data: field_bytes(&h, &[0.5; 300]) }).unwrap();
    }
    rec.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    bytes
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, failure_persistence: None, ..ProptestConfig::default() })]

    /// Cut, flipped or spliced recordings: the scan never panics and never calls a changed
    /// file intact; strict reading fails with the offset; `recover` of it either writes a
    /// file that reads back intact with the messages before the damage, or refuses.
    #[test]
    fn damaged_recordings_are_found(cut in any::<prop::sample::Index>(), flips in prop::collection::vec((any::<prop::sample::Index>(), 0u8..8), 0..3), splice in any::<bool>()) {
        let good = recording();
        let mut bad = good.clone();
        for (i, bit) in &flips {
            let i = i.index(bad.len());
            bad[i] ^= 1 << bit;
        }
        if splice {
            let at = cut.index(bad.len());
            bad.splice(at..at, b"\x05garbage".iter().copied());
        } else if flips.is_empty() || cut.index(4) == 0 {
            bad.truncate(cut.index(good.len()));
        }
        prop_assume!(bad != good);
        let s = catch_unwind(|| scan(&bad).damage).map_err(|_| TestCaseError::fail("scan panicked"))?;
        let d = s.ok_or_else(|| TestCaseError::fail("a damaged file scanned as intact"))?;
        prop_assert!(d.offset <= bad.len() as u64);
        readable(&d.cause).map_err(TestCaseError::fail)?;
        let dir = std::env::temp_dir().join(format!("bedload-fuzz-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (input, out) = (dir.join("bad.mcap"), dir.join("fixed.mcap"));
        std::fs::write(&input, &bad).unwrap();
        let err = read_all(&input).unwrap_err().to_string();
        prop_assert!(err.contains(&format!("at byte {}", d.offset)), "{}", err);
        if let Ok(r) = recover(&input, &out) {
            let back = read_all(&out).map_err(|e| TestCaseError::fail(format!("recovered file unreadable: {e}")))?;
            prop_assert_eq!(back.len() as u64, r.messages);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Cut or flipped checkpoint envelopes: an error that says what is wrong (a flip in the
    /// magic makes a file of the older, unchecked format: not covered).
    #[test]
    fn damaged_checkpoints_are_refused(cut in any::<prop::sample::Index>(), flip in any::<prop::sample::Index>(), bit in 0u8..8, truncate in any::<bool>()) {
        let e = transport::checkpoint_file::Envelope { role: "particle".into(), step: 7, scene_hash: 42 };
        let good = transport::checkpoint_file::seal(&e, &[3u8; 999]);
        let mut bad = good.clone();
        if truncate {
            bad.truncate(8 + cut.index(good.len() - 8));
        } else {
            let i = 8 + flip.index(good.len() - 8);
            bad[i] ^= 1 << bit;
        }
        let r = catch_unwind(|| transport::checkpoint_file::open(&bad).map(|_| ()))
            .map_err(|_| TestCaseError::fail("open panicked"))?;
        let msg = r.err().ok_or_else(|| TestCaseError::fail("a damaged checkpoint opened"))?;
        readable(&msg).map_err(TestCaseError::fail)?;
    }
}
