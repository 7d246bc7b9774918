//! A CSV time series: a header fixed at creation, one row per step (or per
//! `every` steps).
//!
//! Crash safety, by rewrite-and-rename: rows are buffered in memory and, at
//! each flush, the file on disk is copied to a temporary, the buffered rows
//! appended, the temporary synced and renamed over the CSV ([`AtomicFile::copy_of`]).
//! The CSV on disk is therefore always a header plus whole rows; a crash loses
//! at most the rows since the last flush, never leaves a partial row. Appending
//! in place with `fsync` was rejected: a crash in the middle of a write (or a
//! full disk) leaves a torn last line that breaks parsers.
//!
//! The copy costs O(file size) per flush, so flushes are throttled: at most one
//! every `flush_interval` (5 s by default) and never more often than 20 times
//! the last flush's duration (the copy takes ≤ 5 % of wall time however big the
//! file grows); a 4 MiB backlog flushes anyway, to bound memory.
//!
//! Written by hand rather than with the `csv` crate: every field is a number
//! or a fixed column name (nothing to quote), and the work is the crash-safe
//! flushing above, which a CSV writer does not do.

use super::atomic::{write_atomic, AtomicFile};
use anyhow::{ensure, Context, Result};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The columns every solver run writes first, in this order; case metrics follow.
pub const SOLVER_COLUMNS: &[&str] = &[
    "step",
    "t",
    "dt",
    "ksp_its",
    "ksp_residual",
    "ksp_reason",
    "setup_s",
    "solve_s",
    "step_s",
];

/// Backlog size that forces a flush.
const MAX_PENDING: usize = 4 << 20;

/// One cell of a row.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    F(f64),
    I(i64),
    S(String),
}

impl From<f64> for Value {
    fn from(x: f64) -> Value {
        Value::F(x)
    }
}
impl From<i64> for Value {
    fn from(x: i64) -> Value {
        Value::I(x)
    }
}
impl From<i32> for Value {
    fn from(x: i32) -> Value {
        Value::I(x as i64)
    }
}
impl From<u32> for Value {
    fn from(x: u32) -> Value {
        Value::I(x as i64)
    }
}
impl From<u64> for Value {
    fn from(x: u64) -> Value {
        Value::I(x as i64)
    }
}
impl From<usize> for Value {
    fn from(x: usize) -> Value {
        Value::I(x as i64)
    }
}
impl From<&str> for Value {
    fn from(x: &str) -> Value {
        Value::S(x.to_string())
    }
}
impl From<String> for Value {
    fn from(x: String) -> Value {
        Value::S(x)
    }
}

/// `SOLVER_COLUMNS` followed by `metrics`.
pub fn columns_with(metrics: &[&str]) -> Vec<String> {
    SOLVER_COLUMNS.iter().chain(metrics).map(|s| s.to_string()).collect()
}

/// A CSV file being filled row by row.
pub struct TimeSeries {
    path: PathBuf,
    columns: Vec<String>,
    every: u64,
    pending: String,
    rows: u64,
    flush_interval: Duration,
    last_flush: Instant,
    last_cost: Duration,
}

impl TimeSeries {
    /// Creates `path` holding only the header `columns` (names unique, non-empty).
    pub fn create<S: AsRef<str>>(path: &Path, columns: &[S]) -> Result<TimeSeries> {
        let columns: Vec<String> = columns.iter().map(|c| c.as_ref().to_string()).collect();
        ensure!(
            !columns.is_empty(),
            "{}: a time series needs at least one column",
            path.display()
        );
        for (i, c) in columns.iter().enumerate() {
            ensure!(!c.trim().is_empty(), "{}: column {i} has no name", path.display());
            ensure!(
                !columns[..i].contains(c),
                "{}: column `{c}` given twice",
                path.display()
            );
        }
        let header = columns.iter().map(|c| quote(c)).collect::<Vec<_>>().join(",") + "\n";
        write_atomic(path, header.as_bytes())?;
        Ok(TimeSeries {
            path: path.to_path_buf(),
            columns,
            every: 1,
            pending: String::new(),
            rows: 0,
            flush_interval: Duration::from_secs(5),
            last_flush: Instant::now(),
            last_cost: Duration::ZERO,
        })
    }

    /// Keeps one row every `n` steps (see [`TimeSeries::due`]).
    pub fn every(mut self, n: u64) -> TimeSeries {
        self.every = n.max(1);
        self
    }

    /// Sets the shortest time between two flushes (zero: flush every row, unthrottled).
    pub fn flush_interval(mut self, d: Duration) -> TimeSeries {
        self.flush_interval = d;
        self
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// Rows given so far (flushed or not).
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// True when `step` is one of the steps to keep (a multiple of `every`).
    pub fn due(&self, step: u64) -> bool {
        step % self.every == 0
    }

    /// Adds one row, one value per column; flushes when a flush is due.
    pub fn row(&mut self, values: &[Value]) -> Result<()> {
        ensure!(
            values.len() == self.columns.len(),
            "{}: row {} has {} values for {} columns",
            self.path.display(),
            self.rows + 1,
            values.len(),
            self.columns.len()
        );
        for (i, v) in values.iter().enumerate() {
            if i > 0 {
                self.pending.push(',');
            }
            match v {
                Value::F(x) => self.pending.push_str(&format_f64(*x)),
                Value::I(x) => self.pending.push_str(&x.to_string()),
                Value::S(s) => self.pending.push_str(&quote(s)),
            }
        }
        self.pending.push('\n');
        self.rows += 1;
        let since = self.last_flush.elapsed();
        let throttle = self.flush_interval.max(self.last_cost * 20);
        if self.pending.len() >= MAX_PENDING || self.flush_interval.is_zero() || since >= throttle {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes the buffered rows now (atomically: copy, append, rename).
    pub fn flush(&mut self) -> Result<()> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let start = Instant::now();
        let mut f = AtomicFile::copy_of(&self.path)?;
        f.write_all(self.pending.as_bytes())
            .with_context(|| format!("cannot append to {}", self.path.display()))?;
        f.commit()?;
        self.pending.clear();
        self.last_flush = Instant::now();
        self.last_cost = self.last_flush - start;
        Ok(())
    }

    /// Flushes the last rows; call at the end of a run to see errors.
    pub fn finish(mut self) -> Result<()> {
        self.flush()
    }
}

impl Drop for TimeSeries {
    /// Best-effort flush of the last rows (a run ended by an error still keeps them).
    fn drop(&mut self) {
        let _ = self.flush();
    }
}

/// Shortest round-trip form; plain decimals for ordinary magnitudes, exponent otherwise.
fn format_f64(x: f64) -> String {
    if x == 0.0 || !x.is_finite() || (1e-4..1e15).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// RFC 4180 quoting when a field holds a comma, a quote, a line break or edge spaces.
fn quote(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) || s.trim() != s {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scratch::Scratch;

    #[test]
    fn header_then_rows() {
        let dir = Scratch::new("csv-rows");
        let path = dir.join("timeseries.csv");
        let mut ts = TimeSeries::create(&path, &columns_with(&["e_kin"]))
            .unwrap()
            .flush_interval(Duration::ZERO);
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            SOLVER_COLUMNS.join(",") + ",e_kin\n"
        );
        let row = |k: u64| -> Vec<Value> {
            vec![
                k.into(),
                (k as f64 * 1e-3).into(),
                1e-3.into(),
                12.into(),
                3.5e-9.into(),
                "CONVERGED_RTOL".into(),
                0.01.into(),
                0.02.into(),
                0.05.into(),
                f64::NAN.into(),
            ]
        };
        ts.row(&row(1)).unwrap();
        ts.row(&row(2)).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[2], "2,0.002,0.001,12,3.5e-9,CONVERGED_RTOL,0.01,0.02,0.05,NaN");
        assert!(lines.iter().all(|l| l.split(',').count() == 10));
    }

    #[test]
    fn rows_wait_for_the_flush_interval_and_drop_flushes() {
        let dir = Scratch::new("csv-throttle");
        let path = dir.join("ts.csv");
        let mut ts = TimeSeries::create(&path, &["t"])
            .unwrap()
            .flush_interval(Duration::from_secs(3600));
        for k in 0..10 {
            ts.row(&[(k as f64).into()]).unwrap();
        }
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "t\n",
            "nothing appended before the interval"
        );
        drop(ts);
        assert_eq!(std::fs::read_to_string(&path).unwrap().lines().count(), 11);
    }

    #[test]
    fn wrong_width_and_bad_headers_are_refused() {
        let d = Scratch::new("csv-width");
        let mut ts = TimeSeries::create(&d.join("ts.csv"), &["a", "b"]).unwrap();
        let e = ts.row(&[1.0.into()]).unwrap_err().to_string();
        assert!(e.contains("ts.csv") && e.contains("1 values for 2 columns"), "{e}");
        assert!(TimeSeries::create(&d.join("x.csv"), &["a", "a"]).is_err());
        assert!(TimeSeries::create(&d.join("y.csv"), &["a", " "]).is_err());
        assert!(TimeSeries::create::<&str>(&d.join("z.csv"), &[]).is_err());
    }

    #[test]
    fn strings_are_quoted() {
        let dir = Scratch::new("csv-quote");
        let path = dir.join("ts.csv");
        let mut ts = TimeSeries::create(&path, &["note", "x,y"]).unwrap();
        ts.row(&["say \"hi\", twice".into(), 1.into()]).unwrap();
        ts.finish().unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "note,\"x,y\"\n\"say \"\"hi\"\", twice\",1\n"
        );
    }

    #[test]
    fn every_selects_steps() {
        let dir = Scratch::new("csv-every");
        let ts = TimeSeries::create(&dir.join("ts.csv"), &["t"]).unwrap().every(10);
        assert!(ts.due(0) && ts.due(20) && !ts.due(5));
    }

    #[test]
    fn floats_round_trip() {
        for x in [
            0.0,
            1.0,
            -2.5,
            1e-4,
            9.99e-5,
            1.234567890123e14,
            1e15,
            1e-300,
            f64::MIN_POSITIVE,
            0.1 + 0.2,
        ] {
            assert_eq!(format_f64(x).parse::<f64>().unwrap(), x, "{}", format_f64(x));
        }
        assert_eq!(format_f64(1e-7), "1e-7");
    }
}
