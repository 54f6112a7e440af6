"""The IQ-Learn authors' reward figure beside ours: Pearson of Q's implicit reward with the true one per transition
(ours, benchmark/iq_learn.py's summary) and per episode, of the episodes' sums (their test_iq.py's `measure_correlations`,
which their paper's Sec. 7.4 reports as 0.99 on Hopper), from one checkpoint of an IQ-Learn run.

    python benchmark/results/iq-learn-check/episode_correlation.py RUN_DIR/resume.pt [--episodes 50]

Episodes: the run's demonstrations, uniformly random actions and the checkpoint's deterministic policy, each of the last
two from the final evaluation's starts; the actor and Q of the checkpoint (resume.pt: both of one step).
"""

import argparse
import os
import sys
import warnings

import numpy as np
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
sys.path.insert(0, ROOT)
from benchmark.iq_learn import Actor, Args, SoftQ, implicit_reward, soft_value  # noqa: E402
from benchmark.reward_agreement import correlation  # noqa: E402
from vlbirl_sac_assistive import make_base_env  # noqa: E402
from vlbirl_td3 import evaluation_seeds, load_demonstrations  # noqa: E402


def episodes(env, seeds, act) -> list[dict[str, np.ndarray]]:
    """One episode from each reset seed (its action space seeded too): obs, actions, next_obs, rewards, terminations."""
    out = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        steps, done = {k: [] for k in ("obs", "actions", "next_obs", "rewards", "terminations")}, False
        while not done:
            action = act(obs)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            for key, val in zip(steps, (obs, action, next_obs, float(reward), terminated), strict=True):
                steps[key].append(val)
            obs, done = next_obs, terminated or truncated
        out.append({k: np.array(v, dtype=np.float32) for k, v in steps.items()})
    return out


if __name__ == "__main__":
    warnings.filterwarnings("ignore", message=".*is out of date.*")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", help="an IQ-Learn run's resume.pt (or best.pt)")
    parser.add_argument("--episodes", type=int, default=50, help="episodes of random actions and of the policy")
    cli = parser.parse_args()
    torch.manual_seed(0)
    state = torch.load(cli.checkpoint, map_location="cpu", weights_only=True)
    args = Args(**state["args"])
    env = make_base_env(args.env_id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    actor = Actor(obs_dim, act_dim, args.hidden_sizes, env.action_space.low, env.action_space.high)
    qf = SoftQ(obs_dim, act_dim, args.hidden_sizes, args.double_q)
    actor.load_state_dict(state["actor"])
    qf.load_state_dict(state["qf"])
    demos = load_demonstrations(args.expert_data, env, args.num_expert_episodes)
    ends = np.cumsum(demos["episode_lengths"])
    keys = ("obs", "actions", "next_obs", "rewards", "terminations")
    expert = [
        {k: demos[k][e - n : e].astype(np.float32) for k in keys} for e, n in zip(ends, demos["episode_lengths"], strict=True)
    ]
    seeds = evaluation_seeds(demos["episode_seeds"], args)[0][: cli.episodes]
    with torch.no_grad():
        policy = lambda obs: actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()  # noqa: E731
        sets = {"demonstrations": expert, "random": episodes(env, seeds, lambda obs: env.action_space.sample())}
        sets["policy"] = episodes(env, seeds, policy)
        for eps in sets.values():
            for ep in eps:
                obs, act, nxt, term = (torch.as_tensor(ep[k]) for k in ("obs", "actions", "next_obs", "terminations"))
                ep["learned"] = implicit_reward(qf(obs, act), soft_value(qf, actor, nxt, args.alpha), term, args.gamma).numpy()
    print(f"{cli.checkpoint}: step {state['global_step']}")
    every = [ep for eps in sets.values() for ep in eps]
    for name, eps in [*sets.items(), ("all three", every)]:
        step = correlation(np.concatenate([e["learned"] for e in eps]), np.concatenate([e["rewards"] for e in eps]))
        sums = correlation([e["learned"].sum() for e in eps], [e["rewards"].sum() for e in eps])
        returns = np.array([e["rewards"].sum() for e in eps])
        print(
            f"{name:>15}: {len(eps):3d} episodes (return {returns.mean():7.1f} +- {returns.std():6.1f})  "
            f"Pearson per transition {step:+.3f}, of the episodes' sums {sums:+.3f}"
        )
