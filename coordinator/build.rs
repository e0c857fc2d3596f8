//! Build script of the coordinator: records the source commit it is built from, as the
//! environment variable `CLOGSIM_SOURCE_COMMIT` of the compile (the full hash HEAD names, or
//! "unknown" outside a git work tree or without git). It reruns when HEAD moves (a commit, a
//! checkout); uncommitted changes are not detected.

use std::path::Path;
use std::process::Command;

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
    let commit = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".to_owned());
    println!("cargo:rustc-env=CLOGSIM_SOURCE_COMMIT={commit}");
}
