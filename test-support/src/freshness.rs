//! Whether a built artifact (a C library, a wasm module) is at least as new as
//! the sources it is built from: the tests that use artifacts `cargo test`
//! does not build refuse stale ones instead of testing old code.

use std::path::Path;
use std::time::SystemTime;

/// The newest modification time of the files under `dir` (recursively).
pub fn newest_under(dir: &Path) -> std::io::Result<SystemTime> {
    let mut newest = SystemTime::UNIX_EPOCH;
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        let t = if path.is_dir() { newest_under(&path)? } else { path.metadata()?.modified()? };
        newest = newest.max(t);
    }
    Ok(newest)
}

/// True when `artifact` exists and is no older than every file under each of
/// `sources`.
pub fn is_fresh(artifact: &Path, sources: &[&Path]) -> std::io::Result<bool> {
    let Ok(built) = artifact.metadata().and_then(|m| m.modified()) else {
        return Ok(false);
    };
    for dir in sources {
        if newest_under(dir)? > built {
            return Ok(false);
        }
    }
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_artifact_older_than_a_source_is_stale_and_a_missing_one_too() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("src");
        std::fs::create_dir_all(src.join("deep")).unwrap();
        std::fs::write(src.join("deep/a.rs"), "old").unwrap();
        let artifact = dir.path().join("lib.a");
        assert!(!is_fresh(&artifact, &[&src]).unwrap(), "missing");
        std::fs::write(&artifact, "built").unwrap();
        let later = SystemTime::now() + std::time::Duration::from_secs(60);
        std::fs::File::options().write(true).open(&artifact).unwrap().set_modified(later).unwrap();
        assert!(is_fresh(&artifact, &[&src]).unwrap());
        let newer = later + std::time::Duration::from_secs(60);
        let f = std::fs::File::options().write(true).open(src.join("deep/a.rs")).unwrap();
        f.set_modified(newer).unwrap();
        assert!(!is_fresh(&artifact, &[&src]).unwrap(), "a source changed after the build");
    }
}
