//! The process's heap policy.
//!
//! Each frame allocates and frees buffers of megabytes (image pyramids, flow fields). glibc's
//! `malloc` serves a block that large from a fresh `mmap` and returns it to the system on free,
//! so every frame paid for zeroed pages again: page faults and `memset` were 7 % of the CPU
//! time on the 7-Scenes stretch. Kept in the heap instead, `openvo run` on it took 11.5–11.8 s
//! against 14.1–15.6 s (runs alternated on one machine), the peak resident memory 48 MB against
//! 47 MB (the same buffers are reused).

/// Keeps large freed blocks in the process's heap for reuse instead of returning them to the
/// system (glibc only; elsewhere a no-op). Call it once, first thing in `main`.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // Blocks up to this size come from the heap, not from a fresh mapping each.
        const MMAP_THRESHOLD_BYTES: libc::c_int = 256 << 20;
        // The heap's free top is given back to the system only beyond this.
        const TRIM_THRESHOLD_BYTES: libc::c_int = 1 << 30;
        // SAFETY: `mallopt` only sets allocator parameters; it is called before any other
        // thread exists, and a refused setting leaves the default.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES);
            libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES);
        }
    }
}
