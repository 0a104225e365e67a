//! The planner against every shipped config and against each role's own parser.

use super::*;

#[test]
fn actors_split_the_slots_and_the_server_config_parses() {
    let config = super::super::resolve::resolve(&[], Default::default())
        .unwrap()
        .config;
    let a1 = actor_args(&config, "grpc://x:1", 1, Some("hs-1"));
    assert!(a1.ends_with(&["--shm".to_string(), "hs-1".to_string()]));
    assert!(!actor_args(&config, "grpc://x:1", 1, None).contains(&"--shm".to_string()));
    let slot = a1.iter().position(|a| a == "--first-slot").unwrap();
    assert_eq!(a1[slot + 1], "8");
    let steps = a1.iter().position(|a| a == "--steps").unwrap();
    assert_eq!(a1[steps + 1], "128");
    let text = server_toml(&config);
    let parsed: headstart_buffer_server::config::ServerConfig =
        toml::from_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
    parsed.check().unwrap();
}

/// Every run config this repository ships: configs/*.toml and the compose service's.
fn shipped_configs() -> Vec<(std::path::PathBuf, RunConfig)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut paths: Vec<_> = std::fs::read_dir(root.join("configs"))
        .unwrap()
        .map(|entry| entry.unwrap().path())
        .filter(|path| path.extension().is_some_and(|e| e == "toml"))
        .collect();
    paths.sort();
    paths.push(root.join("deploy/headstart.toml"));
    paths
        .into_iter()
        .map(|path| {
            let config = RunConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
            (path, config)
        })
        .collect()
}

/// A planned command line as the role's own parser and config builder take it.
fn parsed(line: &[String]) -> crate::Command {
    use clap::Parser;
    let argv = std::iter::once("headstart".to_owned()).chain(line.iter().cloned());
    crate::Cli::try_parse_from(argv)
        .unwrap_or_else(|e| panic!("{line:?}: {e}"))
        .command
}

fn seeds(levels: crate::config::Levels) -> headstart_envs::minigrid::SeedRange {
    levels.range().unwrap()
}

/// The actor config a run's values ask for, built from the config's keys alone.
fn expected_actor(
    config: &RunConfig,
    grpc: &str,
    id: usize,
    shm: Option<&str>,
) -> headstart_actor::ActorConfig {
    let (env, actors) = (&config.env, &config.actors);
    let mut want =
        headstart_actor::ActorConfig::rollout(grpc, &env.task, actors.envs, id as u32, actors.seed);
    want.first_slot = Some((id * actors.envs) as u32);
    want.shm = shm.map(str::to_owned);
    want.rng = env.rng.as_deref().unwrap_or("numpy").parse().unwrap();
    want.action_order = env
        .action_order
        .as_deref()
        .unwrap_or("upstream")
        .parse()
        .unwrap();
    want.max_steps = env.max_steps;
    want.distribution_mode = env.distribution_mode.as_deref().map(|m| m.parse().unwrap());
    want.train_levels = seeds(env.train_levels);
    want.mode = actors.mode;
    want.role = headstart_actor::Role::Rollout {
        steps: config.learner.steps_per_update / (actors.count * actors.envs),
        max_rollouts: None,
    };
    want
}

/// Plan -> command line -> what each role actually runs with: equal to the config's
/// values, key by key, for every shipped config (the one typed path from a run config
/// to the roles; `headstart plan` and the container entrypoint take the same lines).
#[test]
fn every_shipped_config_reaches_every_role_unchanged() {
    use crate::Command;
    let grpc = "grpc://127.0.0.1:1";
    let configs = shipped_configs();
    assert!(configs.len() >= 65, "only {} configs", configs.len());
    for (path, config) in &configs {
        let at = path.display();
        if let Err(error) = super::super::resolve::check_runnable(config) {
            let message = format!("{error:#}");
            assert!(message.contains("no such file"), "{at}: {message}");
        }
        // The buffer server: its TOML parses back to the planned config, which holds
        // the run's [demos] keys and sync mode.
        let server: ServerConfig = toml::from_str(&server_toml(config)).unwrap();
        assert_eq!(server, server_config(config), "{at}");
        server.check().unwrap();
        assert_eq!(server.rollouts.mode, config.actors.mode, "{at}");
        match config.table() {
            Some(table) => {
                let demos = &server.demos;
                assert_eq!(
                    (demos.capacity, demos.rank, demos.fill, demos.row_truncation),
                    (table.capacity, table.rank, table.fill, table.row_truncation),
                    "{at}"
                );
                assert_eq!(
                    (demos.w0, demos.w1, demos.w2),
                    (table.w0, table.w1, table.w2)
                );
                assert_eq!(
                    (demos.tie_break, demos.seed),
                    (table.tie_break, config.actors.seed)
                );
            }
            // No BC reads a table (PPO only): it keeps no episode and counts nothing.
            None => assert_eq!(
                server.demos,
                DemosConfig {
                    capacity: 1,
                    w1: 0.0,
                    w2: 0.0,
                    ..DemosConfig::default()
                },
                "{at}"
            ),
        }
        // The learner.
        let Command::Learner(args) = parsed(&learner_args(config, grpc)) else {
            panic!("{at}: not a learner line")
        };
        let eval = crate::cmd::learner::pretrain_eval_settings(&args).unwrap();
        let (service, _hooks) =
            crate::cmd::learner::service(args).unwrap_or_else(|e| panic!("{at}: {e:#}"));
        let learner = &config.learner;
        let mut ppo = if config.env.task.starts_with("procgen:") {
            headstart_learner::PpoConfig::procgen()
        } else {
            headstart_learner::PpoConfig::minigrid()
        };
        ppo.lr = learner.lr.unwrap_or(ppo.lr);
        ppo.epochs = learner.epochs.unwrap_or(ppo.epochs);
        ppo.minibatches = learner.minibatches.unwrap_or(ppo.minibatches);
        ppo.gamma = learner.gamma.unwrap_or(ppo.gamma);
        assert_eq!(service.learner.ppo, ppo, "{at}");
        let bc = &service.learner.bc;
        assert_eq!(
            (bc.batch_size, bc.pretrain_steps, bc.bc_batches),
            (
                learner.bc_batch_size,
                learner.pretrain_steps,
                if learner.concurrent {
                    learner.bc_batches
                } else {
                    0
                }
            ),
            "{at}"
        );
        assert_eq!(service.learner.seed, learner.seed, "{at}");
        assert_eq!(service.learner.backend, learner.backend, "{at}");
        assert_eq!(
            (
                service.steps_per_update,
                service.max_frames,
                service.updates
            ),
            (learner.steps_per_update, learner.total_frames, None),
            "{at}"
        );
        assert_eq!(service.bebold, learner.bebold.map(|c| c as f32), "{at}");
        let env = &config.env;
        let want_eval = crate::cmd::eval::PretrainEval {
            env: crate::cmd::eval::EnvSettings::parse(
                &env.task,
                env.rng.as_deref(),
                env.action_order.as_deref(),
                env.max_steps,
                env.distribution_mode.as_deref(),
            )
            .unwrap(),
            train: Some(seeds(env.train_levels)),
            test: env.test_levels.map(seeds),
            episodes: learner.pretrain_eval_episodes,
            seed: learner.seed,
        };
        assert_eq!(eval, (want_eval.episodes > 0).then_some(want_eval), "{at}");
        // Every rollout actor, over gRPC and over shm.
        for index in 0..config.actors.count {
            for shm in [None, Some("hs-1")] {
                let Command::Actor(args) = parsed(&actor_args(config, grpc, index, shm)) else {
                    panic!("{at}: not an actor line")
                };
                let actor = crate::cmd::actor::config(&args).unwrap();
                assert_eq!(actor, expected_actor(config, grpc, index, shm), "{at}");
            }
        }
        // The evaluator.
        let id = config.actors.count;
        match evaluator_args(config, grpc, id) {
            Some(line) => {
                let Command::Actor(args) = parsed(&line) else {
                    panic!("{at}: not an actor line")
                };
                let actor = crate::cmd::actor::config(&args).unwrap();
                let mut want = expected_actor(config, grpc, id, None);
                // One env, and no hand-over mode: an evaluator plays every new version
                // (rollout actors alone read `actors.mode`).
                want.num_envs = 1;
                want.mode = headstart_proto::SyncMode::default();
                want.role = headstart_actor::Role::Evaluator {
                    test_levels: seeds(env.test_levels.unwrap()),
                    episodes_per_slot: config.actors.eval_episodes,
                    max_evaluations: None,
                };
                assert_eq!(actor, want, "{at}");
            }
            None => assert_eq!(config.actors.eval_episodes, 0, "{at}"),
        }
        // The dataset submission.
        if let Some(dataset) = config.dataset() {
            let demos = config.demos.as_ref().unwrap();
            let Command::Demos(crate::cmd::demos::DemosCommand::Submit(args)) =
                parsed(&submit_args(config, grpc).expect("a config with a dataset submits it"))
            else {
                panic!("{at}: not a demos submit line")
            };
            assert_eq!(
                (args.file.as_path(), args.trajectories, &args.levels),
                (dataset, demos.trajectories, &demos.levels)
            );
        } else {
            assert_eq!(submit_args(config, grpc), None, "{at}");
        }
    }
}
