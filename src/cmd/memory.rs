//! The allocator's settings for the whole process, made once at start.
//!
//! A tune allocates and frees many buffers of a few to a hundred megabytes (filtered signals,
//! influence rows, the plant fit's moments). glibc serves each of those with a fresh `mmap` and
//! returns it with `munmap`, so every one is faulted in again page by page: on the
//! 502,000-sample flight about half of the minor faults and a third of the CPU time in the
//! kernel. Raising the mmap threshold to 256 MiB and the trim threshold to 1 GiB keeps freed
//! buffers in the heap for the next one. The peak memory stays that of the largest set of
//! buffers alive at once; only its return to the system waits for the process's end, which
//! comes after the command's work. One arena for every thread: the tune's parts run side by
//! side on scoped threads, and a buffer one thread frees is then reused by the next one any
//! thread asks for (with an arena per thread each kept its own freed buffers: 1.5 times the
//! peak memory and 1.7 times the minor faults). Other C libraries and systems keep their
//! defaults.

/// Allocations up to this size come from the heap and are reused after a free.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const MMAP_THRESHOLD: libc::c_int = 256 << 20;
/// Free memory at the top of the heap up to this size is kept, not given back.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const TRIM_THRESHOLD: libc::c_int = 1 << 30;

/// The heap grows by at least this much beyond each request, so that the 2 MiB blocks a huge
/// page needs lie whole inside the heap when they are first touched.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const TOP_PAD: libc::c_int = 32 << 20;

/// Arenas of the allocator, shared by all threads.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const ARENAS: libc::c_int = 1;

/// Sets the allocator's thresholds and arenas (glibc); elsewhere does nothing. A refused setting (the C
/// library answers 0) leaves that default in place, which changes only the speed.
pub fn configure() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only changes three numbers of glibc's allocator; it is called before any
    // thread is started and with parameters glibc documents for it.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD);
        libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD);
        libc::mallopt(libc::M_ARENA_MAX, ARENAS);
        libc::mallopt(libc::M_TOP_PAD, TOP_PAD);
    }
}

/// Allocations from this size on are asked to be backed by huge pages.
const HUGE_FROM: usize = 1 << 20;

/// The system allocator, with every allocation of [`HUGE_FROM`] bytes or more marked for
/// transparent huge pages (`MADV_HUGEPAGE`; Linux only, elsewhere the system allocator alone).
///
/// The kept signals and a tune's buffers are vectors of tens of megabytes, each touched once
/// front to back as it is filled. In 4 KiB pages every one costs a minor fault, a zeroed page
/// and a page-table entry per 4 KiB: on the 502,000-sample flight about 31,000 faults and a third
/// of a read's CPU time in the kernel. Most systems enable transparent huge pages only where a
/// program asks (`madvise`), so vrft asks for its large buffers: a 2 MiB page is faulted, zeroed
/// and mapped once. The advice is a hint; a kernel without huge pages, or one short of free
/// 2 MiB blocks, answers with ordinary pages, which changes only the speed.
pub struct HugePages;

// SAFETY: every method hands the layout unchanged to the system allocator and returns what it
// returns; the only addition is `madvise` on whole pages inside the block just returned, which
// changes how the kernel backs the block, never its contents or its addresses.
unsafe impl std::alloc::GlobalAlloc for HugePages {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        // SAFETY: the caller's contract for `alloc` is passed on unchanged.
        advise(unsafe { std::alloc::System.alloc(layout) }, layout.size())
    }

    unsafe fn alloc_zeroed(&self, layout: std::alloc::Layout) -> *mut u8 {
        // SAFETY: the caller's contract for `alloc_zeroed` is passed on unchanged.
        advise(
            unsafe { std::alloc::System.alloc_zeroed(layout) },
            layout.size(),
        )
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: the caller's contract for `dealloc` is passed on unchanged.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: std::alloc::Layout, new: usize) -> *mut u8 {
        // SAFETY: the caller's contract for `realloc` is passed on unchanged.
        advise(unsafe { std::alloc::System.realloc(ptr, layout, new) }, new)
    }
}

/// Marks the pages of a block of `len` bytes at `ptr` for huge pages when the block is large;
/// returns `ptr` unchanged. A null pointer (a failed allocation) is passed through.
///
/// A block inside the heap is advised together with the heap's untouched top up to the
/// current break: glibc grows the heap by `brk` in steps of at least [`TOP_PAD`], and a huge
/// page can back only a 2 MiB block that lies whole inside one advised mapping, so advising
/// only the block itself would leave most of a 2 MiB-sized column on ordinary pages.
#[inline]
fn advise(ptr: *mut u8, len: usize) -> *mut u8 {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    if len >= HUGE_FROM && !ptr.is_null() {
        const PAGE: usize = 4096;
        let from = ptr as usize & !(PAGE - 1);
        // SAFETY: `sbrk(0)` only reads the current program break.
        let brk = unsafe { libc::sbrk(0) } as usize;
        let block_end = (ptr as usize).saturating_add(len);
        let end = if from < brk && block_end <= brk {
            brk
        } else {
            block_end
        };
        let end = end.next_multiple_of(PAGE);
        // SAFETY: MADV_HUGEPAGE changes how the kernel backs the pages of [from, end), never a
        // byte of them or their addresses: the block just handed out, and in the heap the rest
        // up to the break (other blocks and free space, all this process's own heap). A refusal
        // (no huge-page support) only costs speed, so its answer is not needed.
        unsafe {
            libc::madvise(from as *mut libc::c_void, end - from, libc::MADV_HUGEPAGE);
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    let _ = len;
    ptr
}
