"""Rank expert checkpoints on more episodes than a training evaluation has, to choose the one to record.

The best of many 10-episode evaluations during training is often a lucky one: an Ant policy that averaged 3943 at
its evaluation fell over in 4 of the 25 demonstration episodes. `collect_experts.py --keep-evaluated` keeps the
policy of every evaluation (runs/.../evaluated/{step}.pt); this script runs each of them on the same fresh starts,
from reset seeds apart from the demonstrations' (10000 on), and prints them best first. Record the chosen one with
`collect_experts.py --from-checkpoint PATH`.

python benchmark/rank_experts.py runs/Ant-v4__expert_td3__1__*/evaluated/*.pt --min-eval-return 3800
"""

import os
import sys
from dataclasses import dataclass

import numpy as np
import torch
import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from collect_experts import env_action, load_expert, make_base_env  # noqa: E402


@dataclass
class Args:
    checkpoints: tyro.conf.Positional[tuple[str, ...]]
    """expert checkpoints (.pt) of collect_experts.py"""
    episodes: int = 25
    """episodes per checkpoint, as many as a demonstration file has"""
    seed: int = 20_000
    """reset seed of the first episode; episode i uses seed + i (the demonstrations use 10000 on)"""
    min_eval_return: float | None = None
    """skip checkpoints whose training evaluation returned less than this"""


@torch.no_grad()
def run_episodes(policy: torch.nn.Module, env_id: str, seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Return and whether it ended by termination (a fall, for the MuJoCo walkers) of one episode per reset seed."""
    env = make_base_env(env_id)
    returns, terminated_early = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        ret, terminated, truncated = 0.0, False, False
        while not (terminated or truncated):
            obs, reward, terminated, truncated, _ = env.step(env_action(policy, obs, env, torch.device("cpu")))
            ret += float(reward)
        returns.append(ret)
        terminated_early.append(terminated)
    env.close()
    return np.array(returns), np.array(terminated_early)


if __name__ == "__main__":
    args = tyro.cli(Args)
    if not args.checkpoints:
        sys.exit("error: no checkpoints given; pass some, e.g. runs/ENV__expert_td3__1__TIME/evaluated/*.pt")
    torch.set_num_threads(1)
    seeds = list(range(args.seed, args.seed + args.episodes))
    rows = []
    for path in args.checkpoints:
        policy, ckpt = load_expert(path)
        if args.min_eval_return is not None and ckpt["eval_return"] < args.min_eval_return:
            continue
        returns, terminated = run_episodes(policy, ckpt["env_id"], seeds)
        rows.append((returns.mean(), returns.std(), returns.min(), int(terminated.sum()), ckpt, path))
        print(f"{path}: {returns.mean():.2f} +- {returns.std():.2f}", file=sys.stderr, flush=True)
    if not rows:
        sys.exit(f"error: no checkpoint has a training evaluation of at least {args.min_eval_return}; lower --min-eval-return")
    print(f"| checkpoint | training steps | training eval | return over {args.episodes} (mean +- std) | min | terminated |")
    print("| --- | --- | --- | --- | --- | --- |")
    for mean, std, low, n_terminated, ckpt, path in sorted(rows, key=lambda row: -row[0]):
        print(
            f"| `{path}` | {ckpt['training_steps']:,} | {ckpt['eval_return']:.2f} | {mean:.2f} +- {std:.2f} | "
            f"{low:.2f} | {n_terminated} |"
        )
