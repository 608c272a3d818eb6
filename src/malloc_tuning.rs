//! glibc malloc settings for the processes that run the network many times (`taxposed train`,
//! `taxposed eval`, the model benchmark).
//!
//! With glibc's defaults a freed tensor buffer of a few MiB goes back to the kernel: blocks above
//! the mmap threshold are unmapped on free, and the heap's top is trimmed once 128 KiB or more
//! of it are free. The next step's buffer of the same size is then faulted in again, a zeroed
//! page at a time; a training step of `cpu-equi` took about 10 000 such faults (~40 MB), and
//! `perf` put 11% of the step in the kernel. Keeping freed memory in the heap lets the next
//! step reuse it. The peak memory is the same (the buffers were needed at once anyway); the
//! process keeps it until it exits instead of giving it back between steps.
//!
//! Measured (`benches/model_ab.sh`, 8 alternations, `case train cpu-equi 8`, one thread, the
//! same binary with and without these settings): median 526 → 474 ms, page faults per run
//! 127 000 → 63 000 (what is left is the first touch of the peak memory).
//! `viz` has its own allocator (mimalloc), so this is not called there.

/// Largest block glibc serves from its heap instead of a fresh mapping, bytes: glibc's
/// ceiling for this setting on 64-bit targets (32 MiB), above every buffer of the shipped
/// presets' steps.
pub const MMAP_THRESHOLD_BYTES: i32 = 32 << 20;

/// Free memory at the heap's top that glibc keeps before returning it to the kernel, bytes:
/// as large as the setting takes, so it keeps all of it.
pub const TRIM_THRESHOLD_BYTES: i32 = i32::MAX;

/// Extra memory glibc asks the kernel for each time the heap grows, bytes.
pub const TOP_PAD_BYTES: i32 = 64 << 20;

/// Applies the settings above to this process's glibc malloc. Returns whether glibc accepted
/// all three; `false` off glibc (musl, macOS, Windows), where it does nothing. Call it once at
/// start-up, before the first large allocation; it changes only speed, never a value computed.
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: `mallopt` only sets allocator parameters; glibc documents it as safe to call
        // at any time, and these values are within its documented ranges.
        unsafe {
            let mmap = libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES);
            let trim = libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES);
            let pad = libc::mallopt(libc::M_TOP_PAD, TOP_PAD_BYTES);
            mmap == 1 && trim == 1 && pad == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn glibc_accepts_the_settings() {
        // glibc returns 0 for a parameter it does not know or a value out of its range.
        assert!(super::keep_freed_memory());
    }
}
