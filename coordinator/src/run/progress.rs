//! Progress display: a bar with steps/s and ETA on a terminal, plain log lines otherwise.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// Shows run progress.
pub struct Progress {
    bar: Option<ProgressBar>,
    total: u64,
    /// Step at which this segment of the run started (resumed runs start later).
    start: u64,
    started: Instant,
    last_line: Instant,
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
            b
        });
        Progress {
            bar,
            total,
            start,
            started: Instant::now(),
            last_line: Instant::now(),
        }
    }

    /// Updates to `step`, with a short status message.
    pub fn update(&mut self, step: u64, message: impl FnOnce() -> String) {
        if let Some(b) = &self.bar {
            b.set_position(step);
            b.set_message(message());
        } else if self.last_line.elapsed() > Duration::from_secs(5) {
            self.last_line = Instant::now();
            let secs = self.started.elapsed().as_secs_f64();
            let rate = step.saturating_sub(self.start) as f64 / secs.max(1e-9);
            let eta = (self.total.saturating_sub(step)) as f64 / rate.max(1e-9);
            tracing::info!(
                "step {step}/{} ({rate:.0} steps/s, ETA {eta:.0} s) {}",
                self.total,
                message()
            );
        }
    }

    /// Removes the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
