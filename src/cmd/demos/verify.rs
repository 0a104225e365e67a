//! `demos verify`: regenerate each episode's level from its seed with the recorded RNG
//! backend, replay its actions, and compare every observation, every reward, and that the
//! episode ends exactly at its last step. Exit 0 only if every episode replays.

use std::path::PathBuf;

use clap::Args;
use headstart_envs::bot::replay_episode;
use headstart_envs::minigrid::MiniGridEnv;
use headstart_proto::dataset::Episode;
use serde::Serialize;

use super::levels::replay_settings;
use super::{dataset_error, open_dataset};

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
    let (task, rng, order) = replay_settings(&file, reader.metadata())?;
    let mut env = MiniGridEnv::new(task, rng, order);
    let mut verdicts = Vec::with_capacity(reader.num_episodes());
    let bar = crate::cmd::progress::start("verify", reader.num_episodes() as u64, "episodes");
    let mut not_replayed = 0;
    for index in 0..reader.num_episodes() {
        let episode = reader.read_episode(index).map_err(dataset_error)?;
        let mismatch = replay(&mut env, &episode)?;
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

/// Replays one episode; `Some((step, what))` at the first difference.
fn replay(env: &mut MiniGridEnv, episode: &Episode) -> anyhow::Result<Option<(usize, String)>> {
    let mismatch = replay_episode(
        env,
        episode.level_seed,
        &episode.obs,
        &episode.actions,
        &episode.rewards,
    )?;
    Ok(mismatch.map(|m| (m.step, m.what)))
}
