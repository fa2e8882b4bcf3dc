//! The crate's layering, checked from its source: imports point inward.
//!
//! - No import circle between top-level modules, nor between files.
//! - The core (`model`, `integrate`, `detect`, `analysis`, `surface`,
//!   `stats`) imports none of the layers above it and names no middleware
//!   or file-format crate.
//! - The middle layer (`msgs`, `config`, `topics`, `step`) imports no
//!   adapter and names no middleware.
//! - Files stay small enough to read: `node/*.rs` and
//!   `record/replay/*.rs` at most 400 lines.
//!
//! An import is any `crate::…` or `super::…` path in code (comments and
//! `#[cfg(test)]` modules at the end of a file are left out). A path is
//! resolved to the deepest module file it names.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const CORE: &[&str] = &["model", "integrate", "detect", "analysis", "surface", "stats", "error", "excitation"];
const MIDDLE: &[&str] = &["msgs", "config", "topics", "step", "typehash"];
const ADAPTERS: &[&str] = &["node", "record", "local", "playback", "view", "cli"];
const MIDDLEWARE: &[&str] = &["ros2_client", "rustdds", "mcap", "iceoryx2", "zenoh", "tokio", "tokio_tungstenite", "memmap2"];

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// Module path of a library file: `src/node/io.rs` → ["node", "io"],
/// `src/node/mod.rs` → ["node"], `src/lib.rs` → [].
fn module_of(file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src()).unwrap();
    let mut parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    let last = parts.pop().unwrap();
    let stem = last.trim_end_matches(".rs");
    if stem != "mod" && stem != "lib" {
        parts.push(stem.to_string());
    }
    parts
}

fn file_of(module: &[String]) -> Option<PathBuf> {
    if module.is_empty() {
        return Some(src().join("lib.rs"));
    }
    let base = module.iter().fold(src(), |p, m| p.join(m));
    let file = base.with_extension("rs");
    if file.exists() {
        return Some(file);
    }
    let mod_rs = base.join("mod.rs");
    mod_rs.exists().then_some(mod_rs)
}

/// The deepest module named by a path's leading segments.
fn resolve(path: &[String]) -> Vec<String> {
    for n in (1..=path.len()).rev() {
        if file_of(&path[..n]).is_some() {
            return path[..n].to_vec();
        }
    }
    Vec::new()
}

fn library_files() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).unwrap().flatten() {
            let p = entry.path();
            if p.is_dir() {
                if p.file_name().unwrap() != "cli" {
                    walk(&p, out);
                }
            } else if p.extension().is_some_and(|e| e == "rs") && p.file_name().unwrap() != "main.rs" {
                out.push(p);
            }
        }
    }
    let mut files = Vec::new();
    walk(&src(), &mut files);
    files.sort();
    files
}

/// The code of a file: comments dropped, and the trailing test module.
fn code(file: &Path) -> String {
    let text = std::fs::read_to_string(file).unwrap();
    let mut out = String::new();
    for line in text.lines() {
        let trimmed = line.trim_start();
        if trimmed.starts_with("#[cfg(test)]") {
            break;
        }
        if trimmed.starts_with("//") {
            continue;
        }
        out.push_str(line.split(" // ").next().unwrap());
        out.push('\n');
    }
    out
}

fn ident_path(s: &str) -> Vec<String> {
    s.split("::")
        .map(|seg| seg.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect::<String>())
        .take_while(|seg| !seg.is_empty())
        .collect()
}

/// The modules a file's code refers to (resolved), and the crate roots it names.
fn references(file: &Path) -> (BTreeSet<Vec<String>>, BTreeSet<String>) {
    let here = module_of(file);
    let code = code(file);
    let mut modules = BTreeSet::new();
    let mut crates = BTreeSet::new();
    let bytes = code.as_bytes();
    for (i, _) in code.match_indices("crate::") {
        if i > 0 && (bytes[i - 1].is_ascii_alphanumeric() || bytes[i - 1] == b'_' || bytes[i - 1] == b'$') {
            continue;
        }
        let path = ident_path(&code[i + "crate::".len()..]);
        if code[i + "crate::".len()..].starts_with('{') {
            panic!("{}: `crate::{{…}}` groups are not resolved by this check; write one path per module", file.display());
        }
        if !path.is_empty() && !code[i + "crate::".len() + path.join("::").len()..].starts_with('!') {
            modules.insert(resolve(&path));
        }
    }
    for (i, _) in code.match_indices("super::") {
        if i > 0 && (bytes[i - 1].is_ascii_alphanumeric() || bytes[i - 1] == b'_' || bytes[i - 1] == b':') {
            continue;
        }
        // `super` is the parent module, for `a/b.rs` and `a/b/mod.rs` alike.
        let mut base = here.clone();
        let mut rest = &code[i..];
        while let Some(r) = rest.strip_prefix("super::") {
            base.pop();
            rest = r;
        }
        let path: Vec<String> = base.into_iter().chain(ident_path(rest)).collect();
        modules.insert(resolve(&path));
    }
    for krate in MIDDLEWARE {
        let pat = format!("{krate}::");
        for (i, _) in code.match_indices(&pat) {
            if i == 0 || !(bytes[i - 1].is_ascii_alphanumeric() || bytes[i - 1] == b'_' || bytes[i - 1] == b':') {
                crates.insert(krate.to_string());
            }
        }
    }
    modules.remove(&here);
    (modules, crates)
}

/// A cycle in `graph`, if there is one.
fn find_cycle<N: Ord + Clone + std::fmt::Debug>(graph: &BTreeMap<N, BTreeSet<N>>) -> Option<Vec<N>> {
    fn visit<N: Ord + Clone>(n: &N, graph: &BTreeMap<N, BTreeSet<N>>, state: &mut BTreeMap<N, u8>, stack: &mut Vec<N>) -> Option<Vec<N>> {
        match state.get(n) {
            Some(2) => return None,
            Some(1) => {
                let start = stack.iter().position(|m| m == n).unwrap();
                let mut cycle = stack[start..].to_vec();
                cycle.push(n.clone());
                return Some(cycle);
            }
            _ => {}
        }
        state.insert(n.clone(), 1);
        stack.push(n.clone());
        for m in graph.get(n).into_iter().flatten() {
            if let Some(c) = visit(m, graph, state, stack) {
                return Some(c);
            }
        }
        stack.pop();
        state.insert(n.clone(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in graph.keys() {
        let mut stack = Vec::new();
        if let Some(c) = visit(n, graph, &mut state, &mut stack) {
            return Some(c);
        }
    }
    None
}

type Graph = BTreeMap<String, BTreeSet<String>>;

/// (file graph, top-level module graph, crates named per top-level module).
fn graphs() -> (Graph, Graph, Graph) {
    let (mut files, mut top, mut crates) = (Graph::new(), Graph::new(), Graph::new());
    for file in library_files() {
        let here = module_of(&file);
        let (refs, names) = references(&file);
        let name = here.join("::");
        let top_here = here.first().cloned().unwrap_or_default();
        for r in refs {
            files.entry(name.clone()).or_default().insert(r.join("::"));
            let top_there = r.first().cloned().unwrap_or_default();
            if !top_here.is_empty() && !top_there.is_empty() && top_here != top_there {
                top.entry(top_here.clone()).or_default().insert(top_there);
            }
        }
        crates.entry(top_here).or_default().extend(names);
    }
    (files, top, crates)
}

#[test]
fn no_import_circle_between_modules_or_files() {
    let (files, top, _) = graphs();
    assert!(files.len() > 30, "the check sees the files ({} with imports)", files.len());
    assert!(top.get("node").is_some_and(|t| t.contains("step")), "the check sees imports: {top:?}");
    if let Some(cycle) = find_cycle(&top) {
        panic!("modules import each other: {}", cycle.join(" -> "));
    }
    if let Some(cycle) = find_cycle(&files) {
        panic!("files import each other: {}", cycle.join(" -> "));
    }
}

#[test]
fn imports_point_inward() {
    let (_, top, crates) = graphs();
    for (module, deps) in &top {
        let above: &[&str] = if CORE.contains(&module.as_str()) {
            &[MIDDLE, ADAPTERS].concat()
        } else if MIDDLE.contains(&module.as_str()) {
            ADAPTERS
        } else {
            &[]
        };
        for d in deps {
            assert!(!above.contains(&d.as_str()), "`{module}` imports `{d}`, a layer above it");
        }
    }
    for (module, names) in &crates {
        if CORE.contains(&module.as_str()) || MIDDLE.contains(&module.as_str()) {
            assert!(names.is_empty(), "`{module}` names {names:?}");
        }
    }
    // The check can fail: the node does name DDS.
    assert!(crates.get("node").is_some_and(|n| n.contains("ros2_client")));
}

#[test]
fn the_cycle_finder_finds_cycles() {
    let g: BTreeMap<u8, BTreeSet<u8>> = BTreeMap::from([(1, BTreeSet::from([2])), (2, BTreeSet::from([3])), (3, BTreeSet::from([1])), (4, BTreeSet::new())]);
    assert_eq!(find_cycle(&g).map(|c| c.len()), Some(4));
    let g: BTreeMap<u8, BTreeSet<u8>> = BTreeMap::from([(1, BTreeSet::from([2, 3])), (2, BTreeSet::from([3])), (3, BTreeSet::new())]);
    assert_eq!(find_cycle(&g), None);
}

#[test]
fn the_split_files_stay_small() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(src().join("node")).unwrap().flatten().map(|e| e.path()).collect();
    files.extend(std::fs::read_dir(src().join("record/replay")).unwrap().flatten().map(|e| e.path()));
    for f in files {
        let lines = std::fs::read_to_string(&f).unwrap().lines().count();
        assert!(lines <= 400, "{} has {lines} lines", f.display());
    }
}
