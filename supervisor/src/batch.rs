//! Batches of independent stops on every core.
//!
//! [`par_map`] runs one closure per item on rayon's pool (one thread per core by default;
//! `RAYON_NUM_THREADS` sets another count) and returns the results in the items' order, so a
//! batch gives the same results, in the same order, as a serial loop: every stop is a pure
//! function of its config. On a terminal an indicatif progress bar counts the finished items;
//! off a terminal (a log, CI) it draws nothing.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

/// The progress bar of a batch of `n` items (hidden off a terminal).
pub fn bar(label: &str, n: usize) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(n as u64), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:32}] {pos}/{len} {elapsed:>4} (eta {eta}) {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(label.to_string());
    bar
}

/// `f` of every item, on all cores, in the items' order (module docs).
pub fn par_map<T: Sync, R: Send>(label: &str, items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let bar = bar(label, items.len());
    let out = items
        .par_iter()
        .map(|item| {
            let r = f(item);
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    out
}

/// The number of threads a batch runs on.
pub fn jobs() -> usize {
    rayon::current_num_threads()
}
