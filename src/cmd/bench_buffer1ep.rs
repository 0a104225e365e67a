//! `headstart bench buffer --phase buffer1ep`: what the paper's Buffer_1ep table holds on
//! Procgen. Real episodes of a uniform random policy on a Procgen game (libenv, `--levels`
//! training levels) go into a demos table with Buffer_1ep's settings (one episode per level,
//! returns only: `w1 = w2 = 0`, no row cap), and the report says what it holds: rows,
//! observation bytes as received and compressed, bytes held per row, the process's resident
//! growth per stored row, and the time to insert an episode and to draw a BC batch.
//! `--obs-budget-mb` is the table's `demos.obs_memory_budget_mb` (0: every episode
//! compressed; large: none).

use std::time::Instant;

use headstart_buffer_server::config::{DemosConfig, Rank};
use headstart_buffer_server::demos::{DemoTable, Origin};
use headstart_envs::procgen::{Game, OBS_BYTES, ProcgenOptions};
use headstart_proto::v1::{Episode, EpisodeSource};
use serde_json::json;

use super::bench_buffer::{BufferBenchArgs, percentile};
use super::bench_soak::server::resident_kb;
use super::demos::RandomPlay;
use super::{bad_input, progress};

pub fn buffer1ep(args: &BufferBenchArgs) -> anyhow::Result<()> {
    let game = Game::from_task_id(&args.task).map_err(|e| bad_input(format!("--task: {e}")))?;
    let envs = 16;
    let mut options = ProcgenOptions::new(game, envs);
    options.num_levels = args.levels;
    options.validate().map_err(|e| bad_input(e.to_string()))?;
    let mut table = DemoTable::new(DemosConfig {
        rank: Rank::OnePerLevel,
        w1: 0.0,
        w2: 0.0,
        obs_memory_budget_mb: args.obs_budget_mb,
        ..DemosConfig::default()
    });
    let env_id = format!("procgen:{}", game.name());
    let header = Episode {
        env_id: env_id.clone(),
        source: EpisodeSource::Online as i32,
        ..Default::default()
    };
    // The stepping of `demos generate --task procgen:...` (one action generator per slot).
    let mut play = RandomPlay::new(options, 0, header)?;
    let rss_start_kb = resident_kb(std::process::id()).unwrap_or(0);
    let (mut frames, mut inserted, mut insert_s) = (0u64, 0u64, Vec::new());
    let _bar = progress::start("bench buffer: buffer1ep", args.frames, "frames");
    while frames < args.frames {
        let finished: Vec<Episode> = play.step()?.into_iter().map(|(e, _)| e).collect();
        frames += envs as u64;
        if !finished.is_empty() {
            inserted += finished.len() as u64;
            let start = Instant::now();
            table.insert(finished, Origin::Online);
            insert_s.push(start.elapsed().as_secs_f64());
            progress::set(frames, format!("{} levels held", table.stats().episodes));
        }
    }
    let rss_end_kb = resident_kb(std::process::id()).unwrap_or(0);
    table.check_invariants().map_err(|e| anyhow::anyhow!(e))?;
    let start = Instant::now();
    for seed in 0..args.bc_batches as u64 {
        std::hint::black_box(table.sample(args.bc_batch, seed)?);
    }
    let sample_ms = start.elapsed().as_secs_f64() * 1e3 / args.bc_batches.max(1) as f64;
    insert_s.sort_by(f64::total_cmp);
    let insert_ms = |q| {
        if insert_s.is_empty() {
            0.0
        } else {
            percentile(&insert_s, q) * 1e3
        }
    };
    let stats = table.stats();
    let held = stats.obs_bytes_raw + stats.obs_bytes_lz4;
    let raw_equivalent = stats.rows * OBS_BYTES as u64;
    let per_row = |bytes: f64| {
        if stats.rows == 0 {
            0.0
        } else {
            bytes / stats.rows as f64
        }
    };
    println!(
        "{}",
        json!({
            "bench": "buffer-buffer1ep",
            "task": env_id,
            "levels": args.levels,
            "frames": frames,
            "episodes_inserted": inserted,
            "obs_budget_mb": args.obs_budget_mb,
            "table_episodes": stats.episodes,
            "table_rows": stats.rows,
            "distinct_observations": stats.distinct_observations,
            "obs_bytes_raw": stats.obs_bytes_raw,
            "obs_bytes_lz4": stats.obs_bytes_lz4,
            "obs_held_bytes_per_row": per_row(held as f64),
            "obs_received_bytes_per_row": OBS_BYTES,
            "compression_ratio": if held == 0 { 0.0 } else { raw_equivalent as f64 / held as f64 },
            "rss_growth_kb": rss_end_kb.saturating_sub(rss_start_kb),
            "rss_growth_bytes_per_row": per_row(rss_end_kb.saturating_sub(rss_start_kb) as f64 * 1024.0),
            "insert_ms_p50": insert_ms(0.5),
            "insert_ms_p99": insert_ms(0.99),
            "bc_batch_rows": args.bc_batch,
            "bc_sample_ms_mean": sample_ms,
        })
    );
    Ok(())
}
