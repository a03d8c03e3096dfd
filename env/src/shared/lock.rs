//! An exclusive lock on a file, so that two processes never write one run
//! at once (the trainer's run folder, the sweep's point).
//!
//! The lock is an advisory `flock`, taken without waiting: the operating
//! system releases it when its process ends, however it ends, so a killed run
//! never leaves a stale lock. The file keeps its holder's process id and host
//! for the message the other process prints.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// Why a lock was not taken.
#[derive(Debug)]
pub enum LockFailure {
    /// Another process holds it; what its lock file says of it.
    Held(String),
    /// The lock file could not be opened, locked or written.
    Io(std::io::Error),
}

/// A held lock; released when dropped.
#[derive(Debug)]
pub struct FileLock {
    file: File,
    path: PathBuf,
}

fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown host".into())
}

impl FileLock {
    /// Takes the lock at `path` (creating the file and its folder), or says
    /// who holds it.
    pub fn acquire(path: &Path) -> Result<FileLock, LockFailure> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(LockFailure::Io)?;
        }
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(LockFailure::Io)?;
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
                return Err(LockFailure::Held(holder));
            }
            Err(TryLockError::Error(e)) => return Err(LockFailure::Io(e)),
        }
        let me = format!("pid {} on {}", std::process::id(), host());
        file.set_len(0)
            .and_then(|_| file.rewind())
            .and_then(|_| file.write_all(me.as_bytes()))
            .map_err(LockFailure::Io)?;
        Ok(FileLock { file, path: path.to_path_buf() })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for FileLock {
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
        let first = FileLock::acquire(&path).unwrap();
        match FileLock::acquire(&path) {
            Err(LockFailure::Held(holder)) => {
                assert!(holder.contains(&format!("pid {}", std::process::id())), "{holder}")
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(first.path(), path);
        drop(first);
        FileLock::acquire(&path).unwrap();
    }
}
