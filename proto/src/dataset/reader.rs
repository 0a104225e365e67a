//! Dataset reader: validates the whole file on open (header, sizes, per-episode
//! consistency), keeps the small columns in memory and reads observations from disk one
//! episode at a time, so a dataset far larger than RAM can be iterated.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use super::error::{DatasetError, Result};
use super::layout::{
    self, COLUMNS, Column, MAX_HEADER_LEN, TensorEntry, column_shape, parse_header,
};
use super::metadata::DatasetMetadata;
use super::writer::episode_return;

/// One episode read back: `obs` holds `len * obs_len` bytes, step-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub index: usize,
    pub level_seed: u64,
    pub episode_return: f32,
    pub obs: Vec<u8>,
    pub actions: Vec<u8>,
    pub rewards: Vec<f32>,
}

impl Episode {
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}

/// An open, validated dataset. `R` is where the bytes come from: a buffered file for
/// [`DatasetReader::open`], any seekable reader (for instance bytes in memory, as the
/// fuzz targets use) for [`DatasetReader::from_reader`]; both run the same checks.
pub struct DatasetReader<R = BufReader<File>> {
    path: PathBuf,
    file: R,
    metadata: DatasetMetadata,
    /// Absolute file offset of the first obs byte.
    obs_start: u64,
    actions: Vec<u8>,
    rewards: Vec<f32>,
    episode_lengths: Vec<u32>,
    level_seeds: Vec<u64>,
    returns: Vec<f32>,
    /// Index of each episode's first step (plus the total at the end).
    episode_starts: Vec<u64>,
}

/// Largest gap tolerated between a stored return and the sum of its rewards (relative to
/// max(1, |return|)); both are f32, summed in f64.
const RETURN_TOLERANCE: f64 = 1e-5;

impl DatasetReader {
    /// Opens and validates `path`.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_owned();
        let io = |error| DatasetError::io(&path, error);
        let file = File::open(&path).map_err(io)?;
        let file_len = file.metadata().map_err(io)?.len();
        Self::from_reader(path, BufReader::with_capacity(1 << 20, file), file_len)
    }
}

/// Why a list of chosen levels cannot be selected (`one_per_listed_level`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ListedLevelError {
    #[error("holds no trajectory on level {0}")]
    Missing(u64),
    #[error("level {0} is listed twice")]
    Twice(u64),
}

impl<R: Read + Seek> DatasetReader<R> {
    /// Validates the `file_len` bytes of `file` as a dataset; `path` labels errors.
    pub fn from_reader(path: impl Into<PathBuf>, mut file: R, file_len: u64) -> Result<Self> {
        let path = path.into();
        let io = |error| DatasetError::io(&path, error);
        let truncated = |detail: String| DatasetError::Truncated {
            path: path.clone(),
            detail,
        };

        if file_len < 8 {
            return Err(truncated(format!(
                "{file_len} bytes, too short for the 8-byte header length"
            )));
        }
        let mut len_bytes = [0u8; 8];
        file.read_exact(&mut len_bytes).map_err(io)?;
        let header_len = u64::from_le_bytes(len_bytes);
        if header_len > MAX_HEADER_LEN {
            return Err(DatasetError::BadHeader {
                path: path.clone(),
                detail: format!(
                    "header length {header_len} exceeds the {MAX_HEADER_LEN}-byte limit (not a safetensors file?)"
                ),
            });
        }
        if 8 + header_len > file_len {
            return Err(truncated(format!(
                "header needs {header_len} bytes, the file has only {}",
                file_len - 8
            )));
        }
        let mut header_bytes = vec![0u8; header_len as usize];
        file.read_exact(&mut header_bytes).map_err(io)?;
        let header = parse_header(&path, &header_bytes)?;
        let metadata = DatasetMetadata::from_map(&path, &header.metadata)?;

        let data_start = 8 + header_len;
        let data_len = file_len - data_start;
        let entries = check_entries(&path, &header.tensors, &metadata, data_len)?;

        let mut read_column = |column: Column| -> Result<Vec<u8>> {
            let entry = &entries[COLUMNS
                .iter()
                .position(|c| *c == column)
                .expect("column is in COLUMNS")];
            file.seek(SeekFrom::Start(data_start + entry.begin))
                .map_err(io)?;
            let mut bytes = vec![0u8; (entry.end - entry.begin) as usize];
            file.read_exact(&mut bytes).map_err(io)?;
            Ok(bytes)
        };
        let actions = read_column(layout::ACTIONS)?;
        let rewards = le_values(&read_column(layout::REWARDS)?, f32::from_le_bytes);
        let episode_lengths = le_values(&read_column(layout::EPISODE_LENGTHS)?, u32::from_le_bytes);
        let level_seeds = le_values(&read_column(layout::LEVEL_SEEDS)?, u64::from_le_bytes);
        let returns = le_values(&read_column(layout::RETURNS)?, f32::from_le_bytes);
        let obs_start = data_start + entries[0].begin;

        let reader = DatasetReader {
            episode_starts: episode_starts(&episode_lengths),
            path,
            file,
            metadata,
            obs_start,
            actions,
            rewards,
            episode_lengths,
            level_seeds,
            returns,
        };
        reader.check_rows()?;
        Ok(reader)
    }

    /// Checks what the header cannot: lengths add up, actions are in range, returns match rewards.
    fn check_rows(&self) -> Result<()> {
        let inconsistent = |detail: String| DatasetError::Inconsistent {
            path: self.path.clone(),
            detail,
        };
        let total: u64 = self.episode_lengths.iter().map(|&l| u64::from(l)).sum();
        if total != self.actions.len() as u64 {
            return Err(inconsistent(format!(
                "episode_lengths sum to {total} but the dataset has {} steps",
                self.actions.len()
            )));
        }
        if let Some(index) = self.episode_lengths.iter().position(|&l| l == 0) {
            return Err(inconsistent(format!("episode {index} has length 0")));
        }
        if let Some((step, &action)) = self
            .actions
            .iter()
            .enumerate()
            .find(|&(_, &a)| u32::from(a) >= self.metadata.num_actions)
        {
            return Err(inconsistent(format!(
                "action {action} at step {step} is not below num_actions {}",
                self.metadata.num_actions
            )));
        }
        if let Some((step, reward)) = self
            .rewards
            .iter()
            .enumerate()
            .find(|(_, r)| !r.is_finite())
        {
            return Err(inconsistent(format!(
                "reward {reward} at step {step} is not finite"
            )));
        }
        for index in 0..self.num_episodes() {
            let (start, end) = self.step_range(index);
            let summed = episode_return(&self.rewards[start..end]);
            let stored = self.returns[index];
            let gap = (f64::from(summed) - f64::from(stored)).abs();
            if gap.is_nan() || gap > RETURN_TOLERANCE * f64::from(stored.abs()).max(1.0) {
                return Err(inconsistent(format!(
                    "episode {index}: stored return {stored} but its rewards sum to {summed}"
                )));
            }
        }
        Ok(())
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn metadata(&self) -> &DatasetMetadata {
        &self.metadata
    }

    pub fn num_steps(&self) -> usize {
        self.actions.len()
    }

    pub fn num_episodes(&self) -> usize {
        self.episode_lengths.len()
    }

    /// Every step's action, all episodes back to back.
    pub fn actions(&self) -> &[u8] {
        &self.actions
    }

    /// Every step's reward, all episodes back to back.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    pub fn episode_lengths(&self) -> &[u32] {
        &self.episode_lengths
    }

    pub fn level_seeds(&self) -> &[u64] {
        &self.level_seeds
    }

    pub fn returns(&self) -> &[f32] {
        &self.returns
    }

    /// Steps `start..end` of episode `index` (indices into `actions()` / `rewards()`).
    pub fn step_range(&self, index: usize) -> (usize, usize) {
        (
            self.episode_starts[index] as usize,
            self.episode_starts[index + 1] as usize,
        )
    }

    /// Reads episode `index`, observations included.
    pub fn read_episode(&mut self, index: usize) -> Result<Episode> {
        if index >= self.num_episodes() {
            return Err(DatasetError::EpisodeOutOfRange {
                path: self.path.clone(),
                index,
                num_episodes: self.num_episodes(),
            });
        }
        let (start, end) = self.step_range(index);
        let obs_len = self.metadata.obs_len() as u64;
        let mut obs = vec![0u8; (end - start) * obs_len as usize];
        self.file
            .seek(SeekFrom::Start(self.obs_start + start as u64 * obs_len))
            .and_then(|_| self.file.read_exact(&mut obs))
            .map_err(|error| DatasetError::io(&self.path, error))?;
        Ok(Episode {
            index,
            level_seed: self.level_seeds[index],
            episode_return: self.returns[index],
            obs,
            actions: self.actions[start..end].to_vec(),
            rewards: self.rewards[start..end].to_vec(),
        })
    }

    /// The paper's low-data selection (Appendix B: one trajectory per level, N levels): the
    /// first episode of each of the first `levels` distinct levels, in file order. `None`
    /// when the file holds fewer distinct levels. Taking the first N episodes instead would
    /// give fewer levels wherever a level has several trajectories (90% buffers hold ~2).
    pub fn one_per_level(&self, levels: usize) -> Option<Vec<usize>> {
        let mut seen = std::collections::HashSet::new();
        let picked: Vec<usize> = (0..self.num_episodes())
            .filter(|&index| seen.insert(self.level_seeds[index]))
            .take(levels)
            .collect();
        (picked.len() == levels).then_some(picked)
    }

    /// The low-data selection on chosen levels: the first episode of each level in `levels`
    /// (level seeds), in that order. Refuses a level the file does not hold and a level
    /// listed twice (which would submit the same trajectory twice).
    pub fn one_per_listed_level(
        &self,
        levels: &[u64],
    ) -> std::result::Result<Vec<usize>, ListedLevelError> {
        let mut seen = std::collections::HashSet::new();
        levels
            .iter()
            .map(|&seed| {
                if !seen.insert(seed) {
                    return Err(ListedLevelError::Twice(seed));
                }
                self.level_seeds
                    .iter()
                    .position(|&s| s == seed)
                    .ok_or(ListedLevelError::Missing(seed))
            })
            .collect()
    }

    /// Iterates over all episodes in order, reading observations lazily.
    pub fn episodes(&mut self) -> impl Iterator<Item = Result<Episode>> + '_ {
        (0..self.num_episodes()).map(move |index| self.read_episode(index))
    }

    /// All observations at once (`num_steps * obs_len` bytes), for consumers such as BC
    /// that sample rows uniformly from the whole dataset.
    pub fn read_all_obs(&mut self) -> Result<Vec<u8>> {
        let mut obs = vec![0u8; self.num_steps() * self.metadata.obs_len()];
        self.file
            .seek(SeekFrom::Start(self.obs_start))
            .and_then(|_| self.file.read_exact(&mut obs))
            .map_err(|error| DatasetError::io(&self.path, error))?;
        Ok(obs)
    }
}

/// Validates the tensor entries against the metadata and the data section's size and
/// returns them in [`COLUMNS`] order.
fn check_entries(
    path: &Path,
    tensors: &std::collections::BTreeMap<String, TensorEntry>,
    metadata: &DatasetMetadata,
    data_len: u64,
) -> Result<Vec<TensorEntry>> {
    let bad_tensor = |tensor: &str, detail: String| DatasetError::BadTensor {
        path: path.to_owned(),
        tensor: tensor.to_owned(),
        detail,
    };
    if let Some(name) = tensors
        .keys()
        .find(|name| !COLUMNS.iter().any(|c| c.name == name.as_str()))
    {
        return Err(bad_tensor(name, "is not a dataset column (expected obs, actions, rewards, episode_lengths, level_seeds, returns)".to_owned()));
    }
    let mut entries = Vec::with_capacity(COLUMNS.len());
    for column in COLUMNS {
        let entry = tensors
            .get(column.name)
            .ok_or_else(|| bad_tensor(column.name, "is missing".to_owned()))?;
        if entry.dtype != column.dtype {
            return Err(bad_tensor(
                column.name,
                format!(
                    "dtype is {}, expected {}",
                    entry.dtype.name(),
                    column.dtype.name()
                ),
            ));
        }
        let elements = entry
            .shape
            .iter()
            .try_fold(1u64, |acc, &d| acc.checked_mul(d));
        let expected_bytes = elements.and_then(|n| n.checked_mul(column.dtype.size()));
        if expected_bytes != Some(entry.end - entry.begin) {
            return Err(bad_tensor(
                column.name,
                format!(
                    "shape {:?} does not match its {} data bytes",
                    entry.shape,
                    entry.end - entry.begin
                ),
            ));
        }
        entries.push(entry.clone());
    }
    let num_steps = entries[0].shape.first().copied().unwrap_or(0);
    let num_episodes = tensors[layout::EPISODE_LENGTHS.name]
        .shape
        .first()
        .copied()
        .unwrap_or(0);
    for (column, entry) in COLUMNS.iter().zip(&entries) {
        let expected = column_shape(*column, &metadata.obs_shape, num_steps, num_episodes);
        if entry.shape != expected {
            let rows = if column.per_step {
                format!("{num_steps} steps")
            } else {
                format!("{num_episodes} episodes")
            };
            return Err(bad_tensor(
                column.name,
                format!(
                    "shape {:?} does not match {rows} and obs_shape {:?}: expected {expected:?}",
                    entry.shape, metadata.obs_shape
                ),
            ));
        }
    }
    // The tensors must tile the data section exactly, in some order, with no gaps or overlaps.
    let mut spans: Vec<(u64, u64, &str)> = COLUMNS
        .iter()
        .zip(&entries)
        .map(|(c, e)| (e.begin, e.end, c.name))
        .collect();
    spans.sort();
    let mut cursor = 0u64;
    for (begin, end, name) in spans {
        if begin != cursor {
            return Err(bad_tensor(
                name,
                format!(
                    "data starts at byte {begin}, expected {cursor} (tensors must be contiguous)"
                ),
            ));
        }
        cursor = end;
    }
    if cursor > data_len {
        return Err(DatasetError::Truncated {
            path: path.to_owned(),
            detail: format!("header declares {cursor} data bytes, the file holds {data_len}"),
        });
    }
    if cursor < data_len {
        return Err(DatasetError::Inconsistent {
            path: path.to_owned(),
            detail: format!("{} bytes after the last tensor", data_len - cursor),
        });
    }
    Ok(entries)
}

fn episode_starts(lengths: &[u32]) -> Vec<u64> {
    let mut starts = Vec::with_capacity(lengths.len() + 1);
    let mut total = 0u64;
    starts.push(0);
    for &length in lengths {
        total += u64::from(length);
        starts.push(total);
    }
    starts
}

fn le_values<T, const N: usize>(bytes: &[u8], from_bytes: fn([u8; N]) -> T) -> Vec<T> {
    bytes
        .chunks_exact(N)
        .map(|chunk| from_bytes(chunk.try_into().expect("chunks_exact yields N bytes")))
        .collect()
}
