"""Reads a run folder's TensorBoard event files with TensorBoard's own loader and prints
every scalar as one JSON line {"tag", "step", "value"} (tests/train.rs compares them with
metrics.jsonl)."""

import json
import sys

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def main() -> None:
    run_dir = sys.argv[1]
    accumulator = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    accumulator.Reload()
    for tag in sorted(accumulator.Tags()["scalars"]):
        for event in accumulator.Scalars(tag):
            print(json.dumps({"tag": tag, "step": event.step, "value": event.value}))


if __name__ == "__main__":
    main()
