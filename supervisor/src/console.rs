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
