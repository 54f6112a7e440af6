"""Benchmark (not a test): collect_experts.py's off-policy training with the env in-process and with --async-env.

    python benchmark/async_env.py                                   # FeedingSawyer-v1, SAC [512,512]: about 6 min
    python benchmark/async_env.py --env-id Hopper-v4 --algo td3

Both variants run the same steps with the same seed (they train bit-identically, tests/test_sac.py), interleaved
over --rounds, each on one torch thread. SPS is that of the learning phase: the steps between the first progress
line after learning starts and the last, over their wall time (collect_experts.py's own progress lines). With
--async-env the env's physics runs in a second process while the learner updates, so the gain needs a free core:
measure on an otherwise idle machine.
"""

import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass

import numpy as np
import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass
class Args:
    env_id: str = "FeedingSawyer-v1"
    """the env to train on (an Assistive Gym id needs the Assistive Gym venv, docs/assistive_gym.md)"""
    algo: str = "sac"
    """td3 or sac"""
    learning_starts: int = 200
    """random steps before the first update (not timed)"""
    steps: int = 1000
    """timed learning steps of each run"""
    log_freq: int = 200
    """steps between collect_experts.py's progress lines, each one SPS sample"""
    rounds: int = 2
    """interleaved rounds of the two variants"""


def learning_sps(args: Args, async_env: bool, out: str) -> float:
    """The median of the run's progress-line SPS, over the lines after the first update."""
    flags = ["--env-id", args.env_id, "--algo", args.algo, "--learning-starts", str(args.learning_starts)]
    flags += ["--total-timesteps", str(args.learning_starts + args.steps), "--log-freq", str(args.log_freq)]
    flags += ["--eval-freq", str(10 * (args.learning_starts + args.steps)), "--eval-episodes", "1", "--num-episodes", "1"]
    flags += ["--runs-dir", os.path.join(out, "runs"), "--output", os.path.join(out, f"{async_env}.npz"), "--overwrite"]
    proc = subprocess.run(
        [sys.executable, os.path.join(ROOT, "collect_experts.py"), *flags, *(["--async-env"] if async_env else [])],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        sys.exit(f"error: collect_experts.py failed: {proc.stderr.strip().splitlines()[-1]}")
    lines = re.findall(r"step\s+(\d+)/\d+\s+SPS\s+(\d+)", proc.stdout)
    sps = [float(s) for step, s in lines if int(step) > args.learning_starts + args.log_freq]
    return float(np.median(sps))


if __name__ == "__main__":
    args = tyro.cli(Args)
    results = {False: [], True: []}
    with tempfile.TemporaryDirectory() as out:
        for r in range(args.rounds):
            for async_env in (False, True):
                results[async_env].append(learning_sps(args, async_env, out))
                print(f"round {r + 1}: {'--async-env' if async_env else 'in-process'}: {results[async_env][-1]:.1f} SPS")
    sync, asy = np.median(results[False]), np.median(results[True])
    print(f"\n{args.env_id}, {args.algo}, {os.cpu_count()} CPUs: in-process {sync:.1f} SPS, --async-env {asy:.1f} SPS")
    print(f"speed-up {asy / sync:.2f}x (medians of {args.rounds} rounds of {args.steps} learning steps)")
