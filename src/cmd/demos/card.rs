//! `demos stats F --markdown`: a dataset card to publish beside a dataset: what the file
//! is (hash, format, environment, level RNG, action order), where it came from (its
//! provenance text), the paper's quality table, and the episode-length histogram as a PNG.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use headstart_proto::dataset::{
    DatasetReader, DatasetStats, FORMAT_NAME, FORMAT_VERSION, compute_stats,
};
use sha2::{Digest, Sha256};

/// The card's two files.
pub struct Card {
    pub markdown: PathBuf,
    pub histogram: PathBuf,
}

/// Writes `<dir>/<stem>.md` and `<dir>/<stem>-lengths.png` for the dataset `file`.
pub fn write(file: &Path, reader: &DatasetReader, dir: &Path) -> anyhow::Result<Card> {
    let stem = file
        .file_stem()
        .map(|stem| stem.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".to_owned());
    std::fs::create_dir_all(dir)
        .map_err(|e| anyhow::anyhow!("creating the card directory {}: {e}", dir.display()))?;
    let stats = compute_stats(
        reader.episode_lengths(),
        reader.level_seeds(),
        reader.returns(),
    );
    let histogram = dir.join(format!("{stem}-lengths.png"));
    let bars: Vec<(String, u64)> = stats
        .length_histogram
        .iter()
        .map(|bin| (bin_label(bin.min_length, bin.max_length), bin.episodes))
        .collect();
    crate::cmd::plot::write_bars(
        &bars,
        "episode length ((s,a) pairs)",
        "episodes",
        &format!("{stem}: episode lengths"),
        &histogram,
    )?;
    let markdown = dir.join(format!("{stem}.md"));
    let text = card_text(file, &stem, reader, &stats, &histogram)?;
    std::fs::write(&markdown, text)
        .map_err(|e| anyhow::anyhow!("writing {}: {e}", markdown.display()))?;
    Ok(Card {
        markdown,
        histogram,
    })
}

fn bin_label(min: u32, max: u32) -> String {
    if min == max {
        min.to_string()
    } else {
        format!("{min}-{max}")
    }
}

fn card_text(
    file: &Path,
    stem: &str,
    reader: &DatasetReader,
    stats: &DatasetStats,
    histogram: &Path,
) -> anyhow::Result<String> {
    let bytes =
        std::fs::read(file).map_err(|e| anyhow::anyhow!("reading {}: {e}", file.display()))?;
    let sha256 = hex::encode(Sha256::digest(&bytes));
    let metadata = reader.metadata();
    let file_name = file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let seeds = reader.level_seeds();
    let (lowest, highest) = (
        seeds.iter().min().copied().unwrap_or(0),
        seeds.iter().max().copied().unwrap_or(0),
    );
    let shape = metadata
        .obs_shape
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join("x");
    let rows: u64 = reader.episode_lengths().iter().map(|&l| u64::from(l)).sum();

    let mut out = String::new();
    writeln!(out, "# Dataset card: {stem}\n")?;
    writeln!(out, "| | |\n|---|---|")?;
    writeln!(
        out,
        "| file | `{file_name}`, {} bytes, sha256 `{sha256}` |",
        bytes.len()
    )?;
    writeln!(
        out,
        "| format | {FORMAT_NAME} v{FORMAT_VERSION} (safetensors; see headstart's docs/datasets.md) |"
    )?;
    writeln!(out, "| environment | `{}` |", metadata.env_id)?;
    writeln!(out, "| level RNG | `{}` |", metadata.rng_backend)?;
    writeln!(
        out,
        "| actions | {} (`{}` order) |",
        metadata.num_actions, metadata.action_order
    )?;
    writeln!(out, "| observation | {shape} uint8 |")?;
    writeln!(out, "| source | `{}` |", metadata.source)?;
    writeln!(
        out,
        "| levels | {} distinct level seeds, lowest {lowest}, highest {highest} |",
        stats.levels
    )?;

    writeln!(out, "\n## Provenance\n")?;
    // The provenance is JSON when headstart collected the dataset; shown as it is otherwise.
    match serde_json::from_str::<serde_json::Value>(&metadata.source_detail) {
        Ok(value) if value.is_object() => writeln!(
            out,
            "```json\n{}\n```",
            serde_json::to_string_pretty(&value)?
        )?,
        _ if metadata.source_detail.is_empty() => writeln!(out, "(none recorded)")?,
        _ => writeln!(out, "```\n{}\n```", metadata.source_detail)?,
    }

    writeln!(out, "\n## Quality\n")?;
    writeln!(
        out,
        "The columns of the paper's buffer table, plus the success rate and size.\n"
    )?;
    writeln!(
        out,
        "| #levels | trajectories / level | mean (s,a) / trajectory | mean return | success rate | episodes | (s,a) rows |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|")?;
    writeln!(
        out,
        "| {} | {:.2} | {:.2} | {:.3} | {:.3} | {} | {rows} |",
        stats.levels,
        stats.trajectories_per_level,
        stats.mean_length,
        stats.mean_return,
        stats.success_rate,
        stats.episodes
    )?;

    writeln!(out, "\n## Episode lengths\n")?;
    let png_name = histogram
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    writeln!(out, "![episode lengths]({png_name})\n")?;
    writeln!(out, "| length | episodes |\n|---|---|")?;
    for bin in &stats.length_histogram {
        writeln!(
            out,
            "| {} | {} |",
            bin_label(bin.min_length, bin.max_length),
            bin.episodes
        )?;
    }

    writeln!(out, "\n## Check it\n")?;
    writeln!(
        out,
        "`headstart demos verify {file_name}` regenerates every level from its seed and replays \
         the actions; it succeeds only if every observation and reward matches the file. \
         `sha256sum {file_name}` must print the hash above."
    )?;
    Ok(out)
}
