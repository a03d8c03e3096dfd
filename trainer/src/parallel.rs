//! Where the trainer's work runs.
//!
//! Every kernel of [`crate::kernels::dense`], [`crate::kernels::block`], [`crate::kernels::trunk`] and
//! the optimizer splits its work with rayon. Called from a thread outside
//! rayon's pool (the program's main thread), each of those hundreds of
//! parallel sections per step hands its job to the pool and puts the caller
//! to sleep until the job is done; the caller then has to be woken and
//! scheduled again, on a machine whose cores the pool's workers are still
//! spinning on, looking for the next job. Run from a worker of the pool, a
//! parallel section starts at once on the calling thread and only the spare
//! halves are stolen. [`on_workers`] runs a whole training run that way: it
//! took the training step from 454 to 434 ms on the small preset and from 112
//! to 103 ms on tiny (2 cores, docs/PERFORMANCE.md).
//! [`crate::process`] has the other process-wide settings of a training
//! program.

/// Runs `f` on a worker thread of rayon's global pool and returns its
/// result; the calling thread waits. From inside the pool, `f` runs on the
/// calling thread. `RAYON_NUM_THREADS` sizes the global pool; a training run
/// with the config's `threads` set runs on a pool of its own instead.
pub fn on_workers<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        return f();
    }
    rayon::scope(|_| f())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn work_runs_on_a_pool_worker_and_returns_its_result() {
        assert_eq!(
            rayon::current_thread_index(),
            None,
            "the test harness thread is not a rayon worker"
        );
        let (inside, nested, value) = on_workers(|| {
            (rayon::current_thread_index(), on_workers(rayon::current_thread_index), 6 * 7)
        });
        assert!(inside.is_some(), "on_workers ran its closure outside the pool");
        assert_eq!(nested, inside, "a nested call ran on another thread");
        assert_eq!(value, 42);
    }

    #[test]
    fn errors_come_back_to_the_caller() {
        let r: Result<(), String> = on_workers(|| Err("no batch".to_string()));
        assert_eq!(r.unwrap_err(), "no batch");
    }
}
