//! Build script of the coordinator: records the source commit it is built from, as the
//! environment variable `CLOGSIM_SOURCE_COMMIT` of the compile: the full hash HEAD names, with
//! "-dirty" appended when a tracked file of the sources the binaries are built from
//! ([`SOURCES`]) differs from HEAD, or "unknown" outside a git work tree or without git. It
//! reruns when HEAD moves (a commit, a checkout) and when any file under [`SOURCES`] changes.

use std::path::Path;
use std::process::Command;

/// The paths, relative to the workspace root, whose tracked files make up the binaries'
/// sources: an uncommitted change under one of them marks the build "-dirty".
const SOURCES: [&str; 6] = [
    "fluid-proc",
    "membrane-proc",
    "protocol",
    "coordinator",
    "Cargo.toml",
    "Cargo.lock",
];

/// Output of `git ARGS` in the crate's directory, trimmed; `None` if git is missing or fails.
fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    if let Some(dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        let mut watched = vec![format!("{dir}/HEAD"), format!("{dir}/packed-refs")];
        if let Some(branch) = git(&["symbolic-ref", "-q", "HEAD"]) {
            watched.push(format!("{dir}/{branch}"));
        }
        // Only files that exist: cargo reruns a script on every build for a missing one.
        for file in watched.iter().filter(|f| Path::new(f).is_file()) {
            println!("cargo:rerun-if-changed={file}");
        }
    }
    for source in SOURCES {
        println!("cargo:rerun-if-changed=../{source}");
    }
    let commit = match git(&["rev-parse", "HEAD"]) {
        Some(head) => {
            // `:/` roots each path at the top of the work tree, wherever git runs.
            let mut args = vec!["status", "--porcelain", "--untracked-files=no", "--"];
            let rooted: Vec<String> = SOURCES.iter().map(|s| format!(":/{s}")).collect();
            args.extend(rooted.iter().map(String::as_str));
            match git(&args) {
                Some(changes) if !changes.is_empty() => format!("{head}-dirty"),
                _ => head,
            }
        }
        None => "unknown".to_owned(),
    };
    println!("cargo:rustc-env=CLOGSIM_SOURCE_COMMIT={commit}");
}
