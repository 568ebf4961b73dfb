//! Which module of a crate imports which, read from its sources, and the check that no modules
//! import each other in a loop. Shared by the layering tests of every crate of the workspace
//! (the workspace's `tests/import_loops.rs` includes this file).
//!
//! A module is a source file (`io/pcd.rs` is `io::pcd`, `io/mod.rs` is `io`). An import is a
//! path outside comments starting with `crate::`, `super::` or `self::` (use groups `{..}`
//! included, over several lines), resolved to the longest module it names. Loops are looked
//! for among the modules of each folder: an import between two modules of a folder counts as
//! one between the two children of the folder holding them (a subfolder is one module), and a
//! module's use of its own parent or children counts as none (a `mod.rs` dispatching to its
//! files and they using its types is the usual shape of a module, not a loop). Test code
//! counts as code. `super` in an inline module (a file's `mod tests`) is read as the file's
//! `super`: the test module's own parent, which counts as none.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// A module: its path below the crate root (`["io", "pcd"]`; the root is `[]`).
pub type Module = Vec<String>;

/// Each module and the modules it imports.
pub type Graph = BTreeMap<Module, BTreeSet<Module>>;

/// The import graph of the crate whose sources are under `src` (holding `lib.rs` or `main.rs`).
pub fn crate_graph(src: &Path) -> Graph {
    let mut files = Vec::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                files.push(path);
            }
        }
    }
    let module_of = |path: &Path| -> Module {
        let rel = path.strip_prefix(src).unwrap();
        let mut parts: Module =
            rel.components().map(|c| c.as_os_str().to_str().unwrap().to_string()).collect();
        let last = parts.pop().unwrap();
        let stem = last.strip_suffix(".rs").unwrap();
        let is_root = parts.is_empty() && (stem == "lib" || stem == "main");
        if stem != "mod" && !is_root {
            parts.push(stem.to_string());
        }
        parts
    };
    let sources: Vec<(Module, bool, String)> = files
        .iter()
        .map(|p| {
            let dir_module = p.file_name().is_some_and(|n| n == "mod.rs")
                || (p.parent() == Some(src)
                    && p.file_stem().is_some_and(|s| s == "lib" || s == "main"));
            (module_of(p), dir_module, std::fs::read_to_string(p).unwrap())
        })
        .collect();
    graph_of_sources(&sources)
}

/// The import graph of sources given as `(module, is a folder's own file (mod.rs, lib.rs),
/// text)`: [`crate_graph`] without the file system.
pub fn graph_of_sources(sources: &[(Module, bool, String)]) -> Graph {
    let known: BTreeSet<Module> = sources.iter().map(|(m, _, _)| m.clone()).collect();
    let mut graph = Graph::new();
    for (module, dir_module, text) in sources {
        let deps = graph.entry(module.clone()).or_default();
        // `super` of `io/pcd.rs` is `io`; of `io/mod.rs` the crate root.
        let parent_of_file: Module = if *dir_module {
            module[..module.len().saturating_sub(1)].to_vec()
        } else {
            module[..module.len() - 1].to_vec()
        };
        let code = without_comments(text);
        for path in paths(&code) {
            let mut base: Module = match path.first().map(String::as_str) {
                Some("crate") => Vec::new(),
                Some("self") => module.clone(),
                Some("super") => parent_of_file.clone(),
                _ => continue,
            };
            let mut rest = &path[1..];
            while rest.first().is_some_and(|s| s == "super") {
                base.pop();
                rest = &rest[1..];
            }
            base.extend(rest.iter().cloned());
            while !base.is_empty() && !known.contains(&base) {
                base.pop();
            }
            if &base != module && known.contains(&base) {
                deps.insert(base);
            }
        }
    }
    graph
}

/// `text` with its `//` and `/* */` comments removed (string literals are not told apart:
/// a `//` in a string cuts its line, which drops no import).
fn without_comments(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        out.push_str(line.split("//").next().unwrap());
        out.push('\n');
    }
    while let Some(start) = out.find("/*") {
        let end = out[start..].find("*/").map_or(out.len(), |e| start + e + 2);
        out.replace_range(start..end, " ");
    }
    out
}

/// Every path starting with `crate`, `self` or `super` in `code`, use groups expanded:
/// `crate::{a::b, c}` gives `crate::a::b` and `crate::c`.
fn paths(code: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let bytes = code.as_bytes();
    for root in ["crate::", "self::", "super::"] {
        for (i, _) in code.match_indices(root) {
            let before = code[..i].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            let name = root.trim_end_matches(':').to_string();
            let mut pos = i + root.len();
            tree(code, bytes, &mut pos, vec![name], &mut out);
        }
    }
    out
}

/// Reads a use tree at `pos` (`a::b`, `a::{b, c::d}`, `*`) below `prefix`, pushing each path.
fn tree(
    code: &str,
    bytes: &[u8],
    pos: &mut usize,
    prefix: Vec<String>,
    out: &mut Vec<Vec<String>>,
) {
    let skip_space = |pos: &mut usize| {
        while *pos < bytes.len() && (bytes[*pos] as char).is_whitespace() {
            *pos += 1;
        }
    };
    let mut path = prefix;
    loop {
        skip_space(pos);
        if *pos < bytes.len() && bytes[*pos] == b'{' {
            *pos += 1;
            loop {
                skip_space(pos);
                if *pos >= bytes.len() {
                    return;
                }
                if bytes[*pos] == b'}' {
                    *pos += 1;
                    return;
                }
                if bytes[*pos] == b',' {
                    *pos += 1;
                    continue;
                }
                let before = *pos;
                tree(code, bytes, pos, path.clone(), out);
                // Anything else (`as x`, a stray character) is skipped to the next `,` or `}`.
                while *pos < bytes.len() && !matches!(bytes[*pos], b',' | b'}') {
                    *pos += 1;
                }
                if *pos == before {
                    *pos += 1;
                }
            }
        }
        let start = *pos;
        while *pos < bytes.len() && ((bytes[*pos] as char).is_alphanumeric() || bytes[*pos] == b'_')
        {
            *pos += 1;
        }
        if *pos == start {
            out.push(path);
            return;
        }
        path.push(code[start..*pos].to_string());
        if code[*pos..].starts_with("::") {
            *pos += 2;
        } else {
            out.push(path);
            return;
        }
    }
}

/// The import graph within each folder: for every module with children, the imports among its
/// children (each standing for itself and every module below it).
pub fn folder_graphs(graph: &Graph) -> BTreeMap<Module, Graph> {
    let mut out: BTreeMap<Module, Graph> = BTreeMap::new();
    for (from, deps) in graph {
        for to in deps {
            let common = from.iter().zip(to).take_while(|(a, b)| a == b).count();
            // One is the other's parent (or ancestor): no import between siblings.
            if common == from.len() || common == to.len() {
                continue;
            }
            let folder = from[..common].to_vec();
            let a = from[..=common].to_vec();
            let b = to[..=common].to_vec();
            out.entry(folder.clone()).or_default().entry(a).or_default().insert(b);
        }
    }
    out
}

/// A loop of imports in `graph`, as the modules along it (the first one repeated at the end),
/// if there is one.
pub fn find_loop(graph: &Graph) -> Option<Vec<Module>> {
    // Depth-first search; a module met again while on the current path closes a loop.
    fn visit<'a>(
        m: &'a Module,
        graph: &'a Graph,
        path: &mut Vec<&'a Module>,
        done: &mut BTreeSet<&'a Module>,
    ) -> Option<Vec<Module>> {
        if done.contains(m) {
            return None;
        }
        if let Some(k) = path.iter().position(|p| *p == m) {
            let mut cycle: Vec<Module> = path[k..].iter().map(|m| (*m).clone()).collect();
            cycle.push(m.clone());
            return Some(cycle);
        }
        path.push(m);
        for d in graph.get(m).into_iter().flatten() {
            if let Some(cycle) = visit(d, graph, path, done) {
                return Some(cycle);
            }
        }
        path.pop();
        done.insert(m);
        None
    }
    let mut done = BTreeSet::new();
    graph.keys().find_map(|m| visit(m, graph, &mut Vec::new(), &mut done))
}

/// The loops of imports among the modules of each folder of the crate under `src`, each as a
/// line `a -> b -> a` (empty when there is none; every import that closes a loop is in one).
pub fn loops_in_crate(src: &Path) -> Vec<String> {
    loops(&crate_graph(src))
}

/// [`loops_in_crate`] of a graph.
pub fn loops(graph: &Graph) -> Vec<String> {
    let name = |m: &Module| if m.is_empty() { "crate".to_string() } else { m.join("::") };
    let mut out = Vec::new();
    for mut g in folder_graphs(graph).into_values() {
        // Each loop found loses its closing import, so that the next search finds another.
        while let Some(cycle) = find_loop(&g) {
            out.push(cycle.iter().map(name).collect::<Vec<_>>().join(" -> "));
            let (a, b) = (&cycle[cycle.len() - 2], &cycle[cycle.len() - 1]);
            g.get_mut(a).unwrap().remove(b);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(s: &str) -> Module {
        s.split("::").filter(|p| !p.is_empty()).map(String::from).collect()
    }

    fn src(module: &str, dir_module: bool, text: &str) -> (Module, bool, String) {
        (m(module), dir_module, text.to_string())
    }

    #[test]
    fn imports_are_read_from_every_form_of_path() {
        let sources = [
            src("", true, "mod geometry;\nmod io;\nmod plan;\nmod pose;\n"),
            src("geometry", false, ""),
            src("io", true, "mod cloud;\nmod pcd;\npub use self::cloud::read;\n"),
            src("io::cloud", false, "use super::pcd::Header; // crate::pose::x in a comment\n"),
            src(
                "io::pcd",
                false,
                "use crate::{\n    geometry::Rigid,\n    geometry::{a, b},\n};\n",
            ),
            src("plan", false, "fn f() { let x = crate::io::cloud::read(); }\n/* crate::pose */\n"),
            src("pose", false, "use other_crate::io; let s = \"x\"; use super::plan;\n"),
        ];
        let g = graph_of_sources(&sources);
        let deps = |s: &str| g[&m(s)].iter().map(|d| d.join("::")).collect::<Vec<_>>();
        assert_eq!(deps("io"), ["io::cloud"]);
        assert_eq!(deps("io::cloud"), ["io::pcd"]);
        assert_eq!(deps("io::pcd"), ["geometry"]);
        assert_eq!(deps("plan"), ["io::cloud"]);
        assert_eq!(deps("pose"), ["plan"]);
        assert!(loops(&g).is_empty(), "{:?}", loops(&g));
    }

    #[test]
    fn a_loop_of_files_in_a_folder_is_found() {
        // The shape of a loop once in io: cloud -> pcd -> scalar -> cloud.
        let sources = [
            src("", true, "mod io;\n"),
            src("io", true, "mod cloud; mod pcd; mod scalar;\n"),
            src("io::cloud", false, "use super::pcd;\n"),
            src("io::pcd", false, "use super::scalar::parse;\n"),
            src("io::scalar", false, "use crate::io::cloud::Cloud;\n"),
        ];
        let found = loops(&graph_of_sources(&sources));
        assert_eq!(found, ["io::cloud -> io::pcd -> io::scalar -> io::cloud"]);
    }

    #[test]
    fn a_loop_between_folders_is_found_at_their_level() {
        let sources = [
            src("", true, "mod a; mod b;\n"),
            src("a", true, "mod x;\n"),
            src("a::x", false, "use crate::b::y::f;\n"),
            src("b", true, "mod y;\n"),
            src("b::y", false, "use crate::a::x::g;\n"),
        ];
        assert_eq!(loops(&graph_of_sources(&sources)), ["a -> b -> a"]);
    }

    #[test]
    fn a_folder_and_its_own_files_are_no_loop() {
        let sources = [
            src("", true, "mod calib;\n"),
            src("calib", true, "mod kitti; pub struct Calibration; fn f() { kitti::read(); }\n"),
            src("calib::kitti", false, "use super::Calibration;\n"),
        ];
        assert!(loops(&graph_of_sources(&sources)).is_empty());
    }

    #[test]
    fn the_check_fails_on_a_two_module_loop() {
        let mut g = Graph::new();
        g.entry(m("lidar")).or_default().insert(m("scene"));
        g.entry(m("scene")).or_default().insert(m("lidar"));
        assert_eq!(loops(&g), ["lidar -> scene -> lidar"]);
        // Two loops through one module: both reported.
        g.entry(m("scene")).or_default().insert(m("camera"));
        g.entry(m("camera")).or_default().insert(m("scene"));
        assert_eq!(loops(&g).len(), 2, "{:?}", loops(&g));
        let cycle = find_loop(&g).expect("a loop");
        assert_eq!(cycle.first(), cycle.last());
    }
}
