//! Replaying a recorded episode against the env: the check behind `demos verify`.

use crate::EnvError;
use crate::minigrid::{IMAGE_BYTES, MiniGridEnv};

/// Where and how a replay first differed from the recording.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayMismatch {
    pub step: usize,
    pub what: String,
}

/// Resets `env` to `level_seed`, replays `actions` (in the env's action order) and compares
/// the observation before every action with `obs[t]`, the reward after it with
/// `rewards[t]` (bit-exact as f32), and that the episode ends at its last step and not
/// before. `None` when everything matches.
pub fn replay_episode(
    env: &mut MiniGridEnv,
    level_seed: u64,
    obs: &[u8],
    actions: &[u8],
    rewards: &[f32],
) -> Result<Option<ReplayMismatch>, EnvError> {
    replay(env, level_seed, obs, actions, rewards, true)
}

/// [`replay_episode`] of a recording that may stop before its episode ends (one cut short by
/// its recorder, marked truncated): it must match as far as it goes and not outlive the
/// replayed episode.
pub fn replay_recording(
    env: &mut MiniGridEnv,
    level_seed: u64,
    obs: &[u8],
    actions: &[u8],
    rewards: &[f32],
) -> Result<Option<ReplayMismatch>, EnvError> {
    replay(env, level_seed, obs, actions, rewards, false)
}

fn replay(
    env: &mut MiniGridEnv,
    level_seed: u64,
    obs: &[u8],
    actions: &[u8],
    rewards: &[f32],
    must_end: bool,
) -> Result<Option<ReplayMismatch>, EnvError> {
    let mismatch = |step: usize, what: String| Ok(Some(ReplayMismatch { step, what }));
    if actions.is_empty()
        || rewards.len() != actions.len()
        || obs.len() != actions.len() * IMAGE_BYTES
    {
        return mismatch(
            0,
            format!(
                "{} actions, {} rewards and {} observation bytes do not describe one episode",
                actions.len(),
                rewards.len(),
                obs.len()
            ),
        );
    }
    env.reset(level_seed)?;
    let mut image = [0u8; IMAGE_BYTES];
    let last = actions.len() - 1;
    for (step, (&action, &recorded_reward)) in actions.iter().zip(rewards).enumerate() {
        env.write_image(&mut image);
        let recorded = &obs[step * IMAGE_BYTES..(step + 1) * IMAGE_BYTES];
        if let Some(offset) = image.iter().zip(recorded).position(|(a, b)| a != b) {
            return mismatch(
                step,
                format!(
                    "observation byte {offset} (view cell x={}, y={}): replay {} vs recorded {}",
                    offset / 21,
                    offset / 3 % 7,
                    image[offset],
                    recorded[offset]
                ),
            );
        }
        let outcome = env.step(action)?;
        let reward = outcome.reward as f32;
        if reward.to_bits() != recorded_reward.to_bits() {
            return mismatch(
                step,
                format!("reward: replay {reward} vs recorded {recorded_reward}"),
            );
        }
        let ended = outcome.terminated || outcome.truncated;
        if ended && step < last {
            return mismatch(
                step,
                format!(
                    "the replayed episode ends here, {} steps before the recorded end",
                    last - step
                ),
            );
        }
        if must_end && !ended && step == last {
            return mismatch(
                step,
                "the recorded episode stops here but the replayed one goes on".to_owned(),
            );
        }
    }
    Ok(None)
}
