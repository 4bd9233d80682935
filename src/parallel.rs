//! Work spread over the machine's cores: how many threads to use (the environment variable
//! `VRFT_THREADS` where set to a positive whole number, else
//! `std::thread::available_parallelism`), an order-keeping parallel map on scoped threads, and
//! a two-stage pipeline ([`pipeline`]) that applies a stream of operations in their order on a
//! second thread. Each item's result depends only on the item, and the pipeline applies the
//! same operations in the same order as one thread would, so the output does not depend on the
//! thread count.

/// The number of threads one tuning may run: `VRFT_THREADS` where it is a positive whole number
/// (a fleet that runs one log per core sets it to 1), else the machine's available parallelism.
pub(crate) fn threads() -> usize {
    std::env::var("VRFT_THREADS")
        .ok()
        .and_then(|v| v.trim().parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| {
            std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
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

/// Runs `produce`, which hands batches of work to its sink, and applies each batch to `target`
/// with `apply` (which leaves the batch empty), in the order produced: with two or more
/// [`threads`] on a second (scoped) thread, so that producing and applying overlap, else
/// directly. The sink gives back an empty batch to fill next (one applied before, so that
/// their room is reused). Returns what `produce` returned and `target` after the last batch.
/// A panic on the second thread is resumed on this one once `produce` is done, as if both had
/// run here.
pub(crate) fn pipeline<T: Send, B: Send + Default, R>(
    mut target: T,
    apply: impl Fn(&mut T, &mut B) + Sync,
    produce: impl FnOnce(&mut dyn FnMut(B) -> B) -> R,
) -> (R, T) {
    if threads() < 2 {
        let r = produce(&mut |mut b| {
            apply(&mut target, &mut b);
            b
        });
        return (r, target);
    }
    let (tx, rx) = std::sync::mpsc::sync_channel::<B>(4);
    let (back_tx, back) = std::sync::mpsc::sync_channel::<B>(8);
    std::thread::scope(|sc| {
        let apply = &apply;
        let stage = sc.spawn(move || {
            for mut b in rx {
                apply(&mut target, &mut b);
                // a full return queue (or a producer gone) drops the batch instead
                let _ = back_tx.try_send(b);
            }
            target
        });
        // a send fails only when the stage has stopped (panicked): its join says so
        let r = produce(&mut |b| {
            let _ = tx.send(b);
            back.try_recv().unwrap_or_default()
        });
        drop(tx);
        match stage.join() {
            Ok(target) => (r, target),
            Err(panic) => std::panic::resume_unwind(panic),
        }
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn keeps_the_order_for_any_length() {
        for n in [0usize, 1, 2, 3, 7, 100] {
            let v: Vec<usize> = (0..n).collect();
            assert_eq!(
                super::map(&v, |x| x * 2),
                v.iter().map(|x| x * 2).collect::<Vec<_>>()
            );
        }
    }

    #[test]
    fn the_pipeline_applies_every_batch_in_order() {
        for n in [0usize, 1, 3, 100] {
            let (r, seen) = super::pipeline(
                Vec::new(),
                |v: &mut Vec<usize>, b: &mut Vec<usize>| v.append(b),
                |sink| {
                    let mut b = Vec::new();
                    for i in 0..n {
                        b.extend([2 * i, 2 * i + 1]);
                        b = sink(b);
                        assert!(b.is_empty());
                    }
                    n
                },
            );
            assert_eq!(r, n);
            assert_eq!(seen, (0..2 * n).collect::<Vec<_>>());
        }
    }
}
