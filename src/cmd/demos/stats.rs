//! `demos stats`: the paper's buffer table for one dataset.

use std::path::{Path, PathBuf};

use clap::Args;
use headstart_proto::dataset::compute_stats;
use serde_json::json;

use super::open_dataset;

#[derive(Args)]
pub struct StatsArgs {
    /// Dataset to summarise.
    #[arg(required_unless_present = "server", conflicts_with = "server")]
    pub file: Option<PathBuf>,
    /// Summarise a live buffer server's demos table instead (grpc://HOST:PORT).
    #[arg(long)]
    pub server: Option<String>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Print one Markdown row of the paper's buffer table (file, #levels, trajectories per
    /// level, mean (s,a) per trajectory, mean return, (s,a) rows), to hold beside its Table.
    #[arg(long, conflicts_with_all = ["json", "server"])]
    pub paper_table: bool,
    /// Write a dataset card to publish beside the file: `<stem>.md` (provenance, format,
    /// levels, the paper's quality table) and `<stem>-lengths.png` (length histogram), into
    /// DIR (default: the dataset's own directory).
    #[arg(long, value_name = "DIR", num_args = 0..=1,
          conflicts_with_all = ["json", "server", "paper_table"])]
    pub markdown: Option<Option<PathBuf>>,
    /// TLS to the --server.
    #[command(flatten)]
    pub tls: crate::cmd::TlsArgs,
}

pub fn run(args: &StatsArgs) -> anyhow::Result<()> {
    let file = match (&args.file, &args.server) {
        (Some(file), _) => file,
        (None, Some(server)) => return super::client::stats(server, &args.tls, args.json),
        (None, None) => unreachable!("clap requires FILE unless --server is given"),
    };
    let reader = open_dataset(file)?;
    if let Some(dir) = &args.markdown {
        // `--markdown` alone: beside the dataset (a bare file name's folder is ".").
        let dir = match dir {
            Some(dir) => dir.as_path(),
            None => file
                .parent()
                .filter(|parent| !parent.as_os_str().is_empty())
                .unwrap_or(Path::new(".")),
        };
        let card = super::card::write(file, &reader, dir)?;
        println!(
            "{}",
            json!({
                "event": "dataset_card",
                "markdown": card.markdown.display().to_string(),
                "histogram": card.histogram.display().to_string(),
            })
        );
        return Ok(());
    }
    let stats = compute_stats(
        reader.episode_lengths(),
        reader.level_seeds(),
        reader.returns(),
    );
    let metadata = reader.metadata();
    if args.paper_table {
        let name = file
            .file_stem()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        println!(
            "| {name} | {} | {:.2} | {:.2} | {:.2} | {} |",
            stats.levels,
            stats.trajectories_per_level,
            stats.mean_length,
            stats.mean_return,
            reader
                .episode_lengths()
                .iter()
                .map(|&l| u64::from(l))
                .sum::<u64>()
        );
        return Ok(());
    }
    if args.json {
        let mut value = serde_json::to_value(&stats)?;
        value["file"] = json!(file.display().to_string());
        value["env_id"] = json!(metadata.env_id);
        value["source"] = json!(metadata.source.as_str());
        println!("{value}");
        return Ok(());
    }
    println!(
        "{} ({}, source {}: {})",
        file.display(),
        metadata.env_id,
        metadata.source,
        metadata.source_detail
    );
    println!("  #levels               {}", stats.levels);
    println!(
        "  trajectories / level  {:.2}",
        stats.trajectories_per_level
    );
    println!("  mean (s,a) / traj     {:.2}", stats.mean_length);
    println!("  mean return           {:.3}", stats.mean_return);
    println!("  success rate          {:.3}", stats.success_rate);
    println!(
        "  episodes / steps      {} / {}",
        stats.episodes, stats.steps
    );
    println!("  length histogram:");
    let widest = stats
        .length_histogram
        .iter()
        .map(|bin| bin.episodes)
        .max()
        .unwrap_or(1)
        .max(1);
    for bin in &stats.length_histogram {
        let bar = "#".repeat(((bin.episodes * 40).div_ceil(widest)) as usize);
        println!(
            "    {:>5}-{:<5} {:>7} {bar}",
            bin.min_length, bin.max_length, bin.episodes
        );
    }
    Ok(())
}
