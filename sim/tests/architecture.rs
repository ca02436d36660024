//! Architecture invariants of the sim crate, enforced in CI: its modules
//! import one another without cycles (world → scene → physics / render →
//! scenario runner → outputs), and `assets`, which says where files are
//! found, imports nothing from the crate.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A module of `sim/src` and the file that holds it.
struct Module {
    path: String,
    text: String,
    children: Vec<String>,
}

fn module_path(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).ok()?.with_extension("");
    let parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    match parts.as_slice() {
        [only] if only == "lib" => None,
        [first, ..] if first == "bin" => None,
        [.., last] if last == "mod" => Some(parts[..parts.len() - 1].join("::")),
        _ => Some(parts.join("::")),
    }
}

/// The file's code without comments and without its `#[cfg(test)]` tail
/// (a test module's `super` is the file itself).
fn code_of(text: &str) -> String {
    let body = text.split("#[cfg(test)]").next().unwrap_or_default();
    body.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

fn modules() -> Vec<Module> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut stack: Vec<PathBuf> = vec![src.clone()];
    let mut out = Vec::new();
    while let Some(p) = stack.pop() {
        if p.is_dir() {
            for e in std::fs::read_dir(&p).expect("readable src") {
                stack.push(e.expect("entry").path());
            }
            continue;
        }
        if p.extension().is_none_or(|e| e != "rs") {
            continue;
        }
        let Some(path) = module_path(&src, &p) else { continue };
        let text = code_of(&std::fs::read_to_string(&p).expect("readable"));
        let children = text
            .lines()
            .filter_map(|l| {
                let l = l.trim();
                let rest = l.strip_prefix("pub mod ").or_else(|| l.strip_prefix("mod "))?;
                rest.strip_suffix(';').map(str::to_string)
            })
            .collect();
        out.push(Module { path, text, children });
    }
    out
}

/// The modules a module's code names: `crate::a::b`, `super::x`, and in a
/// module with children, `child::` (resolved to the longest known module).
fn imports(m: &Module, known: &BTreeSet<String>) -> BTreeSet<String> {
    let resolve = |segments: Vec<&str>| -> Option<String> {
        (1..=segments.len())
            .rev()
            .map(|n| segments[..n].join("::"))
            .find(|p| known.contains(p))
    };
    let parent: Vec<&str> = {
        let mut p: Vec<&str> = m.path.split("::").collect();
        p.pop();
        p
    };
    let own: Vec<&str> = m.path.split("::").collect();
    let mut found = BTreeSet::new();
    let idents = |s: &str| -> Vec<String> {
        s.split("::")
            .map(|seg| {
                seg.chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect::<String>()
            })
            .take_while(|seg| !seg.is_empty())
            .collect()
    };
    for (prefix, base) in [("crate::", Vec::new()), ("super::", parent.clone())] {
        for (i, _) in m.text.match_indices(prefix) {
            let before = m.text[..i].chars().last();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            let tail = idents(&m.text[i + prefix.len()..]);
            let mut segs: Vec<&str> = base.clone();
            segs.extend(tail.iter().map(String::as_str));
            if let Some(p) = resolve(segs) {
                found.insert(p);
            }
        }
    }
    for child in &m.children {
        let token = format!("{child}::");
        for (i, _) in m.text.match_indices(&token) {
            let before = m.text[..i].chars().last();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            let mut segs = own.clone();
            let tail = idents(&m.text[i..]);
            segs.extend(tail.iter().map(String::as_str));
            if let Some(p) = resolve(segs) {
                found.insert(p);
            }
        }
    }
    found.remove(&m.path);
    found
}

fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let mods = modules();
    let known: BTreeSet<String> = mods.iter().map(|m| m.path.clone()).collect();
    mods.iter().map(|m| (m.path.clone(), imports(m, &known))).collect()
}

/// A cycle through the graph, if there is one.
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        Open,
        Done,
    }
    fn visit(
        node: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        marks: &mut BTreeMap<String, Mark>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        match marks.get(node) {
            Some(Mark::Done) => return None,
            Some(Mark::Open) => {
                let start = stack.iter().position(|n| n == node).unwrap_or(0);
                let mut cycle = stack[start..].to_vec();
                cycle.push(node.to_string());
                return Some(cycle);
            }
            None => {}
        }
        marks.insert(node.to_string(), Mark::Open);
        stack.push(node.to_string());
        for next in graph.get(node).into_iter().flatten() {
            if let Some(c) = visit(next, graph, marks, stack) {
                return Some(c);
            }
        }
        stack.pop();
        marks.insert(node.to_string(), Mark::Done);
        None
    }
    let mut marks = BTreeMap::new();
    for node in graph.keys() {
        let mut stack = Vec::new();
        if let Some(c) = visit(node, graph, &mut marks, &mut stack) {
            return Some(c);
        }
    }
    None
}

#[test]
fn sim_modules_import_one_another_without_cycles() {
    let g = graph();
    assert!(
        g.len() > 30,
        "too few modules found: {:?}",
        g.keys().collect::<Vec<_>>()
    );
    // The scanner sees the edges that matter: the runner calls the plots and
    // writes the report.
    for (from, to) in [("scenario::runner", "plot"), ("scenario::runner", "scenario::report")] {
        assert!(g[from].contains(to), "{from} should import {to}: {:?}", g[from]);
    }
    if let Some(cycle) = find_cycle(&g) {
        panic!("import cycle: {}", cycle.join(" -> "));
    }
}

#[test]
fn the_cycle_finder_finds_a_cycle() {
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    g.insert("a".into(), ["b".to_string()].into());
    g.insert("b".into(), ["c".to_string()].into());
    g.insert("c".into(), ["a".to_string()].into());
    assert_eq!(
        find_cycle(&g),
        Some(vec!["a".into(), "b".into(), "c".into(), "a".into()])
    );
    g.insert("c".into(), BTreeSet::new());
    assert_eq!(find_cycle(&g), None);
}

#[test]
fn outputs_and_the_world_never_import_the_runner() {
    let g = graph();
    for (module, deps) in &g {
        let is_output = [
            "plot",
            "overlay",
            "dump",
            "draw",
            "scenario::report",
            "scenario::scoring",
            "record",
            "perturb",
            "study::merge",
            "study::chart",
        ]
        .contains(&module.as_str());
        if is_output || module == "world" || module.starts_with("world::") {
            assert!(
                !deps.contains("scenario::runner"),
                "{module} imports the runner: {deps:?}"
            );
            assert!(!deps.contains("bench"), "{module} imports bench: {deps:?}");
        }
    }
    assert_eq!(g["assets"], BTreeSet::new(), "assets must stay a leaf");
}
