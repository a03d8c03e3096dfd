//! Process-wide settings for a training program, applied once by
//! [`configure`] at the start of `main`.
//!
//! - candle's own parallel kernels (the element-wise ops of its backward
//!   pass) use a pool of their own, whose worker spins for a while after
//!   every op, taking a core from rayon's workers while they run the next
//!   kernel: it is asked to sleep at once instead
//!   (`CANDLE_BARRIER_POOL_SPIN_LIMIT=0`).
//! - mimalloc hands memory that has been free for a while back to the
//!   system; a training step frees and reallocates the same large buffers
//!   every step, so each step faulted them in again and the kernel zeroed
//!   every page (about 1,800 page faults per step on the small preset). The
//!   freed memory is kept instead (`mi_option_purge_delay = -1`): the
//!   process holds its peak memory for its lifetime, which is what a
//!   training run uses anyway.
//!
//! Measured on the small preset's step (2 cores, medians of 8 steps, 3
//! alternating runs each, `step_parts small step`): the spin limit 431 -> 428
//! ms, the kept memory 384 -> 377 ms.

/// `mi_option_purge_delay`: index 15 of mimalloc's `mi_option_e` (v2 and
/// v3 alike); libmimalloc-sys names the options around it but not this one.
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// candle's variable for its pool worker's spin limit.
const SPIN_LIMIT_VAR: &str = "CANDLE_BARRIER_POOL_SPIN_LIMIT";

/// The most worker threads a pool may be given (`threads`,
/// `RAYON_NUM_THREADS`): far above any host's cores, far below where
/// spawning them fails and aborts the process.
pub const MAX_THREADS: usize = 1024;

/// What is wrong with the thread variables of the environment, if anything:
/// `RAYON_NUM_THREADS` must be a whole number of at most [`MAX_THREADS`]
/// (rayon would abort the process on 100000, and ignore a word). Checked
/// before any pool starts.
pub fn thread_settings_problem() -> Option<String> {
    let value = std::env::var_os("RAYON_NUM_THREADS")?;
    let text = value.to_string_lossy();
    match text.trim().parse::<usize>() {
        Ok(n) if n <= MAX_THREADS => None,
        Ok(n) => {
            Some(format!("RAYON_NUM_THREADS={n}: at most {MAX_THREADS} threads (0: all cores)"))
        }
        Err(_) => Some(format!("RAYON_NUM_THREADS={text:?} is not a number of threads")),
    }
}

/// Applies the settings above. Call it first thing in `main`, before any
/// other thread exists: it sets a process environment variable, which candle
/// reads when it starts its pool. An explicitly set `CANDLE_BARRIER_POOL_SPIN_LIMIT`
/// or `MIMALLOC_PURGE_DELAY` is left as it is.
pub fn configure() {
    if std::env::var_os(SPIN_LIMIT_VAR).is_none() {
        std::env::set_var(SPIN_LIMIT_VAR, "0");
    }
    keep_freed_memory();
}

/// Tells mimalloc never to hand freed memory back to the system, unless
/// `MIMALLOC_PURGE_DELAY` says otherwise.
fn keep_freed_memory() {
    if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none() {
        // SAFETY: sets one option of mimalloc, whose options may be changed
        // at run time; a program whose allocator is not mimalloc only sets
        // an unused value.
        unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn freed_memory_is_kept() {
        // (Only the allocator option: setting a variable would race with
        // other test threads reading the environment.)
        keep_freed_memory();
        // SAFETY: reads one mimalloc option.
        let delay = unsafe { libmimalloc_sys::mi_option_get(MI_OPTION_PURGE_DELAY) };
        if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none() {
            assert_eq!(delay, -1);
        }
    }
}
