//! The dataset's `__metadata__`: what produced the rows and how to regenerate their levels.
//!
//! safetensors only allows string values in `__metadata__`, so every field is a string;
//! `obs_shape` is a JSON array inside that string (`"[7,7,3]"`).

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;
use std::str::FromStr;

use super::error::{DatasetError, Result};

/// Value of the `format` key: tells a dataset apart from any other safetensors file.
pub const FORMAT_NAME: &str = "headstart-demos";
/// The one layout this build reads and writes (see `docs/datasets.md`).
pub const FORMAT_VERSION: u32 = 1;

/// Where the trajectories came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DatasetSource {
    /// The built-in expert planner (`demos generate`).
    Bot,
    /// Converted from another format (the paper's `.npy` ranking buffers).
    Import,
    /// Episodes collected by a learning agent during training.
    Online,
    /// Uniformly random actions (the paper's Buffer_1ep_random).
    Random,
}

impl DatasetSource {
    pub const ALL: [DatasetSource; 4] = [Self::Bot, Self::Import, Self::Online, Self::Random];

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Bot => "bot",
            Self::Import => "import",
            Self::Online => "online",
            Self::Random => "random",
        }
    }
}

impl fmt::Display for DatasetSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for DatasetSource {
    type Err = String;
    fn from_str(text: &str) -> std::result::Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|source| source.as_str() == text)
            .ok_or_else(|| {
                format!("unknown source {text:?} (expected bot, import, online or random)")
            })
    }
}

/// Everything a reader needs to interpret and replay the rows.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetMetadata {
    /// Environment id, e.g. `MiniGrid-ObstructedMaze-1Dlhb-v0` or `procgen-ninja`.
    pub env_id: String,
    /// Which RNG turns a level seed into a layout (MiniGrid: `numpy` or `gym021`).
    pub rng_backend: String,
    /// What the action indices mean (MiniGrid: `upstream` or `paper`).
    pub action_order: String,
    /// Shape of one observation, e.g. `[7, 7, 3]`.
    pub obs_shape: Vec<usize>,
    /// Size of the discrete action space; every stored action is below it.
    pub num_actions: u32,
    pub source: DatasetSource,
    /// Free text: generator settings (bot epsilon and seed, imported file name, ...).
    pub source_detail: String,
}

impl DatasetMetadata {
    /// Bytes of one observation (product of `obs_shape`).
    pub fn obs_len(&self) -> usize {
        self.obs_shape.iter().product()
    }

    /// The string map stored as safetensors `__metadata__`.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let shape =
            serde_json::to_string(&self.obs_shape).expect("a list of integers always serialises");
        BTreeMap::from([
            ("format".to_owned(), FORMAT_NAME.to_owned()),
            ("format_version".to_owned(), FORMAT_VERSION.to_string()),
            ("env_id".to_owned(), self.env_id.clone()),
            ("rng_backend".to_owned(), self.rng_backend.clone()),
            ("action_order".to_owned(), self.action_order.clone()),
            ("obs_shape".to_owned(), shape),
            ("num_actions".to_owned(), self.num_actions.to_string()),
            ("source".to_owned(), self.source.as_str().to_owned()),
            ("source_detail".to_owned(), self.source_detail.clone()),
        ])
    }

    /// Parses `__metadata__`; `path` only labels errors.
    pub fn from_map(path: &Path, map: &BTreeMap<String, String>) -> Result<Self> {
        let bad = |detail: String| DatasetError::BadMetadata {
            path: path.to_owned(),
            detail,
        };
        let field = |key: &str| {
            map.get(key)
                .ok_or_else(|| bad(format!("missing key {key:?}")))
        };

        let format = field("format")?;
        if format != FORMAT_NAME {
            return Err(bad(format!(
                "format is {format:?}, expected {FORMAT_NAME:?}"
            )));
        }
        let version = field("format_version")?;
        if version.parse::<u32>().ok() != Some(FORMAT_VERSION) {
            return Err(DatasetError::UnsupportedVersion {
                path: path.to_owned(),
                found: version.clone(),
                supported: FORMAT_VERSION,
            });
        }
        let obs_shape: Vec<usize> = serde_json::from_str(field("obs_shape")?).map_err(|error| {
            bad(format!(
                "obs_shape is not a list of non-negative integers: {error}"
            ))
        })?;
        if obs_shape.is_empty() || obs_shape.contains(&0) {
            return Err(bad(format!(
                "obs_shape {obs_shape:?} must be non-empty with no zero dimension"
            )));
        }
        // obs_len() multiplies the dimensions; a shape whose observation cannot be
        // addressed is refused here, before anything sizes a buffer from it.
        if obs_shape
            .iter()
            .try_fold(1usize, |len, &d| len.checked_mul(d))
            .is_none_or(|len| len > isize::MAX as usize)
        {
            return Err(bad(format!(
                "obs_shape {obs_shape:?}: one observation would exceed the address space"
            )));
        }
        let num_actions_text = field("num_actions")?;
        let num_actions = num_actions_text
            .parse::<u32>()
            .ok()
            .filter(|&n| (1..=256).contains(&n))
            .ok_or_else(|| {
                bad(format!(
                    "num_actions {num_actions_text:?} is not an integer in 1..=256"
                ))
            })?;
        let source = field("source")?.parse::<DatasetSource>().map_err(bad)?;
        let non_empty = |key: &str| -> Result<String> {
            let value = field(key)?;
            if value.is_empty() {
                return Err(bad(format!("{key} is empty")));
            }
            Ok(value.clone())
        };
        Ok(DatasetMetadata {
            env_id: non_empty("env_id")?,
            rng_backend: non_empty("rng_backend")?,
            action_order: non_empty("action_order")?,
            obs_shape,
            num_actions,
            source,
            source_detail: map.get("source_detail").cloned().unwrap_or_default(),
        })
    }
}
