"""A small grpcio client for headstart's buffer server.

- `connect(server, token=None)`: a `BufferServerStub` (64 MiB message limits, optional
  bearer token on every call).
- `episodes_from_dataset(path)`: the episodes of a headstart demo dataset (safetensors)
  as `headstart.v1.Episode` messages, one at a time.
- `submit_demos(stub, episodes)`: streams episodes to SubmitDemos; returns the ack.
- `MiniGridRecorder`: records episodes from a gymnasium MiniGrid env (any policy) as
  Episode messages, for submitting demonstrations from Python.

Stubs are generated from proto/headstart.proto by gen_stubs.py (on first use).
"""

import json
import os
import sys

import gen_stubs

MAX_MESSAGE_BYTES = 64 << 20

if gen_stubs.stale():
    gen_stubs.generate()
sys.path.insert(0, gen_stubs.OUT)

import grpc  # noqa: E402
import numpy as np  # noqa: E402

import headstart_pb2 as pb  # noqa: E402
import headstart_pb2_grpc as pb_grpc  # noqa: E402

_RNG = {"numpy": pb.RNG_BACKEND_NUMPY, "gym021": pb.RNG_BACKEND_GYM021, "procgen": pb.RNG_BACKEND_PROCGEN}
_ORDER = {
    "upstream": pb.ACTION_ORDER_UPSTREAM,
    "paper": pb.ACTION_ORDER_PAPER,
    "procgen": pb.ACTION_ORDER_PROCGEN,
}
_SOURCE = {
    "bot": pb.EPISODE_SOURCE_BOT,
    "import": pb.EPISODE_SOURCE_IMPORT,
    "online": pb.EPISODE_SOURCE_ONLINE,
    "random": pb.EPISODE_SOURCE_RANDOM,
}


class _Token(grpc.UnaryUnaryClientInterceptor, grpc.StreamUnaryClientInterceptor):
    def __init__(self, token):
        self._metadata = ("authorization", f"Bearer {token}")

    def _with(self, details):
        metadata = list(details.metadata or []) + [self._metadata]
        return details._replace(metadata=metadata)

    def intercept_unary_unary(self, continuation, details, request):
        return continuation(self._with(details), request)

    def intercept_stream_unary(self, continuation, details, request_iterator):
        return continuation(self._with(details), request_iterator)


def connect(server: str, token: str | None = None) -> pb_grpc.BufferServerStub:
    """`server` is HOST:PORT (a grpc:// prefix is accepted)."""
    target = server.removeprefix("grpc://")
    options = [
        ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
        ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
    ]
    channel = grpc.insecure_channel(target, options=options)
    if token:
        channel = grpc.intercept_channel(channel, _Token(token))
    return pb_grpc.BufferServerStub(channel)


def episodes_from_dataset(path: str):
    """Yields the dataset's episodes as Episode messages (obs read per episode)."""
    from safetensors import safe_open

    with safe_open(path, framework="np") as f:
        meta = f.metadata() or {}
        if meta.get("format") != "headstart-demos":
            raise ValueError(f"{path}: not a headstart demo dataset (format={meta.get('format')!r})")
        shape = json.loads(meta["obs_shape"])
        lengths = f.get_tensor("episode_lengths").astype(np.int64)
        seeds = f.get_tensor("level_seeds")
        obs_slice = f.get_slice("obs")
        actions = f.get_tensor("actions")
        rewards = f.get_tensor("rewards")
        header = dict(
            env_id=meta["env_id"],
            rng=_RNG.get(meta.get("rng_backend", ""), pb.RNG_BACKEND_UNSPECIFIED),
            action_order=_ORDER.get(meta.get("action_order", ""), pb.ACTION_ORDER_UNSPECIFIED),
            obs_spec=pb.ObsSpec(shape=shape, dtype=pb.OBS_DTYPE_U8),
            source=_SOURCE.get(meta.get("source", ""), pb.EPISODE_SOURCE_OFFLINE),
        )
        start = 0
        for length, seed in zip(lengths, seeds):
            end = start + int(length)
            obs = np.ascontiguousarray(obs_slice[start:end], dtype=np.uint8)
            ep_rewards = rewards[start:end].astype(np.float32)
            yield pb.Episode(
                level_seed=int(seed),
                observations=obs.tobytes(),
                actions=actions[start:end].astype(np.uint8).tobytes(),
                rewards=ep_rewards.tolist(),
                terminated=bool(ep_rewards.sum() > 0),
                **header,
            )
            start = end


def submit_demos(stub: pb_grpc.BufferServerStub, episodes) -> pb.SubmitAck:
    """Streams `episodes` (an iterable of Episode) to SubmitDemos: all accepted or none."""
    return stub.SubmitDemos(iter(episodes))


class MiniGridRecorder:
    """Records episodes of a gymnasium MiniGrid env as Episode messages.

    The observation is the env's 7x7x3 `image` in MiniGrid's own [x][y][c] layout (the
    layout headstart's envs and datasets use); actions use MiniGrid's upstream numbering.
    """

    def __init__(self, env_id: str, max_steps: int | None = None):
        import gymnasium as gym
        import minigrid  # noqa: F401  (registers the MiniGrid envs)

        kwargs = {} if max_steps is None else {"max_steps": max_steps}
        self.env_id = env_id
        self.env = gym.make(env_id, **kwargs)

    def record(self, seed: int, policy) -> pb.Episode:
        """Plays level `seed` with `policy(obs_dict) -> action` until the episode ends."""
        obs, _ = self.env.reset(seed=seed)
        images, actions, rewards = [], [], []
        terminated = truncated = False
        while not (terminated or truncated):
            action = int(policy(obs))
            images.append(np.asarray(obs["image"], dtype=np.uint8))
            obs, reward, terminated, truncated, _ = self.env.step(action)
            actions.append(action)
            rewards.append(float(reward))
        return pb.Episode(
            env_id=self.env_id,
            level_seed=seed,
            rng=pb.RNG_BACKEND_NUMPY,
            action_order=pb.ACTION_ORDER_UPSTREAM,
            obs_spec=pb.ObsSpec(shape=list(images[0].shape), dtype=pb.OBS_DTYPE_U8),
            observations=np.stack(images).tobytes(),
            actions=bytes(actions),
            rewards=rewards,
            terminated=terminated,
            truncated=truncated,
            source=pb.EPISODE_SOURCE_OFFLINE,
        )


def stats(stub: pb_grpc.BufferServerStub) -> dict:
    reply = stub.Stats(pb.StatsRequest())
    return {
        "episodes": reply.demo_episodes,
        "rows": reply.demo_rows,
        "levels": reply.demo_levels,
        "mean_return": reply.demo_mean_return,
        "mean_length": reply.demo_mean_length,
    }


__all__ = [
    "MiniGridRecorder",
    "connect",
    "episodes_from_dataset",
    "pb",
    "stats",
    "submit_demos",
]

if os.environ.get("HEADSTART_CLIENT_DEBUG"):
    print(f"headstart_client: stubs in {gen_stubs.OUT}", file=sys.stderr)
