//! Streaming dataset writer: observations go straight to disk as episodes arrive; only the
//! small columns (5 bytes per step plus 16 per episode) wait in memory. The header slot is
//! reserved up front and filled in by `finish`, once the step count is known.
//!
//! The file is written under a temporary name beside the target and renamed into place by
//! `finish`, so a crash or an error never leaves a half-written dataset under the real name.

use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::error::{DatasetError, Result};
use super::layout::{header_json, reserved_header_len};
use super::metadata::DatasetMetadata;

/// One episode handed to the writer. `obs[t]` is the observation the action `actions[t]`
/// was taken in; `rewards[t]` is the reward that action earned.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeRef<'a> {
    pub level_seed: u64,
    /// `actions.len() * obs_len` bytes, step-major.
    pub obs: &'a [u8],
    pub actions: &'a [u8],
    pub rewards: &'a [f32],
}

/// An episode read back from a dataset, written again as it was.
impl<'a> From<&'a super::reader::Episode> for EpisodeRef<'a> {
    fn from(episode: &'a super::reader::Episode) -> Self {
        EpisodeRef {
            level_seed: episode.level_seed,
            obs: &episode.obs,
            actions: &episode.actions,
            rewards: &episode.rewards,
        }
    }
}

/// An episode imported from one of the paper's ranking buffers.
impl<'a> From<&'a super::paper_buffer::PaperEpisode> for EpisodeRef<'a> {
    fn from(episode: &'a super::paper_buffer::PaperEpisode) -> Self {
        EpisodeRef {
            level_seed: episode.level_seed,
            obs: &episode.obs,
            actions: &episode.actions,
            rewards: &episode.rewards,
        }
    }
}

/// An episode as it arrives over the wire (an actor's, a client's submission).
impl<'a> From<&'a crate::v1::Episode> for EpisodeRef<'a> {
    fn from(episode: &'a crate::v1::Episode) -> Self {
        EpisodeRef {
            level_seed: episode.level_seed,
            obs: &episode.observations,
            actions: &episode.actions,
            rewards: &episode.rewards,
        }
    }
}

/// Sizes of a finished dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WrittenDataset {
    pub num_steps: u64,
    pub num_episodes: u64,
    pub file_bytes: u64,
}

/// Writes one dataset file; call [`DatasetWriter::finish`] to make it appear.
pub struct DatasetWriter {
    path: PathBuf,
    temp_path: PathBuf,
    file: Option<BufWriter<File>>,
    metadata: DatasetMetadata,
    header_slot: u64,
    /// `finish` moved the file into place; nothing to clean up.
    renamed: bool,
    actions: Vec<u8>,
    rewards: Vec<f32>,
    episode_lengths: Vec<u32>,
    level_seeds: Vec<u64>,
    returns: Vec<f32>,
}

impl DatasetWriter {
    /// Starts writing `path` (replaced atomically on `finish`).
    pub fn create(path: impl AsRef<Path>, metadata: DatasetMetadata) -> Result<Self> {
        let path = path.as_ref().to_owned();
        if metadata.obs_shape.is_empty() || metadata.obs_shape.contains(&0) {
            return Err(DatasetError::BadMetadata {
                path,
                detail: format!(
                    "obs_shape {:?} must be non-empty with no zero dimension",
                    metadata.obs_shape
                ),
            });
        }
        let file_name = path
            .file_name()
            .map(|name| name.to_string_lossy().into_owned())
            .unwrap_or_default();
        let temp_path = path.with_file_name(format!(".{file_name}.{}.partial", std::process::id()));
        let header_slot = reserved_header_len(&metadata.to_map(), &metadata.obs_shape);
        // Errors name the requested path: the temporary name is an implementation detail.
        let file = File::create(&temp_path).map_err(|error| DatasetError::io(&path, error))?;
        let mut file = BufWriter::with_capacity(1 << 20, file);
        // Placeholder header; obs data follows right behind it.
        file.write_all(&vec![b' '; 8 + header_slot as usize])
            .map_err(|error| DatasetError::io(&path, error))?;
        Ok(DatasetWriter {
            path,
            temp_path,
            file: Some(file),
            metadata,
            header_slot,
            renamed: false,
            actions: Vec::new(),
            rewards: Vec::new(),
            episode_lengths: Vec::new(),
            level_seeds: Vec::new(),
            returns: Vec::new(),
        })
    }

    pub fn metadata(&self) -> &DatasetMetadata {
        &self.metadata
    }

    pub fn num_episodes(&self) -> usize {
        self.episode_lengths.len()
    }

    pub fn num_steps(&self) -> usize {
        self.actions.len()
    }

    /// Appends one episode. A malformed episode is rejected before anything is written.
    pub fn write_episode(&mut self, episode: EpisodeRef<'_>) -> Result<()> {
        let index = self.episode_lengths.len();
        let bad = |detail: String| DatasetError::BadEpisode {
            path: self.path.clone(),
            index,
            detail,
        };
        let length = episode.actions.len();
        if length == 0 {
            return Err(bad("an episode needs at least one step".to_owned()));
        }
        let length_u32 = u32::try_from(length)
            .map_err(|_| bad(format!("{length} steps do not fit a u32 length")))?;
        if episode.rewards.len() != length {
            return Err(bad(format!(
                "{} rewards for {length} actions",
                episode.rewards.len()
            )));
        }
        let obs_len = self.metadata.obs_len();
        if episode.obs.len() != length * obs_len {
            return Err(bad(format!(
                "{} observation bytes for {length} steps of {obs_len} bytes each",
                episode.obs.len()
            )));
        }
        if let Some((step, &action)) = episode
            .actions
            .iter()
            .enumerate()
            .find(|&(_, &a)| u32::from(a) >= self.metadata.num_actions)
        {
            return Err(bad(format!(
                "action {action} at step {step} is not below num_actions {}",
                self.metadata.num_actions
            )));
        }
        if let Some((step, reward)) = episode
            .rewards
            .iter()
            .enumerate()
            .find(|(_, r)| !r.is_finite())
        {
            return Err(bad(format!("reward {reward} at step {step} is not finite")));
        }
        let file = self
            .file
            .as_mut()
            .expect("file is only taken by finish, which consumes self");
        file.write_all(episode.obs)
            .map_err(|error| DatasetError::io(&self.path, error))?;
        self.actions.extend_from_slice(episode.actions);
        self.rewards.extend_from_slice(episode.rewards);
        self.episode_lengths.push(length_u32);
        self.level_seeds.push(episode.level_seed);
        self.returns.push(episode_return(episode.rewards));
        Ok(())
    }

    /// Writes the small columns and the header, flushes to disk and renames into place.
    pub fn finish(mut self) -> Result<WrittenDataset> {
        let target = self.path.clone();
        let io = |error| DatasetError::io(&target, error);
        let mut file = self.file.take().expect("finish runs once");
        file.write_all(&self.actions).map_err(io)?;
        write_le(&mut file, &self.rewards, |v| v.to_le_bytes()).map_err(io)?;
        write_le(&mut file, &self.episode_lengths, |v| v.to_le_bytes()).map_err(io)?;
        write_le(&mut file, &self.level_seeds, |v| v.to_le_bytes()).map_err(io)?;
        write_le(&mut file, &self.returns, |v| v.to_le_bytes()).map_err(io)?;

        let num_steps = self.actions.len() as u64;
        let num_episodes = self.episode_lengths.len() as u64;
        let header = header_json(
            &self.metadata.to_map(),
            &self.metadata.obs_shape,
            num_steps,
            num_episodes,
        );
        assert!(
            header.len() as u64 <= self.header_slot,
            "reserved header slot is computed from the widest numbers"
        );
        let mut prefix = Vec::with_capacity(8 + self.header_slot as usize);
        prefix.extend_from_slice(&self.header_slot.to_le_bytes());
        prefix.extend_from_slice(header.as_bytes());
        prefix.resize(8 + self.header_slot as usize, b' ');
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        file.write_all(&prefix).map_err(io)?;
        let file = file.into_inner().map_err(|error| io(error.into_error()))?;
        file.sync_all().map_err(io)?;
        let file_bytes = file.metadata().map_err(io)?.len();
        drop(file);
        std::fs::rename(&self.temp_path, &self.path)
            .map_err(|error| DatasetError::io(&self.path, error))?;
        self.renamed = true;
        Ok(WrittenDataset {
            num_steps,
            num_episodes,
            file_bytes,
        })
    }
}

impl Drop for DatasetWriter {
    /// An unfinished (or failed) writer removes its temporary file.
    fn drop(&mut self) {
        drop(self.file.take());
        if !self.renamed {
            let _ = std::fs::remove_file(&self.temp_path);
        }
    }
}

/// Undiscounted return, summed in f64 so long Procgen episodes do not drift.
pub fn episode_return(rewards: &[f32]) -> f32 {
    rewards.iter().map(|&r| f64::from(r)).sum::<f64>() as f32
}

fn write_le<T: Copy, const N: usize>(
    out: &mut impl Write,
    values: &[T],
    to_bytes: impl Fn(T) -> [u8; N],
) -> std::io::Result<()> {
    // Chunked so a 10M-step column needs no second full-size copy.
    let mut buffer = Vec::with_capacity(64 * 1024);
    for chunk in values.chunks(64 * 1024 / N) {
        buffer.clear();
        for &value in chunk {
            buffer.extend_from_slice(&to_bytes(value));
        }
        out.write_all(&buffer)?;
    }
    Ok(())
}
