"""Each VLB-IRL script learns, end to end, on a task that a working imitation learner solves in seconds (toy_envs.py's
Mimic: the expert plays a = x for the x it is shown): a wrong sign, label or batch anywhere in Algorithm 1 fails it.
Mimic's reward depends on the action alone, so a learner with broken values still learns it: the off-policy learners
and PPO also run on Drift, whose reward only values can see."""

import glob
import json
import os

import gymnasium as gym
import numpy as np
import pytest
from conftest import ROOT, run_script

TOY_ENV = {"PYTHONPATH": os.path.join(ROOT, "tests")}
OFF_POLICY = ("--rollout-steps", "250", "--gradient-steps", "250", "--learning-starts", "500", "--hidden-sizes", "64", "64")
RUNS = {  # env, flags
    # TD3 without the gradient penalty: on Mimic's [-1, 1]^2 a classifier held to unit gradients cannot separate the
    # pairs (accuracy below 0.5 after the first iteration), and TD3's actor, pushed to an action bound by that reward,
    # stays there (tanh saturated: no gradient); SAC's stochastic actor recovers (docs/paper.md, "gradient penalty")
    "vlbirl_td3.py": ("Mimic-v0", (*OFF_POLICY, "--total-timesteps", "2000", "--grad-penalty", "0")),
    "vlbirl_sac_assistive.py": ("Mimic-v0", (*OFF_POLICY, "--total-timesteps", "3000")),
    "vlbirl_ppo.py": ("Mimic-discrete-v0", ("--num-envs", "4", "--num-steps", "128", "--total-timesteps", "10240")),
}


def mimic_demos(path: str, env_id: str, episodes: int = 20) -> str:
    """The expert's episodes from reset seeds 10000 + i, in collect_experts.py's format."""
    import toy_envs  # noqa: F401  (registers Mimic)

    env = gym.make(env_id)
    rows = {k: [] for k in ("obs", "next_obs", "actions", "rewards", "terminations", "truncations")}
    returns = []
    for i in range(episodes):
        obs, _ = env.reset(seed=10_000 + i)
        done, ret = False, 0.0
        while not done:
            action = env.unwrapped.expert_action()
            next_obs, reward, terminated, truncated, _ = env.step(action)
            for k, val in zip(rows, (obs, next_obs, action, reward, terminated, truncated), strict=True):
                rows[k].append(val)
            obs, ret, done = next_obs, ret + reward, terminated or truncated
        returns.append(ret)
    np.savez(
        path,
        **{k: np.array(v) for k, v in rows.items()},
        episode_returns=np.array(returns),
        episode_lengths=np.full(episodes, 10),
        episode_seeds=np.arange(episodes) + 10_000,
    )
    return path


# the same TD3 run on the classifier's logit (DAC, the ablation) and on the true reward (the ceiling): each path learns
RUNS["vlbirl_td3.py --policy-reward classifier"] = ("Mimic-v0", (*RUNS["vlbirl_td3.py"][1], "--policy-reward", "classifier"))
RUNS["vlbirl_td3.py --policy-reward env"] = ("Mimic-v0", (*RUNS["vlbirl_td3.py"][1], "--policy-reward", "env"))


# the off-policy learners on the true reward of Drift, which pays for the state before the action: only values that
# look ahead (a trained critic, a target that bootstraps, gamma > 0) tell one action from another there
for script in ("vlbirl_td3.py", "vlbirl_sac_assistive.py"):
    RUNS[f"{script} on Drift-v0"] = ("Drift-v0", (*OFF_POLICY, "--total-timesteps", "2000", "--policy-reward", "env"))
# and PPO's (its critic and GAE), on three discrete moves
RUNS["vlbirl_ppo.py on Drift-discrete-v0"] = ("Drift-discrete-v0", (*RUNS["vlbirl_ppo.py"][1], "--policy-reward", "env"))


@pytest.mark.parametrize("run", list(RUNS))
def test_vlbirl_learns_to_imitate_the_expert(run, tmp_path):
    env_id, flags = RUNS[run]
    script = run.split()[0]
    demos = mimic_demos(str(tmp_path / "demos.npz"), env_id)
    run_script(
        script, "--env-id", f"toy_envs:{env_id}", "--expert-data", demos, *flags, "--eval-freq", "1000",
        "--eval-episodes", "5", "--final-eval-episodes", "20", "--runs-dir", str(tmp_path / "runs"),
        cwd=str(tmp_path), env=TOY_ENV,
    )  # fmt: skip
    (summary,) = glob.glob(str(tmp_path / "runs" / "*" / "summary.json"))
    with open(summary) as f:
        summary = json.load(f)
    assert summary["normalized_score"] > 0.9, summary
