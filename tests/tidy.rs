//! The invariants of ARCHITECTURE.md, checked on the source tree.

use std::path::{Path, PathBuf};

/// The workspace's crates, by directory: the product's, then the tests.
const CRATES: [&str; 8] = [
    "common",
    "ipc",
    "simulator",
    "learner",
    "evaluator",
    "launcher",
    "bridge",
    "tests",
];

/// The product's crates (every one but the tests).
const LIBRARIES: &[&str] = CRATES.split_last().expect("crates").1;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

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

/// Every Rust file of the given crate directories, with its path relative to the workspace.
fn sources(dirs: &[&str]) -> Vec<(String, String)> {
    let root = root();
    let mut files = Vec::new();
    for dir in dirs {
        rust_files(&root.join(dir), &mut files);
    }
    files.sort();
    files
        .into_iter()
        .map(|path| {
            let text = std::fs::read_to_string(&path).unwrap_or_default();
            let name = path
                .strip_prefix(&root)
                .unwrap_or(&path)
                .display()
                .to_string();
            (name, text)
        })
        .collect()
}

/// The lines of `text` outside `#[cfg(test)] mod ... { }` blocks (rustfmt's layout: the block
/// ends at the first `}` at the `mod` line's indentation).
fn code_lines(text: &str) -> Vec<(usize, &str)> {
    let lines: Vec<&str> = text.lines().collect();
    let mut kept = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let next = lines.get(i + 1).map(|l| l.trim_start()).unwrap_or("");
        if lines[i].trim() == "#[cfg(test)]" && next.starts_with("mod ") && next.ends_with('{') {
            let indent = indentation(lines[i + 1]);
            let close = format!("{}}}", " ".repeat(indent));
            i += 2;
            while i < lines.len() && lines[i] != close {
                i += 1;
            }
            i += 1;
            continue;
        }
        kept.push((i + 1, lines[i]));
        i += 1;
    }
    kept
}

fn indentation(line: &str) -> usize {
    line.len() - line.trim_start().len()
}

/// Files (relative to the workspace) that use the crate `name` in code, not just in prose.
fn users_of(name: &str) -> Vec<String> {
    let needle = format!("{name}::");
    let mut users: Vec<String> = sources(&CRATES)
        .into_iter()
        .filter(|(_, text)| {
            text.lines().any(|l| {
                !l.trim_start().starts_with("//") && l.contains(&needle) && !l.contains('"')
            })
        })
        .map(|(name, _)| name)
        .collect();
    users.sort();
    users
}

/// Whether `name` is a library file (not a binary's `main.rs`, not a test or benchmark).
fn is_library(name: &str) -> bool {
    !name.starts_with("tests/") && !name.ends_with("main.rs") && !name.contains("/examples/")
}

/// iceoryx2 stays behind the transport crate; `common::wire` only derives its marker for
/// the messages.
#[test]
fn only_the_transport_crate_and_wire_name_iceoryx2() {
    let users = users_of("iceoryx2");
    let outside: Vec<&String> = users
        .iter()
        .filter(|u| !u.starts_with("ipc/src/") && *u != "common/src/wire.rs")
        .collect();
    assert!(outside.is_empty(), "{outside:?} name iceoryx2");
    assert!(
        users.contains(&"common/src/wire.rs".to_string()),
        "{users:?}"
    );
}

#[test]
fn only_the_lp_module_names_clarabel() {
    assert_eq!(users_of("clarabel"), ["learner/src/lp.rs"]);
}

#[test]
fn only_the_bridge_names_zenoh() {
    let users = users_of("zenoh");
    assert!(!users.is_empty(), "the bridge names zenoh");
    assert!(
        users.iter().all(|u| u.starts_with("bridge/src/")),
        "{users:?}"
    );
}

/// The learner library depends on no other product crate: `irle-common` (the vocabulary) and
/// `irle-ipc` (the transport, named only by its `ipc` ports), in its manifest and in its
/// code; simulator and evaluator stand behind its ports.
#[test]
fn the_learner_library_depends_on_no_other_product_crate() {
    let manifest = std::fs::read_to_string(root().join("learner/Cargo.toml")).unwrap();
    let dependencies = manifest
        .split("[dependencies]")
        .nth(1)
        .and_then(|rest| rest.split("\n[").next())
        .unwrap_or("");
    let products: Vec<&str> = dependencies
        .lines()
        .filter_map(|l| l.split(['.', ' ', '=']).next())
        .filter(|name| name.starts_with("irle-"))
        .collect();
    assert_eq!(products, ["irle-common", "irle-ipc"], "{dependencies}");
    // The transport is the process's business (its ports, its flags): the algorithm never sees it.
    let process = [
        "learner/src/ipc.rs",
        "learner/src/cli.rs",
        "learner/src/main.rs",
    ];
    let transport: Vec<String> = users_of("irle_ipc")
        .into_iter()
        .filter(|u| u.starts_with("learner/") && !process.contains(&u.as_str()))
        .collect();
    assert!(transport.is_empty(), "irle_ipc is named in {transport:?}");
    for other in [
        "irle_simulator",
        "irle_evaluator",
        "irle_launcher",
        "irle_bridge",
    ] {
        let users: Vec<String> = users_of(other)
            .into_iter()
            .filter(|u| u.starts_with("learner/"))
            .collect();
        assert!(users.is_empty(), "{other} is named in {users:?}");
    }
}

/// No function outside tests is longer than 100 lines (rustfmt's layout: a body ends at the
/// first `}` at the indentation of its `fn` line).
#[test]
fn no_function_outside_tests_is_longer_than_100_lines() {
    let mut long = Vec::new();
    for (name, text) in sources(&CRATES) {
        let lines = code_lines(&text);
        for (k, (number, line)) in lines.iter().enumerate() {
            let words: Vec<&str> = line.split_whitespace().collect();
            let is_fn = words
                .iter()
                .take_while(|w| !w.starts_with("fn"))
                .all(|w| ["pub", "pub(crate)", "const", "async", "unsafe"].contains(w))
                && words.contains(&"fn");
            if !is_fn || line.trim_start().starts_with("//") {
                continue;
            }
            let close = format!("{}}}", " ".repeat(indentation(line)));
            let Some(end) = lines[k..].iter().position(|(_, l)| *l == close) else {
                continue;
            };
            let declaration = lines[k..k + end]
                .iter()
                .any(|(_, l)| l.trim_end().ends_with(';'))
                && !lines[k..k + end]
                    .iter()
                    .any(|(_, l)| l.trim_end().ends_with('{'));
            if end + 1 > 100 && !declaration {
                long.push(format!("{name}:{number} ({} lines)", end + 1));
            }
        }
    }
    assert!(long.is_empty(), "functions longer than 100 lines: {long:?}");
}

/// Libraries log through `tracing`, so RUST_LOG filters all they say.
#[test]
fn libraries_log_through_tracing_not_stderr() {
    let printing: Vec<String> = sources(LIBRARIES)
        .into_iter()
        .filter(|(name, _)| is_library(name))
        .filter(|(_, text)| {
            code_lines(text).iter().any(|(_, l)| {
                !l.trim_start().starts_with("//")
                    && (l.contains("eprintln!") || l.contains("eprint!"))
            })
        })
        .map(|(name, _)| name)
        .collect();
    assert!(
        printing.is_empty(),
        "library code prints to stderr: {printing:?}"
    );
}

/// Whether `line` holds a string literal that is a flag alone (`"--name"`, `"--name="`), as
/// a hand-written command line would.
fn has_flag_literal(line: &str) -> bool {
    line.match_indices("\"--").any(|(start, _)| {
        let rest = &line[start + 3..];
        rest.find('"').is_some_and(|end| {
            end > 0
                && rest[..end]
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c == '-' || c == '=')
        })
    })
}

/// The launcher and the bridge build their children's command lines as typed `Args`, never as
/// flag strings.
#[test]
fn the_launcher_and_bridge_write_no_flag_literals() {
    assert!(has_flag_literal(r#"args.extend(["--robot", name]);"#));
    assert!(!has_flag_literal(
        r#"bail!("--noise {} is not a probability");"#
    ));
    let mut found = Vec::new();
    for (name, text) in sources(&["launcher", "bridge"]) {
        for (number, line) in code_lines(&text) {
            if !line.trim_start().starts_with("//") && has_flag_literal(line) {
                found.push(format!("{name}:{number}: {}", line.trim()));
            }
        }
    }
    assert!(found.is_empty(), "flag literals: {found:#?}");
}

/// Each library crate has one error enum; binaries add context to it.
#[test]
fn each_crate_has_one_error_enum() {
    for krate in LIBRARIES {
        let enums: Vec<String> = sources(&[krate])
            .into_iter()
            .flat_map(|(name, text)| {
                code_lines(&text)
                    .into_iter()
                    .filter(|(_, l)| {
                        let l = l.trim_start();
                        l.starts_with("pub enum ")
                            && l.split_whitespace()
                                .nth(2)
                                .is_some_and(|n| n.ends_with("Error"))
                    })
                    .map(|(number, l)| format!("{name}:{number}: {}", l.trim()))
                    .collect::<Vec<_>>()
            })
            .collect();
        assert!(enums.len() <= 1, "{krate}: {enums:#?}");
    }
}

/// The non-blank lines of `path` (relative to the workspace).
fn non_blank_lines(path: &str) -> usize {
    let text = std::fs::read_to_string(root().join(path)).unwrap_or_default();
    text.lines().filter(|l| !l.trim().is_empty()).count()
}

/// `common` is the vocabulary (model, wire, services): the transport is `irle-ipc`'s.
#[test]
fn common_holds_the_vocabulary_and_no_transport() {
    let files = sources(&["common"]);
    let names: Vec<&String> = files.iter().map(|(name, _)| name).collect();
    assert!(
        !names.iter().any(|n| n.starts_with("common/src/ipc")),
        "{names:?}"
    );
    let lines: usize = files.iter().map(|(_, text)| text.lines().count()).sum();
    assert!(lines <= 2500, "common has {lines} lines");
}

/// Each binary is a thin shell over its library (`run` there), the learner's a screen.
#[test]
fn the_binaries_are_thin_shells() {
    let limits = [
        ("learner/src/main.rs", 80),
        ("simulator/src/main.rs", 150),
        ("evaluator/src/main.rs", 150),
        ("launcher/src/main.rs", 150),
        ("bridge/src/main.rs", 150),
    ];
    for (path, limit) in limits {
        let lines = non_blank_lines(path);
        assert!(
            lines <= limit,
            "{path}: {lines} non-blank lines, at most {limit}"
        );
    }
}

/// The `IRLE_*` environment variables (the transport's tuning knobs, the CI switches, a test's
/// child marker) are read in few places: the knobs fill typed flags in one place.
#[test]
fn environment_variables_are_read_in_at_most_three_files() {
    let readers: Vec<String> = sources(&CRATES)
        .into_iter()
        .filter(|(_, text)| {
            code_lines(text)
                .iter()
                .any(|(_, l)| !l.trim_start().starts_with("//") && l.contains("\"IRLE_"))
        })
        .map(|(name, _)| name)
        .collect();
    assert!(readers.len() <= 3, "IRLE_ variables in {readers:?}");
}

/// The tests start the binaries from their typed `Args`: flag literals remain only where a
/// test types what a user would (refused flags too) or runs another program.
#[test]
fn the_tests_write_few_flag_literals() {
    let mut found = Vec::new();
    for (name, text) in sources(&["tests"]) {
        for (number, line) in code_lines(&text) {
            if !line.trim_start().starts_with("//") && has_flag_literal(line) {
                found.push(format!("{name}:{number}"));
            }
        }
    }
    assert!(
        found.len() <= 60,
        "{} lines with flag literals: {found:#?}",
        found.len()
    );
}

/// ARCHITECTURE.md is written one sentence per line, none of them long.
#[test]
fn architecture_lines_are_short() {
    let text = std::fs::read_to_string(root().join("ARCHITECTURE.md")).unwrap();
    let long: Vec<usize> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| l.chars().count() > 240)
        .map(|(i, _)| i + 1)
        .collect();
    assert!(
        long.is_empty(),
        "ARCHITECTURE.md lines over 240 characters: {long:?}"
    );
}

/// The product crates each library depends on, as ARCHITECTURE.md draws them.
#[test]
fn the_crate_graph_is_the_documented_one() {
    let expected = [
        ("common", vec![]),
        ("ipc", vec!["irle-common"]),
        ("simulator", vec!["irle-common", "irle-ipc"]),
        ("learner", vec!["irle-common", "irle-ipc"]),
        (
            "evaluator",
            vec!["irle-common", "irle-ipc", "irle-simulator"],
        ),
        (
            "bridge",
            vec![
                "irle-common",
                "irle-ipc",
                "irle-simulator",
                "irle-evaluator",
            ],
        ),
        (
            "launcher",
            vec![
                "irle-common",
                "irle-ipc",
                "irle-simulator",
                "irle-evaluator",
                "irle-learner",
                "irle-bridge",
            ],
        ),
    ];
    for (krate, mut products) in expected {
        let manifest = std::fs::read_to_string(root().join(krate).join("Cargo.toml")).unwrap();
        let dependencies = manifest
            .split("[dependencies]")
            .nth(1)
            .and_then(|rest| rest.split("\n[").next())
            .unwrap_or("");
        let mut found: Vec<&str> = dependencies
            .lines()
            .filter_map(|l| l.split(['.', ' ', '=']).next())
            .filter(|name| name.starts_with("irle-"))
            .collect();
        found.sort();
        products.sort();
        assert_eq!(found, products, "{krate}/Cargo.toml");
    }
    // The launcher needs the bridge's command line, not its engine: no zenoh in its build (and
    // the bridge's own uses of the simulator and evaluator, for its bench, are in the engine).
    let workspace = std::fs::read_to_string(root().join("Cargo.toml")).unwrap();
    assert!(
        workspace.contains("irle-bridge = { path = \"bridge\", default-features = false }"),
        "the bridge's engine is a default feature the launcher must not get"
    );
}
