//! Output to the terminal that never stops a stop: a closed pipe (`antiskid run | head`), a full
//! device (`2>/dev/full`) or a vanished terminal makes a write fail, and `print!` would panic
//! there (exit 101, the stop abandoned). Here a failed write is remembered, nothing else: the
//! command finishes its work, says once on whichever stream still works what could not be
//! written, and ends with [`OUTPUT_INCOMPLETE`].

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

static STDOUT_FAILED: AtomicBool = AtomicBool::new(false);
static STDERR_FAILED: AtomicBool = AtomicBool::new(false);

/// The exit code of a command that did its work but could not write all of its terminal output.
pub const OUTPUT_INCOMPLETE: u8 = 4;

/// Write to stdout; a failure is remembered.
pub fn out(args: std::fmt::Arguments) {
    let mut o = std::io::stdout().lock();
    if o.write_fmt(args).and_then(|()| o.flush()).is_err() {
        STDOUT_FAILED.store(true, Ordering::Relaxed);
    }
}

/// Write to stderr; a failure is remembered.
pub fn err(args: std::fmt::Arguments) {
    if std::io::stderr().lock().write_fmt(args).is_err() {
        STDERR_FAILED.store(true, Ordering::Relaxed);
    }
}

/// Which of stdout and stderr failed a write so far.
pub fn failed() -> (bool, bool) {
    (STDOUT_FAILED.load(Ordering::Relaxed), STDERR_FAILED.load(Ordering::Relaxed))
}

/// One line on whichever stream still works, for a command whose terminal output was cut
/// short; whether there was anything to say.
pub fn report_failures() -> bool {
    match failed() {
        (false, false) => false,
        (out, errs) => {
            let what = match (out, errs) {
                (true, true) => "stdout and stderr",
                (true, false) => "stdout",
                _ => "stderr",
            };
            let line = format!(
                "antiskid: part of the output to {what} could not be written (closed or full); the files were written\n"
            );
            if !errs {
                let _ = std::io::stderr().write_all(line.as_bytes());
            } else if !out {
                let _ = std::io::stdout().write_all(line.as_bytes());
            }
            true
        }
    }
}

/// `print!` that never panics.
#[macro_export]
macro_rules! say {
    ($($t:tt)*) => { $crate::console::out(format_args!($($t)*)) };
}

/// `println!` that never panics.
#[macro_export]
macro_rules! sayln {
    () => { $crate::console::out(format_args!("\n")) };
    ($($t:tt)*) => { $crate::console::out(format_args!("{}\n", format_args!($($t)*))) };
}

/// `eprint!` that never panics.
#[macro_export]
macro_rules! esay {
    ($($t:tt)*) => { $crate::console::err(format_args!($($t)*)) };
}

/// `eprintln!` that never panics.
#[macro_export]
macro_rules! esayln {
    () => { $crate::console::err(format_args!("\n")) };
    ($($t:tt)*) => { $crate::console::err(format_args!("{}\n", format_args!($($t)*))) };
}

/// A live status line on stderr. On a terminal it is an indicatif line redrawn in place and cut
/// to [`STATUS_WIDTH`] characters, so it never wraps on an 80-column terminal; off a terminal (a
/// log file, a pipe, CI) it is a plain line at most every [`STATUS_EVERY_OFF_TTY`], so a log gets
/// a readable line every few seconds and no `\r`.
pub struct StatusLine {
    bar: Option<indicatif::ProgressBar>,
    last_plain: Option<std::time::Instant>,
}

/// The widest a live status line may be (characters), one less than a standard terminal.
pub const STATUS_WIDTH: usize = 79;
/// How often a status line is written off a terminal.
pub const STATUS_EVERY_OFF_TTY: std::time::Duration = std::time::Duration::from_secs(5);

impl StatusLine {
    /// A status line on stderr; whether it is a terminal decides how it is drawn.
    pub fn stderr() -> Self {
        use std::io::IsTerminal;
        Self::new(std::io::stderr().is_terminal())
    }

    pub fn new(tty: bool) -> Self {
        let bar = tty.then(|| {
            let bar = indicatif::ProgressBar::with_draw_target(None, indicatif::ProgressDrawTarget::stderr());
            bar.set_style(indicatif::ProgressStyle::with_template("{msg}").expect("a valid template"));
            bar
        });
        Self { bar, last_plain: None }
    }

    /// Show `line` (a status line already labelled), as its stream calls for.
    pub fn show(&mut self, line: &str) {
        match (self.text(line, std::time::Instant::now()), &self.bar) {
            (Some(text), Some(bar)) => bar.set_message(text),
            (Some(text), None) => err(format_args!("{text}")),
            (None, _) => {}
        }
    }

    /// What [`StatusLine::show`] draws for `line` at `now`, if anything: on a terminal the line
    /// cut to width, off one the line with its newline, or nothing if the last was too recent.
    pub fn text(&mut self, line: &str, now: std::time::Instant) -> Option<String> {
        if self.bar.is_some() {
            return Some(line.chars().take(STATUS_WIDTH).collect());
        }
        if self.last_plain.is_some_and(|t| now.duration_since(t) < STATUS_EVERY_OFF_TTY) {
            return None;
        }
        self.last_plain = Some(now);
        Some(format!("{line}\n"))
    }

    /// End the live line (a terminal keeps the last one on screen).
    pub fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    #[test]
    fn a_terminal_gets_one_line_cut_to_width_and_a_log_a_plain_line_every_few_seconds() {
        let long = "x".repeat(120);
        let t0 = Instant::now();
        let mut tty = StatusLine { bar: Some(indicatif::ProgressBar::hidden()), last_plain: None };
        assert_eq!(tty.text(&long, t0).unwrap().chars().count(), STATUS_WIDTH);
        assert_eq!(tty.text("t 1 s", t0).as_deref(), Some("t 1 s"), "a terminal is redrawn every time");

        let mut log = StatusLine::new(false);
        assert_eq!(log.text("t 1 s", t0).as_deref(), Some("t 1 s\n"));
        assert_eq!(log.text("t 2 s", t0 + Duration::from_secs(1)), None);
        assert_eq!(log.text("t 5 s", t0 + STATUS_EVERY_OFF_TTY - Duration::from_millis(1)), None);
        assert_eq!(log.text("t 6 s", t0 + STATUS_EVERY_OFF_TTY).as_deref(), Some("t 6 s\n"));
        assert!(!log.text(&long, t0 + 3 * STATUS_EVERY_OFF_TTY).unwrap().contains('\r'));
    }
}
