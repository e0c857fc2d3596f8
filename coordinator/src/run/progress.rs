//! Progress display: a bar with steps/s and ETA on a terminal, plain log lines otherwise.
//!
//! Two kinds of update reach it. A *record* (every `run.status_interval` steps) brings the run's
//! state — flow rate, N(t), τ, the clog state and the membrane health — as a message. A
//! *heartbeat* (a participant's step count while it computes towards the next record) brings only
//! the step. A heartbeat keeps the last record's message, so that every line a log shows has
//! N(t) and the state, however often heartbeats come between records.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// What a line says before the first record of this segment has come.
const BEFORE_FIRST_RECORD: &str = "computing towards the first record";

/// Seconds between two plain log lines (no terminal).
const LOG_LINE_SECONDS: u64 = 5;

/// Shows run progress.
pub struct Progress {
    bar: Option<ProgressBar>,
    total: u64,
    /// Step at which this segment of the run started (resumed runs start later).
    start: u64,
    started: Instant,
    last_line: Instant,
    /// The last record's message (N(t), state, health), repeated by heartbeats.
    message: String,
}

impl Progress {
    /// Progress from step `start` to `total`; a bar only if stderr is a terminal and not
    /// `quiet`. Steps/s and the ETA count from `start`.
    pub fn new(start: u64, total: u64, quiet: bool) -> Progress {
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let b = ProgressBar::new(total);
            b.set_position(start);
            b.reset_eta();
            let style = ProgressStyle::with_template(
                "{bar:40.cyan/blue} {pos}/{len} steps  {per_sec}  ETA {eta}  {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar());
            b.set_style(style);
            b.set_message(BEFORE_FIRST_RECORD);
            b
        });
        Progress {
            bar,
            total,
            start,
            started: Instant::now(),
            last_line: Instant::now(),
            message: BEFORE_FIRST_RECORD.to_string(),
        }
    }

    /// A record at `step`, with the run's state as `message`, kept for the heartbeats after it.
    pub fn record(&mut self, step: u64, message: String) {
        self.message = message;
        if let Some(b) = &self.bar {
            b.set_message(self.message.clone());
        }
        self.show(step);
    }

    /// A heartbeat: the participants are at `step`, between records. The line keeps the last
    /// record's message.
    pub fn heartbeat(&mut self, step: u64) {
        self.show(step);
    }

    fn show(&mut self, step: u64) {
        if let Some(b) = &self.bar {
            b.set_position(step);
        } else if self.last_line.elapsed() > Duration::from_secs(LOG_LINE_SECONDS) {
            self.last_line = Instant::now();
            let line = log_line(
                step,
                self.start,
                self.total,
                self.started.elapsed().as_secs_f64(),
                &self.message,
            );
            tracing::info!("{line}");
        }
    }

    /// Removes the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// One plain progress line: step of `total`, steps/s and ETA (s) counted from the segment's
/// `start` over `elapsed_seconds`, then the last record's `message`.
fn log_line(step: u64, start: u64, total: u64, elapsed_seconds: f64, message: &str) -> String {
    let rate = step.saturating_sub(start) as f64 / elapsed_seconds.max(1e-9);
    let eta = total.saturating_sub(step) as f64 / rate.max(1e-9);
    format!("step {step}/{total} ({rate:.0} steps/s, ETA {eta:.0} s) {message}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_counts_speed_and_eta_from_the_segment_start() {
        // Resumed at 1 000, at 1 500 after 10 s: 50 steps/s, 8 500 steps left → 170 s.
        let line = log_line(1_500, 1_000, 10_000, 10.0, "N = 3/38  undecided");
        assert_eq!(
            line,
            "step 1500/10000 (50 steps/s, ETA 170 s) N = 3/38  undecided"
        );
    }

    #[test]
    fn heartbeats_keep_the_last_records_state() {
        let mut p = Progress::new(0, 100, true);
        assert_eq!(p.message, BEFORE_FIRST_RECORD);
        p.record(10, "N = 4/38  undecided".into());
        p.heartbeat(11);
        p.heartbeat(12);
        assert_eq!(p.message, "N = 4/38  undecided");
        p.record(20, "N = 5/38  blocked".into());
        p.heartbeat(21);
        assert_eq!(p.message, "N = 5/38  blocked");
    }
}
