//! Structured logs: one `tracing` subscriber per process, writing to stderr. Every line of a
//! stage process carries its span `stage{run=PREFIX stage=NAME}`, every line of the supervisor
//! `supervisor{run=PREFIX}`, so the interleaved output of a run's five processes says which
//! process and which run each line comes from.
//!
//! The level comes from `--log-level` (error, warn, info, debug, trace), else from `RUST_LOG`
//! (which also takes per-module directives such as `antiskid=debug`), else `info`. iceoryx2's
//! own logger is separate (its level is `IOX2_LOG_LEVEL`).

use tracing_subscriber::EnvFilter;

/// Why a log level was refused.
#[derive(Debug, thiserror::Error)]
#[error("log level {level:?}: expected error, warn, info, debug or trace ({cause})")]
pub struct LogLevelError {
    pub level: String,
    pub cause: String,
}

/// The filter of `level`, or of `RUST_LOG`, or `info`.
pub fn filter(level: Option<&str>) -> Result<EnvFilter, LogLevelError> {
    match level {
        Some(l) => {
            let ok = ["error", "warn", "info", "debug", "trace", "off"].contains(&l.to_ascii_lowercase().as_str());
            if !ok {
                return Err(LogLevelError { level: l.into(), cause: "not a level".into() });
            }
            EnvFilter::try_new(l).map_err(|e| LogLevelError { level: l.into(), cause: e.to_string() })
        }
        None => Ok(EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"))),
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
    // a second call (tests in one process) keeps the first subscriber
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .without_time()
        .try_init();
    Ok(())
}
