//! Names, units and meanings of a solver's per-step diagnostics (docs/design.md,
//! "Diagnostics").
//!
//! Only the values travel with every status ([`Diagnostics`](crate::solver::Diagnostics));
//! the description travels once, in the `message` of the solver's `Ready` status, as one line
//! per slot, `name<TAB>unit<TAB>description`. A solver in any language describes its slots
//! that way; the coupler names the values in the recording and `summary.json` and writes a
//! JSON Schema for each status channel from it.

use crate::solver::N_DIAGNOSTICS;
use crate::wire::MESSAGE_LEN;

/// One diagnostic slot of a solver. Units are the scene's: lengths in H, velocities in U_τ,
/// times in H/U_τ, the fluid's density 1; `1` marks a number without dimension, `count` an
/// integer count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Diagnostic {
    pub name: &'static str,
    pub unit: &'static str,
    pub description: &'static str,
}

/// A slot as described by a solver over the wire (owned: it may come from another process).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Described {
    pub name: String,
    pub unit: String,
    pub description: String,
}

/// Why a description cannot be sent or read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DescribeError {
    #[error("{n} diagnostic slots described: at most {N_DIAGNOSTICS}")]
    TooMany { n: usize },
    #[error("the description of the diagnostics is {len} bytes: at most {MESSAGE_LEN} (shorten the descriptions)")]
    TooLong { len: usize },
    #[error(
        "diagnostic {index}: name {name:?} must be 1-32 characters of a-z, 0-9 and _, starting with a letter, \
         and unique"
    )]
    BadName { index: usize, name: String },
    #[error("diagnostic {index} ({name}): a unit and a description without tabs or line breaks are required")]
    BadText { index: usize, name: String },
    #[error("line {line} of the description has {fields} tab-separated fields: name, unit, description expected")]
    BadLine { line: usize, fields: usize },
}

fn valid_name(name: &str) -> bool {
    (1..=32).contains(&name.len())
        && name.starts_with(|c: char| c.is_ascii_lowercase())
        && name.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
}

fn check(slots: &[(&str, &str, &str)]) -> Result<(), DescribeError> {
    if slots.len() > N_DIAGNOSTICS {
        return Err(DescribeError::TooMany { n: slots.len() });
    }
    for (index, (name, unit, description)) in slots.iter().enumerate() {
        if !valid_name(name) || slots[..index].iter().any(|s| s.0 == *name) {
            return Err(DescribeError::BadName { index, name: name.to_string() });
        }
        let clean = |s: &str| !s.is_empty() && !s.contains(['\t', '\n', '\r']);
        if !clean(unit) || !clean(description) {
            return Err(DescribeError::BadText { index, name: name.to_string() });
        }
    }
    Ok(())
}

/// The `Ready` status message describing `slots`; an error if it would not fit the message.
pub fn encode(slots: &[Diagnostic]) -> Result<String, DescribeError> {
    check(&slots.iter().map(|d| (d.name, d.unit, d.description)).collect::<Vec<_>>())?;
    let text: String = slots.iter().map(|d| format!("{}\t{}\t{}\n", d.name, d.unit, d.description)).collect();
    if text.len() > MESSAGE_LEN {
        return Err(DescribeError::TooLong { len: text.len() });
    }
    Ok(text)
}

/// Inverse of [`encode`], with the same checks (the text may come from any solver).
pub fn decode(text: &str) -> Result<Vec<Described>, DescribeError> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let parts: Vec<&str> = line.split('\t').collect();
        let [name, unit, description] = parts[..] else {
            return Err(DescribeError::BadLine { line: i + 1, fields: parts.len() });
        };
        out.push(Described { name: name.into(), unit: unit.into(), description: description.into() });
    }
    check(&out.iter().map(|d| (d.name.as_str(), d.unit.as_str(), d.description.as_str())).collect::<Vec<_>>())?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SLOTS: [Diagnostic; 2] = [
        Diagnostic { name: "cfl", unit: "1", description: "largest Courant number" },
        Diagnostic { name: "wall_shear", unit: "U_tau^2", description: "mean ν ∂u/∂z at the bed" },
    ];

    #[test]
    fn round_trip() {
        let text = encode(&SLOTS).unwrap();
        assert_eq!(text, "cfl\t1\tlargest Courant number\nwall_shear\tU_tau^2\tmean ν ∂u/∂z at the bed\n");
        let back = decode(&text).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!((back[1].name.as_str(), back[1].unit.as_str()), ("wall_shear", "U_tau^2"));
        assert_eq!(decode("").unwrap(), vec![]);
    }

    #[test]
    fn refuses_what_a_reader_could_not_name() {
        let bad = |name| [Diagnostic { name, unit: "1", description: "x" }];
        assert!(matches!(encode(&bad("Cfl")), Err(DescribeError::BadName { index: 0, .. })));
        assert!(matches!(encode(&bad("")), Err(DescribeError::BadName { .. })));
        assert!(matches!(encode(&[SLOTS[0], SLOTS[0]]), Err(DescribeError::BadName { index: 1, .. })));
        let tab = [Diagnostic { name: "a", unit: "1", description: "x\ty" }];
        assert!(matches!(encode(&tab), Err(DescribeError::BadText { .. })));
        let description: &'static str = Box::leak("x".repeat(MESSAGE_LEN).into_boxed_str());
        let long = [Diagnostic { name: "a", unit: "1", description }];
        assert!(matches!(encode(&long), Err(DescribeError::TooLong { .. })));
        assert_eq!(decode("cfl\t1"), Err(DescribeError::BadLine { line: 1, fields: 2 }));
        assert!(matches!(decode(&"a\t1\tx\n".repeat(9)), Err(DescribeError::TooMany { n: 9 })));
    }
}
