//! The one error type of every parameter validation pass: key path, value, allowed range.

use std::fmt;

/// An invalid input parameter. `key` is the full path as the user wrote it
/// (`particles.collision.e_n`), `value` its value as text, `allowed` the admissible range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ParamError {
    pub key: String,
    pub value: String,
    pub allowed: String,
}

impl ParamError {
    pub fn new(key: impl Into<String>, value: impl fmt::Display, allowed: impl Into<String>) -> Self {
        Self { key: key.into(), value: compact_numbers(&value.to_string()), allowed: compact_numbers(&allowed.into()) }
    }

    /// Prefix the key with a section name: `collision.e_n` → `particles.collision.e_n`.
    /// Keys of the scene's `[domain]` (`domain.lx`), which every section reads, are full paths
    /// already and stay as they are.
    pub fn within(mut self, section: &str) -> Self {
        if !self.key.starts_with("domain.") {
            self.key = format!("{section}.{}", self.key);
        }
        self
    }
}

/// `text` with every number of more than 17 digits (an f64 such as 1e300 printed in full)
/// written in scientific notation, so that messages stay readable.
pub fn compact_numbers(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        if !b[i].is_ascii_digit() {
            let c = text[i..].chars().next().expect("a char");
            out.push(c);
            i += c.len_utf8();
            continue;
        }
        let start = i;
        while i < b.len() && (b[i].is_ascii_digit() || b[i] == b'.' && b.get(i + 1).is_some_and(u8::is_ascii_digit)) {
            i += 1;
        }
        let digits = text[start..i].bytes().filter(u8::is_ascii_digit).count();
        match text[start..i].parse::<f64>() {
            Ok(v) if digits > 17 => out.push_str(&format!("{v:e}")),
            _ => out.push_str(&text[start..i]),
        }
    }
    out
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid `{}` = {}: allowed {}", self.key, self.value, self.allowed)
    }
}

/// Checks used by every validation pass, so that all messages read alike.
pub mod check {
    use super::ParamError;

    /// `v > 0` and finite.
    pub fn positive(key: &str, v: f64) -> Result<f64, ParamError> {
        if v.is_finite() && v > 0.0 { Ok(v) } else { Err(ParamError::new(key, v, "a finite value > 0")) }
    }

    /// `v >= 0` and finite.
    pub fn non_negative(key: &str, v: f64) -> Result<f64, ParamError> {
        if v.is_finite() && v >= 0.0 { Ok(v) } else { Err(ParamError::new(key, v, "a finite value >= 0")) }
    }

    /// `lo <= v <= hi`.
    pub fn in_closed(key: &str, v: f64, lo: f64, hi: f64) -> Result<f64, ParamError> {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(ParamError::new(key, v, format!("[{lo}, {hi}]")))
        }
    }

    /// `lo < v <= hi`.
    pub fn in_left_open(key: &str, v: f64, lo: f64, hi: f64) -> Result<f64, ParamError> {
        if v.is_finite() && v > lo && v <= hi { Ok(v) } else { Err(ParamError::new(key, v, format!("({lo}, {hi}]"))) }
    }

    /// An integer in `lo..=hi`.
    pub fn int_in(key: &str, v: i64, lo: i64, hi: i64) -> Result<i64, ParamError> {
        if (lo..=hi).contains(&v) { Ok(v) } else { Err(ParamError::new(key, v, format!("an integer in {lo}..={hi}"))) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_names_key_value_and_range() {
        let e = check::in_left_open("e_n", 1.5, 0.0, 1.0).unwrap_err().within("particles.collision");
        assert_eq!(e.to_string(), "invalid `particles.collision.e_n` = 1.5: allowed (0, 1]");
        assert!(check::positive("d_p", f64::NAN).is_err());
        assert!(check::positive("d_p", 0.0).is_err());
        assert_eq!(check::int_in("n", 17, 2, 16).unwrap_err().allowed, "an integer in 2..=16");
    }

    #[test]
    fn long_numbers_are_written_in_scientific_notation() {
        let big = format!("{}", 1e300);
        assert_eq!(
            compact_numbers(&format!("x = {big}, y = 2.5, z = 123456789012345678")),
            "x = 1e300, y = 2.5, z = 1.2345678901234568e17"
        );
        assert_eq!(compact_numbers("step 20000 of 30000 (0.25 µs)"), "step 20000 of 30000 (0.25 µs)");
        assert_eq!(
            ParamError::new("run.dt", 1e300, "(0, 10]").to_string(),
            "invalid `run.dt` = 1e300: allowed (0, 10]"
        );
    }
}
