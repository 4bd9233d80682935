//! Read progress shared between a log reader and whoever shows it: the reader stores how many
//! bytes of its input it has consumed (cheap relaxed atomic stores, every few thousand records);
//! the command layer polls it from another thread and draws a progress line on a terminal.
//! A read split in two parts reports through the first part's reader, on a view that scales
//! its offsets to the whole ([`Progress::head`]).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Bytes consumed out of a total, shared by clones.
#[derive(Clone, Debug, Default)]
pub struct Progress {
    inner: Arc<Counters>,
    /// For the first part of a split read: where that part ends (its offsets are reported as
    /// the same fraction of the total).
    head_end: Option<u64>,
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
        let bytes = match self.head_end {
            Some(end) if end > 0 => {
                let total = self.inner.total.load(Ordering::Relaxed);
                let scaled = u128::from(bytes) * u128::from(total) / u128::from(end);
                u64::try_from(scaled).unwrap_or(u64::MAX).min(total)
            }
            _ => bytes,
        };
        self.inner.done.store(bytes, Ordering::Relaxed);
    }

    /// A view for the first part of a read split at byte `end`, whose second part goes on
    /// another thread at the same pace: an offset `x` of the first part is shown as `x / end`
    /// of the total, so the progress line moves over the whole file instead of stopping at the
    /// split.
    pub fn head(&self, end: u64) -> Progress {
        Progress {
            inner: Arc::clone(&self.inner),
            head_end: Some(end),
        }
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

    #[test]
    fn the_head_of_a_split_read_shows_its_share_of_the_whole() {
        let p = Progress::new();
        p.set_total(1000);
        let h = p.head(400);
        h.set(100);
        assert_eq!(p.get(), (250, 1000));
        h.set(400);
        assert_eq!(p.get(), (1000, 1000));
        h.set(u64::MAX);
        assert_eq!(p.get(), (1000, 1000));
        p.head(0).set(7);
        assert_eq!(p.get(), (7, 1000));
    }
}
