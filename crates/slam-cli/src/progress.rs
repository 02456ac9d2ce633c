//! A one-line progress bar on stderr, redrawn in place (plain lines when stderr is not a terminal).

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::Instant;

pub(crate) struct Progress {
    label: String,
    total: usize,
    start: Instant,
    terminal: bool,
    last_percent: Mutex<usize>,
}

impl Progress {
    pub(crate) fn new(label: &str, total: usize) -> Self {
        Self {
            label: label.to_string(),
            total: total.max(1),
            start: Instant::now(),
            terminal: std::io::stderr().is_terminal(),
            last_percent: Mutex::new(usize::MAX),
        }
    }

    /// Reports `done` of `total` items; cheap to call often.
    pub(crate) fn update(&self, done: usize) {
        let percent = 100 * done / self.total;
        let Ok(mut last) = self.last_percent.lock() else { return };
        let step = if self.terminal { 1 } else { 10 };
        if *last != usize::MAX && percent / step == *last / step && done != self.total {
            return;
        }
        *last = percent;
        let elapsed = self.start.elapsed().as_secs_f64();
        let rate = done as f64 / elapsed.max(1e-9);
        let width = 30;
        let filled = width * done / self.total;
        let bar: String = "#".repeat(filled) + &"-".repeat(width - filled);
        let line = format!("{} [{bar}] {done}/{} ({rate:.1}/s)", self.label, self.total);
        let mut err = std::io::stderr().lock();
        let _ = if self.terminal { write!(err, "\r{line}") } else { writeln!(err, "{line}") };
        if self.terminal && done == self.total {
            let _ = writeln!(err);
        }
    }
}
