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
    }
}
