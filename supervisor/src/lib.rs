//! The `antiskid` program's library: the single-process closed loop ([`sim`]) and the outputs
//! ([`output`]). The binary in `main.rs` is the command line around them.
#![forbid(unsafe_code)]

pub mod bench;
pub mod campaign;
pub mod faults;
pub mod output;
pub mod plots;
pub mod profile;
pub mod run;
pub mod sim;
pub mod tune;
