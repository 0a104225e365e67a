"""Generates the grpcio stubs of proto/headstart.proto into clients/python/_generated/.

Run directly (`python gen_stubs.py`) or let `headstart_client.load_stubs()` do it on import
when the stubs are missing or older than the .proto.
"""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
PROTO_DIR = os.path.normpath(os.path.join(HERE, "..", "..", "proto"))
PROTO = os.path.join(PROTO_DIR, "headstart.proto")
OUT = os.path.join(HERE, "_generated")


def generate() -> str:
    """Runs grpc_tools.protoc; returns the output directory."""
    from grpc_tools import protoc

    os.makedirs(OUT, exist_ok=True)
    args = [
        "grpc_tools.protoc",
        f"-I{PROTO_DIR}",
        f"--python_out={OUT}",
        f"--grpc_python_out={OUT}",
        PROTO,
    ]
    if protoc.main(args) != 0:
        raise RuntimeError(f"grpc_tools.protoc failed on {PROTO}")
    return OUT


def stale() -> bool:
    generated = os.path.join(OUT, "headstart_pb2_grpc.py")
    return not os.path.exists(generated) or os.path.getmtime(generated) < os.path.getmtime(PROTO)


if __name__ == "__main__":
    print(generate())
    sys.exit(0)
