//! include/icrl.h declares exactly the functions the library exports.

use std::collections::BTreeSet;

fn exported() -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    for entry in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/src")).unwrap() {
        let text = std::fs::read_to_string(entry.unwrap().path()).unwrap();
        let mut lines = text.lines().peekable();
        while let Some(line) = lines.next() {
            if line.trim() == "#[no_mangle]" {
                let def = lines.next().unwrap_or_default();
                let name = def.split("fn ").nth(1).and_then(|r| r.split('(').next());
                names.insert(name.expect("a function after #[no_mangle]").trim().to_string());
            }
        }
    }
    names
}

fn declared() -> BTreeSet<String> {
    let header = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/include/icrl.h"))
        .expect("the header");
    header
        .split(|c: char| !(c.is_alphanumeric() || c == '_'))
        .filter(|w| w.starts_with("icrl_") && w.chars().any(|c| c.is_lowercase()))
        .filter(|w| !matches!(*w, "icrl_policy" | "icrl_session" | "icrl_demo"))
        .map(String::from)
        .collect()
}

#[test]
fn the_header_declares_every_export_and_nothing_else() {
    let (exported, declared) = (exported(), declared());
    assert!(exported.len() >= 20, "{exported:?}");
    let missing: Vec<_> = exported.difference(&declared).collect();
    let stale: Vec<_> = declared.difference(&exported).collect();
    assert!(missing.is_empty(), "exported but not in include/icrl.h: {missing:?}");
    assert!(stale.is_empty(), "in include/icrl.h but not exported: {stale:?}");
}

#[test]
fn the_header_codes_are_the_library_codes() {
    let header =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/include/icrl.h")).unwrap();
    use icrl::status::*;
    for (name, value) in [
        ("ICRL_OK", ICRL_OK),
        ("ICRL_ERR_ARGUMENT", ICRL_ERR_ARGUMENT),
        ("ICRL_ERR_IO", ICRL_ERR_IO),
        ("ICRL_ERR_MODEL", ICRL_ERR_MODEL),
        ("ICRL_ERR_INPUT", ICRL_ERR_INPUT),
        ("ICRL_ERR_RUNTIME", ICRL_ERR_RUNTIME),
        ("ICRL_ERR_PANIC", ICRL_ERR_PANIC),
        ("ICRL_OBS_DIM", icrl_env::OBS_DIM as i32),
        ("ICRL_ACTION_DIM", icrl_env::ACTION_DIM as i32),
    ] {
        assert!(header.contains(&format!("#define {name} {value}\n")), "{name} is not {value}");
    }
}
