//! Errors of the policy crate: every one names what was wrong and where.

/// What can go wrong building, running or (de)serialising a network.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// A tensor operation failed inside candle.
    #[error("tensor operation failed: {0}")]
    Candle(#[from] candle_core::Error),
    /// The weights bytes are not a readable safetensors file.
    #[error("weights bytes are not valid safetensors: {0}")]
    Safetensors(#[from] safetensors::SafeTensorError),
    /// The weights header lacks the `headstart` metadata entry or it is malformed.
    #[error("weights metadata: {0}")]
    Metadata(String),
    /// The weights were written by an incompatible format version.
    #[error("weights format version {found} is not supported (this build reads {supported})")]
    FormatVersion { found: u32, supported: u32 },
    /// A parameter the model spec needs is missing from a tensor map.
    #[error("parameter `{name}` is missing")]
    MissingParam { name: String },
    /// A tensor map holds a tensor the model spec does not know.
    #[error("unexpected tensor `{name}` (not a parameter of this model)")]
    UnexpectedParam { name: String },
    /// A parameter has the wrong shape.
    #[error("parameter `{name}` has shape {found:?}, the model expects {expected:?}")]
    ParamShape {
        name: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    /// A parameter has the wrong dtype.
    #[error("parameter `{name}` has dtype {found:?}, the model expects f32")]
    ParamDtype {
        name: String,
        found: candle_core::DType,
    },
    /// An observation batch does not match the model's input.
    #[error(
        "observation batch of {len} bytes is not a whole number of {obs_len}-byte observations (or is empty)"
    )]
    ObsShape { len: usize, obs_len: usize },
    /// The host IMPALA path was given another architecture's spec.
    #[error("the host IMPALA path needs an IMPALA model spec")]
    NotImpala,
    /// Logits handed to the sampler do not match the batch.
    #[error("logits of {len} values do not split into rows of {num_actions} actions")]
    LogitsShape { len: usize, num_actions: usize },
    /// One acting step got a different number of slot generators than observations.
    #[error("{rows} observations but {generators} slot generators")]
    SlotCount { rows: usize, generators: usize },
    /// A device name other than `cpu`, `cuda` or `cuda:N`.
    #[error("unknown device `{0}` (expected cpu, cuda or cuda:N)")]
    DeviceName(String),
    /// A CUDA device was asked of a build without the `cuda` feature.
    #[error(
        "CUDA device {ordinal} asked for, but this headstart was built without CUDA \
         (build with `--features cuda`, see README)"
    )]
    CudaNotBuilt { ordinal: usize },
    /// The CUDA driver or the GPU could not be opened.
    #[error("CUDA device {ordinal} is not available: {reason}")]
    CudaUnavailable { ordinal: usize, reason: String },
}
