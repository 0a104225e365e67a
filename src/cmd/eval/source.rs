//! What `headstart eval SOURCE` reads: a run folder, a checkpoint of either kind or published
//! weights, the run config found beside it, and the policy loaded from the file.

use std::path::{Path, PathBuf};

use candle_core::Device;
use headstart_actor::Policy;
use headstart_learner::Learner;
use headstart_policy::Network;
use serde_json::Value;

use super::pretrain::learner_policy;
use crate::cmd::bad_input;
use crate::config::RunConfig;

/// What `SOURCE` resolved to: the file read, and the run config beside it, if any.
pub(super) struct Source {
    pub(super) file: PathBuf,
    pub(super) config: Option<(PathBuf, RunConfig)>,
}

pub(super) fn locate(source: &Path) -> anyhow::Result<Source> {
    let shown = source.display();
    if source.is_dir() {
        let file = source.join("checkpoints").join("latest.safetensors");
        if !file.is_file() {
            return Err(bad_input(format!(
                "{shown}: a run folder holds checkpoints/latest.safetensors (either mode); \
                 found none"
            )));
        }
        return Ok(Source {
            file,
            config: read_config(&source.join("config.toml"))?,
        });
    }
    if !source.is_file() {
        return Err(bad_input(format!(
            "{shown}: no such run folder or checkpoint file"
        )));
    }
    // A checkpoint inside a run's `checkpoints/` folder: the run's config is one up.
    let beside = source
        .parent()
        .filter(|dir| dir.file_name().is_some_and(|n| n == "checkpoints"))
        .and_then(Path::parent)
        .map(|run| run.join("config.toml"));
    let config = match beside {
        Some(path) => read_config(&path)?,
        None => None,
    };
    Ok(Source {
        file: source.to_path_buf(),
        config,
    })
}

/// A run's `config.toml`, when there is one (one that does not load is bad input).
fn read_config(path: &Path) -> anyhow::Result<Option<(PathBuf, RunConfig)>> {
    if !path.is_file() {
        return Ok(None);
    }
    let config = RunConfig::load(path).map_err(|e| bad_input(e.to_string()))?;
    Ok(Some((path.to_path_buf(), config)))
}

/// The policy in `path`: a learner checkpoint (service or serial) or published weights.
pub(super) fn load_policy(path: &Path) -> anyhow::Result<Policy> {
    let shown = path.display();
    let bytes = std::fs::read(path).map_err(|e| bad_input(format!("cannot read {shown}: {e}")))?;
    let not_checkpoint = match Learner::from_checkpoint_bytes_with(&bytes, &Device::Cpu) {
        Ok((learner, extra, _)) => {
            // The service learner stores the version it published; a serial run's is its
            // update count (what `train --serial` names its weights).
            let version = extra
                .get("version")
                .and_then(Value::as_u64)
                .unwrap_or(learner.counters().updates);
            return learner_policy(&learner, version);
        }
        Err(headstart_learner::LearnerError::Checkpoint { reason, .. }) => reason,
        Err(e) => e.to_string(),
    };
    match headstart_policy::decode_weights(&bytes, &Device::Cpu) {
        Ok(loaded) => {
            let network = Network::for_inference(&loaded.spec, &loaded.tensors, &Device::Cpu)?;
            Ok(Policy::new(network, loaded.policy_version))
        }
        Err(not_weights) => Err(bad_input(format!(
            "{shown} is neither a checkpoint ({not_checkpoint}) nor published weights ({not_weights})"
        ))),
    }
}
