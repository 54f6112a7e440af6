"""Benchmark (not a test): how fast the off-policy learners run against what this CPU allows, and every speed claim as a
ratio measured side by side in one run.

    python benchmark/sps.py                      # TD3 (Hopper-v4), SAC (Reacher-v4), PPO: 3 interleaved rounds
    python benchmark/sps.py --ref 655e145        # the same scripts at another commit beside them

For each learner it runs, round after round in the same order, three variants on the same env, network sizes and
budget: the VLB-IRL script of this checkout, the same script at `--ref` (a `git worktree` of that commit) and the
plain learner without IRL (`collect_experts.py`). Each variant's SPS is that of its learning phase only: env steps
over wall time between its first and last logged update (TensorBoard's event times), so the random-action phase and
the final evaluation are left out. Medians over the rounds are printed.

The floor is the time a learning step cannot go below on this core: the FLOPs of one update of the current code
(counted with torch's FlopCounterMode, backward included) over the fp32 matmul peak measured in the same run, plus
the measured time of one env step and one action. "of floor" is floor time / measured time (1.0 = at the floor), and
"GFLOP/s" is the current update's FLOPs an env step times the SPS (the older code at --ref does more FLOPs a step).
PPO, on-policy and env-bound, gets SPS and ratios only.
"""

import copy
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
import tyro
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from torch.utils.flop_counter import FlopCounterMode

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import vlbirl_sac_assistive as sac_script  # noqa: E402
import vlbirl_td3 as td3_script  # noqa: E402


@dataclass
class Args:
    ref: str = "655e145"
    """the git commit or branch whose VLB-IRL scripts run beside this checkout's (default: the one before --resume)"""
    rounds: int = 3
    """interleaved rounds; medians are printed"""
    learners: tuple[Literal["TD3", "SAC", "PPO"], ...] = ("TD3", "SAC", "PPO")
    """the learners to measure"""
    td3_env: str = "Hopper-v4"
    """env of the TD3 rows (its demonstrations: experts/{env}.npz)"""
    td3_steps: int = 5_000
    """env steps of each TD3 run"""
    sac_env: str = "Reacher-v4"
    """env of the SAC rows"""
    sac_steps: int = 3_000
    """env steps of each SAC run"""
    ppo_env: str = "LunarLander-v3"
    """env of the PPO rows"""
    ppo_steps: int = 8 * 256 * 6
    """env steps of each PPO run (six rollouts of vlbirl_ppo.py's 8 envs x 256 steps)"""
    learning_starts: int = 1_000
    """random steps before the first update, in every off-policy run"""


def run(cmd: list[str], cwd: str) -> None:
    env = {**os.environ, "PYTHONWARNINGS": "ignore::DeprecationWarning"}
    proc = subprocess.run([sys.executable, *cmd], cwd=cwd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"error: {' '.join(cmd[:3])} failed in {cwd}:\n{proc.stdout[-1500:]}\n{proc.stderr[-1500:]}")


def learning_sps(runs_dir: str, tag: str) -> float:
    """Env steps per second between the first and the last logged loss `tag` of the one run in runs_dir."""
    (run_dir,) = [os.path.join(runs_dir, d) for d in os.listdir(runs_dir)]
    events = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    events.Reload()
    logged = events.Scalars(tag)
    if len(logged) < 2:
        sys.exit(f"error: {run_dir} logged {tag} fewer than two times; give the runs more steps")
    return (logged[-1].step - logged[0].step) / (logged[-1].wall_time - logged[0].wall_time)


def variants(learner: str, env_id: str, steps: int, starts: int, ref_dir: str) -> dict[str, tuple[list[str], str]]:
    """The three runs of one learner: (command, working folder) for this checkout, for --ref and for the plain learner."""
    script = {"TD3": "vlbirl_td3.py", "SAC": "vlbirl_sac_assistive.py", "PPO": "vlbirl_ppo.py"}[learner]
    sizes = {"TD3": ["400", "300"], "SAC": ["512", "512"], "PPO": ["64", "64"]}[learner]
    common = ["--env-id", env_id, "--total-timesteps", str(steps), "--hidden-sizes", *sizes]
    common += ["--eval-freq", str(steps), "--eval-episodes", "1"]
    common += ["--learning-starts", str(starts)] if learner != "PPO" else []
    irl = [script, *common, "--expert-data", os.path.join(ROOT, "experts", f"{env_id}.npz"), "--final-eval-episodes", "1"]
    plain = ["collect_experts.py", *common, "--algo", learner.lower()]
    if learner == "TD3":  # vlbirl_td3.py's learner settings in both
        plain += ["--learning-rate", "1e-3", "--exploration-noise", "0.2"]
    if learner == "SAC":  # the paper's Assistive Gym learner in both
        plain += ["--learning-rate", "3e-4", "--gamma", "0.97", "--exploration-noise", "0.2"]
    if learner == "PPO":  # vlbirl_ppo.py's: 8 envs x 256 steps, 10 epochs, minibatch 100
        plain += ["--num-envs", "8", "--num-steps", "256", "--update-epochs", "10", "--minibatch-size", "100"]
        plain += ["--learning-rate", "1e-3", "--gamma", "0.99", "--gae-lambda", "0.95"]
    plain += ["--num-episodes", "1", "--log-freq", "1000", "--checkpoint-freq", str(steps)]
    return {
        "VLB-IRL": ([*irl, "--checkpoint-freq", str(steps)], ROOT),
        f"VLB-IRL at {ref_dir and os.path.basename(ref_dir)}": (irl, ref_dir),
        "plain": (plain, ROOT),
    }


def matmul_peak(shapes=((256, 400, 300), (256, 300, 400), (256, 512, 512))) -> float:
    """Best fp32 GFLOP/s of one thread over matmuls of the shapes these updates run (batch 256, hidden layers)."""
    best = 0.0
    for m, k, n in shapes:
        a, b = torch.randn(m, k), torch.randn(k, n)
        for _ in range(5):
            a @ b
        reps = max(5, int(2e9 / (2 * m * k * n)))
        start = time.perf_counter()
        for _ in range(reps):
            a @ b
        best = max(best, 2 * m * k * n * reps / (time.perf_counter() - start) / 1e9)
    return best


def update_inputs(script, obs_dim: int, act_dim: int, hidden: tuple[int, ...], irl_hidden: tuple[int, ...], batch: int):
    """A script's actor, twin critics and reward net at the given sizes, and one minibatch (s, a, s', terminated)."""
    low, high = -np.ones(act_dim), np.ones(act_dim)
    nets = script.Actor(obs_dim, act_dim, hidden, low, high), script.TwinQ(obs_dim, act_dim, hidden)
    nets += (script.RewardNet(obs_dim, act_dim, irl_hidden),)
    minibatch = torch.randn(batch, obs_dim), torch.rand(batch, act_dim), torch.randn(batch, obs_dim), torch.zeros(batch)
    return nets, minibatch


def td3_update_flops(obs_dim: int, act_dim: int, hidden: tuple[int, ...], batch: int = 256) -> float:
    """FLOPs of one TD3 step of vlbirl_td3.py's loop, per env step: one critic update and half an actor update."""
    (actor, qf, reward_net), (obs, actions, next_obs, dones) = update_inputs(
        td3_script, obs_dim, act_dim, hidden, (32, 32), batch
    )
    args = td3_script.Args(gamma=0.99)
    with FlopCounterMode(display=False) as critic:
        targets = copy.deepcopy(actor), copy.deepcopy(qf)
        target = td3_script.td3_target(reward_net, *targets, obs, actions, next_obs, dones, args)
        td3_script.td3_critic_loss(qf, obs, actions, target).backward()
    with FlopCounterMode(display=False) as actor_step:
        (-qf.q1(obs, actor(obs)).mean()).backward()
    return critic.get_total_flops() + actor_step.get_total_flops() / args.policy_frequency


def sac_update_flops(obs_dim: int, act_dim: int, hidden: tuple[int, ...], batch: int = 256) -> float:
    """FLOPs of one SAC step of vlbirl_sac_assistive.py's loop: critic, actor and temperature updates."""
    (actor, qf, reward_net), (obs, actions, next_obs, dones) = update_inputs(
        sac_script, obs_dim, act_dim, hidden, (64, 64), batch
    )
    args, alpha = sac_script.Args(gamma=0.97), torch.tensor(0.2)
    log_alpha = torch.tensor(0.0, requires_grad=True)
    with FlopCounterMode(display=False) as counter:
        target = sac_script.sac_target(reward_net, actor, copy.deepcopy(qf), alpha, obs, actions, next_obs, dones, args)
        sac_script.sac_critic_loss(qf, obs, actions, target).backward()
        actor_loss, log_prob = sac_script.sac_actor_loss(actor, qf, obs, alpha)
        actor_loss.backward()
        sac_script.alpha_loss(log_alpha, log_prob, -float(act_dim)).backward()
    return counter.get_total_flops()


@torch.no_grad()
def env_and_act_time(learner: str, env_id: str, hidden: tuple[int, ...], steps: int = 2000) -> float:
    """Seconds per env step of stepping the env with the learner's exploring action (its actor's forward pass)."""
    env = gym.make(env_id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high
    actor = (td3_script if learner == "TD3" else sac_script).Actor(obs_dim, act_dim, hidden, low, high)
    act = actor if learner == "TD3" else (lambda o: actor.sample(o)[0])
    obs, _ = env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        a = act(torch.as_tensor(obs, dtype=torch.float32))
        a = (a + 0.2 * torch.randn_like(a)).clamp(-1, 1).numpy()
        obs, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            obs, _ = env.reset()
    return (time.perf_counter() - start) / steps


if __name__ == "__main__":
    args = tyro.cli(Args)
    for flag, steps in (("--td3-steps", args.td3_steps), ("--sac-steps", args.sac_steps)):
        if steps % 1000 or args.learning_starts % 1000:  # a shorter last iteration would still take 1000 updates
            sys.exit(f"error: {flag} {steps} and --learning-starts {args.learning_starts} must be multiples of 1000")
    warnings.filterwarnings("ignore", category=DeprecationWarning)  # gymnasium's "v4 is out of date"
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    learners = {  # env, steps, network sizes, the loss logged once an iteration, the update's FLOP count
        "TD3": (args.td3_env, args.td3_steps, (400, 300), "losses/qf_loss", td3_update_flops),
        "SAC": (args.sac_env, args.sac_steps, (512, 512), "losses/qf_loss", sac_update_flops),
        "PPO": (args.ppo_env, args.ppo_steps, (64, 64), "losses/policy_loss", None),
    }
    learners = {name: learners[name] for name in args.learners}
    with tempfile.TemporaryDirectory() as tmp:
        ref_dir = os.path.join(tmp, args.ref)
        subprocess.run(["git", "worktree", "prune"], cwd=ROOT)  # worktrees of earlier runs that were killed
        worktree = ["git", "worktree", "add", "--detach", ref_dir, args.ref]
        proc = subprocess.run(worktree, cwd=ROOT, capture_output=True, text=True)
        if proc.returncode != 0:
            sys.exit(f"error: cannot check out --ref {args.ref}: {proc.stderr.strip()}")
        try:
            sps: dict[tuple[str, str], list[float]] = {}
            peaks, squares, step_times = [], [], {name: [] for name in learners}
            for i in range(args.rounds):
                peaks.append(matmul_peak())
                squares.append(matmul_peak([(1024, 1024, 1024)]))
                for name, (env_id, steps, hidden, tag, count) in learners.items():
                    if count:
                        step_times[name].append(env_and_act_time(name, env_id, hidden))
                    runs_of = variants(name, env_id, steps, args.learning_starts, ref_dir)
                    for j, (variant, (cmd, cwd)) in enumerate(runs_of.items()):
                        runs = os.path.join(tmp, f"runs-{name}-{i}-{j}")  # one run folder each
                        out = ["--output", runs + "-demos.npz"] if variant == "plain" else []  # never experts/
                        run([*cmd, "--runs-dir", runs, *out], cwd)
                        sps.setdefault((name, variant), []).append(learning_sps(runs, tag))
                        print(f"round {i + 1}: {name} {variant}: {sps[name, variant][-1]:.1f} SPS", flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", ref_dir], cwd=ROOT, capture_output=True)

    peak = statistics.median(peaks)
    print(f"\nfp32 matmul peak, one thread, the updates' shapes: {peak:.1f} GFLOP/s ({min(peaks):.1f}-{max(peaks):.1f})")
    print(f"(1024 x 1024 x 1024, for reference: {statistics.median(squares):.1f} GFLOP/s)")
    print("\n| learner | env | variant | SPS (median) | rounds | GFLOP/s | of floor | vs VLB-IRL |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, (env_id, _, hidden, _, count) in learners.items():
        env = gym.make(env_id)
        flops = count(env.observation_space.shape[0], env.action_space.shape[0], hidden) if count else math.nan
        step_time = statistics.median(step_times[name]) if count else math.nan
        floor = flops / (peak * 1e9) + step_time
        ours = statistics.median(sps[name, "VLB-IRL"])
        for (learner, variant), values in sps.items():
            if learner != name:
                continue
            med = statistics.median(values)
            rounds = ", ".join(f"{v:.1f}" for v in values)
            gflops = flops * med / 1e9
            row = [name, env_id, variant, f"{med:.1f}", rounds, f"{gflops:.1f}", f"{floor * med:.2f}", f"{med / ours:.2f}"]
            row = [cell.replace("nan", "-") for cell in row]
            print("| " + " | ".join(row) + " |")
        if count:
            print(f"{name}: {flops / 1e9:.3f} GFLOP an env step; env step + action {step_time * 1e3:.2f} ms", end="")
            print(f"; floor {1 / floor:.1f} SPS")
