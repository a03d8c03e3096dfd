//! Every file a tool reads has a size bound suited to its kind, every
//! error message a bounded length, and every thread count a bound: a path to `/dev/zero` (or a symlink to
//! it) is refused at once, exit 2, naming the file; a config whose one line
//! is most of a megabyte does not come back as a megabyte of error.

use std::process::{Command, Output};

use icrl_tests::fuzz::sibling_binary;

fn run(bin: &str, args: &[&str]) -> Output {
    Command::new(sibling_binary(bin).unwrap()).args(args).output().unwrap()
}

fn refused(o: &Output, what: &str, wanted: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{what}: {err}");
    assert!(err.contains(wanted), "{what}: {err}");
}

#[test]
fn endless_files_are_refused_by_their_bound() {
    let dir = tempfile::tempdir().unwrap();
    let zero = dir.path().join("zero.toml");
    std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
    let zero = zero.to_str().unwrap();
    let out = dir.path().join("run");
    let o = run("icrl-train", &["--config", zero, "--out", out.to_str().unwrap()]);
    refused(&o, "icrl-train --config", "larger than the 1048576 bytes a config file may hold");
    let demo = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/demo.json");
    let o = run("icrl-run", &["--model", "/dev/zero", "--demo", demo]);
    refused(
        &o,
        "icrl-run --model",
        "larger than the 536870912 bytes a model or tensor file may hold",
    );
    let o = run("icrl-run", &["--demo", zero]);
    refused(&o, "icrl-run --demo", "larger than the 67108864 bytes a JSON file may hold");
    let o = run("icrl-sweep", &["plan", zero]);
    refused(&o, "icrl-sweep plan", "larger than the 1048576 bytes a config file may hold");
}

#[test]
fn a_parse_error_on_a_huge_line_is_cut() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("long.toml");
    std::fs::write(&cfg, format!("name = \"{}", "x".repeat(900_000))).unwrap();
    let out = dir.path().join("run");
    let o = run("icrl-train", &["--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{}", &err[..err.len().min(500)]);
    assert!(err.len() < 5000 && err.contains("more characters)"), "{} bytes", err.len());
}

#[test]
fn a_thread_count_past_the_bound_is_refused_before_any_pool_starts() {
    for (value, wanted) in [("100000", "at most 1024 threads"), ("many", "is not a number")] {
        let o = Command::new(sibling_binary("icrl-train").unwrap())
            .args(["--print-config"])
            .env("RAYON_NUM_THREADS", value)
            .output()
            .unwrap();
        refused(&o, &format!("RAYON_NUM_THREADS={value}"), wanted);
    }
    let o = run("icrl-train", &["--print-config", "--set", "threads=100000"]);
    refused(&o, "threads=100000", "threads = 100000: at most 1024");
}

#[test]
fn a_kernel_choice_that_is_not_utf8_is_refused_not_ignored() {
    use std::os::unix::ffi::OsStrExt;
    let demo = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/demo.json");
    let o = Command::new(sibling_binary("icrl-run").unwrap())
        .args(["--demo", demo])
        .env("ICRL_TRACT_KERNELS", std::ffi::OsStr::from_bytes(b"ho\xffst"))
        .output()
        .unwrap();
    refused(&o, "ICRL_TRACT_KERNELS not UTF-8", "is not UTF-8");
}
