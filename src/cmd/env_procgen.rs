//! `headstart env replay|bench --task procgen:<game>`: the Procgen side of `headstart env`
//! (dispatched from `env.rs`). Replay prints gym3-convention JSON lines that
//! scripts/python/procgen_reference.py prints identically from procgen's own Python env.

use std::io::Write;

use anyhow::Context;
use headstart_envs::procgen::{Game, LibenvHandle, NUM_ACTIONS, ProcgenOptions, ProcgenVecEnv};
use serde::Serialize;
use sha2::{Digest, Sha256};

use super::{bad_input, env_bench};

fn parse_game(task: &str) -> anyhow::Result<Game> {
    Game::from_task_id(task).map_err(|e| bad_input(format!("--task: {e}")))
}

/// A level seed: what libenv's `start_level` accepts (0..=2^31-1).
fn parse_level_seed(text: &str) -> anyhow::Result<u32> {
    text.trim()
        .parse::<u32>()
        .ok()
        .filter(|seed| *seed <= i32::MAX as u32)
        .ok_or_else(|| {
            bad_input(format!(
                "--seed: {text:?} is not a Procgen level seed in 0..=2147483647"
            ))
        })
}

fn parse_actions(text: &str) -> anyhow::Result<Vec<u8>> {
    if text.trim().is_empty() {
        return Ok(Vec::new());
    }
    text.split(',')
        .enumerate()
        .map(|(i, item)| {
            let item = item.trim();
            item.parse::<u8>()
                .ok()
                .filter(|action| usize::from(*action) < NUM_ACTIONS)
                .ok_or_else(|| {
                    bad_input(format!(
                        "--actions: item {} ({item:?}) is not a Procgen action 0..{}",
                        i + 1,
                        NUM_ACTIONS - 1
                    ))
                })
        })
        .collect()
}

#[derive(Serialize)]
struct FirstFrame<'a> {
    t: usize,
    image_sha256: &'a str,
}

/// Field order is the output order (gym3's `reward_t, ob_{t+1}, first_{t+1}`).
#[derive(Serialize)]
struct StepLine<'a> {
    t: usize,
    action: u8,
    image_sha256: &'a str,
    /// As f64 so the digits match Python's `float(np.float32)`.
    reward: f64,
    first: bool,
}

/// Replays `actions` on level `seed` of `task` (one env, start_level=seed, num_levels=1,
/// easy, rand_seed=0, centred agent, backgrounds, inline stepping). Episodes auto-reset, so
/// every action is applied; `first` marks the frame that begins the next episode.
pub fn replay(task: &str, seed: &str, actions: &str) -> anyhow::Result<()> {
    replay_to(&mut std::io::stdout().lock(), task, seed, actions)
}

fn replay_to(out: &mut impl Write, task: &str, seed: &str, actions: &str) -> anyhow::Result<()> {
    let game = parse_game(task)?;
    let seed = parse_level_seed(seed)?;
    let actions = parse_actions(actions)?;
    let options = ProcgenOptions {
        num_levels: 1,
        start_level: seed,
        ..ProcgenOptions::new(game, 1)
    };
    let mut handle = LibenvHandle::new(options).with_context(|| format!("creating {task}"))?;
    let hash = |handle: &LibenvHandle| hex::encode(Sha256::digest(handle.observations()));
    writeln!(
        out,
        "{}",
        serde_json::to_string(&FirstFrame {
            t: 0,
            image_sha256: &hash(&handle)
        })?
    )?;
    for (i, &action) in actions.iter().enumerate() {
        handle.step(&[action])?;
        let line = StepLine {
            t: i + 1,
            action,
            image_sha256: &hash(&handle),
            reward: f64::from(handle.rewards()[0]),
            first: handle.first()[0] != 0,
        };
        writeln!(out, "{}", serde_json::to_string(&line)?)?;
    }
    Ok(())
}

/// What `bench` measures.
pub struct BenchParams<'a> {
    pub task: &'a str,
    /// Env slots in total, split evenly over `threads` libenv handles.
    pub envs: usize,
    /// Env steps in total (over all slots).
    pub steps: u64,
    /// Rust threads, each driving its own handle with libenv's `num_threads=0`.
    pub threads: usize,
    /// Levels 0..num_levels (0 = unlimited).
    pub num_levels: u64,
    /// Seeds the level streams and the random policy.
    pub seed: u64,
    pub json: bool,
}

/// Steps `envs` slots of `task` with a uniform-random policy through [`ProcgenVecEnv`] (all
/// bookkeeping included) and reports env-steps/s. Layout: `threads` handles x
/// `envs / threads` games, one Rust thread per handle, no libenv worker threads, so each core
/// runs one handle with no oversubscription. Env creation (and libenv's one-time asset
/// load) happens before the clock starts.
pub fn bench(params: &BenchParams) -> anyhow::Result<()> {
    let game = parse_game(params.task)?;
    env_bench::check_layout(params.envs, params.threads, params.steps)?;
    let num_levels = u32::try_from(params.num_levels)
        .ok()
        .filter(|n| *n <= i32::MAX as u32)
        .ok_or_else(|| bad_input("--num-levels must be at most 2147483647 for Procgen"))?;
    let rand_seed = (params.seed % (i32::MAX as u64 + 1)) as u32;
    let vector_steps = params.steps.div_ceil(params.envs as u64);

    let mut vec_envs = Vec::with_capacity(params.threads);
    for t in 0..params.threads {
        let num_envs = env_bench::envs_of_thread(params.envs, params.threads, t);
        let options = ProcgenOptions {
            num_levels,
            rand_seed: rand_seed.wrapping_add(t as u32) & (i32::MAX as u32),
            ..ProcgenOptions::new(game, num_envs)
        };
        vec_envs.push(
            ProcgenVecEnv::new(options).with_context(|| format!("creating {}", params.task))?,
        );
    }

    let totals = env_bench::run_random(&mut vec_envs, vector_steps, params.seed)?;
    let (steps, episodes, seconds) = (totals.steps, totals.episodes, totals.seconds);
    let steps_per_sec = totals.steps_per_sec();
    let layout = format!(
        "{} handles x ~{} envs, libenv num_threads=0",
        params.threads,
        params.envs / params.threads
    );
    if params.json {
        let line = serde_json::json!({
            "task": params.task,
            "impl": "headstart",
            "envs": params.envs,
            "threads": params.threads,
            "layout": layout,
            "steps": steps,
            "episodes": episodes,
            "seconds": seconds,
            "steps_per_sec": steps_per_sec,
            "cpu_seconds": totals.cpu_seconds,
            "steps_per_cpu_sec": totals.steps_per_cpu_sec(),
        });
        println!("{line}");
    } else {
        println!(
            "{}: {steps} steps, {episodes} episodes in {seconds:.3} s = {steps_per_sec:.0} steps/s ({layout})",
            params.task
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cmd::is_bad_input;
    use std::process::Command;

    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    use headstart_envs::procgen::locate::python_interpreter;

    /// The replay lines are byte-identical to procgen's own Python env (through
    /// scripts/python/procgen_reference.py), across episode ends, for Ninja and Climber.
    #[test]
    fn procgen_replay_prints_what_python_procgen_prints() {
        let mut rng = Pcg64::seed_from_u64(4);
        for (task, seed) in [("procgen:ninja", 17), ("procgen:climber", 3)] {
            // Mostly "right" so the runs reach goals and deaths, not only time-outs.
            let actions: Vec<String> = (0..1400)
                .map(|_| {
                    if rng.random_bool(0.5) {
                        "8".to_owned()
                    } else {
                        rng.random_range(0..15).to_string()
                    }
                })
                .collect();
            let actions = actions.join(",");
            let mut rust = Vec::new();
            replay_to(&mut rust, task, &seed.to_string(), &actions).unwrap();
            let script = concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/scripts/python/procgen_reference.py"
            );
            let python = Command::new(python_interpreter())
                .args([
                    script,
                    "replay",
                    "--game",
                    &task[8..],
                    "--seed",
                    &seed.to_string(),
                    "--actions",
                    &actions,
                ])
                .output()
                .expect("run procgen_reference.py (run scripts/setup.sh)");
            assert!(
                python.status.success(),
                "{}",
                String::from_utf8_lossy(&python.stderr)
            );
            let rust = String::from_utf8(rust).unwrap();
            let python = String::from_utf8(python.stdout).unwrap();
            for (t, (r, p)) in rust.lines().zip(python.lines()).enumerate() {
                assert_eq!(r, p, "{task}: line {t} differs");
            }
            assert_eq!(rust.lines().count(), 1401);
            assert_eq!(rust, python);
            assert!(
                rust.contains(r#""first":true"#),
                "{task}: no episode ended; the test would not cover resets"
            );
        }
    }

    #[test]
    fn procgen_replay_rejects_bad_input_as_usage_errors() {
        let cases = [
            ("procgen:nonsense", "0", "1"),
            ("procgen:ninja", "-1", "1"),
            ("procgen:ninja", "2147483648", "1"),
            ("procgen:ninja", "x", "1"),
            ("procgen:ninja", "0", "15"),
            ("procgen:ninja", "0", "1,-1"),
            ("procgen:ninja", "0", "1,,2"),
        ];
        for (task, seed, actions) in cases {
            let error = replay_to(&mut Vec::new(), task, seed, actions).unwrap_err();
            assert!(is_bad_input(&error), "{task} {seed} {actions}: {error:#}");
        }
    }

    #[test]
    fn procgen_bench_rejects_bad_layouts_as_usage_errors() {
        let base = BenchParams {
            task: "procgen:ninja",
            envs: 4,
            steps: 8,
            threads: 1,
            num_levels: 0,
            seed: 0,
            json: true,
        };
        for params in [
            BenchParams { envs: 0, ..base },
            BenchParams { threads: 0, ..base },
            BenchParams { threads: 5, ..base },
            BenchParams { steps: 0, ..base },
            BenchParams {
                num_levels: 1 << 31,
                ..base
            },
            BenchParams {
                task: "procgen:nope",
                ..base
            },
        ] {
            let error = bench(&params).unwrap_err();
            assert!(is_bad_input(&error), "{error:#}");
        }
    }
}
