//! The fuzz targets over files a run leaves and finds: nested SVG, a cut
//! `metrics.jsonl`, damaged checkpoints, unbounded files and racing writers
//! of one run folder (targets of the fuzz harness). Each builds its input in a
//! temporary folder of its own from the case's generator, so a case is a
//! function of its seed and index (the racing writers' timings aside, which
//! decide nothing but whether the lock is ever held twice).

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::fuzz_case::{contained, mutate_bytes, Cause, Outcome};
use icrl_env::shared::io::{read_bounded, FileKind};

fn temp() -> Result<tempfile::TempDir, Outcome> {
    tempfile::tempdir().map_err(|e| Outcome::Panicked(format!("no temporary folder: {e}")))
}

fn refused() -> Outcome {
    Outcome::Refused(Cause::Validation)
}

/// `<svg>` holding `depth` nested `<g>`, a path in the innermost; some
/// mutants leave tags unclosed or close too many.
pub fn nested_svg(rng: &mut ChaCha8Rng) -> Outcome {
    let depth = 10f64.powf(rng.gen_range(0.0..5.3)) as usize;
    let (open, close) = match rng.gen_range(0..4) {
        0 => (depth, depth.saturating_sub(rng.gen_range(1..4))),
        1 => (depth, depth + rng.gen_range(1..4)),
        _ => (depth, depth),
    };
    let mut svg = String::with_capacity(8 * (open + close) + 200);
    svg.push_str(r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 100 100">"#);
    for _ in 0..open {
        svg.push_str("<g>");
    }
    svg.push_str(r#"<path d="M 10 10 L 90 20 L 50 80"/>"#);
    for _ in 0..close {
        svg.push_str("</g>");
    }
    svg.push_str("</svg>");
    let format = icrl_env::data::user_drawing::DrawingFormat::Svg;
    contained(|| match icrl_env::data::user_drawing::parse_drawing(&svg, format, "nested svg") {
        Ok(_) if depth > icrl_env::data::user_drawing::SVG_MAX_DEPTH => Outcome::Broken(format!(
            "an SVG nested {depth} deep was read (at most {} are)",
            icrl_env::data::user_drawing::SVG_MAX_DEPTH
        )),
        Ok(_) => Outcome::Accepted,
        Err(_) => refused(),
    })
}

/// One evaluation record of step `step`, as the trainer writes it.
fn record(step: usize) -> String {
    let rec = icrl_trainer::metrics::EvalRecord {
        step,
        train_zero_shot: 0.25,
        train_one_shot: 0.05 + 1.0 / step as f64,
        test_zero_shot: 0.26,
        test_one_shot: 0.06,
        test_one_shot_ci: 0.004,
        test_loss_teacher_forced: 0.01,
        train_loss: 0.012,
        test_loss_by_episode: vec![0.02, 0.01],
        train_loss_by_episode: Vec::new(),
        elapsed_s: step as f64 * 0.1,
    };
    serde_json::to_string(&rec).expect("a record serialises")
}

/// A `metrics.jsonl` of up to 12 records, cut at a random byte, with bytes
/// edited or lines doubled, then cut back to a checkpoint's step as a
/// resumed run does: the file left must hold only whole JSON lines and no
/// record past the checkpoint, and the curves reader must take it.
pub fn cut_jsonl(rng: &mut ChaCha8Rng) -> Outcome {
    let n = rng.gen_range(1..=12);
    let mut bytes: Vec<u8> =
        (1..=n).map(|i| format!("{}\n", record(10 * i))).collect::<String>().into_bytes();
    for _ in 0..rng.gen_range(1..=3) {
        match rng.gen_range(0..4) {
            0 => bytes.truncate(rng.gen_range(0..=bytes.len())),
            1 => mutate_bytes(&mut bytes, rng),
            2 => {
                let extra = record(10 * (n + 1));
                let cut = rng.gen_range(0..extra.len());
                bytes.extend_from_slice(&extra.as_bytes()[..cut]);
            }
            _ => {
                let copy = bytes.clone();
                bytes.extend_from_slice(&copy[..rng.gen_range(0..=copy.len())]);
            }
        }
    }
    let checkpoint = 10 * rng.gen_range(0..=n);
    let dir = match temp() {
        Ok(d) => d,
        Err(o) => return o,
    };
    let path = dir.path().join("metrics.jsonl");
    if let Err(e) = std::fs::write(&path, &bytes) {
        return Outcome::Panicked(format!("cannot write metrics.jsonl: {e}"));
    }
    contained(|| {
        if icrl_trainer::metrics::truncate_metrics(&path, checkpoint).is_err() {
            // Not UTF-8: the resume stops, naming the file, and changes nothing.
            return match std::fs::read(&path) {
                Ok(now) if now == bytes => refused(),
                _ => Outcome::Broken("a refused metrics.jsonl was changed".into()),
            };
        }
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) => {
                return Outcome::Broken(format!("metrics.jsonl unreadable after the cut: {e}"))
            }
        };
        for line in text.lines() {
            let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
                return Outcome::Broken(format!(
                    "a line that is not whole JSON was kept: {line:?}"
                ));
            };
            if let Ok(r) = serde_json::from_value::<icrl_trainer::metrics::EvalRecord>(v) {
                if r.step > checkpoint {
                    return Outcome::Broken(format!(
                        "a record of step {} kept past the checkpoint at {checkpoint}",
                        r.step
                    ));
                }
            }
        }
        match icrl_trainer::plot::read_records(&path) {
            Ok(_) => Outcome::Accepted,
            Err(_) => refused(),
        }
    })
}

/// A checkpoint's covered files (random contents), their digests written as
/// the trainer writes them, then one file edited, cut, emptied or removed
/// (or, in one case in ten, nothing): verification must pass the intact
/// folder and refuse every damaged one.
pub fn damaged_checkpoint(rng: &mut ChaCha8Rng) -> Outcome {
    use icrl_trainer::checkpoint_digests::{verify, write, COVERED, FILE};
    let dir = match temp() {
        Ok(d) => d,
        Err(o) => return o,
    };
    let mut files = Vec::new();
    for name in COVERED {
        let len = rng.gen_range(1..4096);
        let bytes: Vec<u8> = (0..len).map(|_| rng.gen()).collect();
        if let Err(e) = std::fs::write(dir.path().join(name), &bytes) {
            return Outcome::Panicked(format!("cannot write {name}: {e}"));
        }
        files.push(bytes);
    }
    if let Err(e) = write(dir.path()) {
        return Outcome::Panicked(format!("cannot write the digests: {e}"));
    }
    let damaged = if rng.gen_bool(0.1) {
        false
    } else if rng.gen_bool(0.15) {
        // The digest file itself: refused or, where the edit kept its
        // meaning (whitespace), passed; never a panic.
        let mut b = std::fs::read(dir.path().join(FILE)).unwrap_or_default();
        mutate_bytes(&mut b, rng);
        let _ = std::fs::write(dir.path().join(FILE), &b);
        return contained(|| match verify(dir.path()) {
            Ok(_) => Outcome::Accepted,
            Err(_) => refused(),
        });
    } else {
        let i = rng.gen_range(0..COVERED.len());
        let path = dir.path().join(COVERED[i]);
        let mut b = files[i].clone();
        match rng.gen_range(0..4) {
            0 => b.truncate(rng.gen_range(0..b.len())),
            1 => b.clear(),
            2 => {
                let _ = std::fs::remove_file(&path);
                b = Vec::new();
            }
            _ => {
                while b == files[i] {
                    mutate_bytes(&mut b, rng);
                }
            }
        }
        if path.exists() || !b.is_empty() {
            let _ = std::fs::write(&path, &b);
        }
        true
    };
    contained(|| match (verify(dir.path()), damaged) {
        (Ok(_), false) => Outcome::Accepted,
        (Ok(_), true) => Outcome::Broken("a damaged checkpoint passed its digests".into()),
        (Err(_), true) => refused(),
        (Err(e), false) => Outcome::Broken(format!("an intact checkpoint was refused: {e}")),
    })
}

/// What an unbounded-file case reads.
enum Source {
    /// A character device that never ends.
    Zero,
    /// A link to one.
    LinkToZero,
    /// A sparse regular file one byte over the kind's bound (no disk used).
    OverBound,
    /// A regular file of a few bytes.
    Small,
    /// A folder.
    Folder,
    /// Two links to each other.
    Loop,
}

/// A source read as a kind of input: the over-bound ones must be refused
/// (the endless ones by reading at most the bound, which is why they are
/// read as configs only: 1 MiB), the folder and the loop refused, the
/// small file read.
pub fn unbounded_file(rng: &mut ChaCha8Rng) -> Outcome {
    let kinds =
        [FileKind::Config, FileKind::Json, FileKind::Drawing, FileKind::Metrics, FileKind::Model];
    let source = match rng.gen_range(0..6) {
        0 => Source::Zero,
        1 => Source::LinkToZero,
        2 => Source::OverBound,
        3 => Source::Small,
        4 => Source::Folder,
        _ => Source::Loop,
    };
    let kind = match source {
        Source::Zero | Source::LinkToZero => FileKind::Config,
        _ => kinds[rng.gen_range(0..kinds.len())],
    };
    let dir = match temp() {
        Ok(d) => d,
        Err(o) => return o,
    };
    let path = dir.path().join("input");
    let made = match source {
        Source::Zero => {
            if !Path::new("/dev/zero").exists() {
                return refused();
            }
            return read_as(Path::new("/dev/zero"), kind, true);
        }
        Source::LinkToZero => std::os::unix::fs::symlink("/dev/zero", &path),
        Source::OverBound => std::fs::File::create(&path).and_then(|f| f.set_len(kind.bound() + 1)),
        Source::Small => std::fs::write(&path, b"name = \"x\"\n"),
        Source::Folder => std::fs::create_dir(&path),
        Source::Loop => std::os::unix::fs::symlink(dir.path().join("other"), &path)
            .and_then(|_| std::os::unix::fs::symlink(&path, dir.path().join("other"))),
    };
    if let Err(e) = made {
        return Outcome::Panicked(format!("cannot make the input: {e}"));
    }
    read_as(&path, kind, !matches!(source, Source::Small))
}

/// Reads `path` as `kind` (and, for a model, loads it as a policy):
/// `must_refuse` says whether accepting it breaks the bound.
fn read_as(path: &Path, kind: FileKind, must_refuse: bool) -> Outcome {
    contained(|| {
        let read = read_bounded(path, kind).map(|b| b.len());
        let loaded = if kind == FileKind::Model {
            icrl_runtime::IcrlPolicy::load(path).map(|_| 0).map_err(|e| e.to_string())
        } else {
            read.as_ref().map(|n| *n).map_err(|e| e.to_string())
        };
        match (read, loaded, must_refuse) {
            (Ok(n), _, true) => {
                Outcome::Broken(format!("{n} bytes of an unbounded input were read as {kind:?}"))
            }
            (_, Ok(_), true) => Outcome::Broken(format!("an unbounded input loaded as {kind:?}")),
            (Ok(_), _, false) => Outcome::Accepted,
            (Err(_), _, _) => refused(),
        }
    })
}

/// Two to four writers start together (each after a jitter of up to half a
/// millisecond) on one run folder and hold its lock for up to 0.3 ms: at no
/// time may two hold it, and once all have let go it can be taken again.
pub fn concurrent_writers(rng: &mut ChaCha8Rng) -> Outcome {
    let dir = match temp() {
        Ok(d) => d,
        Err(o) => return o,
    };
    let writers: Vec<(u64, u64)> =
        (0..rng.gen_range(2..=4)).map(|_| (rng.gen_range(0..500), rng.gen_range(0..300))).collect();
    let holders = Arc::new(AtomicUsize::new(0));
    let twice = Arc::new(AtomicBool::new(false));
    let threads: Vec<_> = writers
        .into_iter()
        .map(|(jitter, hold)| {
            let (out, holders, twice) = (dir.path().to_path_buf(), holders.clone(), twice.clone());
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_micros(jitter));
                if let Ok(lock) = icrl_trainer::run_folder::lock(&out) {
                    if holders.fetch_add(1, Ordering::SeqCst) != 0 {
                        twice.store(true, Ordering::SeqCst);
                    }
                    std::thread::sleep(Duration::from_micros(hold));
                    holders.fetch_sub(1, Ordering::SeqCst);
                    drop(lock);
                }
            })
        })
        .collect();
    for t in threads {
        if t.join().is_err() {
            return Outcome::Panicked("a writer panicked".into());
        }
    }
    if twice.load(Ordering::SeqCst) {
        return Outcome::Broken("two writers held one run folder's lock at once".into());
    }
    match icrl_trainer::run_folder::lock(dir.path()) {
        Ok(_) => Outcome::Accepted,
        Err(e) => Outcome::Broken(format!("the lock was not released: {e}")),
    }
}
