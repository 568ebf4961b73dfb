//! The crate's layering, checked on its sources: each stage of the data path imports only the
//! stages before it, the shared modules import no stage, and no two modules import each other
//! in a loop. A `crate::module` path outside comments counts as an import.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The data path, in order: a stage may import the ones before it, never one after.
const DATA_PATH: [&str; 8] =
    ["io", "pairs", "plan", "network", "matcher", "pose", "register", "calibrate"];

/// Modules every layer may use; they import only each other.
const SHARED: [&str; 8] =
    ["error", "times", "geometry", "rng", "cloud", "voxel_key", "support", "names"];

/// The top-level modules each source file's code names through `crate::` (comments dropped).
fn imports() -> BTreeMap<String, BTreeSet<String>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut stack = vec![root.clone()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") || path == root.join("lib.rs") {
                continue;
            }
            let rel = path.strip_prefix(&root).unwrap();
            let first = rel.components().next().unwrap().as_os_str().to_str().unwrap();
            let module = first.strip_suffix(".rs").unwrap_or(first).to_string();
            let deps = graph.entry(module.clone()).or_default();
            for line in std::fs::read_to_string(&path).unwrap().lines() {
                let code = line.split("//").next().unwrap();
                for (i, _) in code.match_indices("crate::") {
                    // A longer name ending in `crate` (`other_crate::`) is not this crate's root.
                    if code[..i].ends_with(|c: char| c.is_alphanumeric() || c == '_') {
                        continue;
                    }
                    let rest = &code[i + "crate::".len()..];
                    let names: Vec<&str> = match rest.strip_prefix('{') {
                        Some(group) => group.split(['}', ',']).map(str::trim).collect(),
                        None => vec![rest],
                    };
                    for n in names {
                        let name: String =
                            n.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                        if !name.is_empty() && name != module {
                            deps.insert(name);
                        }
                    }
                }
            }
        }
    }
    graph
}

#[test]
fn stages_import_only_the_stages_before_them() {
    let graph = imports();
    for (k, stage) in DATA_PATH.iter().enumerate() {
        let deps = graph.get(*stage).unwrap_or_else(|| panic!("no module {stage}"));
        for later in &DATA_PATH[k + 1..] {
            assert!(
                !deps.contains(*later),
                "{stage} imports {later}, which comes after it in the data path"
            );
        }
    }
    for shared in SHARED {
        let deps = graph.get(shared).unwrap_or_else(|| panic!("no module {shared}"));
        for d in deps {
            assert!(
                SHARED.contains(&d.as_str()),
                "{shared} is shared by every layer but imports {d}"
            );
        }
    }
}

#[test]
fn no_modules_import_each_other_in_a_loop() {
    let graph = imports();
    // Depth-first search; a module met again while on the current path closes a loop.
    fn visit<'a>(
        m: &'a str,
        graph: &'a BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<&'a str>,
        done: &mut BTreeSet<&'a str>,
    ) {
        if done.contains(m) {
            return;
        }
        if let Some(k) = path.iter().position(|p| *p == m) {
            panic!("modules import each other in a loop: {} -> {m}", path[k..].join(" -> "));
        }
        path.push(m);
        for d in graph.get(m).into_iter().flatten() {
            visit(d, graph, path, done);
        }
        path.pop();
        done.insert(m);
    }
    let mut done = BTreeSet::new();
    for m in graph.keys() {
        visit(m, &graph, &mut Vec::new(), &mut done);
    }
}
