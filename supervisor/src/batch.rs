//! Batches of independent stops on every core.
//!
//! [`par_map`] runs one closure per item on rayon's pool (one thread per core by default;
//! `RAYON_NUM_THREADS` sets another count) and returns the results in the items' order, so a
//! batch gives the same results, in the same order, as a serial loop: every stop is a pure
//! function of its config. On a terminal an indicatif progress bar counts the finished items;
//! off a terminal (a log, a batch job) a plain line at every tenth of the batch instead.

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
    use std::io::IsTerminal;
    let bar = bar(label, items.len());
    let logged = !std::io::stderr().is_terminal() && items.len() >= 20;
    let (done, start) = (std::sync::atomic::AtomicUsize::new(0), std::time::Instant::now());
    let tenth = items.len().div_ceil(10).max(1);
    let out = items
        .par_iter()
        .map(|item| {
            let r = f(item);
            bar.inc(1);
            let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if logged && (n.is_multiple_of(tenth) || n == items.len()) {
                crate::esayln!("{label}: {n}/{} done ({:.0} s)", items.len(), start.elapsed().as_secs_f64());
            }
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
