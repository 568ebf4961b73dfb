//! The crate's layering, checked on its sources: each stage of the data path imports only the
//! stages before it, the shared modules import no stage, and no two modules of a folder import
//! each other in a loop (the imports as [`import_graph`] reads them).

pub mod import_graph;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The data path, in order: a stage may import the ones before it, never one after.
const DATA_PATH: [&str; 8] =
    ["io", "pairs", "plan", "network", "matcher", "pose", "register", "calibrate"];

/// Modules every layer may use; they import only each other.
const SHARED: [&str; 8] =
    ["error", "times", "geometry", "rng", "cloud", "voxel_key", "support", "names"];

/// The top-level modules each top-level module's code imports ([`import_graph`]); every top
/// module is a key.
fn imports() -> BTreeMap<String, BTreeSet<String>> {
    let graph = import_graph::crate_graph(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    let mut top: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (from, deps) in &graph {
        let Some(a) = from.first() else { continue };
        let entry = top.entry(a.clone()).or_default();
        for b in deps.iter().filter_map(|d| d.first()).filter(|b| *b != a) {
            entry.insert(b.clone());
        }
    }
    top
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
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let loops = import_graph::loops_in_crate(&src);
    assert!(loops.is_empty(), "modules import each other in a loop: {}", loops.join("; "));
}
