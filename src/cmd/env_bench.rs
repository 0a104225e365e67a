//! The stepping loop both `headstart env bench` back ends share (MiniGrid in `env.rs`,
//! Procgen in `env_procgen.rs`): one thread per vector env, a uniform-random policy seeded
//! per thread, resets included, wall time and each thread's CPU time measured.

use std::time::Instant;

use headstart_envs::VecEnv;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::bad_input;

/// What all threads of one bench did together.
pub struct Totals {
    pub steps: u64,
    pub episodes: u64,
    /// Wall time of the stepping (env creation excluded).
    pub seconds: f64,
    /// CPU time the stepping threads spent (None where /proc is unavailable).
    pub cpu_seconds: Option<f64>,
}

impl Totals {
    pub fn steps_per_sec(&self) -> f64 {
        self.steps as f64 / self.seconds
    }

    /// Per CPU-second of the stepping threads: far less sensitive than wall time to other
    /// processes competing for the cores, so it is the figure to compare implementations by.
    pub fn steps_per_cpu_sec(&self) -> Option<f64> {
        self.cpu_seconds.map(|cpu| self.steps as f64 / cpu)
    }
}

/// Rejects layouts the bench cannot run: no envs, more threads than envs, no steps.
pub fn check_layout(envs: usize, threads: usize, steps: u64) -> anyhow::Result<()> {
    if envs == 0 {
        return Err(bad_input("--envs must be at least 1"));
    }
    if threads == 0 || threads > envs {
        return Err(bad_input(format!(
            "--threads must be in 1..={envs} (the number of envs)"
        )));
    }
    if steps == 0 {
        return Err(bad_input("--steps must be at least 1"));
    }
    Ok(())
}

/// How many of `envs` slots thread `thread` of `threads` owns (split as evenly as possible).
pub fn envs_of_thread(envs: usize, threads: usize, thread: usize) -> usize {
    envs / threads + usize::from(thread < envs % threads)
}

/// Steps every vector env `vector_steps` times on its own thread.
pub fn run_random<E: VecEnv + Send>(
    vec_envs: &mut [E],
    vector_steps: u64,
    seed: u64,
) -> anyhow::Result<Totals> {
    let started = Instant::now();
    let results: Vec<anyhow::Result<ThreadResult>> = std::thread::scope(|scope| {
        let workers: Vec<_> = vec_envs
            .iter_mut()
            .enumerate()
            .map(|(t, env)| scope.spawn(move || random_policy(env, vector_steps, seed, t)))
            .collect();
        workers
            .into_iter()
            .map(|w| w.join().expect("bench thread panicked"))
            .collect()
    });
    let seconds = started.elapsed().as_secs_f64();
    let mut totals = Totals {
        steps: 0,
        episodes: 0,
        seconds,
        cpu_seconds: Some(0.0),
    };
    for result in results {
        let result = result?;
        totals.steps += result.steps;
        totals.episodes += result.episodes;
        totals.cpu_seconds = totals
            .cpu_seconds
            .zip(result.cpu_seconds)
            .map(|(a, b)| a + b);
    }
    Ok(totals)
}

struct ThreadResult {
    steps: u64,
    episodes: u64,
    cpu_seconds: Option<f64>,
}

/// CPU time of the calling thread so far: the first field of Linux's
/// `/proc/thread-self/schedstat` (nanoseconds on CPU, the same clock as C's
/// `CLOCK_THREAD_CPUTIME_ID` that benches/procgen_c_harness.c reads).
fn thread_cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let nanos: u64 = text.split_whitespace().next()?.parse().ok()?;
    Some(nanos as f64 * 1e-9)
}

fn random_policy<E: VecEnv>(
    env: &mut E,
    vector_steps: u64,
    seed: u64,
    thread: usize,
) -> anyhow::Result<ThreadResult> {
    let cpu_start = thread_cpu_seconds();
    let mut policy =
        Pcg64::seed_from_u64(seed ^ (thread as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let num_actions = env.num_actions() as u8;
    let mut actions = vec![0u8; env.num_envs()];
    let mut episodes = 0;
    for _ in 0..vector_steps {
        for action in &mut actions {
            *action = policy.random_range(0..num_actions);
        }
        env.step(&actions)?;
        episodes += env.finished_episodes().len() as u64;
    }
    let cpu_seconds = thread_cpu_seconds()
        .zip(cpu_start)
        .map(|(end, start)| end - start);
    Ok(ThreadResult {
        steps: vector_steps * env.num_envs() as u64,
        episodes,
        cpu_seconds,
    })
}
