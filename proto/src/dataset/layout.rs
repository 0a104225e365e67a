//! The safetensors container: the columns a dataset holds, and the JSON header that says
//! where each one lives. Written and parsed here by hand (instead of through the
//! `safetensors` crate) so the writer can stream and every defect gets a precise error.
//!
//! File = 8-byte little-endian header length, the JSON header (padded with spaces, which
//! safetensors allows), then the tensors' bytes back to back with no gaps.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{Map, Value, json};

use super::error::{DatasetError, Result};

/// Element type of a column, as safetensors spells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    U8,
    U32,
    U64,
    F32,
}

impl Dtype {
    pub fn name(self) -> &'static str {
        match self {
            Dtype::U8 => "U8",
            Dtype::U32 => "U32",
            Dtype::U64 => "U64",
            Dtype::F32 => "F32",
        }
    }

    pub fn size(self) -> u64 {
        match self {
            Dtype::U8 => 1,
            Dtype::U32 | Dtype::F32 => 4,
            Dtype::U64 => 8,
        }
    }
}

/// One column of a dataset: its name and dtype, and whether it has a row per step or per episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Column {
    pub name: &'static str,
    pub dtype: Dtype,
    pub per_step: bool,
}

pub const OBS: Column = Column {
    name: "obs",
    dtype: Dtype::U8,
    per_step: true,
};
pub const ACTIONS: Column = Column {
    name: "actions",
    dtype: Dtype::U8,
    per_step: true,
};
pub const REWARDS: Column = Column {
    name: "rewards",
    dtype: Dtype::F32,
    per_step: true,
};
pub const EPISODE_LENGTHS: Column = Column {
    name: "episode_lengths",
    dtype: Dtype::U32,
    per_step: false,
};
pub const LEVEL_SEEDS: Column = Column {
    name: "level_seeds",
    dtype: Dtype::U64,
    per_step: false,
};
pub const RETURNS: Column = Column {
    name: "returns",
    dtype: Dtype::F32,
    per_step: false,
};

/// The order the writer lays columns out in: `obs` first, because it is streamed to disk
/// while the other (small) columns wait in memory until the step count is known.
pub const COLUMNS: [Column; 6] = [OBS, ACTIONS, REWARDS, EPISODE_LENGTHS, LEVEL_SEEDS, RETURNS];

/// Where one tensor's bytes are, relative to the start of the data section.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorEntry {
    pub dtype: Dtype,
    pub shape: Vec<u64>,
    pub begin: u64,
    pub end: u64,
}

/// Largest header we accept (the same cap safetensors uses); guards against a garbage length field.
pub const MAX_HEADER_LEN: u64 = 100_000_000;

/// Shape of a column for `num_steps` rows / `num_episodes` episodes.
pub fn column_shape(
    column: Column,
    obs_shape: &[usize],
    num_steps: u64,
    num_episodes: u64,
) -> Vec<u64> {
    if column == OBS {
        std::iter::once(num_steps)
            .chain(obs_shape.iter().map(|&d| d as u64))
            .collect()
    } else if column.per_step {
        vec![num_steps]
    } else {
        vec![num_episodes]
    }
}

/// The header JSON for a dataset with these metadata and sizes, tensors in [`COLUMNS`] order.
pub fn header_json(
    metadata: &BTreeMap<String, String>,
    obs_shape: &[usize],
    num_steps: u64,
    num_episodes: u64,
) -> String {
    let mut root = Map::new();
    root.insert("__metadata__".to_owned(), json!(metadata));
    let mut offset = 0u64;
    for column in COLUMNS {
        let shape = column_shape(column, obs_shape, num_steps, num_episodes);
        let bytes = shape.iter().product::<u64>() * column.dtype.size();
        root.insert(
            column.name.to_owned(),
            json!({ "dtype": column.dtype.name(), "shape": shape, "data_offsets": [offset, offset + bytes] }),
        );
        offset += bytes;
    }
    Value::Object(root).to_string()
}

/// Bytes to reserve for the header before the step count is known: the header with every
/// number at its widest, rounded so the data section starts 8-byte aligned.
pub fn reserved_header_len(metadata: &BTreeMap<String, String>, obs_shape: &[usize]) -> u64 {
    // u64::MAX / 16 keeps the offset sums from overflowing while still having 19 digits,
    // wider than any real dataset's numbers.
    let widest = u64::MAX / 16;
    let mut root = Map::new();
    root.insert("__metadata__".to_owned(), json!(metadata));
    for column in COLUMNS {
        let mut shape = column_shape(column, obs_shape, widest, widest);
        shape[0] = widest;
        root.insert(
            column.name.to_owned(),
            json!({ "dtype": column.dtype.name(), "shape": shape, "data_offsets": [u64::MAX, u64::MAX] }),
        );
    }
    let len = Value::Object(root).to_string().len() as u64;
    (8 + len).div_ceil(8) * 8 - 8
}

/// A parsed header: the metadata strings and every tensor entry by name.
#[derive(Debug)]
pub struct ParsedHeader {
    pub metadata: BTreeMap<String, String>,
    pub tensors: BTreeMap<String, TensorEntry>,
}

/// Parses the header text (`path` labels errors). Checks JSON structure only; the dataset
/// reader checks that the entries fit together.
pub fn parse_header(path: &Path, text: &[u8]) -> Result<ParsedHeader> {
    let bad = |detail: String| DatasetError::BadHeader {
        path: path.to_owned(),
        detail,
    };
    let text =
        std::str::from_utf8(text).map_err(|error| bad(format!("header is not UTF-8: {error}")))?;
    let root: Value =
        serde_json::from_str(text).map_err(|error| bad(format!("header is not JSON: {error}")))?;
    let Value::Object(root) = root else {
        return Err(bad("header is not a JSON object".to_owned()));
    };
    let mut metadata = BTreeMap::new();
    let mut tensors = BTreeMap::new();
    for (name, value) in root {
        if name == "__metadata__" {
            let Value::Object(map) = value else {
                return Err(bad("__metadata__ is not an object".to_owned()));
            };
            for (key, value) in map {
                let Value::String(value) = value else {
                    return Err(bad(format!(
                        "__metadata__ value of {key:?} is not a string"
                    )));
                };
                metadata.insert(key, value);
            }
            continue;
        }
        tensors.insert(
            name.clone(),
            parse_entry(&value).map_err(|detail| bad(format!("tensor {name:?}: {detail}")))?,
        );
    }
    Ok(ParsedHeader { metadata, tensors })
}

fn parse_entry(value: &Value) -> std::result::Result<TensorEntry, String> {
    let dtype_name = value
        .get("dtype")
        .and_then(Value::as_str)
        .ok_or("missing dtype")?;
    let dtype = [Dtype::U8, Dtype::U32, Dtype::U64, Dtype::F32]
        .into_iter()
        .find(|dtype| dtype.name() == dtype_name)
        .ok_or_else(|| format!("dtype {dtype_name:?} is not one a dataset uses"))?;
    let numbers = |key: &str| -> std::result::Result<Vec<u64>, String> {
        value
            .get(key)
            .and_then(Value::as_array)
            .ok_or_else(|| format!("missing {key}"))?
            .iter()
            .map(|n| {
                n.as_u64()
                    .ok_or_else(|| format!("{key} holds {n}, not a non-negative integer"))
            })
            .collect()
    };
    let shape = numbers("shape")?;
    let offsets = numbers("data_offsets")?;
    let [begin, end] = offsets[..] else {
        return Err(format!(
            "data_offsets has {} numbers, expected 2",
            offsets.len()
        ));
    };
    if end < begin {
        return Err(format!(
            "data_offsets [{begin}, {end}] end before they begin"
        ));
    }
    Ok(TensorEntry {
        dtype,
        shape,
        begin,
        end,
    })
}
