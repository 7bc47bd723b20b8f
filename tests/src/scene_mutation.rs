//! Structure-aware edits of scene files, shared by the fuzz tests (`tests/fuzz_inputs.rs`,
//! `tests/fuzz_commands.rs`): the leaves of a TOML table by path, and setting one.

/// Every leaf key path of a TOML table (`fluid.initial.kind`, …), in the table's order.
pub fn leaves(t: &toml::Table) -> Vec<String> {
    fn walk(t: &toml::Table, prefix: &str, out: &mut Vec<String>) {
        for (k, v) in t {
            let path = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            match v {
                toml::Value::Table(sub) => walk(sub, &path, out),
                _ => out.push(path),
            }
        }
    }
    let mut out = Vec::new();
    walk(t, "", &mut out);
    out
}

/// The table holding `path`'s leaf, and the leaf's name (the path must exist).
pub fn parent<'a>(t: &'a mut toml::Table, path: &str) -> (&'a mut toml::Table, String) {
    let mut parts: Vec<&str> = path.split('.').collect();
    let leaf = parts.pop().expect("a path").to_string();
    let mut cur = t;
    for p in parts {
        cur = cur.get_mut(p).and_then(|v| v.as_table_mut()).expect("a table on the path");
    }
    (cur, leaf)
}

/// A TOML value from its text (`"1e300"`, `"[1, 2]"`, `"\"x\""`).
pub fn value(text: &str) -> toml::Value {
    format!("x = {text}").parse::<toml::Table>().expect("a TOML value")["x"].clone()
}
