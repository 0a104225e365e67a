//! The paper's ranking-buffer `.npy` files (docs/METHOD.md section 4): float64 rows of 307
//! columns, one row per (s,a) pair, rows of an episode in no particular order. Import groups
//! rows into episodes and sorts each by its step-order column; export writes our datasets
//! back in that layout for people running the paper's code.

use std::collections::{BTreeMap, HashSet};
use std::path::Path;

use super::error::{DatasetError, Result};
use super::npy::{F64Matrix, read_f64_matrix, write_f64_matrix};
use super::reader::DatasetReader;

/// Columns per row and their positions (`ranking_buffer.py` `setDataFormatIdx`).
pub const PAPER_COLUMNS: usize = 307;
const OBS_LEN: usize = 147;
const OBS: usize = 0;
const ACTION: usize = 147;
const REWARD: usize = 148;
const NEXT_OBS: usize = 149;
const DONE: usize = 296;
const EPISODE: usize = 297;
const RETURN: usize = 298;
const DISCOUNTED_RETURN: usize = 299;
const STEP_ORDER: usize = 300;
const LOCAL: usize = 301;
const TOTAL_SCORE: usize = 303;
const LEVEL: usize = 304;
/// The paper's MiniGrid has 7 actions (in its own order: 3 toggle, 4 pickup, 5 drop).
pub const PAPER_NUM_ACTIONS: u8 = 7;
/// The discount the paper's code hard-codes for its return-to-go column.
const PAPER_GAMMA: f64 = 0.99;
/// RAPID's default weight of the local (uniqueness) score, used for the exported total score.
const RAPID_W1: f64 = 0.1;
/// Gap tolerated between the stored return column and the sum of an episode's rewards.
const RETURN_TOLERANCE: f64 = 1e-6;

/// A complete episode recovered from a buffer, in time order.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperEpisode {
    /// The collector's global episode counter (column 297).
    pub episode_idx: u64,
    pub level_seed: u64,
    /// `len * 147` bytes.
    pub obs: Vec<u8>,
    /// In the paper's action order.
    pub actions: Vec<u8>,
    pub rewards: Vec<f32>,
    /// Column 298, checked against the rewards.
    pub stored_return: f64,
}

/// An episode the buffer kept only part of (row-level truncation, docs/METHOD.md 1.2); it
/// cannot be replayed, so import leaves it out and reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PartialEpisode {
    pub episode_idx: u64,
    pub rows: usize,
    pub reason: String,
}

/// What an import recovered.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperBuffer {
    pub rows: usize,
    /// Sorted by `episode_idx`.
    pub episodes: Vec<PaperEpisode>,
    pub partial: Vec<PartialEpisode>,
}

/// Reads a paper ranking buffer.
pub fn read_paper_buffer(path: &Path) -> Result<PaperBuffer> {
    let matrix = read_f64_matrix(path)?;
    paper_buffer_from_matrix(path, &matrix)
}

/// Groups and checks the rows of a buffer already parsed from `.npy` (`path` labels errors).
pub fn paper_buffer_from_matrix(path: &Path, matrix: &F64Matrix) -> Result<PaperBuffer> {
    let bad = |detail: String| DatasetError::BadPaperBuffer {
        path: path.to_owned(),
        detail,
    };
    if matrix.cols != PAPER_COLUMNS {
        return Err(bad(format!(
            "rows have {} columns, expected {PAPER_COLUMNS}",
            matrix.cols
        )));
    }
    let mut by_episode: BTreeMap<u64, Vec<usize>> = BTreeMap::new();
    for row_index in 0..matrix.rows {
        let row = matrix.row(row_index);
        let episode = integral(row[EPISODE], u64::MAX).ok_or_else(|| {
            bad(format!(
                "row {row_index}: episode index {} is not a non-negative integer",
                row[EPISODE]
            ))
        })?;
        by_episode.entry(episode).or_default().push(row_index);
    }
    let mut episodes = Vec::new();
    let mut partial = Vec::new();
    for (episode_idx, mut rows) in by_episode {
        let step_of = |row: usize| integral(matrix.row(row)[STEP_ORDER], u64::MAX);
        if let Some(&row) = rows.iter().find(|&&row| step_of(row).is_none()) {
            return Err(bad(format!(
                "row {row}: step order {} is not a non-negative integer",
                matrix.row(row)[STEP_ORDER]
            )));
        }
        rows.sort_by_key(|&row| step_of(row));
        let steps: Vec<u64> = rows
            .iter()
            .map(|&row| step_of(row).expect("checked above"))
            .collect();
        if let Some(pair) = steps.windows(2).find(|pair| pair[0] == pair[1]) {
            return Err(bad(format!(
                "episode {episode_idx}: step {} appears twice",
                pair[0]
            )));
        }
        let contiguous = steps.iter().enumerate().all(|(i, &s)| s == i as u64);
        let ends_done = matrix.row(*rows.last().expect("a group has a row"))[DONE] == 1.0;
        if !contiguous || !ends_done {
            let reason = if !contiguous {
                format!(
                    "has {} of its steps (orders {}..={})",
                    rows.len(),
                    steps[0],
                    steps[steps.len() - 1]
                )
            } else {
                format!(
                    "its last kept step {} is not marked done",
                    steps[steps.len() - 1]
                )
            };
            partial.push(PartialEpisode {
                episode_idx,
                rows: rows.len(),
                reason,
            });
            continue;
        }
        episodes.push(episode_from_rows(matrix, episode_idx, &rows).map_err(bad)?);
    }
    Ok(PaperBuffer {
        rows: matrix.rows,
        episodes,
        partial,
    })
}

fn episode_from_rows(
    matrix: &F64Matrix,
    episode_idx: u64,
    rows: &[usize],
) -> std::result::Result<PaperEpisode, String> {
    let first = matrix.row(rows[0]);
    let level_seed = integral(first[LEVEL], u64::MAX).ok_or_else(|| {
        format!(
            "row {}: level {} is not a non-negative integer",
            rows[0], first[LEVEL]
        )
    })?;
    let stored_return = first[RETURN];
    let mut obs = Vec::with_capacity(rows.len() * OBS_LEN);
    let mut actions = Vec::with_capacity(rows.len());
    let mut rewards = Vec::with_capacity(rows.len());
    for &row_index in rows {
        let row = matrix.row(row_index);
        if row[LEVEL] != first[LEVEL] || row[RETURN] != stored_return {
            return Err(format!(
                "episode {episode_idx}: row {row_index} disagrees with the episode's level or return"
            ));
        }
        for (offset, &code) in row[OBS..OBS + OBS_LEN].iter().enumerate() {
            let code = integral(code, 255).ok_or_else(|| {
                format!("row {row_index}: observation value {code} at offset {offset} is not an integer in 0..=255")
            })?;
            obs.push(code as u8);
        }
        let action = integral(row[ACTION], u64::from(PAPER_NUM_ACTIONS) - 1).ok_or_else(|| {
            format!(
                "row {row_index}: action {} is not an integer in 0..{PAPER_NUM_ACTIONS}",
                row[ACTION]
            )
        })?;
        actions.push(action as u8);
        if !row[REWARD].is_finite() {
            return Err(format!(
                "row {row_index}: reward {} is not finite",
                row[REWARD]
            ));
        }
        rewards.push(row[REWARD] as f32);
    }
    let summed: f64 = rows.iter().map(|&row| matrix.row(row)[REWARD]).sum();
    if (summed - stored_return).abs() > RETURN_TOLERANCE {
        return Err(format!(
            "episode {episode_idx}: return column says {stored_return} but its rewards sum to {summed}"
        ));
    }
    Ok(PaperEpisode {
        episode_idx,
        level_seed,
        obs,
        actions,
        rewards,
        stored_return,
    })
}

/// `value` as an integer if it is one, within 0..=max.
fn integral(value: f64, max: u64) -> Option<u64> {
    (value.is_finite() && value >= 0.0 && value.fract() == 0.0 && value <= max as f64)
        .then_some(value as u64)
}

/// Writes every episode of `reader` as paper buffer rows, in time order. `action_map` turns
/// the dataset's action indices into the paper's (identity when it already uses the paper
/// order). Columns the paper's code recomputes or that have no offline meaning are written
/// as: next_obs of the final step all zeros (the dataset does not store the final
/// observation), global score 0, total score `return + 0.1 * local`, regret and longevity 0.
pub fn export_paper_buffer(
    reader: &mut DatasetReader,
    action_map: &[u8; 7],
    path: &Path,
) -> Result<usize> {
    let source = reader.path().to_owned();
    let metadata = reader.metadata().clone();
    if metadata.obs_shape != [7, 7, 3] || metadata.num_actions != 7 {
        return Err(DatasetError::BadMetadata {
            path: source,
            detail: format!(
                "the paper layout holds 7x7x3 MiniGrid observations and 7 actions, this dataset has obs_shape {:?} and {} actions",
                metadata.obs_shape, metadata.num_actions
            ),
        });
    }
    let mut values = Vec::with_capacity(reader.num_steps() * PAPER_COLUMNS);
    for index in 0..reader.num_episodes() {
        let episode = reader.read_episode(index)?;
        let len = episode.len();
        let unique: HashSet<&[u8]> = episode.obs.chunks_exact(OBS_LEN).collect();
        let local = unique.len() as f64 / len as f64;
        let episode_return = f64::from(episode.episode_return);
        let mut return_to_go = vec![0.0f64; len + 1];
        for t in (0..len).rev() {
            return_to_go[t] = f64::from(episode.rewards[t]) + PAPER_GAMMA * return_to_go[t + 1];
        }
        for t in 0..len {
            let mut row = [0.0f64; PAPER_COLUMNS];
            for (slot, &code) in row[OBS..OBS + OBS_LEN]
                .iter_mut()
                .zip(&episode.obs[t * OBS_LEN..(t + 1) * OBS_LEN])
            {
                *slot = f64::from(code);
            }
            row[ACTION] = f64::from(action_map[episode.actions[t] as usize]);
            row[REWARD] = f64::from(episode.rewards[t]);
            if t + 1 < len {
                for (slot, &code) in row[NEXT_OBS..NEXT_OBS + OBS_LEN]
                    .iter_mut()
                    .zip(&episode.obs[(t + 1) * OBS_LEN..(t + 2) * OBS_LEN])
                {
                    *slot = f64::from(code);
                }
            }
            row[DONE] = if t + 1 == len { 1.0 } else { 0.0 };
            row[EPISODE] = index as f64;
            row[RETURN] = episode_return;
            row[DISCOUNTED_RETURN] = return_to_go[t];
            row[STEP_ORDER] = t as f64;
            row[LOCAL] = local;
            row[TOTAL_SCORE] = episode_return + RAPID_W1 * local;
            row[LEVEL] = episode.level_seed as f64;
            values.extend_from_slice(&row);
        }
    }
    let rows = values.len() / PAPER_COLUMNS;
    write_f64_matrix(
        path,
        &F64Matrix {
            rows,
            cols: PAPER_COLUMNS,
            values,
        },
    )?;
    Ok(rows)
}
