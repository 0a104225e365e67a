//! The actor's durable state (`--state-dir`): slots saved after a rollout and taken up by a
//! fresh process give the rollouts the actor would have collected had it never stopped
//! (episodes that span the restart included); a file of another actor, or a damaged one, is
//! refused naming it.

mod common;

use common::{actor, policy};
use headstart_actor::resume;
use headstart_actor::{ActorConfig, Collected, Policy, Slots, collect_rollout};
use headstart_envs::VecEnv;
use headstart_envs::minigrid::SeedRange;
use headstart_proto::v1::EpisodeBatch;

fn config(actor_id: u32) -> ActorConfig {
    // DoorKey: episodes of a random policy run long, so most span rollouts.
    let mut config = ActorConfig::rollout("grpc://127.0.0.1:1", "DoorKey-5x5", 3, actor_id, 5);
    config.train_levels = SeedRange::new(0, 20).unwrap();
    config
}

fn save(
    dir: &std::path::Path,
    config: &ActorConfig,
    env: &dyn VecEnv,
    slots: &Slots,
    c: &Collected,
) {
    let episodes = (!c.episodes.is_empty()).then(|| EpisodeBatch {
        episodes: c.episodes.clone(),
    });
    resume::save(
        dir,
        config,
        env,
        slots,
        c.chunk.policy_version,
        episodes.as_ref(),
        &c.chunk,
    )
    .unwrap();
}

#[test]
fn taken_up_slots_collect_what_the_actor_would_have() {
    let config = config(1);
    // 8 x 37 steps: past DoorKey-5x5's 250-step limit, so every slot ends an episode.
    let policies: Vec<Policy> = (0..8).map(|v| policy(v, 100 + v)).collect();
    let (mut env, mut slots) = actor(&config);
    let calm: Vec<Collected> = policies
        .iter()
        .map(|p| collect_rollout(env.as_mut(), p, &mut slots, 37).unwrap())
        .collect();
    assert!(
        calm.iter().any(|c| !c.episodes.is_empty()),
        "no episode finished"
    );

    // The same actor, stopped after each rollout and taken up by a fresh process.
    let dir = tempfile::tempdir().unwrap();
    let (mut env, mut slots) = actor(&config);
    let mut restarted = Vec::new();
    for (v, policy) in policies.iter().enumerate() {
        if v > 0 {
            let (mut fresh_env, mut fresh_slots) = actor(&config);
            let restored = resume::load(dir.path(), &config, fresh_env.as_mut(), &mut fresh_slots)
                .unwrap()
                .expect("a state file");
            // What it sends again is the rollout it saved.
            assert_eq!(restored.version, v as u64 - 1);
            assert_eq!(restored.chunk, calm[v - 1].chunk);
            let episodes = restored.episodes.map(|b| b.episodes).unwrap_or_default();
            assert_eq!(episodes, calm[v - 1].episodes);
            assert_eq!(fresh_env.observations(), env.observations());
            assert_eq!(fresh_slots.episodes, slots.episodes);
            (env, slots) = (fresh_env, fresh_slots);
        }
        let collected = collect_rollout(env.as_mut(), policy, &mut slots, 37).unwrap();
        save(dir.path(), &config, env.as_ref(), &slots, &collected);
        restarted.push(collected);
    }
    assert_eq!(restarted, calm);
}

#[test]
fn another_actors_or_a_damaged_state_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (mut env, mut slots) = actor(&config(1));
    let (mut none_env, mut none_slots) = actor(&config(1));
    assert!(
        resume::load(dir.path(), &config(1), none_env.as_mut(), &mut none_slots)
            .unwrap()
            .is_none()
    );
    let collected = collect_rollout(env.as_mut(), &policy(0, 1), &mut slots, 5).unwrap();
    save(dir.path(), &config(1), env.as_ref(), &slots, &collected);
    let (mut other_env, mut other_slots) = actor(&config(2));
    let error = resume::load(dir.path(), &config(2), other_env.as_mut(), &mut other_slots)
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("actor-state.bin") && error.contains("actor 1"),
        "{error}"
    );
    let path = resume::path(dir.path());
    let mut bytes = std::fs::read(&path).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    let (mut env, mut slots) = actor(&config(1));
    let error = resume::load(dir.path(), &config(1), env.as_mut(), &mut slots)
        .unwrap_err()
        .to_string();
    assert!(error.contains("checksum"), "{error}");
}
