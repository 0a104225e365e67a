//! `buffer-server --verify-demos` (the default): every offline demonstration is replayed
//! before the server accepts it. A MiniGrid episode's level is regenerated from its env id,
//! level RNG and seed, its actions are played in its action order, and every observation
//! and reward must match byte for byte (`headstart_envs::bot::replay_recording`, the check
//! behind `demos verify`; an episode marked truncated may stop before its level ends). An
//! episode that names no level RNG or action order, or a task this build does not know,
//! cannot be replayed and is refused. Procgen episodes are accepted unreplayed: the
//! server does not load libenv.

use headstart_buffer_server::verify::{DemoVerifier, Unverified};
use headstart_envs::bot::replay_recording;
use headstart_envs::minigrid::{ActionOrder, MiniGridEnv, RngKind, Task};
use headstart_proto::v1::{self, Episode};

#[derive(Debug, Default)]
pub struct MiniGridReplay;

fn whole(problem: String) -> Unverified {
    Unverified {
        step: None,
        problem,
    }
}

impl DemoVerifier for MiniGridReplay {
    fn verify(&self, episode: &Episode) -> Result<(), Unverified> {
        if episode.env_id.starts_with("procgen") {
            return Ok(());
        }
        let task = Task::from_id(&episode.env_id).map_err(|e| {
            whole(format!(
                "cannot regenerate env_id {:?} ({e}); a server for other envs runs with \
                 --verify-demos false",
                episode.env_id
            ))
        })?;
        let rng = match v1::RngBackend::try_from(episode.rng) {
            Ok(v1::RngBackend::Numpy) => RngKind::Numpy,
            Ok(v1::RngBackend::Gym021) => RngKind::Gym021,
            _ => {
                return Err(whole(
                    "rng names no MiniGrid level generator (numpy or gym021): its level \
                     cannot be regenerated"
                        .into(),
                ));
            }
        };
        let order = match v1::ActionOrder::try_from(episode.action_order) {
            Ok(v1::ActionOrder::Upstream) => ActionOrder::Upstream,
            Ok(v1::ActionOrder::Paper) => ActionOrder::Paper,
            _ => {
                return Err(whole(
                    "action_order is neither upstream nor paper: its actions cannot be replayed"
                        .into(),
                ));
            }
        };
        let mut env = MiniGridEnv::new(task, rng, order);
        let replayed = if episode.truncated && !episode.terminated {
            replay_recording
        } else {
            headstart_envs::bot::replay_episode
        };
        match replayed(
            &mut env,
            episode.level_seed,
            &episode.observations,
            &episode.actions,
            &episode.rewards,
        ) {
            Ok(None) => Ok(()),
            Ok(Some(mismatch)) => Err(Unverified {
                step: Some(mismatch.step),
                problem: mismatch.what,
            }),
            Err(error) => Err(whole(error.to_string())),
        }
    }
}
