//! The sweep's plan: every config x seed resolved up front, with its run folder and the
//! hash of its resolved config.

use std::path::PathBuf;

use anyhow::Context;
use sha2::Digest;

use super::SweepArgs;
use crate::cmd::bad_input;
use crate::cmd::train_service::resolve;

/// One config x seed.
pub(super) struct Planned {
    pub(super) config_path: String,
    pub(super) name: String,
    pub(super) seed: u64,
    pub(super) frames: u64,
    /// Inputs for `headstart train` (config path, overrides, seeds).
    pub(super) inputs: Vec<String>,
    /// sha256 of the resolved config: a finished run counts only for the same plan.
    pub(super) plan_sha256: String,
    pub(super) dir: PathBuf,
    /// `--archive`'s folder for this run.
    pub(super) archived: Option<PathBuf>,
}

impl Planned {
    pub(super) fn label(&self) -> String {
        format!("{} s{}", self.name, self.seed)
    }
}

/// Resolves every config x seed before anything runs, so a bad config changes nothing.
pub(super) fn plan(args: &SweepArgs) -> anyhow::Result<Vec<Planned>> {
    let (overrides, paths): (Vec<&String>, Vec<&String>) =
        args.inputs.iter().partition(|s| s.contains('='));
    if paths.is_empty() {
        return Err(bad_input("sweep: no config given (configs/*.toml)"));
    }
    if args.seeds.is_empty() {
        return Err(bad_input("--seeds: no seed given"));
    }
    let mut planned: Vec<Planned> = Vec::new();
    for path in paths {
        for &seed in &args.seeds {
            let mut inputs = vec![path.clone()];
            inputs.extend(overrides.iter().map(|s| s.to_string()));
            inputs.push(format!("learner.seed={seed}"));
            inputs.push(format!("actors.seed={seed}"));
            let resolved = resolve::resolve(&inputs, resolve::Targets::default())
                .with_context(|| format!("sweep: {path} with seed {seed}"))?;
            let config = &resolved.config;
            if let Some(other) = planned
                .iter()
                .find(|p| p.name == config.name && p.config_path != *path)
            {
                return Err(bad_input(format!(
                    "{path} and {} both name their runs {:?}: run folders would collide",
                    other.config_path, config.name
                )));
            }
            if planned
                .iter()
                .any(|p| p.config_path == *path && p.seed == seed)
            {
                continue;
            }
            let toml = resolve::resolved_toml(config, None)?;
            planned.push(Planned {
                config_path: path.clone(),
                name: config.name.clone(),
                seed,
                frames: config.learner.total_frames,
                inputs,
                plan_sha256: hex::encode(sha2::Sha256::digest(toml.as_bytes())),
                dir: args.out.join(&config.name).join(format!("s{seed}")),
                archived: args
                    .archive
                    .as_ref()
                    .map(|a| a.join(&config.name).join(format!("s{seed}"))),
            });
        }
    }
    Ok(planned)
}
