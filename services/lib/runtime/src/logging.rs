//! Structured logs: one `tracing` subscriber per process, writing to stderr. Every line of a
//! stage process carries its span `stage{run=PREFIX stage=NAME}`, every line of the supervisor
//! `supervisor{run=PREFIX}`, so the interleaved output of a run's five processes says which
//! process and which run each line comes from.
//!
//! The level comes from `--log-level` (error, warn, info, debug, trace), else from `RUST_LOG`
//! (which also takes per-target directives such as `antiskid=debug,info`; a value that does not
//! parse is ignored), else `info`. iceoryx2's own logger is separate (its level is
//! `IOX2_LOG_LEVEL`). The filter is `tracing_subscriber`'s `Targets` (no regular expressions:
//! the build stays small and resolves the same features for the tests and the main job).

use tracing_subscriber::filter::Targets;
use tracing_subscriber::prelude::*;

/// Why a log level was refused.
#[derive(Debug, thiserror::Error)]
#[error("log level {level:?}: expected error, warn, info, debug or trace ({cause})")]
pub struct LogLevelError {
    pub level: String,
    pub cause: String,
}

/// The filter of `level`, or of `RUST_LOG`, or `info`.
pub fn filter(level: Option<&str>) -> Result<Targets, LogLevelError> {
    let info = || "info".parse::<Targets>().expect("a level");
    match level {
        Some(l) => {
            let ok = ["error", "warn", "info", "debug", "trace", "off"].contains(&l.to_ascii_lowercase().as_str());
            if !ok {
                return Err(LogLevelError { level: l.into(), cause: "not a level".into() });
            }
            l.parse::<Targets>().map_err(|e| LogLevelError { level: l.into(), cause: e.to_string() })
        }
        None => Ok(std::env::var("RUST_LOG").ok().and_then(|v| v.parse::<Targets>().ok()).unwrap_or_else(info)),
    }
}

static LEVEL: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// The level given to [`init`] (`--log-level`), if any: the supervisor hands it to the stage
/// processes it starts (as their `RUST_LOG`).
pub fn level() -> Option<&'static str> {
    LEVEL.get().map(String::as_str)
}

/// Install the process's subscriber (stderr, no timestamps: the supervisor's lines interleave
/// with the stages' and the simulated time is in the messages where it matters).
pub fn init(level: Option<&str>) -> Result<(), LogLevelError> {
    let filter = filter(level)?;
    if let Some(l) = level {
        let _ = LEVEL.set(l.to_string());
    }
    use std::io::IsTerminal;
    let layer = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .without_time();
    // a second call (tests in one process) keeps the first subscriber
    let _ = tracing_subscriber::registry().with(layer).with(filter).try_init();
    Ok(())
}
