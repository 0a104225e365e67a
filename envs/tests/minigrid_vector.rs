//! The MiniGrid vector env: auto-reset onto sampled levels, episode bookkeeping that agrees
//! with stepping single envs, atomic rejection of bad batches, and no allocation per step.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use headstart_envs::minigrid::{
    ActionOrder, IMAGE_BYTES, MiniGridEnv, MiniGridVecEnv, RngKind, SeedRange, Task, VecEnvConfig,
};
use headstart_envs::{EnvError, VecEnv};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// Counts allocations made by the thread that switched counting on.
struct CountingAllocator;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    static IS_COUNTED_THREAD: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) && IS_COUNTED_THREAD.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn config(task: &str, rng_kind: RngKind, num_envs: usize) -> VecEnvConfig {
    VecEnvConfig {
        task: Task::from_id(task).unwrap(),
        rng_kind,
        action_order: ActionOrder::Upstream,
        num_envs,
        levels: SeedRange::new(0, 10_000).unwrap(),
        sampler_seed: 3,
        first_slot: 0,
    }
}

fn random_actions(rng: &mut Pcg64, n: usize) -> Vec<u8> {
    (0..n).map(|_| rng.random_range(0..7)).collect()
}

#[test]
fn steady_state_steps_do_not_allocate() {
    for (task, rng_kind) in [
        ("MN12S10", RngKind::Numpy),
        ("O2Dlh", RngKind::Gym021),
        ("O1Dlhb", RngKind::Numpy),
    ] {
        let mut vec_env = MiniGridVecEnv::new(config(task, rng_kind, 4)).unwrap();
        vec_env.reset().unwrap();
        let mut policy = Pcg64::seed_from_u64(1);
        let batches: Vec<Vec<u8>> = (0..3000).map(|_| random_actions(&mut policy, 4)).collect();
        // Warm up: the MultiRoom room lists reach their working size within a few resets.
        for actions in &batches[..1000] {
            vec_env.step(actions).unwrap();
        }
        let mut episodes = 0;
        IS_COUNTED_THREAD.with(|c| c.set(true));
        ALLOCATIONS.store(0, Ordering::Relaxed);
        COUNTING.store(true, Ordering::Relaxed);
        for actions in &batches[1000..] {
            vec_env.step(actions).unwrap();
            episodes += vec_env.finished_episodes().len();
        }
        COUNTING.store(false, Ordering::Relaxed);
        let allocations = ALLOCATIONS.load(Ordering::Relaxed);
        assert!(
            episodes > 4,
            "{task}: the window must include auto-resets (got {episodes})"
        );
        assert_eq!(
            allocations, 0,
            "{task}: {allocations} allocations in 2000 steady-state steps"
        );
    }
}

#[test]
fn slots_match_single_envs_and_report_episodes() {
    let num_envs = 3;
    let cfg = config("DoorKey-5x5", RngKind::Gym021, num_envs);
    let mut vec_env = MiniGridVecEnv::new(cfg).unwrap();
    vec_env.reset().unwrap();
    let mut singles: Vec<MiniGridEnv> = (0..num_envs)
        .map(|i| {
            let mut env = MiniGridEnv::new(cfg.task, cfg.rng_kind, cfg.action_order);
            env.reset(vec_env.level_seeds()[i]).unwrap();
            env
        })
        .collect();
    let mut returns = vec![0.0f64; num_envs];
    let mut lengths = vec![0u32; num_envs];
    let mut policy = Pcg64::seed_from_u64(9);
    let (mut finished, mut successes) = (0, 0);
    for _ in 0..3000 {
        let actions = random_actions(&mut policy, num_envs);
        let seeds_before = vec_env.level_seeds().to_vec();
        vec_env.step(&actions).unwrap();
        let records = vec_env.finished_episodes().to_vec();
        for i in 0..num_envs {
            let outcome = singles[i].step(actions[i]).unwrap();
            returns[i] += outcome.reward;
            lengths[i] += 1;
            assert_eq!(vec_env.rewards()[i], outcome.reward as f32);
            assert_eq!(vec_env.terminated()[i], outcome.terminated);
            assert_eq!(vec_env.truncated()[i], outcome.truncated);
            let slot_obs = &vec_env.observations()[i * IMAGE_BYTES..(i + 1) * IMAGE_BYTES];
            if outcome.terminated || outcome.truncated {
                let record = records
                    .iter()
                    .find(|r| r.env_index == i)
                    .expect("finished slot is reported");
                assert_eq!(record.level_seed, seeds_before[i]);
                assert_eq!(record.episode_return, returns[i]);
                assert_eq!(record.length, lengths[i]);
                assert_eq!(record.success, outcome.terminated && outcome.reward > 0.0);
                assert_eq!(record.truncated, outcome.truncated && !outcome.terminated);
                assert_eq!(vec_env.final_observation(i), singles[i].image());
                finished += 1;
                successes += usize::from(record.success);
                // The slot continues on a freshly sampled level.
                singles[i].reset(vec_env.level_seeds()[i]).unwrap();
                returns[i] = 0.0;
                lengths[i] = 0;
            }
            assert_eq!(slot_obs, singles[i].image(), "slot {i} observation");
        }
        assert_eq!(
            records.len(),
            (0..num_envs)
                .filter(|&i| vec_env.terminated()[i] || vec_env.truncated()[i])
                .count()
        );
    }
    assert!(
        finished > 20 && successes > 0,
        "finished {finished}, successes {successes}"
    );
}

#[test]
fn level_sampling_is_seeded_and_stays_in_range() {
    let mut cfg = config("MN7S8", RngKind::Numpy, 8);
    cfg.levels = SeedRange::new(500, 20).unwrap();
    let run = |cfg: VecEnvConfig| {
        let mut vec_env = MiniGridVecEnv::new(cfg).unwrap();
        vec_env.reset().unwrap();
        let mut seeds = vec_env.level_seeds().to_vec();
        for _ in 0..300 {
            vec_env.step(&[6; 8]).unwrap();
            seeds.extend(vec_env.finished_episodes().iter().map(|r| r.level_seed));
        }
        seeds
    };
    let first = run(cfg);
    assert!(first.iter().all(|s| (500..520).contains(s)));
    assert_eq!(first, run(cfg), "same sampler seed, same levels");
    cfg.sampler_seed = 4;
    assert_ne!(first, run(cfg), "another sampler seed, other levels");
}

#[test]
fn bad_batches_are_rejected_without_moving_anything() {
    let mut vec_env = MiniGridVecEnv::new(config("O1Dlhb", RngKind::Numpy, 2)).unwrap();
    vec_env.reset().unwrap();
    let before = vec_env.observations().to_vec();
    let error = vec_env.step(&[2, 7]).unwrap_err();
    assert!(
        matches!(
            error,
            EnvError::ActionOutOfRange {
                env_index: 1,
                action: 7,
                ..
            }
        ),
        "{error}"
    );
    assert!(matches!(
        vec_env.step(&[2]).unwrap_err(),
        EnvError::WrongActionCount {
            expected: 2,
            got: 1
        }
    ));
    assert_eq!(vec_env.observations(), before);
    assert_eq!(vec_env.env(0).unwrap().step_count(), 0);
    assert!(MiniGridVecEnv::new(config("O1Dlhb", RngKind::Numpy, 0)).is_err());
}
