"""Do two runs give the same numbers? The check that a refactor changes none (issue 35's fixed short runs).

    python benchmark/same_numbers.py RUN_BEFORE RUN_AFTER

Compares every number of the two summary.json files and every point of every TensorBoard scalar for equality, but
those that time a run (wall time, SPS) or name what made it (provenance, arguments); prints what differs and exits 1
if anything does. A tag or a key that only one run has is listed, not counted as a difference.
"""

import argparse
import json
import math
import os
import sys

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

TIMING = {"sps", "wall_time_s", "charts/SPS"}
NOT_NUMBERS = {"provenance", "resumed_provenance", "args", "env_id"}


def numbers(run_dir: str) -> dict[str, float]:
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    return {k: v for k, v in summary.items() if k not in TIMING | NOT_NUMBERS and isinstance(v, int | float)}


def scalars(run_dir: str) -> dict[str, list[tuple[int, float]]]:
    events = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    events.Reload()
    tags = [tag for tag in events.Tags()["scalars"] if tag not in TIMING]
    return {tag: [(e.step, None if math.isnan(e.value) else e.value) for e in events.Scalars(tag)] for tag in tags}


def same(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


def only_in_one(before: dict, after: dict, what: str) -> list[str]:
    return [f"{what} only {side}: {', '.join(sorted(keys))}" for side, keys in (("before", before.keys() - after.keys()),
            ("after", after.keys() - before.keys())) if keys]  # fmt: skip


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", metavar="RUN_BEFORE")
    parser.add_argument("after", metavar="RUN_AFTER")
    cli = parser.parse_args()
    nb, na, sb, sa = numbers(cli.before), numbers(cli.after), scalars(cli.before), scalars(cli.after)
    keys, tags = sorted(nb.keys() & na.keys()), sorted(sb.keys() & sa.keys())
    differ = [f"summary {k}: {nb[k]} -> {na[k]}" for k in keys if not same(nb[k], na[k])]
    differ += [f"scalar {tag} differs" for tag in tags if sb[tag] != sa[tag]]  # (step, value) at every point, NaN as None
    print(f"summary numbers in both: {len(keys)}; scalar tags in both: {len(tags)}, {sum(len(sb[t]) for t in tags)} points")
    print("\n".join(only_in_one(nb, na, "summary keys") + only_in_one(sb, sa, "scalar tags")))
    print("\n".join(differ) if differ else "no number differs")
    sys.exit(1 if differ else 0)
