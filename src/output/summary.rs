//! The run summary: a JSON object written atomically at the end of a run, and
//! printed as the run's last lines in `key: value` form.
//!
//! Keys keep the order they were inserted in (serde_json's own map sorts them),
//! so the JSON and the printout read in the order the solver chose.

use super::atomic::write_atomic;
use anyhow::{Context, Result};
use serde::Serialize;
use serde_json::Value;
use std::fmt::Write as _;
use std::path::Path;

/// An ordered set of `key → JSON value`; inserting an existing key replaces its value in place.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Summary {
    entries: Vec<(String, Value)>,
}

impl Summary {
    pub fn new() -> Summary {
        Summary::default()
    }

    /// Sets `key` to `value` (anything serde can serialise). A non-finite float becomes `null`.
    pub fn insert(&mut self, key: &str, value: impl Serialize) -> Result<&mut Summary> {
        let v = serde_json::to_value(value).with_context(|| format!("summary entry `{key}` is not JSON"))?;
        match self.entries.iter_mut().find(|(k, _)| k == key) {
            Some(e) => e.1 = v,
            None => self.entries.push((key.to_string(), v)),
        }
        Ok(self)
    }

    /// The value of `key`, if set.
    pub fn get(&self, key: &str) -> Option<&Value> {
        self.entries.iter().find(|(k, _)| k == key).map(|(_, v)| v)
    }

    /// Pretty JSON object, keys in insertion order.
    pub fn to_json(&self) -> String {
        let mut s = String::from("{");
        for (i, (k, v)) in self.entries.iter().enumerate() {
            let sep = if i == 0 { "\n" } else { ",\n" };
            let value = serde_json::to_string_pretty(v)
                .expect("a JSON value serialises")
                .replace('\n', "\n  ");
            let key = serde_json::to_string(k).expect("a string serialises");
            let _ = write!(s, "{sep}  {key}: {value}");
        }
        s.push_str(if self.entries.is_empty() { "}\n" } else { "\n}\n" });
        s
    }

    /// Writes the JSON to `path` atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        write_atomic(path, self.to_json().as_bytes())
    }

    /// `key: value` lines; nested objects are flattened to `outer.inner`, arrays
    /// and strings are printed compactly, strings without quotes.
    pub fn to_lines(&self) -> String {
        let mut s = String::new();
        for (k, v) in &self.entries {
            flatten(&mut s, k, v);
        }
        s
    }

    /// Prints [`Summary::to_lines`] to standard output, after a line naming `path`.
    pub fn print(&self, path: &Path) {
        print!("summary ({}):\n{}", path.display(), self.to_lines());
    }
}

/// Reads a summary JSON back (as a generic value).
pub fn read_summary(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))
}

fn flatten(out: &mut String, key: &str, v: &Value) {
    match v {
        Value::Object(m) if !m.is_empty() => {
            for (k, v) in m {
                flatten(out, &format!("{key}.{k}"), v);
            }
        }
        Value::String(s) => {
            let _ = writeln!(out, "  {key}: {s}");
        }
        v => {
            let _ = writeln!(out, "  {key}: {v}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scratch::Scratch;

    fn sample() -> Summary {
        let mut s = Summary::new();
        s.insert("case", "dam_break").unwrap();
        s.insert("steps", 1200).unwrap();
        s.insert("ksp", serde_json::json!({"its_mean": 12.5, "reason": "CONVERGED_RTOL"}))
            .unwrap();
        s.insert("t_end", 1.5).unwrap();
        s.insert("frames", [0, 1, 2]).unwrap();
        s
    }

    #[test]
    fn json_keeps_insertion_order_and_parses() {
        let dir = Scratch::new("summary");
        let path = dir.join("summary.json");
        let s = sample();
        s.write(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let at = |k: &str| text.find(&format!("\"{k}\"")).unwrap();
        assert!(
            at("case") < at("steps") && at("steps") < at("ksp") && at("ksp") < at("t_end"),
            "{text}"
        );
        let v = read_summary(&path).unwrap();
        assert_eq!(v["ksp"]["its_mean"], 12.5);
        assert_eq!(v["frames"][2], 2);
        assert_eq!(v.as_object().unwrap().len(), 5);
    }

    #[test]
    fn lines_flatten_nested_objects() {
        assert_eq!(
            sample().to_lines(),
            "  case: dam_break\n  steps: 1200\n  ksp.its_mean: 12.5\n  ksp.reason: CONVERGED_RTOL\n  t_end: 1.5\n  frames: [0,1,2]\n"
        );
    }

    #[test]
    fn insert_replaces_in_place_and_nan_is_null() {
        let mut s = sample();
        s.insert("case", "other").unwrap();
        s.insert("bad", f64::NAN).unwrap();
        assert_eq!(s.to_lines().lines().next(), Some("  case: other"));
        assert_eq!(s.get("bad"), Some(&Value::Null));
        assert_eq!(Summary::new().to_json(), "{}\n");
        serde_json::from_str::<Value>(&s.to_json()).unwrap();
    }
}
