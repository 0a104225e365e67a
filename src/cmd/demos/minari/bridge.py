"""The Python half of `headstart demos import-minari` / `demos export --format minari`.

The headstart binary runs this file (embedded in it) with the interpreter it locates
(HEADSTART_PYTHON, else the .venv beside the source tree). This side only speaks Minari, with
the real `minari` package; the headstart side (task mapping, level seeds, replay, the
safetensors reader and writer) stays in Rust. They talk over a pipe (docs/datasets.md,
"Minari"): one JSON line per record, each episode's line followed by its raw arrays.

    python -c BRIDGE read PATH_OR_ID      -> dataset + episode records on stdout
    python -c BRIDGE write --out DIR      <- dataset + episode records on stdin

Exit status: 0 done, 2 the input cannot be mapped (the message names dataset, episode and
field), 3 minari (or h5py, numpy) is not installed for this interpreter.
"""

import json
import os
import sys
import warnings

try:
    import numpy as np
    import minari
    from minari.dataset.minari_storage import MinariStorage
except ImportError as error:  # the caller turns this into an install hint
    print(f"cannot import minari: {error}", file=sys.stderr)
    sys.exit(3)

IMAGE_SHAPE = (7, 7, 3)
IMAGE_BYTES = 7 * 7 * 3
# Dict observation fields that MiniGrid's image does not carry but the level does: the agent's
# direction and the mission text follow from the level seed, so replay regenerates them.
DERIVED_FIELDS = {"direction", "mission"}


class Unmappable(Exception):
    """The dataset holds something headstart's MiniGrid format cannot represent."""


def send(out, record):
    out.write(json.dumps(record).encode() + b"\n")


# ---------------------------------------------------------------------------------------
# read: Minari -> records


def resolve(path_or_id):
    """A dataset directory (holding data/metadata.json, or the data/ folder itself), else a
    dataset id under minari's root (MINARI_DATASETS_PATH, default ~/.minari/datasets; the same
    rule as minari.storage.get_dataset_path, without creating the root)."""
    if os.path.isdir(path_or_id):
        if os.path.isfile(os.path.join(path_or_id, "data", "metadata.json")):
            return os.path.join(path_or_id, "data")
        if os.path.isfile(os.path.join(path_or_id, "metadata.json")):
            return path_or_id
        raise Unmappable(f"{path_or_id}: a directory but not a Minari dataset (no data/metadata.json)")
    root = os.environ.get("MINARI_DATASETS_PATH") or os.path.join(
        os.path.expanduser("~"), ".minari", "datasets"
    )
    data = os.path.join(root, path_or_id, "data")
    if not os.path.isfile(os.path.join(data, "metadata.json")):
        raise Unmappable(
            f"{path_or_id}: neither a dataset directory nor a dataset id under the Minari root "
            f"{root} (no {os.path.join(data, 'metadata.json')}; MINARI_DATASETS_PATH sets the root)"
        )
    return data


def image_of(name, episode_id, observations, steps):
    """The (steps + 1, 7, 7, 3) uint8 image stack of one episode's observations."""
    field = "observations"
    if isinstance(observations, dict):
        unknown = sorted(set(observations) - DERIVED_FIELDS - {"image"})
        if unknown:
            raise Unmappable(
                f"{name}: episode {episode_id}: observation field {field}/{unknown[0]} has no "
                f"counterpart in headstart's MiniGrid observation (the 7x7x3 image; "
                f"{'/'.join(sorted(DERIVED_FIELDS))} are regenerated from the level)"
            )
        if "image" not in observations:
            raise Unmappable(f"{name}: episode {episode_id}: dict observations without an 'image' field")
        field, observations = "observations/image", observations["image"]
    elif not isinstance(observations, np.ndarray):
        raise Unmappable(
            f"{name}: episode {episode_id}: observations are a {type(observations).__name__}, "
            f"not an image array or a dict with an image"
        )
    shape = tuple(observations.shape)
    if observations.dtype != np.uint8 or shape[1:] != IMAGE_SHAPE:
        raise Unmappable(
            f"{name}: episode {episode_id}: field {field} is {observations.dtype} {list(shape[1:])} "
            f"per step, not MiniGrid's uint8 [7, 7, 3] partial view (ImgObsWrapper's image)"
        )
    if shape[0] != steps + 1:
        raise Unmappable(
            f"{name}: episode {episode_id}: field {field} has {shape[0]} rows for {steps} steps "
            f"(Minari stores steps + 1 observations)"
        )
    return observations


def read(path_or_id, out):
    data_path = resolve(path_or_id)
    name = os.path.dirname(data_path) if os.path.basename(data_path) == "data" else data_path
    try:
        storage = MinariStorage.read(data_path)
    except Exception as error:  # minari's own message says what is wrong with the files
        raise Unmappable(f"{name}: minari cannot read the dataset: {error}") from error
    meta = MinariStorage.read_raw_metadata(data_path)
    env_spec = json.loads(meta["env_spec"]) if meta.get("env_spec") else None
    registered_kwargs = None
    if env_spec is not None:
        import gymnasium as gym
        try:
            import minigrid  # noqa: F401  (registers the MiniGrid ids)
            registered_kwargs = gym.spec(env_spec["id"]).kwargs
        except Exception:
            registered_kwargs = None  # not a registered MiniGrid id: the caller refuses it
    send(out, {
        "kind": "dataset",
        "dataset": name,
        "dataset_id": meta.get("dataset_id"),
        "minari_version": meta.get("minari_version"),
        "env_spec": env_spec,
        "registered_kwargs": registered_kwargs,
        "action_space": meta.get("action_space"),
        "total_episodes": storage.total_episodes,
    })
    indices = range(storage.total_episodes)
    for episode, attrs in zip(storage.get_episodes(indices), storage.get_episode_metadata(indices)):
        episode_id = episode["id"]
        rewards = np.asarray(episode["rewards"])
        steps = len(rewards)
        fields = {k: np.asarray(episode[k]) for k in ("actions", "terminations", "truncations")}
        if steps == 0:
            raise Unmappable(f"{name}: episode {episode_id}: an episode without steps")
        for key, values in fields.items():
            if values.shape != (steps,):
                raise Unmappable(
                    f"{name}: episode {episode_id}: field {key} has shape {list(values.shape)}, "
                    f"expected [{steps}] (one per reward)"
                )
        actions = fields["actions"]
        if not np.issubdtype(actions.dtype, np.integer) or actions.min() < 0 or actions.max() > 6:
            raise Unmappable(
                f"{name}: episode {episode_id}: field actions must be MiniGrid's discrete actions 0..6, "
                f"found {actions.dtype} in [{actions.min()}, {actions.max()}]"
            )
        if not (np.issubdtype(rewards.dtype, np.floating) or np.issubdtype(rewards.dtype, np.integer)):
            raise Unmappable(f"{name}: episode {episode_id}: field rewards is {rewards.dtype}, not numeric")
        ended = fields["terminations"] | fields["truncations"]
        if ended[:-1].any():
            step = int(np.flatnonzero(ended[:-1])[0])
            raise Unmappable(
                f"{name}: episode {episode_id}: field terminations/truncations marks an end at step "
                f"{step} of {steps}: one Minari episode holds more than one env episode"
            )
        image = image_of(name, episode_id, episode["observations"], steps)
        seed = attrs.get("seed")
        send(out, {
            "kind": "episode",
            "id": int(episode_id),
            "seed": None if seed is None else int(seed),
            "steps": steps,
            "terminated": bool(fields["terminations"][-1]),
            "truncated": bool(fields["truncations"][-1]),
        })
        # The observation each action was taken in; Minari's extra final one is not stored
        # by headstart's format (docs/datasets.md).
        out.write(np.ascontiguousarray(image[:steps]).tobytes())
        out.write(actions.astype(np.uint8).tobytes())
        out.write(rewards.astype("<f4").tobytes())
    send(out, {"kind": "end"})
    out.flush()


# ---------------------------------------------------------------------------------------
# write: records -> Minari


def read_exact(stream, size):
    data = stream.read(size)
    if len(data) != size:
        raise EOFError(f"the pipe closed after {len(data)} of {size} bytes")
    return data


def episodes_from(stream):
    from minari.data_collector.episode_buffer import EpisodeBuffer

    while True:
        record = json.loads(stream.readline())
        if record["kind"] == "end":
            return
        steps = record["steps"]
        obs = np.frombuffer(read_exact(stream, (steps + 1) * IMAGE_BYTES), np.uint8)
        actions = np.frombuffer(read_exact(stream, steps), np.uint8).astype(np.int64)
        rewards = np.frombuffer(read_exact(stream, steps * 8), "<f8")
        terminations = np.zeros(steps, bool)
        truncations = np.zeros(steps, bool)
        terminations[-1] = record["terminated"]
        truncations[-1] = record["truncated"]
        yield EpisodeBuffer(
            id=record["index"],
            seed=record["seed"],
            observations=obs.reshape((steps + 1,) + IMAGE_SHAPE),
            actions=actions,
            rewards=rewards,
            terminations=terminations,
            truncations=truncations,
            infos={},
        )


def write(out_dir, stdin, out):
    import shutil
    import gymnasium as gym
    import minigrid  # noqa: F401  (registers the MiniGrid ids)
    from minigrid.wrappers import ImgObsWrapper

    header = json.loads(stdin.readline())
    out_dir = os.path.abspath(out_dir)
    dataset_id = header["dataset_id"]
    # Minari writes <root>/<dataset id>; build it under a scratch root beside DIR and rename it
    # into place at the end, so a failure leaves nothing at DIR.
    scratch = os.path.join(os.path.dirname(out_dir), f".{os.path.basename(out_dir)}.partial-{os.getpid()}")
    os.makedirs(scratch)
    try:
        os.environ["MINARI_DATASETS_PATH"] = scratch
        env = ImgObsWrapper(gym.make(header["env_id"]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # minari warns about every optional field left out
            dataset = minari.create_dataset_from_buffers(
                dataset_id=dataset_id,
                buffer=[],
                env=env,
                algorithm_name=header["algorithm_name"],
                description=header["description"],
                jpeg_encoding=False,
            )
        batch = []
        for episode in episodes_from(stdin):
            batch.append(episode)
            if len(batch) == 64:
                dataset.storage.update_episodes(batch)
                batch = []
        if batch:
            dataset.storage.update_episodes(batch)
        summary = {"out": out_dir, "dataset_id": dataset_id,
                   "episodes": dataset.storage.total_episodes, "steps": dataset.storage.total_steps}
        os.rename(os.path.join(scratch, dataset_id), out_dir)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    send(out, summary)
    out.flush()


def main(argv):
    out = sys.stdout.buffer
    try:
        if len(argv) == 2 and argv[0] == "read":
            read(argv[1], out)
        elif len(argv) == 3 and argv[0] == "write" and argv[1] == "--out":
            write(argv[2], sys.stdin.buffer, out)
        else:
            print(f"usage: read PATH_OR_ID | write --out DIR (got {argv})", file=sys.stderr)
            return 2
    except Unmappable as error:
        print(error, file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 1  # the headstart side stopped reading: it reports why
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
