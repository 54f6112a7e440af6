"""Every demonstration file shipped in experts/: it loads as the scripts load it, its arrays fit its env, its expert
checkpoint loads safely, and its first episode replays from the stored seed and actions to the stored return."""

import glob
import json
import os

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import ROOT, TINY_ENV, run_script

import vlbirl_ppo
import vlbirl_sac_assistive
import vlbirl_td3

SHIPPED = sorted(glob.glob(os.path.join(ROOT, "experts", "*.npz")))
ASSISTIVE = ("FeedingSawyer", "BedBathingSawyer", "ScratchItchSawyer")
try:
    import assistive_gym  # noqa: F401

    NO_ASSISTIVE_GYM = None
except ImportError:
    NO_ASSISTIVE_GYM = "Assistive Gym is not installed here: bash scripts/install_assistive_gym.sh installs it"


def shipped_param(path: str):
    """A shipped file; an Assistive Gym task's runs where Assistive Gym is installed (.ci/run's second venv)."""
    if not os.path.basename(path).startswith(ASSISTIVE):
        return pytest.param(path, id=os.path.basename(path))
    marks = [pytest.mark.assistive_gym, pytest.mark.skipif(NO_ASSISTIVE_GYM is not None, reason=str(NO_ASSISTIVE_GYM))]
    return pytest.param(path, id=os.path.basename(path), marks=marks)


def read(path: str) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


PAPER_ENVS = ("Hopper-v4", "Walker2d-v4", "HalfCheetah-v4", "Ant-v4", "LunarLander-v3")


def test_every_paper_env_has_optimal_and_noisy_demonstrations():
    names = {os.path.basename(p) for p in SHIPPED}
    expected = {f"{env_id}{kind}.npz" for env_id in PAPER_ENVS for kind in ("", "-noisy")}
    expected.add("Reacher-v4.npz")  # the SAC script's demos on MuJoCo, where Assistive Gym cannot be installed
    assert expected <= names, f"missing: {sorted(expected - names)}"


@pytest.mark.parametrize("env_id", PAPER_ENVS)
def test_noisy_expert_is_below_the_optimal_one(env_id):
    optimal, noisy = (read(os.path.join(ROOT, "experts", f"{env_id}{kind}.npz"))["episode_returns"] for kind in ("", "-noisy"))
    assert noisy.mean() < optimal.mean()


@pytest.mark.parametrize("path", [shipped_param(path) for path in SHIPPED])
def test_shipped_demos_fit_their_env_and_replay(path):
    assert os.path.getsize(path) < 5 * 2**20, "shipped demonstration files stay under 5 MB"
    raw = read(path)
    meta = json.loads(str(raw["meta"]))
    assistive = meta["env_id"].startswith(ASSISTIVE)
    env = vlbirl_sac_assistive.make_base_env(meta["env_id"]) if assistive else gym.make(meta["env_id"])
    discrete = isinstance(env.action_space, gym.spaces.Discrete)
    # the script that learns from it accepts it (each loader checks the arrays against the env)
    script = vlbirl_ppo if discrete else vlbirl_sac_assistive if assistive else vlbirl_td3
    data = script.load_demonstrations(path, env)
    if discrete:
        assert data["actions"].dtype == np.int64 and data["actions"].ndim == 1
    else:
        assert data["actions"].dtype == np.float32
    n, e = len(data["obs"]), len(data["episode_lengths"])
    assert data["obs"].shape == (n, *env.observation_space.shape) and data["obs"].dtype == np.float32
    assert data["next_obs"].shape == data["obs"].shape  # rebuilt by the loader in the compact layout
    for key in ("rewards", "terminations", "truncations"):
        assert data[key].shape == (n,), key
    assert data["episode_lengths"].sum() == n and data["episode_returns"].shape == data["episode_seeds"].shape == (e,)
    assert e == meta["num_episodes"] >= 25
    # each episode ends exactly once, at its last row
    ends = np.cumsum(data["episode_lengths"]) - 1
    done = data["terminations"] | data["truncations"]
    assert done[ends].all() and done.sum() == e

    ckpt = torch.load(os.path.splitext(path)[0] + ".pt", map_location="cpu", weights_only=True)
    assert ckpt["env_id"] == meta["env_id"] and ckpt["algo"] == meta["algo"]

    obs, _ = env.reset(seed=int(data["episode_seeds"][0]))
    total = 0.0
    for t in range(int(data["episode_lengths"][0])):
        np.testing.assert_array_equal(obs.astype(np.float32), data["obs"][t])
        obs, reward, terminated, truncated, _ = env.step(data["actions"][t])
        total += float(reward)
    np.testing.assert_array_equal(obs.astype(np.float32), data["next_obs"][ends[0]])
    assert total == pytest.approx(float(data["episode_returns"][0]), rel=1e-6, abs=1e-6)
    assert float(data["rewards"][: data["episode_lengths"][0]].sum()) == pytest.approx(total, rel=1e-4, abs=1e-3)


LOADERS = {"td3": (vlbirl_td3, "tiny_demos"), "sac": (vlbirl_sac_assistive, "tiny_demos")}
LOADERS["ppo"] = (vlbirl_ppo, "tiny_discrete_demos")


@pytest.mark.parametrize("script", list(LOADERS))
def test_compact_layout_loads_as_the_full_one(script, tmp_path, request):
    """Each script's loader rebuilds next_obs of the compact layout (obs shifted within each episode, then its final_obs)
    exactly as the full layout stores it, with every episode or with the first few."""
    module, fixture = LOADERS[script]
    demos = request.getfixturevalue(fixture)
    with np.load(demos, allow_pickle=False) as f:
        env_id, episodes = json.loads(str(f["meta"]))["env_id"], len(f["episode_lengths"])
    out = str(tmp_path / "compact.npz")
    flags = ("--from-checkpoint", demos.replace(".npz", ".pt"), "--num-episodes", str(episodes), "--compact")
    run_script("collect_experts.py", "--env-id", env_id, *flags, "--output", out)
    stored = read(out)
    assert "next_obs" not in stored and len(stored["final_obs"]) == episodes
    assert json.loads(str(stored["meta"]))["layout"] == "compact"
    env = gym.make(env_id)
    full, small = module.load_demonstrations(demos, env), module.load_demonstrations(out, env)
    assert not np.array_equal(full["next_obs"][:-1], full["obs"][:-1])
    for key in ("obs", "actions", "next_obs", "terminations", "truncations"):
        np.testing.assert_array_equal(full[key], small[key])
    first = module.load_demonstrations(out, env, num_episodes=episodes - 1)  # and with fewer episodes kept
    np.testing.assert_array_equal(first["next_obs"], full["next_obs"][: len(first["obs"])])


def test_compact_file_with_a_wrong_final_obs_is_refused(tmp_path, tiny_demos, capsys):
    data = read(tiny_demos)
    data["final_obs"] = data.pop("next_obs")[:2]  # 3 episodes, 2 rows
    path = str(tmp_path / "bad.npz")
    np.savez(path, **data)
    with pytest.raises(SystemExit):
        vlbirl_td3.load_demonstrations(path, gym.make(TINY_ENV))
    assert "final_obs has shape" in capsys.readouterr().err


@pytest.mark.skipif(not os.path.exists(os.path.join(ROOT, "experts", "Walker2d-v4.npz")), reason="no Walker2d demos yet")
def test_walker2d_runs_from_the_shipped_demos(tmp_path):
    """`python vlbirl_td3.py --env-id Walker2d-v4 --total-timesteps 5000` on a fresh clone, here on 2000 steps: the
    shipped demos load, random steps fill half the budget (the learning_starts default of a short run), then IRL."""
    runs = tmp_path / "runs"
    flags = ("--env-id", "Walker2d-v4", "--total-timesteps", "2000", "--rollout-steps", "500", "--gradient-steps", "10")
    flags += ("--eval-freq", "1000", "--eval-episodes", "1", "--final-eval-episodes", "2", "--hidden-sizes", "32", "32")
    run_script("vlbirl_td3.py", *flags, "--runs-dir", str(runs))
    (summary_path,) = glob.glob(str(runs / "*" / "summary.json"))
    with open(summary_path) as f:
        summary = json.load(f)
    assert summary["args"]["learning_starts"] == 1000 and summary["args"]["gamma"] == 0.98
    assert summary["expert_return_mean"] > 1000 and summary["final_eval_episodes"] == 2
