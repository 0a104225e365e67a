"""Streams a headstart demo dataset to a buffer server's SubmitDemos.

    python submit_demos.py --server HOST:PORT FILE.safetensors [--token T]

Prints {"accepted": N, "rows": R} on success. Exit codes: 0 accepted, 2 rejected
(INVALID_ARGUMENT, UNAUTHENTICATED, unreadable file), 1 any other failure.
"""

import argparse
import json
import os
import sys

import grpc

import headstart_client as hc


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--server", required=True, help="HOST:PORT of the buffer server")
    parser.add_argument("--token", default=os.environ.get("HEADSTART_TOKEN"))
    parser.add_argument("file")
    args = parser.parse_args()
    try:
        episodes = hc.episodes_from_dataset(args.file)
        first = next(episodes, None)
        if first is None:
            print(f"error: {args.file} holds no episodes", file=sys.stderr)
            return 2
        stub = hc.connect(args.server, args.token)

        def stream():
            yield first
            yield from episodes

        ack = hc.submit_demos(stub, stream())
    except (OSError, ValueError, KeyError) as error:
        print(f"error: {args.file}: {error}", file=sys.stderr)
        return 2
    except grpc.RpcError as error:
        print(f"error: SubmitDemos: {error.code().name}: {error.details()}", file=sys.stderr)
        bad = (grpc.StatusCode.INVALID_ARGUMENT, grpc.StatusCode.UNAUTHENTICATED)
        return 2 if error.code() in bad else 1
    print(json.dumps({"file": args.file, "accepted": ack.accepted, "rows": ack.rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
