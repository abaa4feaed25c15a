//! The invariants of ARCHITECTURE.md, checked on the source tree.

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, found: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir)
        .expect("the source tree is readable")
        .flatten()
    {
        let path = entry.path();
        if path.is_dir() && path.file_name().is_some_and(|n| n != "target") {
            rust_files(&path, found);
        } else if path.extension().is_some_and(|e| e == "rs") {
            found.push(path);
        }
    }
}

/// Files (relative to the workspace) that use the crate `name` in code, not just in prose.
fn users_of(name: &str) -> Vec<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut files = Vec::new();
    for dir in ["common", "simulator", "learner", "evaluator", "tests"] {
        rust_files(&root.join(dir), &mut files);
    }
    let needle = format!("{name}::");
    files
        .into_iter()
        .filter(|path| {
            std::fs::read_to_string(path)
                .unwrap_or_default()
                .lines()
                .any(|l| {
                    !l.trim_start().starts_with("//") && l.contains(&needle) && !l.contains("\"")
                })
        })
        .map(|path| {
            path.strip_prefix(&root)
                .unwrap_or(&path)
                .display()
                .to_string()
        })
        .collect()
}

#[test]
fn only_common_ipc_and_wire_name_iceoryx2() {
    let mut users = users_of("iceoryx2");
    users.sort();
    assert_eq!(users, ["common/src/ipc.rs", "common/src/wire.rs"]);
}

#[test]
fn only_the_lp_module_names_clarabel() {
    assert_eq!(users_of("clarabel"), ["learner/src/lp.rs"]);
}
