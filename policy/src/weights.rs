//! Weights <-> safetensors bytes, so the learner can publish a policy and actors can rebuild it.
//!
//! The file holds every parameter of the model (f32, by name) and one metadata entry,
//! `headstart`, whose value is a JSON object `{format_version, policy_version, model_spec}`.
//! One entry (not one per field) because safetensors writes its metadata from a HashMap, and
//! several entries would come out in a different order each run: the bytes would not be
//! reproducible.

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::PolicyError;
use crate::params::check_tensors;
use crate::spec::ModelSpec;

/// Version of the weights layout this build writes and reads.
pub const WEIGHTS_FORMAT_VERSION: u32 = 1;

/// The metadata key holding the JSON header.
const METADATA_KEY: &str = "headstart";

#[derive(Serialize, Deserialize)]
struct Header {
    format_version: u32,
    policy_version: u64,
    model_spec: ModelSpec,
}

/// Decoded weights: the architecture, the policy version and the parameters.
pub struct LoadedWeights {
    pub spec: ModelSpec,
    pub policy_version: u64,
    /// Every parameter of `spec`, checked for presence, shape and dtype.
    pub tensors: HashMap<String, Tensor>,
}

/// Serialises `tensors` (every parameter of `spec`) with `policy_version` into safetensors bytes.
pub fn encode_weights(
    spec: &ModelSpec,
    policy_version: u64,
    tensors: &HashMap<String, Tensor>,
) -> Result<Vec<u8>, PolicyError> {
    check_tensors(spec, tensors)?;
    let header = Header {
        format_version: WEIGHTS_FORMAT_VERSION,
        policy_version,
        model_spec: spec.clone(),
    };
    let json = serde_json::to_string(&header).map_err(|e| PolicyError::Metadata(e.to_string()))?;
    let metadata = HashMap::from([(METADATA_KEY.to_string(), json)]);
    let mut named: Vec<(String, Tensor)> = Vec::new();
    for p in spec.params() {
        // Host copies so that GPU-resident weights serialise too.
        named.push((p.name.clone(), tensors[&p.name].to_device(&Device::Cpu)?));
    }
    Ok(safetensors::serialize(named, Some(metadata))?)
}

/// Parses weights bytes written by [`encode_weights`], onto `device`.
pub fn decode_weights(bytes: &[u8], device: &Device) -> Result<LoadedWeights, PolicyError> {
    let (_, metadata) = safetensors::SafeTensors::read_metadata(bytes)?;
    let json = metadata
        .metadata()
        .as_ref()
        .and_then(|m| m.get(METADATA_KEY))
        .ok_or_else(|| {
            PolicyError::Metadata(format!(
                "no `{METADATA_KEY}` entry in the safetensors metadata"
            ))
        })?;
    // Read the version first so a future layout gets a version error, not a parse error.
    let version: serde_json::Value = serde_json::from_str(json)
        .map_err(|e| PolicyError::Metadata(format!("`{METADATA_KEY}` is not JSON: {e}")))?;
    let found = version
        .get("format_version")
        .and_then(|v| v.as_u64())
        .unwrap_or(0) as u32;
    if found != WEIGHTS_FORMAT_VERSION {
        return Err(PolicyError::FormatVersion {
            found,
            supported: WEIGHTS_FORMAT_VERSION,
        });
    }
    let header: Header = serde_json::from_value(version)
        .map_err(|e| PolicyError::Metadata(format!("`{METADATA_KEY}`: {e}")))?;
    let tensors = candle_core::safetensors::load_buffer(bytes, device)?;
    check_tensors(&header.model_spec, &tensors)?;
    Ok(LoadedWeights {
        spec: header.model_spec,
        policy_version: header.policy_version,
        tensors,
    })
}
