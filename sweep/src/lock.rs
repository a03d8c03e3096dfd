//! One lock per point, so that two processes handed the same point (a
//! scheduler's retry, two laptops on one shared folder) never train it at once.
//!
//! The lock is an advisory `flock` on `<run dir>.lock`, taken without
//! waiting: the operating system releases it when its process ends, however
//! it ends, so a killed run never leaves a stale lock. The file keeps its
//! holder's process id and host for the message the other process prints.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// A held point lock; released when dropped.
#[derive(Debug)]
pub struct PointLock {
    file: File,
    path: PathBuf,
}

fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown host".into())
}

impl PointLock {
    /// Takes the lock at `path` for point `id`, or says who holds it.
    pub fn acquire(path: &Path, id: &str) -> Result<PointLock> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = if holder.trim().is_empty() {
                    "holder unknown".to_string()
                } else {
                    holder.trim().to_string()
                };
                return Err(Error::Busy { id: id.to_string(), holder });
            }
            Err(TryLockError::Error(e)) => {
                return Err(Error::io(path, format!("cannot lock: {e}")))
            }
        }
        let me = format!("pid {} on {}", std::process::id(), host());
        file.set_len(0)
            .and_then(|_| file.rewind())
            .and_then(|_| file.write_all(me.as_bytes()))
            .map_err(|e| Error::io(path, e))?;
        Ok(PointLock { file, path: path.to_path_buf() })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for PointLock {
    fn drop(&mut self) {
        let _ = self.file.set_len(0);
        let _ = self.file.unlock();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_until_the_first_lets_go() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs/p.lock");
        let first = PointLock::acquire(&path, "p").unwrap();
        let err = PointLock::acquire(&path, "p").unwrap_err().to_string();
        assert!(
            err.contains("point p is being run by another process")
                && err.contains(&format!("pid {}", std::process::id())),
            "{err}"
        );
        assert_eq!(first.path(), path);
        drop(first);
        PointLock::acquire(&path, "p").unwrap();
    }
}
