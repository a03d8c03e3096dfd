//! One lock per point, so that two processes handed the same point (a
//! scheduler's retry, two laptops on one shared folder) never train it at once.
//!
//! The lock is an advisory `flock` on `<run dir>.lock`, taken without
//! waiting: the operating system releases it when its process ends, however
//! it ends, so a killed run never leaves a stale lock. The file keeps its
//! holder's process id and host for the message the other process prints.

use std::path::Path;

use icrl_env::shared::lock::{FileLock, LockFailure};

use crate::error::{Error, Result};

/// A held point lock; released when dropped.
#[derive(Debug)]
pub struct PointLock(FileLock);

impl PointLock {
    /// Takes the lock at `path` for point `id`, or says who holds it.
    pub fn acquire(path: &Path, id: &str) -> Result<PointLock> {
        match FileLock::acquire(path) {
            Ok(l) => Ok(PointLock(l)),
            Err(LockFailure::Held(holder)) => Err(Error::Busy { id: id.to_string(), holder }),
            Err(LockFailure::Io(e)) => Err(Error::io(path, format!("cannot lock: {e}"))),
        }
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        self.0.path()
    }
}
