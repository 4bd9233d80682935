//! Read progress shared between a log reader and whoever shows it: the reader stores how many
//! bytes of its input it has consumed (cheap relaxed atomic stores, every few thousand records);
//! the command layer polls it from another thread and draws a progress line on a terminal.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Bytes consumed out of a total, shared by clones.
#[derive(Clone, Debug, Default)]
pub struct Progress {
    inner: Arc<Counters>,
}

#[derive(Debug, Default)]
struct Counters {
    done: AtomicU64,
    total: AtomicU64,
}

impl Progress {
    /// A counter at 0 of 0 bytes.
    pub fn new() -> Progress {
        Progress::default()
    }

    /// Sets the number of bytes the reader will consume (the file size, or the uncompressed
    /// size once known).
    pub fn set_total(&self, bytes: u64) {
        self.inner.total.store(bytes, Ordering::Relaxed);
    }

    /// Records that `bytes` of the total have been consumed.
    pub fn set(&self, bytes: u64) {
        self.inner.done.store(bytes, Ordering::Relaxed);
    }

    /// `(done, total)` bytes.
    pub fn get(&self) -> (u64, u64) {
        (
            self.inner.done.load(Ordering::Relaxed),
            self.inner.total.load(Ordering::Relaxed),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clones_share_the_counter() {
        let p = Progress::new();
        let q = p.clone();
        q.set_total(100);
        q.set(40);
        assert_eq!(p.get(), (40, 100));
    }
}
