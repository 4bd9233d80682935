//! Columns that two threads of a split read fill in place: one allocation per column, its
//! front lent to the thread that reads the head of the log and the rest to the one that reads
//! the tail, so that joining the halves moves nothing when the head filled its whole window
//! (and moves the tail's samples down, inside the same block, when it filled less). No sample
//! is copied into fresh memory at the join, and each column's pages are touched once.
//!
//! A [`Window`] is a run of slots of one allocation; only [`Window::put`] writes one, in
//! order, so the first [`Window::len`] slots of a window are always written. The allocation is
//! freed when its last window goes ([`Block`]), or becomes a `Vec<f64>` when the two windows
//! it was split into are handed back together ([`rejoin`]).

use std::mem::MaybeUninit;
use std::sync::Arc;

/// The buffer of a `Vec<f64>` of capacity `cap`, none of it owned as elements; freed on drop.
struct Block {
    /// The buffer's address (an integer, so that the windows may move between threads).
    ptr: usize,
    cap: usize,
}

impl Drop for Block {
    fn drop(&mut self) {
        // SAFETY: `ptr` and `cap` are those of a `Vec<f64>` whose buffer was taken over by this
        // block (see `split`) and never freed; an empty vector with them frees just the buffer.
        drop(unsafe { Vec::<f64>::from_raw_parts(self.ptr as *mut f64, 0, self.cap) });
    }
}

/// A run of slots of one column's allocation, written front to back.
pub(crate) struct Window {
    /// The slots: `slots[..len]` are written. The `'static` is the block's life: the slots are
    /// reached only through this window, which holds the block.
    slots: &'static mut [MaybeUninit<f64>],
    len: usize,
    /// The window's first slot in the block.
    start: usize,
    block: Arc<Block>,
}

impl std::fmt::Debug for Window {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.written()).finish()
    }
}

/// One column of `head + tail` slots split into the head's window (the first `head`) and the
/// tail's (the rest); None when the memory cannot be had.
pub(crate) fn split(head: usize, tail: usize) -> Option<(Window, Window)> {
    let cap = head.checked_add(tail)?;
    let mut v: Vec<f64> = Vec::new();
    v.try_reserve_exact(cap).ok()?;
    let mut v = std::mem::ManuallyDrop::new(v);
    let block = Arc::new(Block {
        ptr: v.as_mut_ptr() as usize,
        cap: v.capacity(),
    });
    // SAFETY: the vector's buffer holds `capacity` slots and is owned by `block` from here on
    // (the vector is never dropped); `MaybeUninit` slots need no initialisation. The slice is
    // kept only by the two windows, each of which holds the block, so it lives as long as any
    // use of it.
    let all: &'static mut [MaybeUninit<f64>] =
        unsafe { std::slice::from_raw_parts_mut(block.ptr as *mut MaybeUninit<f64>, block.cap) };
    let (h, t) = all.split_at_mut(head.min(all.len()));
    let window = |slots, start| Window {
        slots,
        len: 0,
        start,
        block: Arc::clone(&block),
    };
    Some((window(h, 0), window(t, head)))
}

impl Window {
    /// Writes the next slot; false when the window is full.
    #[inline(always)]
    pub(crate) fn put(&mut self, v: f64) -> bool {
        match self.slots.get_mut(self.len) {
            Some(s) => {
                s.write(v);
                self.len += 1;
                true
            }
            None => false,
        }
    }

    /// True when no slot is left.
    #[inline(always)]
    pub(crate) fn is_full(&self) -> bool {
        self.len >= self.slots.len()
    }

    /// Slots written.
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// The values written.
    pub(crate) fn written(&self) -> &[f64] {
        let w = self.slots.get(..self.len).unwrap_or(&[]);
        // SAFETY: `put` is the only writer and raises `len` only after writing slot `len`, so
        // the first `len` slots hold values; `MaybeUninit<f64>` has the layout of `f64`.
        unsafe { &*(w as *const [MaybeUninit<f64>] as *const [f64]) }
    }
}

/// True when `head` and `tail` are the two windows one block was split into, in that order.
pub(crate) fn fits(head: &Window, tail: &Window) -> bool {
    Arc::ptr_eq(&head.block, &tail.block)
        && head.start == 0
        && tail.start == head.slots.len()
        && head.slots.len() + tail.slots.len() == head.block.cap
        && Arc::strong_count(&head.block) == 2
}

/// The column the head's and the tail's windows of one block wrote, the head's values then
/// the tail's, in the block itself; given back unchanged when they are not the two windows of
/// one block (`Ok(None)` cannot happen: the two windows hold the block's only references).
pub(crate) fn rejoin(head: Window, tail: Window) -> Result<Option<Vec<f64>>, (Window, Window)> {
    if !fits(&head, &tail) {
        return Err((head, tail));
    }
    let cap = head.block.cap;
    let (h, t, from) = (head.len, tail.len, tail.start);
    let Window { block, .. } = head;
    let Window { block: other, .. } = tail;
    drop(other);
    let Ok(block) = Arc::try_unwrap(block) else {
        return Ok(None);
    };
    let block = std::mem::ManuallyDrop::new(block);
    // SAFETY: the block is the whole buffer of a `Vec<f64>` of capacity `cap`, and no window
    // reaches it any more; as `MaybeUninit` slots every one of the `cap` is valid.
    let mut v = unsafe {
        Vec::<MaybeUninit<f64>>::from_raw_parts(block.ptr as *mut MaybeUninit<f64>, cap, cap)
    };
    // the tail's values right behind the head's (in place when the head filled its window)
    if from != h {
        v.copy_within(from..from + t, h);
    }
    v.truncate(h + t);
    let mut v = std::mem::ManuallyDrop::new(v);
    // SAFETY: slots `..h` are the head window's written ones, `h..h + t` now hold the tail
    // window's written ones (moved there above), so the first `h + t` are values; the buffer
    // is the vector's own, with its capacity.
    Ok(Some(unsafe {
        Vec::from_raw_parts(v.as_mut_ptr() as *mut f64, v.len(), v.capacity())
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_windows_rejoin_in_place_or_with_the_tail_moved_down() {
        for (hn, tn, hw, tw) in [(3, 4, 3, 4), (3, 4, 1, 2), (0, 5, 0, 3), (4, 0, 2, 0)] {
            let (mut h, mut t) = split(hn, tn).expect("memory");
            for i in 0..hw {
                assert!(h.put(i as f64));
            }
            for i in 0..tw {
                assert!(t.put(100.0 + i as f64));
            }
            assert_eq!(h.is_full(), hw == hn);
            assert_eq!(t.is_full(), tw == tn);
            if tw == tn {
                assert!(!t.put(f64::NAN));
            }
            let v = rejoin(h, t)
                .ok()
                .flatten()
                .expect("the two windows of one block");
            let want: Vec<f64> = (0..hw)
                .map(|i| i as f64)
                .chain((0..tw).map(|i| 100.0 + i as f64))
                .collect();
            assert_eq!(v[..], want[..]);
            assert!(v.capacity() >= hn + tn);
        }
    }

    #[test]
    fn windows_of_different_blocks_are_given_back() {
        let (h, _t) = split(2, 2).expect("memory");
        let (_h2, t2) = split(2, 2).expect("memory");
        let (h, t2) = rejoin(h, t2).expect_err("not one block");
        assert_eq!((h.len(), t2.len()), (0, 0));
        let (mut w, _) = split(2, 0).expect("memory");
        assert!(w.put(1.5) && w.put(2.5) && !w.put(3.5) && w.is_full());
        assert_eq!(w.written(), [1.5, 2.5]);
    }
}
