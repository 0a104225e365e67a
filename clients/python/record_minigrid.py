"""Records episodes from a gymnasium MiniGrid env and submits them as demonstrations.

    python record_minigrid.py --server HOST:PORT --env MiniGrid-DoorKey-5x5-v0 \
        --episodes 5 [--seed 0] [--policy random] [--max-steps N]

The built-in policy is uniformly random (seeded); use `headstart_client.MiniGridRecorder`
with your own policy function for anything smarter. Prints {"accepted": N, "rows": R}.
"""

import argparse
import json
import sys

import grpc
import numpy as np

import headstart_client as hc


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--server", required=True)
    parser.add_argument("--env", required=True)
    parser.add_argument("--episodes", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-steps", type=int, default=None)
    parser.add_argument("--token", default=None)
    args = parser.parse_args()
    recorder = hc.MiniGridRecorder(args.env, max_steps=args.max_steps)
    rng = np.random.default_rng(args.seed)
    num_actions = int(recorder.env.action_space.n)
    episodes = [
        recorder.record(args.seed + i, lambda _obs: rng.integers(num_actions))
        for i in range(args.episodes)
    ]
    try:
        ack = hc.submit_demos(hc.connect(args.server, args.token), episodes)
    except grpc.RpcError as error:
        print(f"error: SubmitDemos: {error.code().name}: {error.details()}", file=sys.stderr)
        return 2 if error.code() == grpc.StatusCode.INVALID_ARGUMENT else 1
    print(json.dumps({"accepted": ack.accepted, "rows": ack.rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
