//! The one way a log file is brought into memory: a read-only memory map (an empty file gives
//! an empty slice, which a map cannot hold), with the kernel told to read ahead, and a way to
//! hand back pages a reader has finished with.

use std::path::Path;

use super::LogError;

/// A whole log file as bytes.
pub(crate) struct Mapped(Option<memmap2::Mmap>);

impl Mapped {
    /// Maps `path` read-only.
    ///
    /// # Errors
    /// [`LogError::Io`] when the file cannot be opened, measured or mapped.
    pub(crate) fn open(path: &Path) -> Result<Self, LogError> {
        let io = |source| LogError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        if file.metadata().map_err(io)?.len() == 0 {
            return Ok(Self(None));
        }
        // SAFETY: the map is read-only and private to the reader that holds it. If another
        // process truncates or rewrites the file while it is read, the bytes may change under
        // us (or a page fault may raise SIGBUS); that is the documented limit of reading logs
        // by memory map. Flight logs are finished files, and every reader reads only through
        // checked slices of the map's length.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        #[cfg(unix)]
        {
            // One pass front to back: let the kernel read ahead. Failure only costs speed.
            let _ = map.advise(memmap2::Advice::Sequential);
        }
        Ok(Self(Some(map)))
    }

    /// Tells the kernel that `len` bytes from `from` will not be read again, so their pages
    /// can be dropped from this process (they are copies of the file). Failure only costs memory.
    pub(crate) fn release(&self, from: usize, len: usize) {
        #[cfg(unix)]
        if let Some(map) = &self.0 {
            // SAFETY: the map is a read-only shared file mapping, so MADV_DONTNEED only drops
            // pages that are copies of the file; a later access reads them from the file again.
            unsafe {
                let _ = map.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, from, len);
            }
        }
        #[cfg(not(unix))]
        let _ = (from, len);
    }
}

impl std::ops::Deref for Mapped {
    type Target = [u8];

    fn deref(&self) -> &[u8] {
        self.0.as_deref().unwrap_or(&[])
    }
}
