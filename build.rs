//! Records the commit the binary is built from (`HEADSTART_COMMIT`), for the provenance
//! that `headstart collect` writes into its datasets. Outside a git checkout it is unset
//! and the provenance says "unknown".

use std::process::Command;

fn main() {
    println!("cargo:rerun-if-changed=.git/HEAD");
    println!("cargo:rerun-if-changed=.git/refs/heads");
    let commit = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|out| out.status.success())
        .and_then(|out| String::from_utf8(out.stdout).ok());
    if let Some(commit) = commit {
        println!("cargo:rustc-env=HEADSTART_COMMIT={}", commit.trim());
    }
}
