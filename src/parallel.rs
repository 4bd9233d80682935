//! Work spread over the machine's cores: how many threads to use (the environment variable
//! `VRFT_THREADS` where set to a positive whole number, else
//! `std::thread::available_parallelism`) and an order-keeping parallel map on scoped threads,
//! two independent computations side by side ([`join`]) and a one-shot answer one thread waits
//! for ([`Latch`]). Each item's result depends only on the item, so the output does not depend
//! on the thread count.

/// The number of threads one tuning may run: `VRFT_THREADS` where it is a positive whole number
/// (a fleet that runs one log per core sets it to 1; read at every call, so a process may change
/// it between tunes), else the machine's available parallelism (asked once per process: on
/// Linux it reads the cgroup files, which cost more than a small parallel map).
pub(crate) fn threads() -> usize {
    static CORES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    std::env::var("VRFT_THREADS")
        .ok()
        .and_then(|v| v.trim().parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| {
            *CORES.get_or_init(|| {
                std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
            })
        })
}

/// `items.iter().map(f).collect()`, spread over [`threads`] scoped threads in contiguous
/// chunks, results in the items' order. A chunk whose thread fails is mapped again on this one.
pub(crate) fn map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let n = threads().min(items.len());
    if n < 2 {
        return items.iter().map(&f).collect();
    }
    let size = items.len().div_ceil(n);
    let chunks: Vec<&[T]> = items.chunks(size).collect();
    let run = |c: &[T]| c.iter().map(&f).collect::<Vec<R>>();
    std::thread::scope(|sc| {
        let handles: Vec<_> = chunks[1..].iter().map(|c| sc.spawn(|| run(c))).collect();
        let mut out = run(chunks[0]);
        for (h, c) in handles.into_iter().zip(&chunks[1..]) {
            out.extend(h.join().unwrap_or_else(|_| run(c)));
        }
        out
    })
}

/// [`map`] for items of uneven cost: each thread takes the next item not yet taken, so none
/// waits while another still has a long chunk; the results in the items' order. An item whose
/// thread fails is mapped again on this one.
pub(crate) fn map_each<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let n = threads().min(items.len());
    if n < 2 {
        return items.iter().map(&f).collect();
    }
    let next = AtomicUsize::new(0);
    let run = || {
        let mut done = Vec::new();
        loop {
            let k = next.fetch_add(1, Ordering::Relaxed);
            let Some(item) = items.get(k) else {
                return done;
            };
            done.push((k, f(item)));
        }
    };
    let mut slots: Vec<Option<R>> = items.iter().map(|_| None).collect();
    std::thread::scope(|sc| {
        let handles: Vec<_> = (1..n).map(|_| sc.spawn(run)).collect();
        let mut all = run();
        for h in handles {
            all.extend(h.join().unwrap_or_default());
        }
        for (k, r) in all {
            slots[k] = Some(r);
        }
    });
    items
        .iter()
        .zip(slots)
        .map(|(item, r)| r.unwrap_or_else(|| f(item)))
        .collect()
}

/// `(a(), b())`, `b` on a second scoped thread when [`threads`] allows two (else one after the
/// other). A panic in either is raised again here once both have ended.
pub(crate) fn join<A: Send, B: Send>(
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    if threads() < 2 {
        let ra = a();
        return (ra, b());
    }
    std::thread::scope(|sc| {
        let hb = sc.spawn(b);
        let ra = a();
        let rb = hb.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
        (ra, rb)
    })
}

/// A yes-or-no answer given once by one thread and waited for by another. Dropping the
/// [`Answer`] that gives it without giving it answers no, so a waiter is never left waiting
/// (e.g. when the answering thread fails).
#[derive(Default)]
pub(crate) struct Latch {
    value: std::sync::Mutex<Option<bool>>,
    ready: std::sync::Condvar,
}

impl Latch {
    /// The answer, once given.
    pub(crate) fn wait(&self) -> bool {
        let mut v = self
            .value
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        loop {
            if let Some(x) = *v {
                return x;
            }
            v = self
                .ready
                .wait(v)
                .unwrap_or_else(std::sync::PoisonError::into_inner);
        }
    }

    /// The one handle that gives the answer.
    pub(crate) fn answer(&self) -> Answer<'_> {
        Answer(self)
    }

    fn set(&self, x: bool) {
        let mut v = self
            .value
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        v.get_or_insert(x);
        self.ready.notify_all();
    }
}

/// Gives a [`Latch`] its answer ([`Answer::give`]), or no when dropped first.
pub(crate) struct Answer<'a>(&'a Latch);

impl Answer<'_> {
    /// Gives the answer `x`.
    pub(crate) fn give(self, x: bool) {
        self.0.set(x);
    }
}

impl Drop for Answer<'_> {
    fn drop(&mut self) {
        self.0.set(false);
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn keeps_the_order_for_any_length() {
        for n in [0usize, 1, 2, 3, 7, 100] {
            let v: Vec<usize> = (0..n).collect();
            let want: Vec<usize> = v.iter().map(|x| x * 2).collect();
            assert_eq!(super::map(&v, |x| x * 2), want);
            // uneven costs: the late items finish first, the order is kept
            let slow = |x: &usize| {
                std::thread::sleep(std::time::Duration::from_micros(((n - x) * 50) as u64));
                x * 2
            };
            assert_eq!(super::map_each(&v, slow), want);
        }
    }

    #[test]
    fn join_returns_both_and_a_dropped_answer_says_no() {
        assert_eq!(super::join(|| 1, || "two"), (1, "two"));
        let latch = super::Latch::default();
        let (said, ()) = super::join(|| latch.wait(), || drop(latch.answer()));
        assert!(!said);
        let latch = super::Latch::default();
        let (said, ()) = super::join(|| latch.wait(), || latch.answer().give(true));
        assert!(said);
    }
}
