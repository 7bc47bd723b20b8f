//! Older scene files: the keys that moved to `[domain]` (the box, Re_τ and the driving used to
//! be written in the fluid and the particle sections, with nothing to say they agreed).
//!
//! [`domain_keys`] moves each one found into `[domain]` and returns one note per key moved.
//! Two keys that set the same domain value differently are an error that names both, so an
//! old scene whose fluid and particle boxes differed is refused instead of run inconsistently.

use schemas::ParamError;
use toml::{Table, Value};

/// How an old key's value becomes `[domain]` entries.
#[derive(Clone, Copy)]
enum Moved {
    /// The same value under another name.
    Same(&'static str),
    /// `[lx, ly, lz]` (`prescribed_flow.lengths`).
    Lengths,
    /// A G vector (`particles.physics.g`): a pressure-gradient forcing.
    GradientVector,
    /// G along x (`prescribed_flow.g`): a pressure-gradient forcing (g, 0, 0).
    GradientX,
}

/// (section path, old key, where it went).
const MOVED: &[(&str, &str, Moved)] = &[
    ("fluid", "re_tau", Moved::Same("re_tau")),
    ("fluid", "lx", Moved::Same("lx")),
    ("fluid", "ly", Moved::Same("ly")),
    ("fluid", "z1", Moved::Same("lz")),
    ("fluid", "forcing", Moved::Same("forcing")),
    ("particles.physics", "re_tau", Moved::Same("re_tau")),
    ("particles.physics", "g", Moved::GradientVector),
    ("particles.bed", "lx", Moved::Same("lx")),
    ("particles.bed", "ly", Moved::Same("ly")),
    ("particles.bed", "lz", Moved::Same("lz")),
    ("prescribed_flow", "re_tau", Moved::Same("re_tau")),
    ("prescribed_flow", "g", Moved::GradientX),
    ("prescribed_flow", "lengths", Moved::Lengths),
];

fn section<'a>(table: &'a mut Table, path: &str) -> Option<&'a mut Table> {
    path.split('.').try_fold(table, |t, k| t.get_mut(k)?.as_table_mut())
}

fn gradient(g: Value) -> Value {
    let mut t = Table::new();
    t.insert("kind".into(), Value::String("pressure_gradient".into()));
    t.insert("g".into(), g);
    Value::Table(t)
}

/// Numbers compare by value (`1` = `1.0`), tables and arrays element by element.
fn same(a: &Value, b: &Value) -> bool {
    let num = |v: &Value| match v {
        Value::Integer(i) => Some(*i as f64),
        Value::Float(f) => Some(*f),
        _ => None,
    };
    match (a, b) {
        (Value::Array(x), Value::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(p, q)| same(p, q)),
        (Value::Table(x), Value::Table(y)) => {
            x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same(v, w)))
        }
        _ => match (num(a), num(b)) {
            (Some(p), Some(q)) => p == q,
            _ => a == b,
        },
    }
}

/// The `[domain]` entries an old key's value stands for.
fn entries(how: Moved, key: &str, v: Value) -> Result<Vec<(&'static str, Value)>, ParamError> {
    Ok(match how {
        Moved::Same(k) => vec![(k, v)],
        Moved::GradientVector => vec![("forcing", gradient(v))],
        Moved::GradientX => vec![("forcing", gradient(Value::Array(vec![v, Value::Float(0.0), Value::Float(0.0)])))],
        Moved::Lengths => match v {
            Value::Array(l) if l.len() == 3 => ["lx", "ly", "lz"].into_iter().zip(l).collect(),
            other => return Err(ParamError::new(key, other, "three lengths [lx, ly, lz] (now domain.lx, ly, lz)")),
        },
    })
}

/// Moves the keys of [`MOVED`] found in `table` into its `[domain]`; `fluid.z0` (the floor,
/// now always z = 0) is dropped when it is 0 and refused otherwise. Returns a note per key.
pub fn domain_keys(table: &mut Table) -> Result<Vec<String>, ParamError> {
    let mut notes = Vec::new();
    if let Some(f) = section(table, "fluid")
        && let Some(z0) = f.remove("z0")
    {
        if !same(&z0, &Value::Float(0.0)) {
            return Err(ParamError::new("fluid.z0", z0, "0: the floor is z = 0 and the height domain.lz"));
        }
        notes.push("`fluid.z0` = 0 dropped (the floor is always z = 0)".to_string());
    }
    // Where each domain entry came from: the [domain] table itself, or an old key.
    let mut from: Vec<(String, String)> = Vec::new();
    let old_layout = !table.contains_key("domain");
    let mut domain = match table.remove("domain") {
        Some(Value::Table(d)) => d,
        Some(other) => return Err(ParamError::new("domain", other, "a table")),
        None => Table::new(),
    };
    // An older file's sections each ran on their own defaults where they wrote nothing: those
    // count as written, so that a value one section set and another left at its default is
    // the disagreement it was (e.g. `fluid.re_tau = 395` under a DEM at Re_τ = 180).
    let implied = if old_layout { implied_defaults(table) } else { Vec::new() };
    from.extend(domain.keys().map(|k| (k.clone(), format!("domain.{k}"))));
    for &(path, key, how) in MOVED {
        let Some(v) = section(table, path).and_then(|s| s.remove(key)) else { continue };
        let old = format!("{path}.{key}");
        for (entry, value) in entries(how, &old, v)? {
            match domain.get(entry) {
                Some(have) if !same(have, &value) => {
                    let (_, src) = from.iter().find(|(e, _)| *e == entry).expect("recorded");
                    return Err(ParamError::new(
                        &old,
                        value,
                        format!("equal to `{src}` = {have}: both set domain.{entry}; write it once, in [domain]"),
                    ));
                }
                Some(_) => {}
                None => {
                    domain.insert(entry.into(), value);
                    from.push((entry.into(), old.clone()));
                }
            }
        }
        notes.push(format!("`{old}` moved to [domain]"));
    }
    for (key, entry, value) in implied {
        match domain.get(entry) {
            Some(have) if !same(have, &value) => {
                let (_, src) = from.iter().find(|(e, _)| e == entry).expect("recorded");
                return Err(ParamError::new(
                    key,
                    format!("{value} (its default: the key is absent)"),
                    format!("equal to `{src}` = {have}: both set domain.{entry}; write it once, in [domain]"),
                ));
            }
            Some(_) => {}
            None => {
                domain.insert(entry.into(), value);
                from.push((entry.into(), format!("{key} (default)")));
            }
        }
    }
    if old_layout && !notes.is_empty() {
        pin_particle_count(table, &domain, &mut notes);
    }
    if !domain.is_empty() || !notes.is_empty() {
        table.insert("domain".into(), Value::Table(domain));
    }
    Ok(notes)
}

/// The old defaults of the domain keys a present solver section did not write: (old key,
/// domain entry, value). The paper's box, Re_τ = 180 and G = (1, 0, 0) for `[fluid]` and
/// `[particles]`, 1 × 1 × 1 for `[prescribed_flow]`. Called before the keys move.
fn implied_defaults(table: &Table) -> Vec<(String, &'static str, Value)> {
    use std::f64::consts::PI;
    let g = |x: f64| gradient(Value::Array(vec![Value::Float(x), Value::Float(0.0), Value::Float(0.0)]));
    let (lx, ly, lz) = (Value::Float(4.0 * PI), Value::Float(4.0 * PI / 3.0), Value::Float(1.31));
    let one = Value::Float(1.0);
    // (solver section, table of the key, key, domain entry, old default)
    let rows: [(&str, &str, &str, &'static str, Value); 13] = [
        ("fluid", "fluid", "re_tau", "re_tau", Value::Float(180.0)),
        ("fluid", "fluid", "lx", "lx", lx.clone()),
        ("fluid", "fluid", "ly", "ly", ly.clone()),
        ("fluid", "fluid", "z1", "lz", lz.clone()),
        ("fluid", "fluid", "forcing", "forcing", g(1.0)),
        ("particles", "particles.physics", "re_tau", "re_tau", Value::Float(180.0)),
        ("particles", "particles.physics", "g", "forcing", g(1.0)),
        ("particles", "particles.bed", "lx", "lx", lx),
        ("particles", "particles.bed", "ly", "ly", ly),
        ("particles", "particles.bed", "lz", "lz", lz),
        ("prescribed_flow", "prescribed_flow", "re_tau", "re_tau", Value::Float(180.0)),
        ("prescribed_flow", "prescribed_flow", "g", "forcing", g(1.0)),
        ("prescribed_flow", "prescribed_flow", "lengths", "lx", one),
    ];
    let mut out = Vec::new();
    for (solver, path, key, entry, value) in rows {
        let written = section_of(table, path).is_some_and(|t| t.contains_key(key));
        if section_of(table, solver).is_none() || written {
            continue;
        }
        if key == "lengths" {
            for e in ["lx", "ly", "lz"] {
                out.push((format!("{path}.lengths"), e, Value::Float(1.0)));
            }
        } else {
            out.push((format!("{path}.{key}"), entry, value));
        }
    }
    out
}

fn section_of<'a>(table: &'a Table, path: &str) -> Option<&'a Table> {
    path.split('.').try_fold(table, |t, k| t.get(k)?.as_table())
}

/// An older file's `bed.depth` gave the count at a bulk packing of 0.6 (now the wanted mean
/// bed surface, `particle_proc::params::SURFACE_PACKING`): the count it gave is written
/// as `bed.n_particles`, so that the old scene runs (and replays) the same bed.
fn pin_particle_count(table: &mut Table, domain: &Table, notes: &mut Vec<String>) {
    let num = |t: Option<&Value>, default: f64| match t {
        Some(Value::Float(f)) => *f,
        Some(Value::Integer(i)) => *i as f64,
        _ => default,
    };
    let Some(p) = table.get_mut("particles").and_then(Value::as_table_mut) else { return };
    let d = num(p.get("physics").and_then(|s| s.get("d_p")), 0.025);
    let bed = p.entry("bed").or_insert_with(|| Value::Table(Table::new()));
    let Some(bed) = bed.as_table_mut() else { return };
    if bed.contains_key("n_particles") {
        return;
    }
    let (lx, ly) =
        (num(domain.get("lx"), 4.0 * std::f64::consts::PI), num(domain.get("ly"), 4.0 * std::f64::consts::PI / 3.0));
    let n = (0.6 * lx * ly * num(bed.get("depth"), 0.31) / particle_proc::params::volume(d)).round() as i64;
    bed.insert("n_particles".into(), Value::Integer(n));
    notes.push(format!("`particles.bed.depth` of an older file pinned as `particles.bed.n_particles` = {n}"));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn migrate(text: &str) -> Result<(Table, Vec<String>), ParamError> {
        let mut t: Table = toml::from_str(text).unwrap();
        let notes = domain_keys(&mut t)?;
        Ok((t, notes))
    }

    #[test]
    fn old_keys_move_to_domain() {
        let (t, notes) = migrate(
            "[fluid]\nlx = 0.5\nz0 = 0.0\nz1 = 1.1\n[fluid.forcing]\nkind = 'pressure_gradient'\ng = [1.0, 0.0, 0.0]\n\
             [particles.physics]\ng = [1, 0, 0]\nshields = 0.05\n[particles.bed]\nlx = 0.5\nlz = 1.1\n",
        )
        .unwrap();
        let d = t["domain"].as_table().unwrap();
        assert_eq!((d["lx"].as_float(), d["lz"].as_float()), (Some(0.5), Some(1.1)));
        assert_eq!(d["forcing"]["kind"].as_str(), Some("pressure_gradient"));
        assert!(t["fluid"].get("lx").is_none() && t["particles"]["bed"].get("lx").is_none());
        assert_eq!(t["particles"]["physics"]["shields"].as_float(), Some(0.05));
        assert_eq!(notes.len(), 8, "{notes:?}");
        assert!(notes.iter().any(|n| n.contains("particles.bed.lz")));
        // the count an old depth gave (bulk packing 0.6, default depth 0.31) is pinned
        let n = (0.6 * 0.5 * 4.0 * std::f64::consts::PI / 3.0 * 0.31 / particle_proc::params::volume(0.025)).round();
        assert_eq!(t["particles"]["bed"]["n_particles"].as_integer(), Some(n as i64));
    }

    #[test]
    fn two_keys_that_disagree_are_named_both() {
        let e = migrate("[fluid]\nlx = 0.5\n[particles.bed]\nlx = 0.6\n").unwrap_err();
        assert_eq!(e.key, "particles.bed.lx");
        assert!(e.allowed.contains("`fluid.lx` = 0.5"), "{e}");
        let e = migrate("[domain]\nre_tau = 180.0\n[fluid]\nre_tau = 395.0\n").unwrap_err();
        assert!(e.key == "fluid.re_tau" && e.allowed.contains("`domain.re_tau` = 180"), "{e}");
        let e = migrate("[fluid]\nz0 = -1.0\n").unwrap_err();
        assert_eq!(e.key, "fluid.z0");
        let (t, _) = migrate("[prescribed_flow]\nlengths = [1.0, 0.5, 1.2]\ng = 2.0\n").unwrap();
        assert_eq!(t["domain"]["ly"].as_float(), Some(0.5));
        assert_eq!(t["domain"]["forcing"]["g"][0].as_float(), Some(2.0));
        assert!(migrate("[prescribed_flow]\nlengths = [1.0, 0.5]\n").is_err());
    }

    #[test]
    fn a_key_left_at_its_default_in_one_section_counts() {
        // the old DEM ran at its default Re_τ = 180 under a fluid at 395: refused
        let e = migrate("[fluid]\nre_tau = 395.0\n[particles.bed]\ndepth = 0.1\n").unwrap_err();
        assert!(e.key == "particles.physics.re_tau" && e.allowed.contains("`fluid.re_tau` = 395"), "{e}");
        // the old prescribed box was 1 × 1 × 1 by default: kept
        let (t, _) = migrate("[prescribed_flow]\nre_tau = 180.0\n[external_particles]\n").unwrap();
        assert_eq!((t["domain"]["lx"].as_float(), t["domain"]["lz"].as_float()), (Some(1.0), Some(1.0)));
        // a file with [domain] and one old key left is not pinned
        let (t, notes) = migrate("[domain]\nlx = 1.0\n[fluid]\nz0 = 0.0\n[particles.bed]\ndepth = 0.1\n").unwrap();
        assert!(t["particles"]["bed"].get("n_particles").is_none() && notes.len() == 1, "{notes:?}");
    }

    #[test]
    fn a_new_scene_is_untouched() {
        let text = "[domain]\nlx = 0.5\n[fluid]\norder = 5\n";
        let (t, notes) = migrate(text).unwrap();
        assert!(notes.is_empty());
        assert_eq!(t, toml::from_str::<Table>(text).unwrap());
    }
}
