//! Workspace-level test and benchmark suite; see `tests/` and `benches/`.
