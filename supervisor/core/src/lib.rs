//! The supervisor's pure core: what `antiskid run` knows about its four stage processes and
//! decides from it, with the current time passed in.
//!
//! - [`Stage`] names the four stages, and [`PerStage`] holds one value per stage, addressed by
//!   the stage (no index arithmetic).
//! - [`Time`]: instants of a run as nanoseconds since its start. The driver reads the clock; the
//!   core only compares and adds, so the same decisions can be made on synthetic time.
//! - [`health`]: a stage's health, the supervisor's state of one stage ([`StageState`]) and the
//!   lockstep acknowledgement gates.
//! - [`policy`]: restart policies.
//! - [`hang`]: when a stage that does not answer is hung (lockstep and realtime rules).
//! - [`book`]: the fault book, one record per fault from its injection to its outcome.
//!
//! Nothing here reads a clock, starts or signals a process, touches a file or shared memory:
//! `tests/architecture.rs` checks the crate's dependencies and sources.

#![forbid(unsafe_code)]

pub mod book;
pub mod hang;
pub mod health;
pub mod policy;
mod stage;
mod time;

pub use book::{Fault, FaultBook, FaultKind, FaultRecord, Found, Outcome};
pub use hang::ProcState;
pub use health::{Counters, Due, Gate, Health, StageState};
pub use policy::{RestartBook, RestartRule, Verdict};
pub use stage::{PerStage, Stage, UnknownStage};
pub use time::Time;
