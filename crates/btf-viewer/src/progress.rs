//! Progress bars for long jobs (indicatif), adapted to btf-core's `Progress` callback.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar with a message, counting `total` units; hidden when stderr is not a terminal.
pub(crate) fn bar(total: u64, message: &str) -> ProgressBar {
    let pb = ProgressBar::new(total);
    pb.set_style(
        ProgressStyle::with_template("{msg:>12} [{bar:40}] {pos}/{len} ({percent}%, {elapsed} elapsed, ETA {eta})")
            .expect("invariant: the template is valid")
            .progress_chars("=> "),
    );
    pb.set_message(message.to_string());
    pb
}

/// A `btf_core::Progress`-compatible closure that moves `pb`.
pub(crate) fn callback(pb: &ProgressBar) -> impl Fn(u64, u64) + Sync + '_ {
    move |done, total| {
        pb.set_length(total);
        pb.set_position(done);
    }
}

/// A sweep-style progress closure (steps done, steps in all, what runs now) that moves `pb`.
pub(crate) fn steps(pb: &ProgressBar) -> impl FnMut(u64, u64, &str) + '_ {
    move |done, total, what| {
        pb.set_length(total);
        pb.set_position(done);
        pb.set_message(what.to_string());
    }
}
