"""Print experts/README.md's table of the shipped demonstrations, read from experts/*.npz and their metadata.

python benchmark/expert_table.py
"""

import glob
import json
import os

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The experts' returns in the paper (Tables 1 to 3; optimal, then noisy: Assistive Gym has no noisy experts)
PAPER = {
    "LunarLander": (266.67, 240.60),
    "Hopper": (3606.22, 2409.77),
    "Walker2d": (4835.76, 3873.86),
    "HalfCheetah": (9714.77, 2948.79),
    "Ant": (5547.41, 4588.19),
    "FeedingSawyer": (117.74, None),
    "BedBathingSawyer": (67.60, None),
    "ScratchItchSawyer": (61.64, None),
}

if __name__ == "__main__":
    columns = ["file", "expert", "training steps", "training wall time", "episodes", "return (mean +- std)"]
    columns += ["task success", "paper's expert", "size"]
    print("| " + " | ".join(columns) + " |")
    print("|" + " --- |" * len(columns))
    for path in sorted(glob.glob(os.path.join(ROOT, "experts", "*.npz"))):
        with np.load(path, allow_pickle=False) as f:
            meta, returns = json.loads(str(f["meta"])), f["episode_returns"]
            success = f"{f['episode_success'].mean():.2f}" if "episode_success" in f.files else "-"  # Assistive Gym
        noisy = path.endswith("-noisy.npz")
        paper = PAPER.get(meta["env_id"].split("-")[0])
        paper_text = f"{paper[noisy]:.2f}" if paper and paper[noisy] is not None else "-"
        wall_text = f"{meta['training_wall_time_s'] / 60:.1f} min"
        print(
            f"| `experts/{os.path.basename(path)}` | {meta['algo'].upper()} | {meta['training_steps']:,} | {wall_text} | "
            f"{len(returns)} | {returns.mean():.2f} +- {returns.std():.2f} | {success} | {paper_text} | "
            f"{os.path.getsize(path) / 1e6:.2f} MB |"
        )
