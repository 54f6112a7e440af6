"""How well a VLB-IRL run's learned reward agrees with the true one (docs/metrics.md, "Judging the learned reward").

    python benchmark/reward_agreement.py runs/Hopper-v4__vlbirl_td3__1__1797400000 [RUN_DIR ...]

R_phi's mean of the run's best.pt against the env's reward, Pearson and Spearman correlation, over three sets of
transitions together: the run's demonstrations, uniformly random actions and the best checkpoint's deterministic policy,
one episode from each of the final evaluation's starts. Written to RUN_DIR/reward_agreement.json (a file already there
is read, never overwritten); benchmark/grid.py writes it for each VLB-IRL cell and benchmark/aggregate.py tables it.
"""

import argparse
import importlib
import json
import math
import os
import sys
import warnings

import gymnasium as gym
import numpy as np
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def correlation(x: np.ndarray, y: np.ndarray, rank: bool = False) -> float:
    """Pearson's correlation, or Spearman's with `rank` (Pearson's of the ranks, ties at their average rank); NaN where
    either side is constant (InvertedPendulum's true reward is always 1)."""
    x, y = np.array(x, np.float64), np.array(y, np.float64)  # copies: the ranks are written into them
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan
    if rank:
        for v in (x, y):
            _, inverse, counts = np.unique(v, return_inverse=True, return_counts=True)
            v[:] = (np.cumsum(counts) - (counts - 1) / 2)[inverse]
    return float(np.corrcoef(x, y)[0, 1])


def script_of(best: dict) -> str:
    """Which of the three scripts wrote a best.pt: PPO's holds an `agent`, SAC's its temperature, TD3's an actor target."""
    return "vlbirl_ppo" if "agent" in best else "vlbirl_sac_assistive" if "log_alpha" in best else "vlbirl_td3"


@torch.no_grad()
def episodes(env: gym.Env, seeds: list[int], act) -> dict[str, np.ndarray]:
    """(obs, actions, true rewards) of one episode from each reset seed (its action space seeded by it too)."""
    steps = {"obs": [], "actions": [], "rewards": []}
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        done = False
        while not done:
            action = act(obs)
            steps["obs"].append(obs)
            steps["actions"].append(action)
            obs, reward, terminated, truncated, _ = env.step(action)
            steps["rewards"].append(float(reward))
            done = terminated or truncated
    return {k: np.array(v) for k, v in steps.items()}


@torch.no_grad()
def reward_agreement(run_dir: str) -> dict:
    """R_phi of RUN_DIR/best.pt against the true reward on the demonstrations, random actions and the best policy."""
    best_path = os.path.join(run_dir, "best.pt")
    if not os.path.exists(best_path):
        sys.exit(f"error: {run_dir} holds no best.pt; give the folder of a VLB-IRL run (runs/...)")
    best = torch.load(best_path, map_location="cpu", weights_only=True)
    module = importlib.import_module(script_of(best))
    args = module.Args(**best["args"])  # as the run resolved them
    absorbing = args.termination == "absorbing"
    env = module.make_base_env(args.env_id) if hasattr(module, "make_base_env") else gym.make(args.env_id)
    demos = module.load_demonstrations(args.expert_data, env, args.num_expert_episodes)
    if absorbing:
        env, demos["obs"] = module.AbsorbingIndicator(env), module.with_indicator(demos["obs"])
    obs_dim, space = int(np.prod(env.observation_space.shape)), env.action_space
    discrete = isinstance(space, gym.spaces.Discrete)
    act_dim = int(space.n) if discrete else int(np.prod(space.shape))
    if discrete:
        policy = module.Agent(obs_dim, act_dim, args.hidden_sizes, absorbing)
        policy.load_state_dict(best["agent"])
        act = lambda obs: int(policy.act(torch.as_tensor(obs, dtype=torch.float32)))  # noqa: E731
    else:
        policy = module.Actor(obs_dim, act_dim, args.hidden_sizes, space.low, space.high, absorbing)
        policy.load_state_dict(best["actor"])
        act = lambda obs: policy(torch.as_tensor(obs, dtype=torch.float32)).numpy()  # noqa: E731
    reward_net = module.RewardNet(obs_dim, act_dim, tuple(args.irl_hidden_sizes), absorbing)
    reward_net.load_state_dict(best["reward_net"])
    final_seeds = module.evaluation_seeds(demos["episode_seeds"], args)[0]
    sets = [demos, episodes(env, final_seeds, lambda obs: space.sample()), episodes(env, final_seeds, act)]
    obs, actions, true = (np.concatenate([s[k] for s in sets]) for k in ("obs", "actions", "rewards"))
    actions = torch.as_tensor(actions)
    actions = module.one_hot(actions, act_dim) if discrete else actions.float()
    mu = reward_net(torch.as_tensor(obs, dtype=torch.float32), actions)[0].numpy()
    env.close()
    return {
        "reward_pearson": correlation(mu, true),
        "reward_spearman": correlation(mu, true, rank=True),
        "reward_transitions": len(true),
        "best_step": int(best["global_step"]),
    }


if __name__ == "__main__":
    warnings.filterwarnings("ignore", message=".*is out of date.*")  # gymnasium's v4 warning, as in the scripts
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="folders of VLB-IRL runs (their best.pt)")
    for run_dir in parser.parse_args().run_dirs:
        out = os.path.join(run_dir, "reward_agreement.json")
        if os.path.exists(out):
            with open(out) as f:
                agreement = json.load(f)
        else:
            agreement = reward_agreement(run_dir)
            with open(out + ".tmp", "w") as f:
                json.dump(agreement, f, indent=2)
            os.replace(out + ".tmp", out)
        figures = "  ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in agreement.items())
        print(f"{run_dir}: {figures}")
