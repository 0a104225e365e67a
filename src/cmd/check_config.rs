//! `headstart check-config FILE...`: parses and checks run configs (`configs/*.toml`, see
//! `src/config.rs`) and prints each resolved config as one JSON line; a bad file exits 2.

use std::path::PathBuf;

use clap::Args;
use serde_json::json;

use super::bad_input;
use crate::config::RunConfig;

#[derive(Args, Debug)]
pub struct CheckConfigArgs {
    /// Run config files (TOML).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
}

pub fn run(args: CheckConfigArgs) -> anyhow::Result<()> {
    for path in &args.files {
        let config = RunConfig::load(path).map_err(|e| bad_input(e.to_string()))?;
        println!(
            "{}",
            json!({"event": "config", "path": path.display().to_string(), "config": config})
        );
    }
    Ok(())
}
