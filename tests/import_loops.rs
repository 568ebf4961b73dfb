//! No modules import each other in a loop, in any crate of the workspace: the library's
//! modules, the synthetic generator's, the trainer bridge's and the command-line tool's files
//! (the check, and its own tests on graphs with and without loops, in
//! `crates/vp2p-core/src/layering/import_graph.rs`).

#[path = "../crates/vp2p-core/src/layering/import_graph.rs"]
mod import_graph;

use std::path::Path;

#[test]
fn no_crate_of_the_workspace_has_an_import_loop() {
    let crates = Path::new(env!("CARGO_MANIFEST_DIR")).join("crates");
    let mut checked = Vec::new();
    let mut found = Vec::new();
    for entry in std::fs::read_dir(&crates).unwrap() {
        let src = entry.unwrap().path().join("src");
        if !src.is_dir() {
            continue;
        }
        let name = src.parent().unwrap().file_name().unwrap().to_string_lossy().to_string();
        for l in import_graph::loops_in_crate(&src) {
            found.push(format!("{name}: {l}"));
        }
        checked.push(name);
    }
    checked.sort();
    assert_eq!(checked, ["vp2p-cli", "vp2p-core", "vp2p-synth", "vp2p-train-export"]);
    assert!(found.is_empty(), "modules import each other in a loop:\n{}", found.join("\n"));
}
