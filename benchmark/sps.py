"""Benchmark (not a test): the cost of the IRL part of each VLB-IRL script, as the ratio of its SPS to the SPS of the
same learner without IRL (collect_experts.py) on the same env, network sizes and budget, in the same run.

    python benchmark/sps.py                 # TD3 on Hopper-v4, SAC on Reacher-v4, PPO on LunarLander-v3

Each VLB-IRL run learns from the one-episode demonstrations that the plain run before it just recorded: only the
speed is measured here, not what is learned.
"""

import json
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass

import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass
class Args:
    td3_env: str = "Hopper-v4"
    """environment of the TD3 comparison"""
    td3_steps: int = 15_000
    """env steps of each TD3 run"""
    td3_learning_starts: int = 5_000
    """random steps of each TD3 run before the first update"""
    sac_env: str = "Reacher-v4"
    """environment of the SAC comparison"""
    sac_steps: int = 10_000
    """env steps of each SAC run"""
    sac_learning_starts: int = 5_000
    """random steps of each SAC run before the first update"""
    ppo_env: str = "LunarLander-v3"
    """environment of the PPO comparison"""
    ppo_steps: int = 102_400
    """env steps of each PPO run"""


def run(cmd: list[str], cwd: str) -> str:
    print("$", " ".join(cmd), flush=True)
    env = {**os.environ, "PYTHONWARNINGS": "ignore::DeprecationWarning"}
    proc = subprocess.run([sys.executable, *cmd], cwd=cwd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return proc.stdout


def irl_sps(stdout: str) -> float:
    run_dir = re.search(r"^run folder: (.+)$", stdout, re.M).group(1)
    with open(os.path.join(ROOT, run_dir, "summary.json")) as f:
        return json.load(f)["sps"]


def off_policy_row(learner: str, script: str, env_id: str, steps: int, starts: int, plain_flags: list[str], tmp: str):
    """One plain and one VLB-IRL run of an off-policy learner, with the same settings: a table row."""
    runs, demos = os.path.join(tmp, "runs"), os.path.join(tmp, f"{learner}.npz")
    common = ["--env-id", env_id, "--total-timesteps", str(steps), "--learning-starts", str(starts)]
    common += ["--eval-freq", str(steps), "--eval-episodes", "1"]
    plain = run(
        ["collect_experts.py", *common, *plain_flags, "--num-episodes", "1", "--output", demos, "--runs-dir", runs], ROOT
    )
    # the VLB-IRL run learns from the plain run's own expert, one episode
    irl = run([script, *common, "--expert-data", demos, "--final-eval-episodes", "1", "--runs-dir", runs], ROOT)
    return learner, env_id, steps, float(re.search(r"at SPS (\d+)", plain).group(1)), irl_sps(irl)


if __name__ == "__main__":
    args = tyro.cli(Args)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        runs = os.path.join(tmp, "runs")
        # TD3: the paper's [400, 300] and lr 1e-3 in both, one gradient step per env step after learning_starts
        td3 = ["--algo", "td3", "--hidden-sizes", "400", "300", "--learning-rate", "1e-3"]
        rows.append(off_policy_row("TD3", "vlbirl_td3.py", args.td3_env, args.td3_steps, args.td3_learning_starts, td3, tmp))
        # SAC: the paper's Assistive Gym settings in both ([512, 512], lr 3e-4, gamma 0.97, action noise 0.2)
        sac = ["--algo", "sac", "--hidden-sizes", "512", "512", "--learning-rate", "3e-4", "--gamma", "0.97"]
        sac += ["--exploration-noise", "0.2"]
        rows.append(
            off_policy_row("SAC", "vlbirl_sac_assistive.py", args.sac_env, args.sac_steps, args.sac_learning_starts, sac, tmp)
        )
        # PPO: vlbirl_ppo.py's learner settings in both (8 envs x 256 steps, 10 epochs, minibatch 100, [64, 64])
        steps = str(args.ppo_steps)
        common = ["--env-id", args.ppo_env, "--total-timesteps", steps, "--eval-freq", steps, "--eval-episodes", "1"]
        ppo_flags = [
            "--num-envs",
            "8",
            "--num-steps",
            "256",
            "--update-epochs",
            "10",
            "--minibatch-size",
            "100",
            "--learning-rate",
            "1e-3",
            "--gamma",
            "0.99",
            "--gae-lambda",
            "0.95",
            "--hidden-sizes",
            "64",
            "64",
        ]
        plain = run(
            [
                "collect_experts.py",
                *common,
                "--algo",
                "ppo",
                *ppo_flags,
                "--num-episodes",
                "1",
                "--output",
                os.path.join(tmp, "ppo.npz"),
                "--runs-dir",
                runs,
            ],
            ROOT,
        )
        demos = ["--expert-data", os.path.join(tmp, "ppo.npz")]
        irl = run(["vlbirl_ppo.py", *common, *demos, "--final-eval-episodes", "1", "--runs-dir", runs], ROOT)
        rows.append(("PPO", args.ppo_env, args.ppo_steps, float(re.search(r"at SPS (\d+)", plain).group(1)), irl_sps(irl)))

    print("\n| learner | env | steps | plain SPS (collect_experts.py) | VLB-IRL SPS | ratio |")
    print("| --- | --- | --- | --- | --- | --- |")
    for learner, env_id, steps, plain_sps, vlb_sps in rows:
        print(f"| {learner} | {env_id} | {steps:,} | {plain_sps:.0f} | {vlb_sps:.0f} | {vlb_sps / plain_sps:.2f} |")
