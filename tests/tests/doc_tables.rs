//! The tables in README.md and docs/RESULTS.md that a command writes from the
//! committed summaries (between `<!-- generated: ... -->` markers) equal that
//! command's output now (`tools/doc_tables.py`), and the check catches a
//! table edited by hand; and their links resolve (`tools/doc_links.py`).

use std::path::Path;
use std::process::Command;

/// Runs `tools/<tool>` on the files from the repository root: its success and output.
fn run_tool(tool: &str, files: &[&Path]) -> (bool, String) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new("python3")
        .arg(root.join("tools").join(tool))
        .args(files)
        .current_dir(&root)
        .output()
        .unwrap_or_else(|e| panic!("python3 runs tools/{tool}: {e}"));
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

fn check(files: &[&Path]) -> (bool, String) {
    run_tool("doc_tables.py", files)
}

#[test]
fn generated_tables_match_their_summaries_and_an_edit_is_caught() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let (readme, results) = (root.join("README.md"), root.join("docs/RESULTS.md"));
    let (ok, text) = check(&[&readme, &results]);
    assert!(ok, "{text}");
    let blocks: usize = text
        .split_whitespace()
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count in {text:?}"));
    assert!(blocks >= 11, "only {blocks} generated tables: {text}");

    // A figure edited by hand inside a generated block fails the check.
    let doc = std::fs::read_to_string(&results).unwrap();
    let at = doc.find("\n<!-- generated: ").unwrap();
    let cell = at + doc[at..].find(" ± ").unwrap() - 1;
    let mut edited = doc.clone();
    let digit = if &doc[cell..cell + 1] == "9" { "8" } else { "9" };
    edited.replace_range(cell..cell + 1, digit);
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("RESULTS.md");
    std::fs::write(&copy, edited).unwrap();
    let (ok, text) = check(&[&copy]);
    assert!(!ok && text.contains("differs from its summaries"), "{text}");
}

#[test]
fn document_links_resolve_and_a_broken_one_is_caught() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    // Every document of the checkout, the dated notes included: a note
    // moved into docs/notes/ keeps links written from docs/.
    let mut paths = Vec::new();
    for dir in ["", "docs", "docs/notes", "models", "python", "web", "examples/pytorch"] {
        for entry in std::fs::read_dir(root.join(dir)).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "md") {
                paths.push(path);
            }
        }
    }
    assert!(paths.len() > 10, "{paths:?}");
    let run = |files: &[&Path]| run_tool("doc_links.py", files);
    let (ok, text) = run(&paths.iter().map(|p| p.as_path()).collect::<Vec<_>>());
    assert!(ok, "{text}");

    // A link to a section that does not exist fails the check.
    let dir = tempfile::tempdir().unwrap();
    let doc = dir.path().join("doc.md");
    std::fs::write(&doc, "# Title\n\n[there](#title) and [nowhere](#no-such-section)\n").unwrap();
    let (ok, text) = run(&[&doc]);
    assert!(!ok && text.contains("no-such-section"), "{text}");
}
