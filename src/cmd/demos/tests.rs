//! The demos subcommands end to end (in-process): generate -> verify -> stats, import of
//! the paper-format fixture -> verify, and bad input classified as exit code 2.

use std::path::{Path, PathBuf};

use headstart_proto::dataset::{
    DatasetMetadata, DatasetReader, DatasetSource, DatasetWriter, EpisodeRef,
};

use super::export::{ExportArgs, ExportFormat};
use super::generate::{GenerateArgs, PolicyKind};
use super::import::ImportArgs;
use super::stats::StatsArgs;
use super::verify::VerifyArgs;
use super::{DemosCommand, run};
use crate::cmd::is_bad_input;

fn temp_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("headstart-demos-tests-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn generate_args(out: &Path) -> GenerateArgs {
    GenerateArgs {
        task: "O1Dlhb".to_owned(),
        episodes: 6,
        rng: "numpy".to_owned(),
        action_order: "upstream".to_owned(),
        levels: Some("10..13".to_owned()),
        policy: PolicyKind::Bot,
        epsilon: 0.0,
        seed: 0,
        max_states: headstart_envs::bot::DEFAULT_MAX_STATES,
        out: out.to_owned(),
    }
}

fn verify(file: &Path) -> anyhow::Result<()> {
    run(DemosCommand::Verify(VerifyArgs {
        file: file.to_owned(),
        json: true,
    }))
}

#[test]
fn demos_generate_verify_stats_export() {
    let out = temp_dir().join("generated.safetensors");
    run(DemosCommand::Generate(generate_args(&out))).unwrap();
    let reader = DatasetReader::open(&out).unwrap();
    // 6 episodes cycling over levels 10, 11, 12: two trajectories per level.
    assert_eq!(reader.level_seeds(), &[10, 11, 12, 10, 11, 12]);
    assert_eq!(reader.metadata().source, DatasetSource::Bot);
    assert!(reader.returns().iter().all(|&r| r > 0.0));
    verify(&out).unwrap();
    run(DemosCommand::Stats(StatsArgs {
        file: Some(out.clone()),
        server: None,
        json: true,
        paper_table: false,
        markdown: None,
        tls: Default::default(),
    }))
    .unwrap();
    run(DemosCommand::Stats(StatsArgs {
        file: Some(out.clone()),
        server: None,
        json: false,
        paper_table: true,
        markdown: None,
        tls: Default::default(),
    }))
    .unwrap();
    // The dataset card: its hash is the file's, its quality row the stats', the PNG a PNG.
    let card_dir = temp_dir().join("card");
    run(DemosCommand::Stats(StatsArgs {
        file: Some(out.clone()),
        server: None,
        json: false,
        paper_table: false,
        markdown: Some(Some(card_dir.clone())),
        tls: Default::default(),
    }))
    .unwrap();
    let card = std::fs::read_to_string(card_dir.join("generated.md")).unwrap();
    let sha256 = {
        use sha2::Digest;
        hex::encode(sha2::Sha256::digest(std::fs::read(&out).unwrap()))
    };
    assert!(card.contains(&sha256), "{card}");
    let stats = headstart_proto::dataset::compute_stats(
        reader.episode_lengths(),
        reader.level_seeds(),
        reader.returns(),
    );
    let row = format!(
        "| {} | {:.2} | {:.2} | {:.3} |",
        stats.levels, stats.trajectories_per_level, stats.mean_length, stats.mean_return
    );
    assert!(card.contains(&row), "{row} not in {card}");
    assert!(card.contains("![episode lengths](generated-lengths.png)"));
    let png = std::fs::read(card_dir.join("generated-lengths.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let npy = temp_dir().join("generated.npy");
    run(DemosCommand::Export(ExportArgs {
        file: out.clone(),
        format: ExportFormat::Npy,
        out: npy.clone(),
    }))
    .unwrap();
    let buffer = headstart_proto::dataset::paper_buffer::read_paper_buffer(&npy).unwrap();
    assert_eq!(buffer.rows, reader.num_steps());
}

#[test]
fn demos_random_policy_one_episode_per_level() {
    let out = temp_dir().join("random.safetensors");
    let mut args = generate_args(&out);
    args.policy = PolicyKind::Random;
    args.task = "MN7S8".to_owned();
    args.episodes = 3;
    args.levels = Some("0..3".to_owned());
    run(DemosCommand::Generate(args)).unwrap();
    let reader = DatasetReader::open(&out).unwrap();
    assert_eq!(reader.metadata().source, DatasetSource::Random);
    assert_eq!(reader.level_seeds(), &[0, 1, 2]);
    verify(&out).unwrap();
}

#[test]
fn demos_imported_paper_fixture_verifies() {
    let fixture = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/datasets/O1Dlhb_paper_buffer.npy");
    let out = temp_dir().join("imported.safetensors");
    run(DemosCommand::ImportNpy(ImportArgs {
        file: fixture,
        task: "O1Dlhb".to_owned(),
        out: out.clone(),
        rng: "gym021".to_owned(),
        action_order: "paper".to_owned(),
    }))
    .unwrap();
    let reader = DatasetReader::open(&out).unwrap();
    assert_eq!(reader.num_episodes(), 3);
    assert_eq!(reader.metadata().source, DatasetSource::Import);
    verify(&out).unwrap();
}

#[test]
fn demos_verify_fails_on_a_tampered_dataset() {
    let good = temp_dir().join("to_tamper.safetensors");
    let mut args = generate_args(&good);
    args.episodes = 2;
    run(DemosCommand::Generate(args)).unwrap();
    let mut reader = DatasetReader::open(&good).unwrap();
    let bad = temp_dir().join("tampered.safetensors");
    let mut writer = DatasetWriter::create(&bad, reader.metadata().clone()).unwrap();
    for index in 0..2 {
        let mut episode = reader.read_episode(index).unwrap();
        if index == 1 {
            episode.actions[0] = (episode.actions[0] + 1) % 3;
        }
        writer
            .write_episode(EpisodeRef {
                level_seed: episode.level_seed,
                obs: &episode.obs,
                actions: &episode.actions,
                rewards: &episode.rewards,
            })
            .unwrap();
    }
    writer.finish().unwrap();
    let error = verify(&bad).unwrap_err();
    assert!(
        !is_bad_input(&error),
        "a replay mismatch is a verification failure (exit 1): {error:#}"
    );
    assert!(
        error.to_string().contains("1 of 2 episodes do not replay"),
        "{error:#}"
    );
}

#[test]
fn demos_bad_input_exits_with_code_2() {
    let dir = temp_dir();
    let text = dir.join("not_a_dataset.safetensors");
    std::fs::write(&text, "hello").unwrap();
    let error = run(DemosCommand::Stats(StatsArgs {
        file: Some(text.clone()),
        server: None,
        json: false,
        paper_table: false,
        markdown: None,
        tls: Default::default(),
    }))
    .unwrap_err();
    assert!(
        is_bad_input(&error) && error.to_string().contains("not_a_dataset.safetensors"),
        "{error:#}"
    );
    let error = verify(&dir.join("missing.safetensors")).unwrap_err();
    assert!(is_bad_input(&error), "{error:#}");

    for (change, needle) in [
        (
            Box::new(|a: &mut GenerateArgs| a.levels = Some("5..2".to_owned()))
                as Box<dyn Fn(&mut GenerateArgs)>,
            "--levels",
        ),
        (
            Box::new(|a: &mut GenerateArgs| a.epsilon = 1.5),
            "--epsilon",
        ),
        (
            Box::new(|a: &mut GenerateArgs| a.task = "NoSuchTask".to_owned()),
            "--task",
        ),
        (
            Box::new(|a: &mut GenerateArgs| a.rng = "mt".to_owned()),
            "--rng",
        ),
        (
            Box::new(|a: &mut GenerateArgs| a.episodes = 0),
            "--episodes",
        ),
    ] {
        let mut args = generate_args(&dir.join("never.safetensors"));
        change(&mut args);
        let error = run(DemosCommand::Generate(args)).unwrap_err();
        assert!(
            is_bad_input(&error) && error.to_string().contains(needle),
            "{needle}: {error:#}"
        );
    }

    let error = run(DemosCommand::ImportNpy(ImportArgs {
        file: text,
        task: "O1Dlhb".to_owned(),
        out: dir.join("never.safetensors"),
        rng: "gym021".to_owned(),
        action_order: "paper".to_owned(),
    }))
    .unwrap_err();
    assert!(
        is_bad_input(&error) && error.to_string().contains("NUMPY magic"),
        "{error:#}"
    );

    // A dataset of an env this build cannot replay.
    let procgen = dir.join("procgen.safetensors");
    let meta = DatasetMetadata {
        env_id: "procgen:ninja".to_owned(),
        rng_backend: "procgen".to_owned(),
        action_order: "procgen".to_owned(),
        obs_shape: vec![64, 64, 3],
        num_actions: 15,
        source: DatasetSource::Online,
        source_detail: String::new(),
    };
    let obs = vec![0u8; 64 * 64 * 3];
    let mut writer = DatasetWriter::create(&procgen, meta).unwrap();
    writer
        .write_episode(EpisodeRef {
            level_seed: 0,
            obs: &obs,
            actions: &[3],
            rewards: &[10.0],
        })
        .unwrap();
    writer.finish().unwrap();
    let error = verify(&procgen).unwrap_err();
    assert!(
        is_bad_input(&error) && error.to_string().contains("cannot replay env_id"),
        "{error:#}"
    );
}

#[test]
fn demos_bundled_dataset_regenerates_byte_for_byte() {
    // The command in data/README.md.
    let bundled = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/O1Dlhb_bot.safetensors");
    let out = temp_dir().join("bundled_again.safetensors");
    let mut args = generate_args(&out);
    args.episodes = 64;
    args.levels = Some("0..64".to_owned());
    run(DemosCommand::Generate(args)).unwrap();
    assert!(
        std::fs::read(&out).unwrap() == std::fs::read(&bundled).unwrap(),
        "data/O1Dlhb_bot.safetensors is stale"
    );
    verify(&bundled).unwrap();
}

/// `--markdown` takes its folder or none (then the card goes beside the dataset).
#[test]
fn demos_stats_markdown_takes_a_folder_or_none() {
    use clap::Parser;
    let markdown = |argv: &[&str]| match crate::Cli::try_parse_from(argv)
        .unwrap_or_else(|e| panic!("{argv:?}: {e}"))
        .command
    {
        crate::Command::Demos(DemosCommand::Stats(args)) => args.markdown,
        _ => panic!("{argv:?}: not demos stats"),
    };
    let bare = ["headstart", "demos", "stats", "F.safetensors", "--markdown"];
    assert_eq!(markdown(&bare), Some(None));
    let with_dir = [
        "headstart",
        "demos",
        "stats",
        "F.safetensors",
        "--markdown",
        "cards",
    ];
    assert_eq!(markdown(&with_dir), Some(Some(PathBuf::from("cards"))));
    assert_eq!(markdown(&bare[..4]), None);
}
