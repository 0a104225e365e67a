//! `demos verify`: regenerate each episode's level from its seed with the recorded RNG
//! backend, replay its actions, and compare every observation, every reward, and that the
//! episode ends exactly at its last step. Exit 0 only if every episode replays.
//!
//! Procgen (`procgen:<game>`, level RNG `procgen`): each episode gets a fresh one-slot libenv
//! env whose only level is the episode's seed (`start_level = seed, num_levels = 1`). libenv
//! re-seeds a game's generator with the level seed on every reset, so the layout and the
//! dynamics are a function of the seed and the actions; the distribution mode and libenv's
//! `rand_seed` come from the file's `source_detail` (JSON, as `demos generate` writes it;
//! easy and 0 when absent).

use std::path::PathBuf;

use clap::Args;
use headstart_envs::VecEnv;
use headstart_envs::bot::replay_episode;
use headstart_envs::minigrid::MiniGridEnv;
use headstart_envs::procgen::{
    DistributionMode, Game, OBS_BYTES, OBS_SHAPE, ProcgenOptions, ProcgenVecEnv,
};
use headstart_proto::dataset::{DatasetMetadata, Episode};
use serde::Serialize;

use super::levels::replay_settings;
use super::{dataset_error, open_dataset};
use crate::cmd::bad_input;

#[derive(Args)]
pub struct VerifyArgs {
    /// Dataset to check.
    pub file: PathBuf,
    /// Print `{"ok":bool,"episodes":[...]}` instead of a summary.
    #[arg(long)]
    pub json: bool,
}

/// One episode's verdict (the `--json` row).
#[derive(Serialize)]
struct EpisodeVerdict {
    index: usize,
    level_seed: u64,
    length: usize,
    #[serde(rename = "return")]
    episode_return: f32,
    replayed_ok: bool,
    first_mismatch_step: Option<usize>,
    /// What differed at `first_mismatch_step`.
    mismatch: Option<String>,
}

#[derive(Serialize)]
struct Report {
    ok: bool,
    episodes: Vec<EpisodeVerdict>,
}

pub fn run(args: &VerifyArgs) -> anyhow::Result<()> {
    let mut reader = open_dataset(&args.file)?;
    let file = args.file.display().to_string();
    let mut replayer = Replayer::new(&file, reader.metadata())?;
    let mut verdicts = Vec::with_capacity(reader.num_episodes());
    let bar = crate::cmd::progress::start("verify", reader.num_episodes() as u64, "episodes");
    let mut not_replayed = 0;
    for index in 0..reader.num_episodes() {
        let episode = reader.read_episode(index).map_err(dataset_error)?;
        let mismatch = replayer.replay(&episode)?;
        let mismatch_seen = mismatch.is_some();
        verdicts.push(EpisodeVerdict {
            index,
            level_seed: episode.level_seed,
            length: episode.len(),
            episode_return: episode.episode_return,
            replayed_ok: mismatch.is_none(),
            first_mismatch_step: mismatch.as_ref().map(|(step, _)| *step),
            mismatch: mismatch.map(|(_, what)| what),
        });
        not_replayed += usize::from(mismatch_seen);
        crate::cmd::progress::set(index as u64 + 1, format!("{not_replayed} do not replay"));
    }
    drop(bar);
    let failed: Vec<&EpisodeVerdict> = verdicts.iter().filter(|v| !v.replayed_ok).collect();
    let failed_count = failed.len();
    if args.json {
        let report = Report {
            ok: failed.is_empty(),
            episodes: verdicts,
        };
        println!("{}", serde_json::to_string(&report)?);
    } else {
        for verdict in &failed {
            println!(
                "episode {} (level {}): mismatch at step {}: {}",
                verdict.index,
                verdict.level_seed,
                verdict.first_mismatch_step.unwrap_or_default(),
                verdict.mismatch.as_deref().unwrap_or_default()
            );
        }
        println!(
            "{file}: {} of {} episodes replay exactly",
            verdicts.len() - failed_count,
            verdicts.len()
        );
    }
    if failed_count > 0 {
        anyhow::bail!(
            "{file}: {failed_count} of {} episodes do not replay",
            reader.num_episodes()
        );
    }
    Ok(())
}

/// How a file's episodes are replayed.
enum Replayer {
    MiniGrid(Box<MiniGridEnv>),
    Procgen(ProcgenOptions),
}

impl Replayer {
    /// The replayer of a file's env; anything this build cannot replay is bad input.
    fn new(file: &str, metadata: &DatasetMetadata) -> anyhow::Result<Replayer> {
        if !metadata.env_id.starts_with("procgen:") {
            let (task, rng, order) = replay_settings(file, metadata)?;
            return Ok(Replayer::MiniGrid(Box::new(MiniGridEnv::new(
                task, rng, order,
            ))));
        }
        let game = Game::from_task_id(&metadata.env_id).map_err(|e| {
            bad_input(format!(
                "{file}: cannot replay env_id {:?}: {e}",
                metadata.env_id
            ))
        })?;
        if metadata.rng_backend != "procgen" || metadata.action_order != "procgen" {
            return Err(bad_input(format!(
                "{file}: a Procgen dataset needs rng_backend and action_order \"procgen\", not {:?} and {:?}",
                metadata.rng_backend, metadata.action_order
            )));
        }
        if metadata.obs_shape != OBS_SHAPE {
            return Err(bad_input(format!(
                "{file}: obs_shape {:?} is not Procgen's {OBS_SHAPE:?}",
                metadata.obs_shape
            )));
        }
        // What `demos generate` records; other Procgen files ran the benchmark's defaults.
        let detail: serde_json::Value =
            serde_json::from_str(&metadata.source_detail).unwrap_or_default();
        let mode = match detail.get("distribution_mode").and_then(|m| m.as_str()) {
            None => DistributionMode::Easy,
            Some(name) => name
                .parse()
                .map_err(|e| bad_input(format!("{file}: source_detail distribution_mode: {e}")))?,
        };
        let rand_seed = match detail.get("libenv_rand_seed") {
            None => 0,
            Some(seed) => seed
                .as_u64()
                .and_then(|s| u32::try_from(s).ok())
                .filter(|&s| s <= i32::MAX as u32)
                .ok_or_else(|| {
                    bad_input(format!(
                        "{file}: source_detail libenv_rand_seed {seed} is not in 0..=2147483647"
                    ))
                })?,
        };
        let mut options = ProcgenOptions::new(game, 1);
        options.distribution_mode = mode;
        options.rand_seed = rand_seed;
        options.num_levels = 1;
        options
            .validate()
            .map_err(|e| bad_input(format!("{file}: {e}")))?;
        Ok(Replayer::Procgen(options))
    }

    /// Replays one episode; `Some((step, what))` at the first difference.
    fn replay(&mut self, episode: &Episode) -> anyhow::Result<Option<(usize, String)>> {
        match self {
            Replayer::MiniGrid(env) => {
                let mismatch = replay_episode(
                    env,
                    episode.level_seed,
                    &episode.obs,
                    &episode.actions,
                    &episode.rewards,
                )?;
                Ok(mismatch.map(|m| (m.step, m.what)))
            }
            Replayer::Procgen(options) => replay_procgen(options, episode),
        }
    }
}

/// One Procgen episode in a fresh env whose only level is the episode's.
fn replay_procgen(
    options: &ProcgenOptions,
    episode: &Episode,
) -> anyhow::Result<Option<(usize, String)>> {
    let Some(level) = u32::try_from(episode.level_seed)
        .ok()
        .filter(|&l| l <= i32::MAX as u32)
    else {
        return Ok(Some((
            0,
            format!(
                "level seed {} is past libenv's 2^31 - 1",
                episode.level_seed
            ),
        )));
    };
    let mut env = ProcgenVecEnv::new(ProcgenOptions {
        start_level: level,
        ..options.clone()
    })?;
    let last = episode.len().saturating_sub(1);
    for step in 0..episode.len() {
        let recorded = &episode.obs[step * OBS_BYTES..(step + 1) * OBS_BYTES];
        let replayed = env.observations();
        if replayed != recorded {
            let differing = replayed
                .iter()
                .zip(recorded)
                .filter(|(a, b)| a != b)
                .count();
            return Ok(Some((
                step,
                format!("observation differs in {differing} of {OBS_BYTES} bytes"),
            )));
        }
        env.step(&episode.actions[step..step + 1])?;
        let reward = env.rewards()[0];
        if reward.to_bits() != episode.rewards[step].to_bits() {
            return Ok(Some((
                step,
                format!("reward {} replays as {reward}", episode.rewards[step]),
            )));
        }
        let ended = env.terminated()[0] || env.truncated()[0];
        if ended != (step == last) {
            let what = if ended {
                format!("the episode ends here, {} steps early", last - step)
            } else {
                "the episode does not end at its last step".to_owned()
            };
            return Ok(Some((step, what)));
        }
    }
    Ok(None)
}
