//! Progress of a run on standard error.
//!
//! On a terminal: one line redrawn in place (carriage return) at most every
//! 0.25 s, with a bar, the percentage of simulated time, step, `dt`, steps per
//! second and the ETA. Elsewhere (a log file, CI): a plain line at every 5 % of
//! simulated time and at least every 30 s of wall time. [`Progress::update`]
//! costs one clock read and two comparisons unless a line is due, so it can be
//! called every step.
//!
//! Kept by hand rather than `indicatif`: indicatif draws nothing when standard
//! error is not a terminal, where a CI log needs the plain lines above, and a
//! test reading its output needs a terminal emulation (`TermLike`) where this
//! writes to any `Write` ([`Progress::to_writer`]); the redraw here is one
//! `format!` and a `\r`.

use std::io::{IsTerminal, Stderr, Write};
use std::time::{Duration, Instant};

/// How progress is shown.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProgressMode {
    /// `Bar` when standard error is a terminal, `Lines` otherwise.
    Auto,
    Bar,
    Lines,
    Off,
}

const BAR_WIDTH: usize = 24;
const REDRAW: Duration = Duration::from_millis(250);
const LINE_EVERY: Duration = Duration::from_secs(30);
const LINE_FRACTION: f64 = 0.05;

/// Reports the advance of simulated time from `t0` to `t_end`.
pub struct Progress<W: Write = Stderr> {
    out: W,
    mode: ProgressMode,
    t0: f64,
    t_end: f64,
    started: Instant,
    last_print: Instant,
    last_step: u64,
    first_step: Option<u64>,
    /// The next plain line is due at `next_mark × LINE_FRACTION` of the run.
    next_mark: u32,
    drawn: bool,
}

impl Progress<Stderr> {
    /// Progress on standard error, a bar on a terminal and lines elsewhere.
    pub fn new(t0: f64, t_end: f64) -> Progress<Stderr> {
        Progress::with_mode(ProgressMode::Auto, t0, t_end)
    }

    pub fn with_mode(mode: ProgressMode, t0: f64, t_end: f64) -> Progress<Stderr> {
        let err = std::io::stderr();
        let mode = match mode {
            ProgressMode::Auto if err.is_terminal() => ProgressMode::Bar,
            ProgressMode::Auto => ProgressMode::Lines,
            m => m,
        };
        Progress::to_writer(err, mode, t0, t_end)
    }
}

impl<W: Write> Progress<W> {
    /// Progress written to `out`; `Auto` is taken as `Lines`.
    pub fn to_writer(out: W, mode: ProgressMode, t0: f64, t_end: f64) -> Progress<W> {
        let mode = if mode == ProgressMode::Auto {
            ProgressMode::Lines
        } else {
            mode
        };
        let now = Instant::now();
        Progress {
            out,
            mode,
            t0,
            t_end,
            started: now,
            last_print: now,
            last_step: 0,
            first_step: None,
            next_mark: 1,
            drawn: false,
        }
    }

    pub fn mode(&self) -> ProgressMode {
        self.mode
    }

    /// Call after each step with the step number, the new time and the step's `dt`.
    pub fn update(&mut self, step: u64, t: f64, dt: f64) {
        if self.mode != ProgressMode::Off {
            self.update_at(step, t, dt, Instant::now());
        }
    }

    fn update_at(&mut self, step: u64, t: f64, dt: f64, now: Instant) {
        let first = *self.first_step.get_or_insert(step);
        if first == step {
            self.last_step = step;
        }
        let since = now.saturating_duration_since(self.last_print);
        let due = match self.mode {
            ProgressMode::Bar => since >= REDRAW,
            ProgressMode::Lines => self.fraction(t) >= self.mark() || since >= LINE_EVERY,
            _ => false,
        };
        if !due {
            return;
        }
        let rate = step.saturating_sub(self.last_step) as f64 / since.as_secs_f64().max(1e-9);
        let line = self.render(step, t, dt, rate, now);
        let _ = match self.mode {
            ProgressMode::Bar => write!(self.out, "\r{line}\x1b[K"),
            _ => writeln!(self.out, "{line}"),
        };
        let _ = self.out.flush();
        self.drawn = true;
        self.last_print = now;
        self.last_step = step;
        while self.mark() <= self.fraction(t) {
            self.next_mark += 1;
        }
    }

    /// Prints the final state and ends the bar's line.
    pub fn finish(&mut self, step: u64, t: f64) {
        self.end("done", step, t)
    }

    /// As [`Progress::finish`], for a run that stopped before its end (a
    /// failure, a signal): its line says so, not "done".
    pub fn stopped(&mut self, step: u64, t: f64) {
        self.end("stopped", step, t)
    }

    fn end(&mut self, how: &str, step: u64, t: f64) {
        if self.mode == ProgressMode::Off {
            return;
        }
        let wall = self.started.elapsed().as_secs_f64();
        let steps = step.saturating_sub(self.first_step.unwrap_or(step));
        let line = format!(
            "{how}: step {step}, t {}, {} wall, {:.1} steps/s",
            self.time(t),
            format_duration(wall),
            steps as f64 / wall.max(1e-9)
        );
        let _ = match self.mode {
            ProgressMode::Bar => writeln!(self.out, "\r{line}\x1b[K"),
            _ => writeln!(self.out, "{line}"),
        };
        let _ = self.out.flush();
        self.drawn = false;
    }

    /// Erases the bar so another message can be printed on a clean line.
    pub fn clear(&mut self) {
        if self.mode == ProgressMode::Bar && self.drawn {
            let _ = write!(self.out, "\r\x1b[K");
            let _ = self.out.flush();
            self.drawn = false;
        }
    }

    /// The fraction of the next plain line, less a rounding allowance.
    fn mark(&self) -> f64 {
        self.next_mark as f64 * LINE_FRACTION - 1e-9
    }

    /// Fraction of simulated time done, in [0, 1].
    fn fraction(&self, t: f64) -> f64 {
        if self.t_end > self.t0 {
            ((t - self.t0) / (self.t_end - self.t0)).clamp(0.0, 1.0)
        } else {
            1.0
        }
    }

    fn time(&self, t: f64) -> String {
        if (1e-2..1e5).contains(&self.t_end.abs()) {
            format!("{t:.4}")
        } else {
            format!("{t:.3e}")
        }
    }

    fn render(&self, step: u64, t: f64, dt: f64, steps_per_s: f64, now: Instant) -> String {
        let f = self.fraction(t);
        let wall = now.saturating_duration_since(self.started).as_secs_f64();
        // ETA from the mean rate of simulated time since the start.
        let done = t - self.t0;
        let eta = if done > 0.0 && wall > 0.0 {
            format_duration((self.t_end - t).max(0.0) * wall / done)
        } else {
            "?".to_string()
        };
        let head = format!(
            "{:5.1}%  t {}/{}  step {step}  dt {dt:.2e}  {steps_per_s:.1} steps/s  ETA {eta}",
            100.0 * f,
            self.time(t),
            self.time(self.t_end)
        );
        match self.mode {
            ProgressMode::Bar => {
                let full = ((f * BAR_WIDTH as f64).round() as usize).min(BAR_WIDTH);
                format!("[{}{}] {head}", "#".repeat(full), "-".repeat(BAR_WIDTH - full))
            }
            _ => head,
        }
    }
}

/// `m:ss` or `h:mm:ss`.
fn format_duration(secs: f64) -> String {
    if !secs.is_finite() {
        return "?".to_string();
    }
    let s = secs.round() as u64;
    let (h, m, s) = (s / 3600, s / 60 % 60, s % 60);
    if h > 0 {
        format!("{h}:{m:02}:{s:02}")
    } else {
        format!("{m}:{s:02}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(p: &Progress<Vec<u8>>) -> String {
        String::from_utf8(p.out.clone()).unwrap()
    }

    #[test]
    fn lines_every_five_percent() {
        let mut p = Progress::to_writer(Vec::new(), ProgressMode::Lines, 0.0, 1.0);
        let now = p.started;
        for k in 0..=1000u64 {
            p.update_at(k, k as f64 * 1e-3, 1e-3, now);
        }
        let out = text(&p);
        assert_eq!(out.lines().count(), 20, "{out}");
        assert!(
            out.lines()
                .next()
                .unwrap()
                .starts_with("  5.0%  t 0.0500/1.0000  step 50"),
            "{out}"
        );
        assert!(!out.contains('\r'));
    }

    #[test]
    fn lines_also_after_thirty_seconds() {
        let mut p = Progress::to_writer(Vec::new(), ProgressMode::Lines, 0.0, 1.0);
        let t0 = p.started;
        p.update_at(0, 0.0, 1e-3, t0);
        p.update_at(1, 0.001, 1e-3, t0 + Duration::from_secs(10));
        assert_eq!(text(&p), "");
        p.update_at(2, 0.002, 1e-3, t0 + Duration::from_secs(31));
        let out = text(&p);
        assert_eq!(out.lines().count(), 1);
        // 0.2 % done in 31 s: 0.998 left takes 31 · 499 s.
        assert!(out.contains("ETA 4:17:49"), "{out}");
    }

    #[test]
    fn bar_redraws_in_place_at_most_four_times_a_second() {
        let mut p = Progress::to_writer(Vec::new(), ProgressMode::Bar, 0.0, 2.0);
        let t0 = p.started;
        for k in 0..100u64 {
            p.update_at(k, k as f64 * 0.01, 0.01, t0 + Duration::from_millis(10 * k));
        }
        let out = text(&p);
        assert_eq!(out.matches('\r').count(), 3, "{out:?}"); // at 250, 500, 750 ms
        assert!(!out.contains('\n'));
        assert!(out.contains("[######------------------]  25.0%  t 0.5000/2.0000  step 50  dt 1.00e-2  100.0 steps/s"));
        p.finish(100, 1.0);
        assert!(text(&p).ends_with("\x1b[K\n"));
        assert!(text(&p).contains("\rdone: step 100"));
    }

    #[test]
    fn a_run_that_stopped_says_so_not_done() {
        let mut p = Progress::to_writer(Vec::new(), ProgressMode::Lines, 0.0, 1.0);
        p.stopped(0, 0.0);
        let out = text(&p);
        assert!(out.starts_with("stopped: step 0") && !out.contains("done"), "{out:?}");
    }

    #[test]
    fn off_writes_nothing() {
        let mut p = Progress::to_writer(Vec::new(), ProgressMode::Off, 0.0, 1.0);
        p.update(1, 1.0, 1.0);
        p.finish(1, 1.0);
        assert!(p.out.is_empty());
    }

    #[test]
    fn durations() {
        assert_eq!(format_duration(0.4), "0:00");
        assert_eq!(format_duration(65.0), "1:05");
        assert_eq!(format_duration(3723.0), "1:02:03");
        assert_eq!(format_duration(f64::INFINITY), "?");
    }
}
