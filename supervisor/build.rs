//! The git revision the program is built from, for the provenance of its outputs (`run.toml`):
//! `ANTISKID_GIT_REVISION`, `unknown` outside a git checkout or without git; and the target
//! triple (`ANTISKID_TARGET`).

use std::process::Command;

fn main() {
    let rev = Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .filter(|r| !r.is_empty())
        .unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=ANTISKID_GIT_REVISION={rev}");
    // the target triple, for `tests/architecture.rs`'s `cargo metadata --filter-platform` (without
    // it `--offline` needs every platform's dependencies, which a Linux build never downloads)
    println!("cargo:rustc-env=ANTISKID_TARGET={}", std::env::var("TARGET").unwrap_or_default());
    // a new commit or checkout moves HEAD or a ref
    // (only paths that exist: a missing one would make cargo run this script on every build)
    for p in ["../.git/HEAD", "../.git/refs", "../.git/packed-refs"] {
        if std::path::Path::new(p).exists() {
            println!("cargo:rerun-if-changed={p}");
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
