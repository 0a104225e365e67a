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
        episodes: Some(6),
        frames: None,
        envs: None,
        distribution_mode: None,
        keep: None,
        obs_memory_budget_mb: headstart_buffer_server::config::DEFAULT_OBS_MEMORY_BUDGET_MB,
        rng: None,
        action_order: None,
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
    args.episodes = Some(3);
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
    args.episodes = Some(2);
    run(DemosCommand::Generate(args)).unwrap();
    let mut reader = DatasetReader::open(&good).unwrap();
    let bad = temp_dir().join("tampered.safetensors");
    let mut writer = DatasetWriter::create(&bad, reader.metadata().clone()).unwrap();
    for index in 0..2 {
        let mut episode = reader.read_episode(index).unwrap();
        if index == 1 {
            episode.actions[0] = (episode.actions[0] + 1) % 3;
        }
        writer.write_episode(EpisodeRef::from(&episode)).unwrap();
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
            Box::new(|a: &mut GenerateArgs| a.rng = Some("mt".to_owned())),
            "--rng",
        ),
        (
            Box::new(|a: &mut GenerateArgs| a.episodes = Some(0)),
            "--episodes",
        ),
        (
            Box::new(|a: &mut GenerateArgs| a.frames = Some(1000)),
            "--frames applies to Procgen",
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
        env_id: "procgen:nosuchgame".to_owned(),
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
    args.episodes = Some(64);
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

/// A small Procgen random-policy generation (Ninja, 10 levels, 16 slots).
fn procgen_args(out: &Path) -> GenerateArgs {
    GenerateArgs {
        task: "procgen:ninja".to_owned(),
        episodes: None,
        frames: Some(20_000),
        envs: Some(16),
        distribution_mode: None,
        keep: None,
        obs_memory_budget_mb: 1,
        rng: None,
        action_order: None,
        levels: Some("0..10".to_owned()),
        policy: PolicyKind::Random,
        epsilon: 0.0,
        seed: 3,
        max_states: headstart_envs::bot::DEFAULT_MAX_STATES,
        out: out.to_owned(),
    }
}

/// Buffer_1ep_random in small: the same arguments give the same bytes, the file holds one
/// episode per level, and each is the best episode of its level by an independent recount
/// (the env's own episode records, replayed outside the generator, best return then fewest
/// steps); every kept episode replays bit for bit from its level seed and actions.
#[test]
fn demos_procgen_random_one_per_level_is_deterministic_and_best() {
    use std::collections::BTreeMap;

    use headstart_envs::VecEnv;
    use headstart_envs::procgen::{Game, NUM_ACTIONS, ProcgenVecEnv};
    use rand::Rng;

    use super::generate_procgen::{ProcgenRun, slot_rng};

    let dir = temp_dir();
    let first = dir.join("ninja_1ep_a.safetensors");
    let second = dir.join("ninja_1ep_b.safetensors");
    run(DemosCommand::Generate(procgen_args(&first))).unwrap();
    // A budget that holds everything raw: memory only, the file must not change.
    let mut again = procgen_args(&second);
    again.obs_memory_budget_mb = 4096;
    run(DemosCommand::Generate(again)).unwrap();
    assert!(
        std::fs::read(&first).unwrap() == std::fs::read(&second).unwrap(),
        "two runs with the same arguments wrote different files"
    );

    let reader = DatasetReader::open(&first).unwrap();
    let meta = reader.metadata();
    assert_eq!(meta.env_id, "procgen:ninja");
    assert_eq!(meta.source, DatasetSource::Random);
    assert_eq!(meta.obs_shape, [64, 64, 3]);
    let detail: serde_json::Value = serde_json::from_str(&meta.source_detail).unwrap();
    assert_eq!(detail["policy"], "random");
    assert_eq!(detail["keep"], "one-per-level");
    assert_eq!(detail["frames"], 20_000);
    assert_eq!(detail["levels"], "0..10");
    assert_eq!(detail["seed"], 3);
    // At most one episode per level, in level order.
    let seeds = reader.level_seeds();
    assert!(seeds.windows(2).all(|w| w[0] < w[1]), "{seeds:?}");
    assert!(seeds.iter().all(|&s| s < 10), "{seeds:?}");

    // The recount: the same env and per-slot action streams, stepped here, with every
    // finished episode's (return, length) logged per level from libenv's records.
    let run_spec = ProcgenRun::from_args(&procgen_args(&first), Game::Ninja).unwrap();
    let mut env = ProcgenVecEnv::new(run_spec.options()).unwrap();
    let mut rngs: Vec<_> = (0..16).map(|slot| slot_rng(3, slot)).collect();
    let mut seen: BTreeMap<u64, Vec<(f64, u32)>> = BTreeMap::new();
    for _ in 0..20_000 / 16 {
        let actions: Vec<u8> = rngs
            .iter_mut()
            .map(|rng| rng.random_range(0..NUM_ACTIONS as u8))
            .collect();
        env.step(&actions).unwrap();
        for record in env.finished_episodes() {
            seen.entry(record.level_seed)
                .or_default()
                .push((record.episode_return, record.length));
        }
    }
    let episodes: usize = seen.values().map(Vec::len).sum();
    assert!(
        episodes > seen.len(),
        "some level must have been played more than once for the ranking to matter"
    );
    let best: BTreeMap<u64, (f64, u32)> = seen
        .iter()
        .map(|(&level, runs)| {
            let top = runs.iter().map(|r| r.0).fold(f64::MIN, f64::max);
            let shortest = runs
                .iter()
                .filter(|r| r.0 == top)
                .map(|r| r.1)
                .min()
                .unwrap();
            (level, (top, shortest))
        })
        .collect();
    let kept: BTreeMap<u64, (f64, u32)> = seeds
        .iter()
        .zip(reader.returns())
        .zip(reader.episode_lengths())
        .map(|((&level, &ret), &len)| (level, (f64::from(ret), len)))
        .collect();
    assert_eq!(kept, best);

    verify(&first).unwrap();

    // What `demos submit` streams passes the buffer server's checks for the config's schema.
    {
        use headstart_buffer_server::config::ValidationConfig;
        use headstart_buffer_server::demos::dataset::{demo_message, episode_header};
        use headstart_buffer_server::validate::Validator;
        let mut reader = DatasetReader::open(&first).unwrap();
        let header = episode_header(reader.metadata());
        let messages: Vec<_> = reader
            .episodes()
            .map(|episode| demo_message(&header, episode.unwrap()))
            .collect();
        let validator = Validator::new(ValidationConfig {
            env_id: Some("procgen:ninja".to_owned()),
            obs_shape: Some(vec![64, 64, 3]),
            ..ValidationConfig::default()
        });
        validator.check_episodes(&messages).unwrap();
    }

    // One changed action in one kept episode no longer replays (exit 1, not bad input).
    let mut reader = DatasetReader::open(&first).unwrap();
    let tampered = dir.join("ninja_1ep_tampered.safetensors");
    let mut writer = DatasetWriter::create(&tampered, reader.metadata().clone()).unwrap();
    let longest = (0..reader.num_episodes())
        .max_by_key(|&i| reader.episode_lengths()[i])
        .unwrap();
    for index in 0..reader.num_episodes() {
        let mut episode = reader.read_episode(index).unwrap();
        if index == longest {
            // Toward the start, so the later frames diverge (a no-op swap is possible
            // for one step, not for the rest of a long episode).
            for action in episode.actions.iter_mut().take(8) {
                *action = (*action + 7) % NUM_ACTIONS as u8;
            }
        }
        writer.write_episode(EpisodeRef::from(&episode)).unwrap();
    }
    writer.finish().unwrap();
    let error = verify(&tampered).unwrap_err();
    assert!(!is_bad_input(&error), "{error:#}");
    assert!(
        error.to_string().contains("1 of"),
        "one episode must fail: {error:#}"
    );
}

/// `--keep all` writes every finished episode; its per-level best is the one-per-level file.
#[test]
fn demos_procgen_keep_all_holds_the_one_per_level_choice() {
    use super::generate_procgen::KeepRule;

    let dir = temp_dir();
    let small = |out: &Path, keep: KeepRule| GenerateArgs {
        // Random Ninja episodes run ~450 steps (many time out at 1,000): 1,000 steps of
        // 4 slots give a few episodes per level.
        frames: Some(4_000),
        envs: Some(4),
        levels: Some("100..102".to_owned()),
        keep: Some(keep),
        ..procgen_args(out)
    };
    let all = dir.join("ninja_all.safetensors");
    let best = dir.join("ninja_best.safetensors");
    run(DemosCommand::Generate(small(&all, KeepRule::All))).unwrap();
    run(DemosCommand::Generate(small(&best, KeepRule::OnePerLevel))).unwrap();
    let mut all = DatasetReader::open(&all).unwrap();
    let mut best = DatasetReader::open(&best).unwrap();
    assert!(all.num_episodes() > best.num_episodes());
    for index in 0..best.num_episodes() {
        let kept = best.read_episode(index).unwrap();
        // The first episode of the level with the highest return, then the fewest steps.
        let chosen = (0..all.num_episodes())
            .filter(|&i| all.level_seeds()[i] == kept.level_seed)
            .min_by(|&a, &b| {
                all.returns()[b]
                    .total_cmp(&all.returns()[a])
                    .then(all.episode_lengths()[a].cmp(&all.episode_lengths()[b]))
                    .then(a.cmp(&b))
            })
            .unwrap();
        let chosen = all.read_episode(chosen).unwrap();
        assert_eq!(chosen.obs, kept.obs, "level {}", kept.level_seed);
        assert_eq!(chosen.actions, kept.actions);
        assert_eq!(chosen.rewards, kept.rewards);
    }
    let levels_all: std::collections::BTreeSet<u64> = all.level_seeds().iter().copied().collect();
    assert_eq!(levels_all.len(), best.num_episodes());

    // Batching: 2 slots for the same 1,000 steps play exactly what slots 0 and 1 of the
    // 4-slot run played (their level streams and action generators are their own), so
    // each of their episodes is in the 4-slot file, in the same order.
    let pair = dir.join("ninja_all_2_slots.safetensors");
    let mut args = small(&pair, KeepRule::All);
    args.envs = Some(2);
    args.frames = Some(2_000);
    run(DemosCommand::Generate(args)).unwrap();
    let mut pair_reader = DatasetReader::open(&pair).unwrap();
    assert!(pair_reader.num_episodes() > 0);
    let mut next = 0;
    for index in 0..pair_reader.num_episodes() {
        let episode = pair_reader.read_episode(index).unwrap();
        let found = (next..all.num_episodes()).find(|&i| {
            let other = all.read_episode(i).unwrap();
            other.level_seed == episode.level_seed
                && other.actions == episode.actions
                && other.rewards == episode.rewards
                && other.obs == episode.obs
        });
        let Some(at) = found else {
            panic!("episode {index} of the 2-slot run is not in the 4-slot run after {next}");
        };
        next = at + 1;
    }
    for path in [all.path().to_owned(), pair] {
        let _ = std::fs::remove_file(path);
    }
}

/// Bad Procgen arguments exit 2, name the flag, and leave no file behind.
#[test]
fn demos_procgen_bad_input_writes_nothing() {
    let dir = temp_dir().join("procgen_bad");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("never.safetensors");
    for (change, needle) in [
        (
            Box::new(|a: &mut GenerateArgs| a.policy = PolicyKind::Bot)
                as Box<dyn Fn(&mut GenerateArgs)>,
            "--policy bot",
        ),
        (
            Box::new(|a: &mut GenerateArgs| a.frames = Some(0)),
            "--frames",
        ),
        (Box::new(|a: &mut GenerateArgs| a.frames = None), "--frames"),
        (
            Box::new(|a: &mut GenerateArgs| a.levels = Some("10..5".to_owned())),
            "--levels",
        ),
        (
            Box::new(|a: &mut GenerateArgs| a.levels = Some("0..3000000000".to_owned())),
            "--levels",
        ),
        (
            Box::new(|a: &mut GenerateArgs| a.levels = Some("zero..ten".to_owned())),
            "--levels",
        ),
        (Box::new(|a: &mut GenerateArgs| a.envs = Some(0)), "--envs"),
        (Box::new(|a: &mut GenerateArgs| a.seed = 1 << 31), "--seed"),
        (
            Box::new(|a: &mut GenerateArgs| a.episodes = Some(10)),
            "--episodes",
        ),
        (
            Box::new(|a: &mut GenerateArgs| a.epsilon = 0.1),
            "--epsilon",
        ),
        (
            Box::new(|a: &mut GenerateArgs| a.distribution_mode = Some("extreme".to_owned())),
            "extreme",
        ),
        (
            Box::new(|a: &mut GenerateArgs| a.task = "procgen:pong".to_owned()),
            "--task",
        ),
    ] {
        let mut args = procgen_args(&out);
        change(&mut args);
        let error = run(DemosCommand::Generate(args)).unwrap_err();
        assert!(
            is_bad_input(&error) && error.to_string().contains(needle),
            "{needle}: {error:#}"
        );
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert!(left.is_empty(), "{needle}: left {left:?}");
    }
}

/// The command in data/README.md parses to the paper's Buffer_1ep_random settings.
#[test]
fn demos_generate_procgen_command_line_parses() {
    use clap::Parser;

    use super::generate_procgen::{KeepRule, ProcgenRun};
    let argv = [
        "headstart",
        "demos",
        "generate",
        "--task",
        "procgen:ninja",
        "--policy",
        "random",
        "--frames",
        "25000000",
        "--levels",
        "0..200",
        "--envs",
        "64",
        "--seed",
        "0",
        "--keep",
        "one-per-level",
        "--out",
        "data/paper/ninja_buffer1ep_random.safetensors",
    ];
    let crate::Command::Demos(DemosCommand::Generate(args)) =
        crate::Cli::try_parse_from(argv).unwrap().command
    else {
        panic!("not demos generate");
    };
    let run = ProcgenRun::from_args(&args, headstart_envs::procgen::Game::Ninja).unwrap();
    assert_eq!(run.levels, 0..200);
    assert_eq!((run.envs, run.frames, run.seed), (64, 25_000_000, 0));
    assert_eq!(run.keep, KeepRule::OnePerLevel);
    assert_eq!(run.mode, headstart_envs::procgen::DistributionMode::Easy);
    let options = run.options();
    assert_eq!((options.start_level, options.num_levels), (0, 200));
}
