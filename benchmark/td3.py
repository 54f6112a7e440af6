"""Benchmark of vlbirl_td3.py (not a test): learning from the shipped demonstrations at a reduced budget, and the
cost of the IRL part as the ratio of its SPS to plain TD3's (collect_experts.py) on the same env in the same run.

    python benchmark/td3.py                                  # InvertedPendulum-v4 30k steps, Hopper-v4 100k steps
    python benchmark/td3.py --envs InvertedPendulum-v4 --steps 30000 --seeds 1 2 3

Every run writes its own runs/ folder and summary.json; this script prints them as one markdown table.
"""

import json
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field

import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass
class Args:
    envs: list[str] = field(default_factory=lambda: ["InvertedPendulum-v4", "Hopper-v4"])
    """environments, each learned from experts/{env}.npz"""
    steps: list[int] = field(default_factory=lambda: [30_000, 100_000])
    """env steps of each environment's VLB-IRL run (one number per env)"""
    seeds: list[int] = field(default_factory=lambda: [1])
    """seeds of the learning runs"""
    learning_starts: int = 10_000
    """random steps before the first update, in every run"""
    sps_env: str = "Hopper-v4"
    """environment of the SPS comparison"""
    sps_steps: int = 15_000
    """env steps of each SPS run (the first --learning-starts of them random)"""
    runs_dir: str = "runs/benchmark"
    """where the runs' folders go"""
    extra: str = ""
    """extra flags for vlbirl_td3.py, e.g. "--optimality reward" """


def run(cmd: list[str]) -> str:
    print("$", " ".join(cmd), flush=True)
    env = {**os.environ, "PYTHONWARNINGS": "ignore::DeprecationWarning"}
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return proc.stdout


def summary_of(stdout: str) -> dict:
    run_dir = re.search(r"^run folder: (.+)$", stdout, re.M).group(1)
    with open(os.path.join(ROOT, run_dir, "summary.json")) as f:
        return json.load(f)


if __name__ == "__main__":
    args = tyro.cli(Args)
    assert len(args.steps) == len(args.envs), "--steps needs one number per --envs"
    py = sys.executable
    rows = []
    for env_id, steps in zip(args.envs, args.steps, strict=True):
        for seed in args.seeds:
            start = time.time()
            out = run(
                [
                    py,
                    "vlbirl_td3.py",
                    "--env-id",
                    env_id,
                    "--total-timesteps",
                    str(steps),
                    "--seed",
                    str(seed),
                    "--learning-starts",
                    str(args.learning_starts),
                    "--runs-dir",
                    args.runs_dir,
                    *args.extra.split(),
                ]
            )
            s = summary_of(out)
            s["wall_min"] = (time.time() - start) / 60
            rows.append(s)

    # The cost of IRL: the same env, network sizes, learning rate, steps and gradient steps, with and without it.
    with tempfile.TemporaryDirectory() as tmp:
        steps = str(args.sps_steps)
        plain = run(
            [
                py,
                "collect_experts.py",
                "--env-id",
                args.sps_env,
                "--total-timesteps",
                steps,
                "--learning-starts",
                str(args.learning_starts),
                "--hidden-sizes",
                "400",
                "300",
                "--learning-rate",
                "1e-3",
                "--eval-freq",
                steps,
                "--eval-episodes",
                "1",
                "--num-episodes",
                "1",
                "--output",
                os.path.join(tmp, "d.npz"),
                "--runs-dir",
                os.path.join(tmp, "runs"),
            ]
        )
        plain_sps = float(re.search(r"at SPS (\d+)", plain).group(1))
    irl = summary_of(
        run(
            [
                py,
                "vlbirl_td3.py",
                "--env-id",
                args.sps_env,
                "--total-timesteps",
                steps,
                "--learning-starts",
                str(args.learning_starts),
                "--eval-freq",
                steps,
                "--eval-episodes",
                "1",
                "--final-eval-episodes",
                "1",
                "--runs-dir",
                args.runs_dir,
            ]
        )
    )

    print(
        "\n| env | seed | steps | eval return (50 ep.) | best eval | expert | random | normalized | ILE | SPS | wall (min) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for s in rows:
        print(
            f"| {s['env_id']} | {s['seed']} | {s['total_timesteps']} | {s['eval_return_mean']:.1f} +- "
            f"{s['eval_return_std']:.1f} | {s['best_eval_return']:.1f} | {s['expert_return_mean']:.1f} | "
            f"{s['random_return_mean']:.1f} | {s['normalized_score']:.3f} | {s['ile']:.1f} | {s['sps']:.0f} | "
            f"{s['wall_min']:.1f} |"
        )
    print(f"\nSPS on {args.sps_env}, {args.sps_steps} steps ({args.learning_starts} random), TD3 [400,300], one thread:")
    print(
        f"plain TD3 (collect_experts.py): {plain_sps:.0f}   VLB-IRL TD3 (vlbirl_td3.py): {irl['sps']:.0f}   "
        f"ratio {irl['sps'] / plain_sps:.2f}"
    )
