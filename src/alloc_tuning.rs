//! Keeps freed tensor buffers in the process instead of returning them to the OS.
//!
//! glibc's `malloc` serves blocks above its mmap threshold (128 KiB at start, raised as big
//! blocks are freed) with fresh `mmap`s and unmaps them on free, so a tensor op's output
//! buffer is often new memory: every 4 KiB page of it costs a page fault on first write.
//! Measured on RAFT's 3x3 256->192 conv at 12x16: 0.4 ms of its 1.8 ms forward was the page
//! faults of one 1.7 MB scratch buffer. With the thresholds below, blocks up to 32 MiB come
//! from the heap and are reused (`focusflow bench model` before and after is in the README).

/// Raises glibc's mmap and trim thresholds (a no-op elsewhere). Called once by the binary.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // 32 MiB is the largest mmap threshold glibc accepts on 64-bit (HEAP_MAX_SIZE / 2).
        const THRESHOLD: libc::c_int = 32 << 20;
        // SAFETY: mallopt only changes allocator parameters; it is called before any threads
        // are started.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, THRESHOLD);
            libc::mallopt(libc::M_TRIM_THRESHOLD, 4 * THRESHOLD);
        }
    }
}
