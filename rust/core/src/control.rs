//! Cancellation and progress of a running integration.
//!
//! One [`Control`] is shared (by reference or `Arc`) between a run — [`crate::run_lanes`],
//! [`crate::sweep()`] — and whoever watches it: every lane checks the flag once per step, and
//! every finished sample, whatever its [`crate::Status`], ticks the counter.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Cancellation flag and progress counter shared between a run and whoever watches it.
#[derive(Debug, Default)]
pub struct Control {
    cancel: AtomicBool,
    done: AtomicUsize,
}

impl Control {
    pub fn new() -> Self {
        Self::default()
    }
    /// Asks the run to stop; trajectories not finished get [`crate::Status::Cancelled`].
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }
    pub fn is_cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
    /// Number of samples finished so far (any status).
    pub fn done(&self) -> usize {
        self.done.load(Ordering::Relaxed)
    }
    /// Counts one finished sample.
    pub(crate) fn tick(&self) {
        self.done.fetch_add(1, Ordering::Relaxed);
    }
}
