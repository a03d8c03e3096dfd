//! The crates' room plans hold: no two modules of a crate import each other,
//! directly or in a loop, nor do the Python package's files; the CPU
//! kernels (crate `icrl-kernels`) name nothing of the trainer.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Module path (`kernels::fused`) of every source file under `src`.
fn modules(src: &Path) -> BTreeMap<String, PathBuf> {
    let mut out = BTreeMap::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                if p.file_name().unwrap() != "bin" {
                    stack.push(p);
                }
                continue;
            }
            let rel = p.strip_prefix(src).unwrap().with_extension("");
            let mut name = rel.to_string_lossy().replace('/', "::");
            if name == "lib" {
                continue;
            }
            if let Some(stripped) = name.strip_suffix("::mod") {
                name = stripped.to_string();
            }
            out.insert(name, p);
        }
    }
    out
}

/// The modules `file` (module `me`) imports, test code and comments aside.
fn imports(me: &str, text: &str, known: &BTreeMap<String, PathBuf>) -> BTreeSet<String> {
    let code = text.split("#[cfg(test)]\nmod tests").next().unwrap_or(text);
    let parent = me.rsplit_once("::").map_or("", |(p, _)| p);
    let mut out = BTreeSet::new();
    for line in code.lines().map(str::trim).filter(|l| !l.starts_with("//")) {
        for (prefix, base) in [("crate::", String::new()), ("super::", parent.to_string())] {
            for (i, _) in line.match_indices(prefix) {
                let rest: String = line[i + prefix.len()..]
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':')
                    .collect();
                let segs: Vec<&str> = rest.split("::").filter(|s| !s.is_empty()).collect();
                // The longest prefix of the path that names a module.
                for n in (1..=segs.len()).rev() {
                    let mut cand = segs[..n].join("::");
                    if !base.is_empty() {
                        cand = format!("{base}::{cand}");
                    }
                    if known.contains_key(&cand) {
                        if cand != me && !me.starts_with(&format!("{cand}::")) {
                            out.insert(cand);
                        }
                        break;
                    }
                }
            }
        }
    }
    out
}

/// The import graph of the crate whose sources are in `src`.
fn graph_of(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let known = modules(src);
    known
        .iter()
        .map(|(m, p)| (m.clone(), imports(m, &std::fs::read_to_string(p).unwrap(), &known)))
        .collect()
}

/// The first import cycle of `graph`, as the modules it passes through.
fn first_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    // Depth-first search for a back edge; report the cycle it closes.
    fn visit(
        m: &str,
        g: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(m.to_string(), 1);
        path.push(m.to_string());
        for d in g.get(m).into_iter().flatten() {
            match state.get(d.as_str()).copied().unwrap_or(0) {
                1 => {
                    let start = path.iter().position(|p| p == d).unwrap();
                    let mut cycle = path[start..].to_vec();
                    cycle.push(d.clone());
                    return Some(cycle);
                }
                0 => {
                    if let Some(c) = visit(d, g, state, path) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        path.pop();
        state.insert(m.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for m in graph.keys() {
        if state.get(m.as_str()).copied().unwrap_or(0) == 0 {
            if let Some(cycle) = visit(m, graph, &mut state, &mut Vec::new()) {
                return Some(cycle);
            }
        }
    }
    None
}

fn crate_src(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(name).join("src")
}

#[test]
fn no_two_modules_of_a_crate_import_each_other_directly_or_in_a_loop() {
    for name in ["env", "kernels", "trainer", "runtime", "sweep", "python", "tests"] {
        let graph = graph_of(&crate_src(name));
        assert!(!graph.is_empty(), "{name}: no module found: the map is not read");
        if let Some(cycle) = first_cycle(&graph) {
            panic!("import cycle in {name}/src: {}", cycle.join(" -> "));
        }
    }
}

/// The package modules a Python file imports relatively (`from .x import`,
/// `from . import x`), native modules included.
fn python_imports(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for line in text.lines().map(str::trim) {
        if let Some(rest) = line.strip_prefix("from .") {
            let (module, names) = rest.split_once(" import ").unwrap_or((rest, ""));
            if module.is_empty() {
                out.extend(names.split(',').map(|n| n.trim().to_string()));
            } else {
                out.insert(module.to_string());
            }
        }
    }
    out
}

#[test]
fn the_python_package_has_no_import_cycle() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../python/icrl");
    let graph: BTreeMap<String, BTreeSet<String>> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "py"))
        .map(|p| {
            let m = p.file_stem().unwrap().to_string_lossy().into_owned();
            (m, python_imports(&std::fs::read_to_string(&p).unwrap()))
        })
        .collect();
    assert!(graph["__init__"].contains("env"), "{graph:?}");
    // A submodule that imports the package itself closes a loop through `__init__`.
    for (m, deps) in &graph {
        assert!(
            !deps.contains("__init__") && !deps.contains(""),
            "{m} imports the package: {deps:?}"
        );
    }
    if let Some(cycle) = first_cycle(&graph) {
        panic!("import cycle in python/icrl: {}", cycle.join(" -> "));
    }
}

#[test]
fn the_kernels_crate_imports_none_of_the_trainer() {
    // Its modules are the kernels only; what picks them (ops, the model) is the trainer's.
    let graph = graph_of(&crate_src("kernels"));
    for m in ["fused", "dense", "attention", "trunk", "block", "buffers"] {
        assert!(graph.contains_key(m), "kernels/src/{m}.rs missing: {:?}", graph.keys());
    }
    let text: String = modules(&crate_src("kernels"))
        .values()
        .map(|p| std::fs::read_to_string(p).unwrap())
        .collect();
    for trainer_module in
        ["icrl_trainer", "crate::model", "crate::config", "crate::ops", "crate::params"]
    {
        assert!(!text.contains(trainer_module), "the kernels name {trainer_module}");
    }
}

/// env/'s folders from the ground up: each may import only the folders
/// before it (and `error`), so no two of them import each other.
const ENV_FLOORS: [&str; 8] =
    ["error", "world", "shared", "data", "tasks", "policies", "pretraining", "evaluation"];

#[test]
fn env_folders_stand_in_floors_and_import_only_those_below_them_tests_included() {
    let src = crate_src("env");
    let mut checked = 0;
    for (module, path) in modules(&src) {
        let floor_of = |m: &str| ENV_FLOORS.iter().position(|f| *f == m);
        let top = module.split("::").next().unwrap();
        let mine = floor_of(top)
            .unwrap_or_else(|| panic!("env/src/{top} is no floor of {ENV_FLOORS:?}: give it one"));
        let text = std::fs::read_to_string(&path).unwrap();
        for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().starts_with("//")) {
            for (i, _) in line.match_indices("crate::") {
                let rest = &line[i + "crate::".len()..];
                let name: String =
                    rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                let at = format!("{}:{}", path.display(), n + 1);
                // A name re-exported at the crate root hides which floor it comes from.
                let theirs = floor_of(&name).unwrap_or_else(|| {
                    panic!("{at} imports `crate::{name}` through the crate root; name its module")
                });
                assert!(theirs <= mine, "{at}: {top}/ imports {name}/, a floor above it");
                checked += 1;
            }
        }
    }
    assert!(checked > 100, "only {checked} imports read: the map is not read");
}
