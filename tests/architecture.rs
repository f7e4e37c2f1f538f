//! ARCHITECTURE.md's crate graph is the workspace's (from `cargo metadata`): every arrow of its
//! `graph` block is a normal dependency in a Cargo.toml and every such dependency between the
//! workspace's crates has its arrow; and no pure crate reaches iceoryx2 through its normal
//! dependencies.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

fn metadata(no_deps: bool) -> serde_json::Value {
    let mut cmd = Command::new(env!("CARGO"));
    // this platform's dependencies only: `--offline` would otherwise need every platform's
    // (e.g. the Windows-only `anstyle-wincon`), which a Linux build never downloads
    cmd.args([
        "metadata",
        "--format-version",
        "1",
        "--offline",
        "--locked",
        "--filter-platform",
        env!("ANTISKID_TARGET"),
    ])
    .current_dir(root());
    if no_deps {
        cmd.arg("--no-deps");
    }
    let out = cmd.output().expect("run cargo metadata");
    assert!(out.status.success(), "cargo metadata: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("metadata JSON")
}

fn short(name: &str) -> String {
    name.strip_prefix("antiskid-").unwrap_or(name).to_string()
}

type Graph = BTreeMap<String, BTreeSet<String>>;

/// The graph the Cargo.toml files declare.
fn declared() -> Graph {
    let m = metadata(true);
    let packages = m["packages"].as_array().unwrap();
    let names: BTreeSet<&str> = packages.iter().map(|p| p["name"].as_str().unwrap()).collect();
    packages
        .iter()
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| d["kind"].is_null() && names.contains(d["name"].as_str().unwrap()))
                .map(|d| short(d["name"].as_str().unwrap()))
                .collect();
            (short(p["name"].as_str().unwrap()), deps)
        })
        .collect()
}

/// The graph ARCHITECTURE.md draws.
fn documented() -> Graph {
    let text = std::fs::read_to_string(root().join("ARCHITECTURE.md")).unwrap();
    let block = text.split("<!-- graph:begin -->").nth(1).and_then(|t| t.split("<!-- graph:end -->").next());
    let block = block.expect("ARCHITECTURE.md has a graph block");
    block
        .lines()
        .filter_map(|l| l.split_once('→'))
        .map(|(from, to)| {
            let deps = to.split(',').map(str::trim).filter(|d| !d.is_empty() && *d != "(none)").map(String::from);
            (from.trim().to_string(), deps.collect())
        })
        .collect()
}

#[test]
fn architecture_md_draws_the_crate_graph_of_the_cargo_files() {
    let (doc, cargo) = (documented(), declared());
    for (name, deps) in &cargo {
        match doc.get(name) {
            None => panic!("ARCHITECTURE.md lacks the crate {name} (→ {deps:?})"),
            Some(d) => assert_eq!(d, deps, "ARCHITECTURE.md: the dependencies of {name}"),
        }
    }
    let extra: Vec<&String> = doc.keys().filter(|k| !cargo.contains_key(*k)).collect();
    assert!(extra.is_empty(), "ARCHITECTURE.md names crates the workspace does not have: {extra:?}");
}

#[test]
fn the_pure_crates_do_not_reach_iceoryx2() {
    let m = metadata(false);
    let nodes: BTreeMap<&str, Vec<&str>> = m["resolve"]["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            let normal = n["deps"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| d["dep_kinds"].as_array().unwrap().iter().any(|k| k["kind"].is_null()))
                .map(|d| d["pkg"].as_str().unwrap())
                .collect();
            (n["id"].as_str().unwrap(), normal)
        })
        .collect();
    let id_of = |name: &str| {
        m["packages"].as_array().unwrap().iter().find(|p| p["name"] == name).map(|p| p["id"].as_str().unwrap()).unwrap()
    };
    let pure =
        ["model", "plant", "estimator", "identifier", "nmpc", "reference", "config", "pipeline", "supervisor-core"];
    for name in pure {
        let mut seen = BTreeSet::new();
        let mut todo = vec![id_of(&format!("antiskid-{name}"))];
        while let Some(id) = todo.pop() {
            if !seen.insert(id) {
                continue;
            }
            assert!(!id.contains("iceoryx2"), "antiskid-{name} reaches {id}");
            todo.extend(nodes.get(id).into_iter().flatten());
        }
    }
}

/// The supervisor's core decides on what it is given: it depends on serde alone (its records are
/// serialised by the driver), and its sources name no clock, process, file, thread, signal,
/// environment or shared memory.
#[test]
fn the_supervisor_core_reads_no_clock_and_touches_no_process_file_or_ipc() {
    let m = metadata(true);
    let core = m["packages"].as_array().unwrap().iter().find(|p| p["name"] == "antiskid-supervisor-core").unwrap();
    let deps: Vec<&str> = core["dependencies"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|d| d["kind"].is_null())
        .map(|d| d["name"].as_str().unwrap())
        .collect();
    assert_eq!(deps, ["serde"], "antiskid-supervisor-core's normal dependencies");
    let forbidden = [
        "Instant",
        "SystemTime",
        "std::process",
        "std::fs",
        "std::thread",
        "std::env",
        "std::net",
        "/proc",
        "nix::",
        "libc::",
        "iceoryx2::",
        "signal_hook",
        "File::",
    ];
    let dir = root().join("supervisor/core/src");
    let mut files = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        files += 1;
        for word in forbidden {
            assert!(!names(&text, word), "{} names {word:?}", path.display());
        }
    }
    assert!(files >= 5, "the core's sources are in {}", dir.display());
}

/// Whether `text` has `word` where it is not part of a longer identifier ("Instant" is named in
/// "Instant::now", not in "Instants").
fn names(text: &str, word: &str) -> bool {
    let ident = |c: char| c.is_alphanumeric() || c == '_';
    text.match_indices(word).any(|(i, _)| {
        let before = text[..i].chars().next_back().is_none_or(|c| !ident(c) || !word.starts_with(ident));
        let after = text[i + word.len()..].chars().next().is_none_or(|c| !ident(c) || !word.ends_with(ident));
        before && after
    })
}
