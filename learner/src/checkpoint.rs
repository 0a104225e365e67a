//! Checkpoints: weights, Adam moments and step counts, the learner RNG, counters, the config,
//! and an opaque `extra` JSON for the caller (serial mode stores its own state there).
//! Restoring one and continuing gives bit-identical results to never having stopped.
//!
//! Layout: one safetensors file; tensors `param/<name>`, `adam/<group>/m/<name>`,
//! `adam/<group>/v/<name>`; one metadata entry `headstart_checkpoint` holding the JSON header
//! (a single entry so the bytes are reproducible; see `headstart_policy::weights`).

use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

use candle_core::{Device, Tensor};
use headstart_policy::{ParamGroup, Params};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::config::Backend;
use crate::error::LearnerError;
use crate::learner::{Counters, Learner, LearnerConfig};

/// Version of the checkpoint layout.
pub const CHECKPOINT_FORMAT_VERSION: u32 = 1;
const METADATA_KEY: &str = "headstart_checkpoint";

#[derive(Serialize, Deserialize)]
struct Header {
    format_version: u32,
    config: LearnerConfig,
    counters: Counters,
    #[serde(with = "crate::learner::rng_json")]
    rng: Pcg64,
    /// Adam step count per group.
    adam_steps: Vec<(ParamGroup, u64)>,
    /// The backend the state was trained on (resolved); a resume may use another one.
    #[serde(default)]
    backend: Backend,
    extra: serde_json::Value,
}

fn group_name(g: ParamGroup) -> &'static str {
    match g {
        ParamGroup::Actor => "actor",
        ParamGroup::Critic => "critic",
        ParamGroup::Shared => "shared",
    }
}

fn bad(reason: impl Into<String>) -> LearnerError {
    LearnerError::Checkpoint {
        path: String::new(),
        reason: reason.into(),
    }
}

impl Learner {
    /// The full learner state as bytes, with `extra` stored alongside.
    pub fn checkpoint_bytes(&self, extra: &serde_json::Value) -> Result<Vec<u8>, LearnerError> {
        self.checkpoint_bytes_with(extra, Vec::new())
    }

    /// Like [`Learner::checkpoint_bytes`], plus caller tensors stored under their own names
    /// (which must not start with `param/` or `adam/`).
    pub fn checkpoint_bytes_with(
        &self,
        extra: &serde_json::Value,
        extra_tensors: Vec<(String, Tensor)>,
    ) -> Result<Vec<u8>, LearnerError> {
        if let Some((name, _)) = extra_tensors
            .iter()
            .find(|(n, _)| n.starts_with("param/") || n.starts_with("adam/"))
        {
            return Err(bad(format!("extra tensor `{name}` uses a reserved prefix")));
        }
        let mut named: Vec<(String, Tensor)> = extra_tensors;
        for (p, var) in self.params().entries() {
            named.push((
                format!("param/{}", p.name),
                var.as_tensor().to_device(&Device::Cpu)?,
            ));
        }
        let mut adam_steps = Vec::new();
        for (g, adam) in self.optims() {
            adam_steps.push((*g, adam.step));
            for (name, m, v) in adam.moments() {
                named.push((
                    format!("adam/{}/m/{name}", group_name(*g)),
                    m.to_device(&Device::Cpu)?,
                ));
                named.push((
                    format!("adam/{}/v/{name}", group_name(*g)),
                    v.to_device(&Device::Cpu)?,
                ));
            }
        }
        let header = Header {
            format_version: CHECKPOINT_FORMAT_VERSION,
            config: self.config().clone(),
            counters: self.counters(),
            rng: self.rng().clone(),
            adam_steps,
            backend: self.backend(),
            extra: extra.clone(),
        };
        let json = serde_json::to_string(&header).map_err(|e| bad(e.to_string()))?;
        let metadata = HashMap::from([(METADATA_KEY.to_string(), json)]);
        safetensors::serialize(named, Some(metadata)).map_err(|e| bad(e.to_string()))
    }

    /// Rebuilds a learner from [`Learner::checkpoint_bytes`]; returns it and the `extra` JSON.
    pub fn from_checkpoint_bytes(
        bytes: &[u8],
        device: &Device,
    ) -> Result<(Learner, serde_json::Value), LearnerError> {
        let (learner, extra, tensors) = Self::from_checkpoint_bytes_with(bytes, device)?;
        if let Some(name) = tensors.keys().min() {
            return Err(bad(format!("unexpected tensor `{name}`")));
        }
        Ok((learner, extra))
    }

    /// Like [`Learner::from_checkpoint_bytes`], also returning the caller tensors stored by
    /// [`Learner::checkpoint_bytes_with`].
    #[allow(clippy::type_complexity)]
    pub fn from_checkpoint_bytes_with(
        bytes: &[u8],
        device: &Device,
    ) -> Result<(Learner, serde_json::Value, HashMap<String, Tensor>), LearnerError> {
        let (_, meta) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| bad(format!("not safetensors: {e}")))?;
        let json = meta
            .metadata()
            .as_ref()
            .and_then(|m| m.get(METADATA_KEY))
            .ok_or_else(|| bad(format!("no `{METADATA_KEY}` metadata")))?;
        let value: serde_json::Value =
            serde_json::from_str(json).map_err(|e| bad(format!("header is not JSON: {e}")))?;
        let found = value
            .get("format_version")
            .and_then(|v| v.as_u64())
            .unwrap_or(0);
        if found != CHECKPOINT_FORMAT_VERSION as u64 {
            return Err(bad(format!(
                "format version {found}, this build reads {CHECKPOINT_FORMAT_VERSION}"
            )));
        }
        let header: Header =
            serde_json::from_value(value).map_err(|e| bad(format!("header: {e}")))?;
        let mut tensors = candle_core::safetensors::load_buffer(bytes, device)?;
        let mut params = HashMap::new();
        for p in header.config.spec.params() {
            let t = tensors
                .remove(&format!("param/{}", p.name))
                .ok_or_else(|| bad(format!("missing `param/{}`", p.name)))?;
            params.insert(p.name, t);
        }
        let params = Params::from_tensors(&header.config.spec, &params, device)?;
        let mut learner =
            Learner::assemble(header.config, device, params, header.rng, header.counters)?;
        for (g, adam) in learner.optims_mut() {
            let step = header
                .adam_steps
                .iter()
                .find(|(hg, _)| hg == g)
                .map(|(_, s)| *s)
                .ok_or_else(|| bad(format!("no Adam step count for group `{}`", group_name(*g))))?;
            let mut ms = Vec::new();
            let mut vs = Vec::new();
            for (name, _) in adam.vars() {
                for (kind, out) in [("m", &mut ms), ("v", &mut vs)] {
                    let key = format!("adam/{}/{kind}/{name}", group_name(*g));
                    out.push(
                        tensors
                            .remove(&key)
                            .ok_or_else(|| bad(format!("missing `{key}`")))?,
                    );
                }
            }
            adam.restore(step, ms, vs)?;
        }
        if let Some(name) = tensors
            .keys()
            .filter(|n| n.starts_with("param/") || n.starts_with("adam/"))
            .min()
        {
            return Err(bad(format!("unexpected tensor `{name}`")));
        }
        Ok((learner, header.extra, tensors))
    }
}

/// Writes `bytes` to `path` atomically: a temp file beside it, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LearnerError> {
    write_replacing(path, bytes, true)
}

/// Writes `bytes` to `path` through a temp file beside it and a rename, so a reader sees
/// the old file or the new one, never part of one; with `fsync` the new file's data is on
/// disk before the rename. Without it the write survives a crash of this process (the data
/// is in the kernel's page cache), and an OS crash can leave the previous file.
pub fn write_replacing(path: &Path, bytes: &[u8], fsync: bool) -> Result<(), LearnerError> {
    let io = |source| LearnerError::Io {
        path: path.display().to_string(),
        source,
    };
    let tmp = path.with_extension("tmp");
    let mut f = std::fs::File::create(&tmp).map_err(io)?;
    f.write_all(bytes).map_err(io)?;
    if fsync {
        f.sync_all().map_err(io)?;
    }
    std::fs::rename(&tmp, path).map_err(io)
}

/// Reads a checkpoint file written by [`write_atomic`] and restores the learner.
pub fn read_checkpoint(
    path: &Path,
    device: &Device,
) -> Result<(Learner, serde_json::Value), LearnerError> {
    let bytes = std::fs::read(path).map_err(|source| LearnerError::Io {
        path: path.display().to_string(),
        source,
    })?;
    Learner::from_checkpoint_bytes(&bytes, device).map_err(|e| match e {
        LearnerError::Checkpoint { reason, .. } => LearnerError::Checkpoint {
            path: path.display().to_string(),
            reason,
        },
        other => other,
    })
}

/// Keeps only the JSON-lines rows of `path` whose `key` is at most `updates`: the rows
/// written after the checkpoint a run resumes from are written again by the resumed run.
/// A missing file is nothing to truncate.
pub fn truncate_metrics(path: &Path, key: &str, updates: u64) -> Result<(), LearnerError> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(LearnerError::Io {
                path: path.display().to_string(),
                source,
            });
        }
    };
    let mut kept = String::with_capacity(text.len());
    for (index, line) in text.lines().enumerate() {
        let row: serde_json::Value =
            serde_json::from_str(line).map_err(|e| LearnerError::Checkpoint {
                path: path.display().to_string(),
                reason: format!("line {}: {e}", index + 1),
            })?;
        let Some(update) = row.get(key).and_then(serde_json::Value::as_u64) else {
            return Err(LearnerError::Checkpoint {
                path: path.display().to_string(),
                reason: format!("line {}: no `{key}` count", index + 1),
            });
        };
        if update <= updates {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    write_atomic(path, kept.as_bytes())
}

#[cfg(test)]
mod truncate_tests {
    use super::*;

    #[test]
    fn rows_past_the_checkpoint_are_dropped_and_a_missing_file_is_fine() {
        let dir = std::env::temp_dir().join(format!("truncate-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("metrics.jsonl");
        truncate_metrics(&path, "update", 3).unwrap();
        assert!(!path.exists());
        std::fs::write(
            &path,
            "{\"update\":1}\n{\"update\":2,\"x\":0}\n{\"update\":3}\n",
        )
        .unwrap();
        truncate_metrics(&path, "update", 2).unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "{\"update\":1}\n{\"update\":2,\"x\":0}\n"
        );
        std::fs::write(&path, "{\"updates\":1}\n").unwrap();
        assert!(truncate_metrics(&path, "update", 2).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
