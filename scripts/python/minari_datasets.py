"""The real `minari` package as headstart's peer in tests/minari.rs.

    collect ROOT ID --env ENV --episodes N --seed S [--seeding explicit|first]
                                                       DataCollector around ImgObsWrapper(env),
                                                       a seeded random policy; reset(seed=S+i),
                                                       or seed S first and no seed after
    dict ROOT ID --env ENV --episodes N --seed S [--extra-field]
                                                       dict observations (image, direction,
                                                       mission) written with
                                                       create_dataset_from_buffers
    cartpole ROOT ID                                   a non-MiniGrid dataset
    check-export ROOT ID --source F.safetensors        minari.load_dataset(ID) under ROOT:
                                                       shapes, values against F, and a replay of
                                                       every episode in minigrid itself

Each prints one JSON line; a failed check raises (non-zero exit, the reason on stderr).
"""

import argparse
import json
import os
import warnings

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid ids)
import numpy as np
from minigrid.wrappers import ImgObsWrapper

warnings.simplefilter("ignore")  # minari warns about every optional metadata field

# headstart's action numbering in files marked action_order=paper -> minigrid's numbering
# (paper: 3 toggle, 4 pickup, 5 drop; upstream: 3 pickup, 4 drop, 5 toggle).
PAPER_TO_UPSTREAM = np.array([0, 1, 2, 5, 3, 4, 6], np.uint8)


def use_root(root):
    os.environ["MINARI_DATASETS_PATH"] = os.path.abspath(root)
    import minari
    return minari


def random_action(rng, n):
    # Half the time forward, so a random walk on a small task sometimes reaches the goal and
    # the dataset holds both terminated and truncated episodes.
    return 2 if rng.random() < 0.5 else int(rng.integers(n))


def collect(args):
    minari = use_root(args.root)
    env = minari.DataCollector(ImgObsWrapper(gym.make(args.env)), record_infos=False)
    rng = np.random.default_rng(args.seed)
    ends = {"terminated": 0, "truncated": 0}
    for episode in range(args.episodes):
        if args.seeding == "explicit" or episode == 0:
            env.reset(seed=args.seed + episode)
        else:  # "first": later episodes continue the env's generator, and with minari's
            # autoseed (a random 64-bit seed it records) turned off no seed is recorded
            env.reset(options={"minari_autoseed": False})
        while True:
            _, _, terminated, truncated, _ = env.step(random_action(rng, 7))
            if terminated or truncated:
                ends["terminated" if terminated else "truncated"] += 1
                break
    dataset = env.create_dataset(dataset_id=args.id, algorithm_name="random", author="headstart tests",
                                 author_email="tests@headstart.invalid", code_permalink="tests/minari.rs",
                                 description="tests/minari.rs")
    seeds = [m.get("seed") for m in dataset.storage.get_episode_metadata(range(dataset.total_episodes))]
    print(json.dumps({"episodes": dataset.total_episodes, "steps": dataset.total_steps, "seeds": seeds, **ends}))


def dict_dataset(args):
    minari = use_root(args.root)
    from minari.data_collector.episode_buffer import EpisodeBuffer

    env = gym.make(args.env)
    spaces = {
        "image": env.observation_space["image"],
        "direction": env.observation_space["direction"],
        "mission": gym.spaces.Text(max_length=200),
    }
    if args.extra_field:
        spaces["carrying"] = gym.spaces.Discrete(11)
    rng = np.random.default_rng(args.seed)
    buffers = []
    for episode in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + episode)
        steps = {k: [] for k in ("obs", "actions", "rewards", "terminations", "truncations")}
        steps["obs"].append(obs)
        while True:
            action = random_action(rng, 7)
            obs, reward, terminated, truncated, _ = env.step(action)
            for key, value in zip(steps, (obs, action, reward, terminated, truncated)):
                steps[key].append(value)
            if terminated or truncated:
                break
        observations = {
            "image": np.stack([o["image"] for o in steps["obs"]]),
            "direction": np.array([o["direction"] for o in steps["obs"]], np.int64),
            "mission": [o["mission"] for o in steps["obs"]],
        }
        if args.extra_field:
            observations["carrying"] = np.zeros(len(steps["obs"]), np.int64)
        buffers.append(EpisodeBuffer(
            id=episode, seed=args.seed + episode, observations=observations,
            actions=np.array(steps["actions"], np.int64), rewards=np.array(steps["rewards"], np.float64),
            terminations=np.array(steps["terminations"]), truncations=np.array(steps["truncations"]),
            infos={}))
    dataset = minari.create_dataset_from_buffers(
        dataset_id=args.id, buffer=buffers, env=args.env, observation_space=gym.spaces.Dict(spaces),
        action_space=env.action_space, algorithm_name="random", description="tests/minari.rs")
    print(json.dumps({"episodes": dataset.total_episodes, "steps": dataset.total_steps}))


def cartpole(args):
    minari = use_root(args.root)
    env = minari.DataCollector(gym.make("CartPole-v1"), record_infos=False)
    env.reset(seed=1)
    for _ in range(20):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    dataset = env.create_dataset(dataset_id=args.id, algorithm_name="random", description="tests/minari.rs")
    print(json.dumps({"episodes": dataset.total_episodes}))


def check_export(args):
    from safetensors import safe_open
    from safetensors.numpy import load_file

    minari = use_root(args.root)
    dataset = minari.load_dataset(args.id)
    source = load_file(args.source)
    meta = safe_open(args.source, framework="np").metadata()
    starts = np.concatenate([[0], np.cumsum(source["episode_lengths"].astype(np.int64))])
    assert dataset.total_episodes == len(source["episode_lengths"]), (dataset.total_episodes,)
    assert dataset.total_steps == int(starts[-1]), (dataset.total_steps, starts[-1])
    assert dataset.spec.env_spec.id == meta["env_id"], dataset.spec.env_spec
    to_upstream = PAPER_TO_UPSTREAM if meta["action_order"] == "paper" else np.arange(7, dtype=np.uint8)
    # The stored env_spec is the task wrapped in ImgObsWrapper; dataset.recover_environment()
    # cannot rebuild that wrapper (it records no constructor arguments), so build it here.
    assert [w.name for w in dataset.spec.env_spec.additional_wrappers] == ["ImgObsWrapper"]
    env = ImgObsWrapper(gym.make(dataset.spec.env_spec.id))
    seeds = dataset.storage.get_episode_metadata(range(dataset.total_episodes))
    ends = {"terminated": 0, "truncated": 0}
    for e, (episode, attrs) in enumerate(zip(dataset.iterate_episodes(), seeds)):
        lo, hi = starts[e], starts[e + 1]
        steps = int(hi - lo)
        assert episode.observations.shape == (steps + 1, 7, 7, 3), episode.observations.shape
        assert episode.observations.dtype == np.uint8
        assert episode.actions.shape == (steps,) and episode.rewards.shape == (steps,)
        assert attrs["seed"] == int(source["level_seeds"][e]), (e, attrs)
        assert np.array_equal(episode.observations[:steps], source["obs"][lo:hi]), e
        assert np.array_equal(episode.actions, to_upstream[source["actions"][lo:hi]]), e
        assert np.array_equal(episode.rewards.astype(np.float32), source["rewards"][lo:hi]), e
        # The episode as minigrid itself plays it: every observation (the final one too),
        # reward (float64, bit for bit) and where and how it ends.
        obs, _ = env.reset(seed=attrs["seed"])
        assert np.array_equal(obs, episode.observations[0]), e
        for t, action in enumerate(episode.actions):
            obs, reward, terminated, truncated, _ = env.step(int(action))
            assert np.array_equal(obs, episode.observations[t + 1]), (e, t)
            assert reward == episode.rewards[t], (e, t, reward, episode.rewards[t])
            assert terminated == episode.terminations[t] and truncated == episode.truncations[t], (e, t)
        assert terminated or truncated, e
        ends["terminated" if terminated else "truncated"] += 1
    print(json.dumps({"episodes": dataset.total_episodes, "steps": dataset.total_steps,
                      "env_id": dataset.spec.env_spec.id, **ends}))


def main():
    parser = argparse.ArgumentParser()
    commands = parser.add_subparsers(dest="command", required=True)
    for name in ("collect", "dict", "cartpole", "check-export"):
        command = commands.add_parser(name)
        command.add_argument("root")
        command.add_argument("id")
        if name in ("collect", "dict"):
            command.add_argument("--env", required=True)
            command.add_argument("--episodes", type=int, required=True)
            command.add_argument("--seed", type=int, required=True)
        if name == "collect":
            command.add_argument("--seeding", choices=["explicit", "first"], default="explicit")
        if name == "dict":
            command.add_argument("--extra-field", action="store_true")
        if name == "check-export":
            command.add_argument("--source", required=True)
    args = parser.parse_args()
    {"collect": collect, "dict": dict_dataset, "cartpole": cartpole, "check-export": check_export}[args.command](args)


if __name__ == "__main__":
    main()
