//! How the process's allocator treats the memory it frees.
//!
//! The `precritic` binary and the `native_train` bench run on mimalloc. mimalloc hands memory that
//! stayed free for its `purge_delay` (a second in mimalloc 3) back to the kernel, and the kernel
//! zeroes each page again when it is next touched. Two of precritic's jobs free and re-allocate
//! big buffers on a rhythm slower than that, so purging costs them the zeroing and gains nothing:
//! their memory returns to the same peak anyway.
//! - A training step's activations and gradients, gigabytes at a 0.5B shape: with purging on, a
//!   sixth of a realistic-shape LoRA step's CPU time was the kernel zeroing pages (`perf`), and the
//!   step ran 1.34–1.48x slower (two runs each, `MIMALLOC_PURGE_DELAY=-1` against the default, one
//!   command). Kept, the process stays at the peak a step reaches anyway (+8 % max RSS there).
//! - A coordinator's request bodies (a UI-TARS call carries its history screenshots as base64,
//!   megabytes a step): at 1 024 concurrent episodes (`perf fleet`) the page faults of bodies
//!   built in purged memory were the biggest kernel cost after the sockets' copies.
//!
//! This module only sets and reads the option; the binary decides which commands keep memory.

/// `mi_option_purge_delay` in mimalloc 3's `mi_option_e` (the version `libmimalloc-sys` builds by
/// default; the bindings do not name it).
const PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Keep freed memory mapped for the rest of the process (mimalloc's purge delay set to never),
/// unless `MIMALLOC_PURGE_DELAY` is set in the environment, which then decides. Without mimalloc
/// as the global allocator it sets an option nothing reads.
#[allow(unsafe_code)]
pub fn keep_freed_memory_mapped() {
    if std::env::var_os("MIMALLOC_PURGE_DELAY").is_some() {
        return;
    }
    // SAFETY: stores one integer option; mimalloc reads its options atomically, at any time.
    unsafe { libmimalloc_sys::mi_option_set(PURGE_DELAY, -1) }
}

/// mimalloc's purge delay now, in milliseconds (-1: never).
#[allow(unsafe_code)]
pub fn purge_delay_ms() -> std::ffi::c_long {
    // SAFETY: reads one integer option.
    unsafe { libmimalloc_sys::mi_option_get(PURGE_DELAY) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_option_set_is_the_purge_delay() {
        if std::env::var_os("MIMALLOC_PURGE_DELAY").is_some() {
            eprintln!("MIMALLOC_PURGE_DELAY is set in the environment: nothing to check");
            return;
        }
        // mimalloc 3's documented default: the option at this index is the purge delay.
        assert_eq!(purge_delay_ms(), 1000);
        keep_freed_memory_mapped();
        assert_eq!(purge_delay_ms(), -1);
    }
}
