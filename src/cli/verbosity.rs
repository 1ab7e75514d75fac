//! How much the commands say on stderr: `-q` (errors only), the default, `-v` (more).

use std::sync::atomic::{AtomicU8, Ordering};

static LEVEL: AtomicU8 = AtomicU8::new(1);

/// Sets the level: 0 quiet, 1 normal, 2 verbose.
pub fn set(level: u8) {
    LEVEL.store(level, Ordering::Relaxed);
}

/// Whether the normal summary lines are printed.
pub fn normal() -> bool {
    LEVEL.load(Ordering::Relaxed) >= 1
}

/// Whether the verbose lines are printed.
pub fn verbose() -> bool {
    LEVEL.load(Ordering::Relaxed) >= 2
}

/// A progress bar of `len` steps on stderr: drawn only when stderr is a terminal (indicatif's
/// target hides itself otherwise) and the level is not quiet.
pub fn bar(len: u64, template: &str) -> indicatif::ProgressBar {
    if !normal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(template) {
        bar.set_style(style);
    }
    bar
}
