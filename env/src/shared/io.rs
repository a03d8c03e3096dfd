//! File input and output that a hostile or unlucky path cannot turn against
//! the tools: atomic output (write to a temporary file beside the target, then
//! rename, so that a crash never leaves a truncated or half-written file) and
//! bounded input (a read stops at a size suited to the file's kind, so that a
//! path to `/dev/zero` or a huge file is an error, not a process that eats
//! the host's memory), with error messages of bounded length.

use std::io::{Read, Write};
use std::path::Path;

use crate::error::{Error, Result};

/// Writes `bytes` to `path` atomically (temp file in the same folder, fsync, rename).
pub fn write_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    let path = path.as_ref();
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let name =
        path.file_name().ok_or_else(|| Error::io(path, std::io::Error::other("no file name")))?;
    let tmp = dir.join(format!(".{}.{}.tmp", name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// The kinds of file the tools read, each with its size bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileKind {
    /// A TOML config or sweep file: 1 MiB.
    Config,
    /// A small JSON file (a run's `latest.json`, `state.json`, a point's
    /// summary, `eval.json`, a demo file, a checkpoint's digests): 64 MiB.
    Json,
    /// A drawing (stroke file, SVG, JSON of strokes): 64 MiB.
    Drawing,
    /// A run's `metrics.jsonl`: 256 MiB.
    Metrics,
    /// A model file, a checkpoint's tensors or a data set's tensor: 512 MiB
    /// (a hundred times the largest preset's).
    Model,
}

impl FileKind {
    /// The most bytes a file of this kind may hold.
    pub fn bound(self) -> u64 {
        match self {
            FileKind::Config => 1 << 20,
            FileKind::Json | FileKind::Drawing => 64 << 20,
            FileKind::Metrics => 256 << 20,
            FileKind::Model => 512 << 20,
        }
    }

    fn name(self) -> &'static str {
        match self {
            FileKind::Config => "config file",
            FileKind::Json => "JSON file",
            FileKind::Drawing => "drawing",
            FileKind::Metrics => "metrics file",
            FileKind::Model => "model or tensor file",
        }
    }
}

/// Reads at most [`FileKind::bound`] bytes of `path`: a longer file (or an
/// endless one: `/dev/zero`, a FIFO that never ends) is an
/// [`std::io::ErrorKind::InvalidData`] error saying so.
pub fn read_bounded(path: impl AsRef<Path>, kind: FileKind) -> std::io::Result<Vec<u8>> {
    let bound = kind.bound();
    let too_large = || {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("larger than the {bound} bytes a {} may hold", kind.name()),
        )
    };
    let file = std::fs::File::open(path.as_ref())?;
    // A regular file says its size: refused without reading it. Devices and
    // pipes do not: read up to the bound.
    let meta = file.metadata()?;
    if meta.is_file() && meta.len() > bound {
        return Err(too_large());
    }
    let mut bytes = Vec::new();
    file.take(bound + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > bound {
        return Err(too_large());
    }
    Ok(bytes)
}

/// [`read_bounded`] as UTF-8 text.
pub fn read_text_bounded(path: impl AsRef<Path>, kind: FileKind) -> std::io::Result<String> {
    String::from_utf8(read_bounded(path, kind)?)
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidData, "not UTF-8 text"))
}

/// `message` cut to at most `max` characters, saying how much was cut: a
/// parser's error may quote a whole line of the file, which can be the whole
/// file.
pub fn bounded_message(message: &str, max: usize) -> String {
    let n = message.chars().count();
    if n <= max {
        return message.to_string();
    }
    let kept: String = message.chars().take(max).collect();
    format!("{kept}... ({} more characters)", n - max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_endless_or_oversized_file_is_refused_and_messages_are_cut() {
        let e = read_bounded("/dev/zero", FileKind::Config).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        assert!(e.to_string().contains("1048576 bytes a config file"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        std::fs::write(&p, vec![b'a'; (1 << 20) + 1]).unwrap();
        assert!(read_text_bounded(&p, FileKind::Config).is_err());
        std::fs::write(&p, "x = 1").unwrap();
        assert_eq!(read_text_bounded(&p, FileKind::Config).unwrap(), "x = 1");
        std::fs::write(&p, [0xff, 0xfe]).unwrap();
        assert!(read_text_bounded(&p, FileKind::Config).unwrap_err().to_string().contains("UTF-8"));
        assert!(read_bounded(dir.path(), FileKind::Json).is_err(), "a folder");
        assert_eq!(bounded_message("short", 10), "short");
        let long = "é".repeat(5000);
        let cut = bounded_message(&long, 100);
        assert!(cut.ends_with("... (4900 more characters)") && cut.chars().count() < 130, "{cut}");
    }

    #[test]
    fn writes_and_replaces_and_reports_unwritable_folders() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temp file left behind");
        let err = write_atomic(dir.path().join("missing/x.json"), b"z").unwrap_err();
        assert!(err.to_string().contains("missing/x.json"), "{err}");
    }
}
