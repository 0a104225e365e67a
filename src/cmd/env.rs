//! `headstart env`: replay actions on one level (JSON lines), and benchmark vector-env
//! stepping. MiniGrid tasks run here; `procgen:` tasks are handed to `env_procgen`.

#[cfg(test)]
mod tests;

use anyhow::Context;
use clap::{Args, Subcommand};
use headstart_envs::VecEnv;
use headstart_envs::minigrid::{
    ActionOrder, MiniGridEnv, MiniGridVecEnv, RngKind, SeedRange, Task, VecEnvConfig,
};
use serde_json::json;

use super::{bad_input, env_bench};

#[derive(Subcommand)]
pub enum EnvCommand {
    /// Replay actions on one level; prints the reset and every step as JSON lines.
    Replay(ReplayArgs),
    /// Steps a vector env with a uniform-random policy (resets included) and reports throughput.
    Bench(BenchArgs),
}

#[derive(Args)]
pub struct ReplayArgs {
    /// Task id: gym id (MiniGrid-ObstructedMaze-1Dlhb-v0), short id (DoorKey-5x5) or alias (O1Dlhb).
    #[arg(long)]
    pub task: String,
    /// Level seed (non-negative integer below 2^64).
    #[arg(long, allow_hyphen_values = true)]
    pub seed: String,
    /// RNG the seed is interpreted with: numpy (minigrid 3.x) or gym021 (the paper's levels).
    #[arg(long, default_value = "numpy")]
    pub rng: String,
    /// Action numbering: upstream (3 pickup, 4 drop, 5 toggle) or paper (3 toggle, 4 pickup, 5 drop).
    #[arg(long, default_value = "upstream")]
    pub action_order: String,
    /// Comma-separated action indices, e.g. 2,2,1,5.
    #[arg(long, allow_hyphen_values = true)]
    pub actions: String,
    /// Override the task's episode length.
    #[arg(long)]
    pub max_steps: Option<u32>,
}

#[derive(Args)]
pub struct BenchArgs {
    /// Task id (as for `replay`).
    #[arg(long)]
    pub task: String,
    /// Number of env slots.
    #[arg(long, default_value_t = 16)]
    pub envs: usize,
    /// Total env steps to take (over all slots).
    #[arg(long, default_value_t = 1_000_000)]
    pub steps: u64,
    /// 1 = one thread steps every slot; more = the slots are split across that many scoped threads.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Print one JSON line instead of a sentence.
    #[arg(long)]
    pub json: bool,
    /// RNG backend for level generation.
    #[arg(long, default_value = "numpy")]
    pub rng: String,
    /// Episodes draw levels uniformly from seeds 0..num-levels.
    #[arg(long, default_value_t = 10_000)]
    pub num_levels: u64,
    /// Seeds the level samplers and the random policy.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Override the task's episode length.
    #[arg(long)]
    pub max_steps: Option<u32>,
}

pub fn run(command: EnvCommand) -> anyhow::Result<()> {
    match command {
        EnvCommand::Replay(args) if is_procgen(&args.task) => procgen_replay(&args),
        EnvCommand::Bench(args) if is_procgen(&args.task) => procgen_bench(&args),
        EnvCommand::Replay(args) => replay(&args),
        EnvCommand::Bench(args) => bench(&args),
    }
}

fn is_procgen(task: &str) -> bool {
    task.starts_with("procgen:")
}

fn procgen_replay(args: &ReplayArgs) -> anyhow::Result<()> {
    super::env_procgen::replay(&args.task, &args.seed, &args.actions)
}

fn procgen_bench(args: &BenchArgs) -> anyhow::Result<()> {
    super::env_procgen::bench(&super::env_procgen::BenchParams {
        task: &args.task,
        envs: args.envs,
        steps: args.steps,
        threads: args.threads,
        num_levels: args.num_levels,
        seed: args.seed,
        json: args.json,
    })
}

fn parse_task(id: &str, max_steps: Option<u32>) -> anyhow::Result<Task> {
    let task = Task::from_id(id).map_err(|e| bad_input(format!("--task: {e}")))?;
    match max_steps {
        Some(max_steps) => task
            .with_max_steps(max_steps)
            .map_err(|e| bad_input(format!("--max-steps: {e}"))),
        None => Ok(task),
    }
}

fn parse_rng(text: &str) -> anyhow::Result<RngKind> {
    text.parse().map_err(|e| bad_input(format!("--rng: {e}")))
}

fn parse_actions(text: &str, order: ActionOrder) -> anyhow::Result<Vec<u8>> {
    text.split(',')
        .enumerate()
        .map(|(i, item)| {
            let item = item.trim();
            let action: u8 = item.parse().map_err(|_| {
                bad_input(format!(
                    "--actions: item {} ({item:?}) is not an action index 0..6",
                    i + 1
                ))
            })?;
            if order.decode(action).is_none() {
                return Err(bad_input(format!(
                    "--actions: item {} is {action}, outside 0..6",
                    i + 1
                )));
            }
            Ok(action)
        })
        .collect()
}

fn replay(args: &ReplayArgs) -> anyhow::Result<()> {
    let task = parse_task(&args.task, args.max_steps)?;
    let seed: u64 = args.seed.trim().parse().map_err(|_| {
        bad_input(format!(
            "--seed: {:?} is not an integer in 0..2^64",
            args.seed
        ))
    })?;
    let rng = parse_rng(&args.rng)?;
    let order: ActionOrder = args
        .action_order
        .parse()
        .map_err(|e| bad_input(format!("--action-order: {e}")))?;
    let actions = parse_actions(&args.actions, order)?;

    let mut env = MiniGridEnv::new(task, rng, order);
    env.reset(seed)
        .with_context(|| format!("resetting {task} with seed {seed}"))?;
    let mut out = std::io::stdout().lock();
    write_replay(&mut env, &actions, &mut out)
}

/// The JSON lines of `env replay`, keys in the documented order; rewards print in their
/// shortest round-trip form.
fn write_replay(
    env: &mut MiniGridEnv,
    actions: &[u8],
    out: &mut impl std::io::Write,
) -> anyhow::Result<()> {
    let image = hex::encode(env.image());
    writeln!(
        out,
        r#"{{"t":0,"image":"{image}","direction":{}}}"#,
        env.agent_dir()
    )?;
    for (i, &action) in actions.iter().enumerate() {
        let outcome = env.step(action)?;
        let image = hex::encode(env.image());
        let reward = serde_json::Value::from(outcome.reward);
        writeln!(
            out,
            r#"{{"t":{},"action":{action},"image":"{image}","direction":{},"reward":{reward},"terminated":{},"truncated":{}}}"#,
            i + 1,
            env.agent_dir(),
            outcome.terminated,
            outcome.truncated
        )?;
        if outcome.terminated || outcome.truncated {
            let unused = actions.len() - i - 1;
            if unused > 0 {
                eprintln!(
                    "episode ended at step {}; {unused} remaining action(s) not applied",
                    i + 1
                );
            }
            break;
        }
    }
    Ok(())
}

fn bench(args: &BenchArgs) -> anyhow::Result<()> {
    let task = parse_task(&args.task, args.max_steps)?;
    let rng_kind = parse_rng(&args.rng)?;
    env_bench::check_layout(args.envs, args.threads, args.steps)?;
    let levels =
        SeedRange::new(0, args.num_levels).map_err(|e| bad_input(format!("--num-levels: {e}")))?;
    let vector_steps = args.steps.div_ceil(args.envs as u64);

    // Slots split as evenly as possible; each thread owns its vector env and policy RNG.
    let mut vec_envs = Vec::with_capacity(args.threads);
    let mut first_slot = 0;
    for t in 0..args.threads {
        let num_envs = env_bench::envs_of_thread(args.envs, args.threads, t);
        let config = VecEnvConfig {
            task,
            rng_kind,
            action_order: ActionOrder::Upstream,
            num_envs,
            levels,
            sampler_seed: args.seed,
            first_slot,
        };
        let mut vec_env = MiniGridVecEnv::new(config)?;
        vec_env.reset()?;
        vec_envs.push(vec_env);
        first_slot += num_envs;
    }

    let totals = env_bench::run_random(&mut vec_envs, vector_steps, args.seed)?;
    let (steps, episodes, seconds) = (totals.steps, totals.episodes, totals.seconds);
    let steps_per_sec = totals.steps_per_sec();
    let resets_per_sec = episodes as f64 / seconds;
    if args.json {
        let line = json!({
            "task": task.info.gym_id,
            "rng": rng_kind.name(),
            "envs": args.envs,
            "threads": args.threads,
            "steps": steps,
            "episodes": episodes,
            "seconds": seconds,
            "steps_per_sec": steps_per_sec,
            "resets_per_sec": resets_per_sec,
            "cpu_seconds": totals.cpu_seconds,
            "steps_per_cpu_sec": totals.steps_per_cpu_sec(),
        });
        println!("{line}");
    } else {
        println!(
            "{task}: {steps} steps, {episodes} episodes in {seconds:.3} s = {steps_per_sec:.0} steps/s, \
             {resets_per_sec:.0} resets/s ({} envs, {} threads, rng {rng_kind})",
            args.envs, args.threads
        );
    }
    Ok(())
}
