//! The lean runtime stays lean: `icrl-runtime` with `default-features = false`
//! (the policy alone) pulls at most ten crates beyond tract-onnx's own, and
//! none of the CLI's, plots', Omniglot archives' or OS entropy's.

use std::collections::BTreeSet;
use std::process::Command;

/// At most this many crates beyond tract-onnx's own, the project's included.
const MAX_EXTRA_CRATES: usize = 10;

/// `name version` of every crate in a package's normal dependency tree.
fn crates(args: &[&str]) -> BTreeSet<String> {
    let out = Command::new(env!("CARGO"))
        .args(["tree", "--offline", "-e", "normal", "--prefix", "none", "-f", "{p}"])
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .expect("cargo tree runs");
    assert!(out.status.success(), "cargo tree {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout)
        .expect("utf-8")
        .lines()
        .map(|l| l.trim_end_matches(" (*)").split(" (").next().unwrap_or(l).trim().to_string())
        .filter(|l| !l.is_empty())
        .collect()
}

fn name(krate: &str) -> &str {
    krate.split_whitespace().next().unwrap_or(krate)
}

#[test]
fn the_lean_runtime_adds_at_most_ten_crates_to_tract() {
    let tract = crates(&["-p", "tract-onnx"]);
    let lean = crates(&["-p", "icrl-runtime", "--no-default-features"]);
    let extra: Vec<&String> = lean.difference(&tract).collect();
    assert!(
        extra.len() <= MAX_EXTRA_CRATES,
        "the lean runtime pulls {} crates beyond tract-onnx's: {extra:?}",
        extra.len()
    );
    for banned in ["clap", "plotters", "image", "zip", "roxmltree", "font8x8", "getrandom", "sha2"]
    {
        let from_us = extra.iter().any(|c| name(c) == banned);
        assert!(!from_us, "the lean runtime depends on {banned}: {extra:?}");
    }
    assert!(lean.iter().any(|c| name(c) == "icrl-env"), "{lean:?}");
}

#[test]
fn the_full_runtime_still_has_its_cli_and_plots() {
    let full = crates(&["-p", "icrl-runtime"]);
    for wanted in ["clap", "plotters", "image", "zip"] {
        assert!(full.iter().any(|c| name(c) == wanted), "icrl-runtime lost {wanted}");
    }
}
