//! Behaviour cloning: the loss falls on a fixed demo set, only the actor moves (MiniGrid),
//! sampling is uniform with replacement and seeded, bad input is a typed error.

use candle_core::Device;
use headstart_learner::bc::DemoSource;
use headstart_learner::{
    BcConfig, DemoRows, Learner, LearnerConfig, LearnerError, PpoConfig, Rollout, seeded_rng,
};
use headstart_policy::{ModelSpec, ParamGroup};

fn learner(lr: f64) -> Learner {
    let config = LearnerConfig {
        spec: ModelSpec::minigrid(),
        ppo: PpoConfig {
            lr,
            ..PpoConfig::minigrid()
        },
        bc: BcConfig {
            batch_size: 256,
            pretrain_steps: 0,
            bc_batches: 5,
        },
        seed: 3,
        backend: Default::default(),
    };
    Learner::new(config, &Device::Cpu).unwrap()
}

/// 40 distinct MiniGrid-like observations (empty cells `1,0,0`, two marked cells per row),
/// each labelled with one action.
fn table() -> DemoRows {
    let rows = 40;
    let mut obs = Vec::new();
    for r in 0..rows {
        let mut o: Vec<u8> = (0..147).map(|i| if i % 3 == 0 { 1 } else { 0 }).collect();
        o[(r % 49) * 3..(r % 49) * 3 + 3].copy_from_slice(&[5, (r % 6) as u8, 0]);
        let c = (r * 7 + 3) % 49;
        o[c * 3..c * 3 + 3].copy_from_slice(&[2, 5, 0]);
        obs.extend(o);
    }
    let actions = (0..rows).map(|r| (r * 5 % 7) as u8).collect();
    DemoRows::new(147, obs, actions).unwrap()
}

fn group_values(l: &Learner, g: ParamGroup) -> Vec<f32> {
    l.params()
        .group(g)
        .iter()
        .flat_map(|(_, v)| v.flatten_all().unwrap().to_vec1::<f32>().unwrap())
        .collect()
}

#[test]
fn bc_loss_decreases_on_a_fixed_set_and_moves_only_the_actor() {
    let mut l = learner(1e-3);
    let mut demos = table();
    let critic_before = group_values(&l, ParamGroup::Critic);
    let actor_before = group_values(&l, ParamGroup::Actor);
    let first = l.bc_steps(&mut demos, 10).unwrap();
    l.bc_steps(&mut demos, 300).unwrap();
    let last = l.bc_steps(&mut demos, 10).unwrap();
    eprintln!("BC loss {first:.4} -> {last:.4}");
    // ln 7 = 1.946 at init; a 40-row set is memorised well below that.
    assert!(first > 1.5, "initial loss {first}");
    assert!(
        last < 0.5 * first,
        "loss {first} -> {last} did not fall enough"
    );
    assert_eq!(
        group_values(&l, ParamGroup::Critic),
        critic_before,
        "BC must not move the MiniGrid critic"
    );
    assert_ne!(group_values(&l, ParamGroup::Actor), actor_before);
    assert_eq!(l.counters().bc_steps, 320);
}

#[test]
fn sampling_is_uniform_with_replacement_and_seeded() {
    let mut demos = table();
    let mut rng = seeded_rng(1, 9);
    let batch = demos.sample(40_000, &mut rng).unwrap();
    let mut counts = [0usize; 7];
    for &a in &batch.actions {
        counts[a as usize] += 1;
    }
    // Each action labels a known number of the 40 rows; frequencies follow the row counts.
    let rows_per_action: Vec<usize> = (0..7)
        .map(|a| demos.actions().iter().filter(|&&x| x == a).count())
        .collect();
    for a in 0..7 {
        let want = rows_per_action[a] as f64 / 40.0;
        let got = counts[a] as f64 / 40_000.0;
        assert!((got - want).abs() < 0.01, "action {a}: {got} vs {want}");
    }
    assert_eq!(
        demos.sample(64, &mut seeded_rng(5, 9)).unwrap(),
        demos.sample(64, &mut seeded_rng(5, 9)).unwrap()
    );
}

#[test]
fn bad_demos_and_bad_rollouts_are_typed_errors() {
    assert!(matches!(
        DemoRows::new(147, vec![0; 100], vec![0]),
        Err(LearnerError::Demos(_))
    ));
    let mut l = learner(1e-4);
    let mut empty = DemoRows::new(147, vec![], vec![]).unwrap();
    assert!(matches!(l.bc_step(&mut empty), Err(LearnerError::Demos(_))));
    let mut wrong = DemoRows::new(10, vec![0; 10], vec![0]).unwrap();
    assert!(matches!(l.bc_step(&mut wrong), Err(LearnerError::Demos(_))));
    let mut bad_action = DemoRows::new(147, vec![0; 147], vec![9]).unwrap();
    assert!(matches!(
        l.bc_step(&mut bad_action),
        Err(LearnerError::Demos(_))
    ));

    let n = 8;
    let good = Rollout {
        num_steps: 8,
        num_envs: 1,
        obs_len: 147,
        obs: vec![1; n * 147],
        actions: vec![0; n],
        log_probs: vec![-1.9; n],
        values: vec![0.0; n],
        rewards: vec![0.0; n],
        terminated: vec![false; n],
        truncated: vec![false; n],
        truncation_values: vec![0.0; n],
        last_values: vec![0.0],
    };
    let mut r = good.clone();
    r.actions[3] = 7;
    assert!(matches!(l.ppo_update(&r), Err(LearnerError::Rollout(m)) if m.contains("row 3")));
    let mut r = good.clone();
    r.rewards.pop();
    assert!(matches!(l.ppo_update(&r), Err(LearnerError::Rollout(m)) if m.contains("rewards")));
    let mut r = good.clone();
    r.num_steps = 6;
    r.obs.truncate(6 * 147);
    for v in [
        &mut r.log_probs,
        &mut r.values,
        &mut r.rewards,
        &mut r.truncation_values,
    ] {
        v.truncate(6);
    }
    r.actions.truncate(6);
    r.terminated.truncate(6);
    r.truncated.truncate(6);
    // 6 rows do not split into 4 minibatches.
    assert!(matches!(
        l.ppo_update(&r),
        Err(LearnerError::Config {
            name: "minibatches",
            ..
        })
    ));
    assert_eq!(l.counters().updates, 0, "a rejected batch changes nothing");
    l.ppo_update(&good).unwrap();
    assert_eq!(l.counters().updates, 1);
}

#[test]
fn procgen_ppo_update_and_bc_step_move_the_shared_network() {
    let config = LearnerConfig {
        spec: ModelSpec::procgen(),
        ppo: PpoConfig::procgen(),
        bc: BcConfig {
            batch_size: 4,
            pretrain_steps: 0,
            bc_batches: 1,
        },
        seed: 1,
        backend: Default::default(),
    };
    let mut l = Learner::new(config, &Device::Cpu).unwrap();
    let obs_len = 64 * 64 * 3;
    let n = 16;
    let obs: Vec<u8> = (0..n * obs_len).map(|i| (i * 37 % 251) as u8).collect();
    let rollout = Rollout {
        num_steps: n,
        num_envs: 1,
        obs_len,
        obs: obs.clone(),
        actions: (0..n).map(|i| (i % 15) as u8).collect(),
        log_probs: vec![-(15f32).ln(); n],
        values: vec![0.0; n],
        rewards: (0..n).map(|i| if i == 7 { 10.0 } else { 0.0 }).collect(),
        terminated: (0..n).map(|i| i == 7).collect(),
        truncated: vec![false; n],
        truncation_values: vec![0.0; n],
        last_values: vec![0.0],
    };
    let before = group_values(&l, ParamGroup::Shared);
    let stats = l.ppo_update(&rollout).unwrap();
    assert!(stats.policy_loss.is_finite() && stats.value_loss > 0.0);
    let after_ppo = group_values(&l, ParamGroup::Shared);
    assert_ne!(before, after_ppo);
    let mut demos = DemoRows::new(obs_len, obs[..4 * obs_len].to_vec(), vec![1, 2, 3, 4]).unwrap();
    l.bc_step(&mut demos).unwrap();
    assert_ne!(
        group_values(&l, ParamGroup::Shared),
        after_ppo,
        "BC moves the shared Procgen net"
    );
}
