"""vlbirl_ppo.py: its buffer, encoding and advantages, and the script end to end; collect_experts.py's PPO and A2C."""

import glob
import json
import math
import os
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import DISCRETE_ENV, error_line, run_script, scalars

import vlbirl_ppo as v


def test_one_hot_encoding():
    enc = v.one_hot(torch.tensor([0, 3, 1]), 4)
    torch.testing.assert_close(enc, torch.tensor([[1.0, 0, 0, 0], [0, 0, 0, 1], [0, 1, 0, 0]]))


def test_fifo_keeps_the_newest_and_samples_only_filled_rows():
    rb = v.RolloutFIFO(5, 1, 2, torch.device("cpu"))

    def add(values):
        x = torch.tensor(values, dtype=torch.float32)
        rb.add(x[:, None], torch.zeros(len(x), 2), x, x[:, None], torch.zeros(len(x)))

    add([1, 2, 3])
    assert rb.size == 3
    sampled = rb.sample(1000)[0].flatten()
    assert set(sampled.tolist()) == {1.0, 2.0, 3.0}  # never the 2 empty rows
    add([4, 5, 6, 7])  # 7 transitions into 5 rows: 1 and 2 are gone, the oldest first
    assert rb.size == 5
    assert sorted(rb.obs.flatten().tolist()) == [3.0, 4.0, 5.0, 6.0, 7.0]
    assert set(rb.sample(1000)[4].tolist()) == {3.0, 4.0, 5.0, 6.0, 7.0}


def test_gae_stops_at_termination_and_bootstraps_through_truncation():
    rewards, values = torch.ones(3, 1), torch.zeros(3, 1)
    next_values = torch.full((3, 1), 10.0)
    term, trunc = torch.tensor([[0.0], [1.0], [0.0]]), torch.tensor([[0.0], [0.0], [1.0]])
    adv, ret = v.gae(rewards, values, next_values, term, trunc, gamma=0.5, lam=1.0)
    # t=2 truncated: 1 + 0.5 * 10; t=1 terminated: 1; t=0: delta 1 + 0.5 * 10, then + 0.5 * adv[1]
    torch.testing.assert_close(adv.flatten(), torch.tensor([6.0 + 0.5 * 1.0, 1.0, 6.0]))
    torch.testing.assert_close(ret, adv + values)


def test_gae_cuts_the_trace_at_a_truncation_mid_rollout_and_weighs_it_by_lambda():
    """A time limit at t=1, then a new episode at t=2: every delta is 1 + 0.5 * 10 = 6 (truncation bootstraps), the
    trace of t=1 stops there, and t=0 adds gamma * lambda = 0.25 of t=1's advantage."""
    rewards, values, next_values = torch.ones(3, 1), torch.zeros(3, 1), torch.full((3, 1), 10.0)
    term, trunc = torch.zeros(3, 1), torch.tensor([[0.0], [1.0], [0.0]])
    adv, _ = v.gae(rewards, values, next_values, term, trunc, gamma=0.5, lam=0.5)
    torch.testing.assert_close(adv.flatten(), torch.tensor([6.0 + 0.25 * 6.0, 6.0, 6.0]))


def test_gae_with_values_that_are_not_zero_by_hand():
    """r = (1, 2, 3), V(s) = (0.5, 1, 2), V(s') = (1, 2, 4), gamma 0.9, lambda 0.5, one episode that goes on after the
    rollout: deltas 1 + 0.9 - 0.5 = 1.4, 2 + 1.8 - 1 = 2.8, 3 + 3.6 - 2 = 4.6; advantages from the back: 4.6,
    2.8 + 0.45 * 4.6 = 4.87, 1.4 + 0.45 * 4.87 = 3.5915; returns = advantages + V(s), not the advantages."""
    rewards, values = torch.tensor([[1.0], [2.0], [3.0]]), torch.tensor([[0.5], [1.0], [2.0]])
    next_values, zeros = torch.tensor([[1.0], [2.0], [4.0]]), torch.zeros(3, 1)
    adv, ret = v.gae(rewards, values, next_values, zeros, zeros, gamma=0.9, lam=0.5)
    torch.testing.assert_close(adv.flatten(), torch.tensor([3.5915, 4.87, 4.6]))
    torch.testing.assert_close(ret.flatten(), torch.tensor([4.0915, 5.87, 6.6]))


def rollout(seed: int, true_rewards_scale: float):
    g = torch.Generator().manual_seed(seed)
    t, n = 6, 3
    return {
        "obs": torch.randn(t, n, 8, generator=g),
        "actions_onehot": v.one_hot(torch.randint(0, 4, (t, n), generator=g), 4),
        "values": torch.randn(t, n, generator=g),
        "next_values": torch.randn(t, n, generator=g),
        "terminations": torch.zeros(t, n),
        "truncations": torch.zeros(t, n),
        "true_rewards": torch.randn(t, n) * true_rewards_scale,
    }


def test_ppo_advantages_come_from_the_learned_reward_not_the_env_reward():
    torch.manual_seed(0)
    reward_net = v.RewardNet(8, 4, (16, 16))
    args = SimpleNamespace(policy_reward="reward", gamma=0.99, gae_lambda=0.95)
    a, b = rollout(0, 1.0), rollout(0, 1000.0)  # the same rollout but for its env rewards
    adv_a, _ = v.ppo_advantages(reward_net, None, a, args)
    adv_b, _ = v.ppo_advantages(reward_net, None, b, args)
    torch.testing.assert_close(adv_a, adv_b)
    mu = reward_net(a["obs"], a["actions_onehot"])[0].detach()
    expected, _ = v.gae(mu, a["values"], a["next_values"], a["terminations"], a["truncations"], 0.99, 0.95)
    torch.testing.assert_close(adv_a, expected)
    with_env_reward, _ = v.gae(
        a["true_rewards"], a["values"], a["next_values"], a["terminations"], a["truncations"], 0.99, 0.95
    )
    assert not torch.allclose(adv_a, with_env_reward)


def test_ppo_loss_is_the_clipped_surrogate():
    torch.manual_seed(0)
    agent = v.Agent(8, 4, (16,))
    obs, actions = torch.randn(32, 8), torch.randint(0, 4, (32,))
    with torch.no_grad():
        old_logp = agent.dist(obs).log_prob(actions)
    adv, ret = torch.randn(32), torch.randn(32)
    args = SimpleNamespace(clip_coef=0.2, vf_coef=0.5, ent_coef=0.0)
    loss, info = v.ppo_loss(agent, obs, actions, old_logp, adv, ret, args)
    norm_adv = (adv - adv.mean()) / (adv.std() + 1e-8)  # ratio 1: the surrogate is -mean(A)
    torch.testing.assert_close(info["losses/policy_loss"], -norm_adv.mean(), atol=1e-6, rtol=0)
    loss.backward()
    assert all(p.grad is not None for p in agent.parameters())


@pytest.mark.parametrize("ratio", [1.5, 0.5])
def test_ppo_loss_clips_the_ratio_where_it_helps_the_objective_and_adds_value_and_entropy_terms(ratio):
    torch.manual_seed(0)
    agent = v.Agent(8, 4, (16,))
    obs, actions = torch.randn(32, 8), torch.randint(0, 4, (32,))
    with torch.no_grad():
        old_logp = agent.dist(obs).log_prob(actions) - math.log(ratio)  # every ratio pi / pi_old is `ratio`
        values, entropy = agent.value(obs), agent.dist(obs).entropy().mean()
    adv = torch.linspace(-1.0, 1.0, 32)  # both signs, mean 0
    ret = torch.randn(32)
    args = SimpleNamespace(clip_coef=0.2, vf_coef=0.5, ent_coef=0.01)
    loss, info = v.ppo_loss(agent, obs, actions, old_logp, adv, ret, args)
    a = adv / adv.std()
    # the pessimistic bound: the clipped ratio (1.2 or 0.8) counts where it gives the smaller objective
    kept = torch.where(a > 0, torch.full_like(a, min(ratio, 1.2)), torch.full_like(a, max(ratio, 0.8)))
    torch.testing.assert_close(info["losses/policy_loss"], (-a * kept).mean())
    torch.testing.assert_close(info["losses/value_loss"], 0.5 * (values - ret).pow(2).mean())
    torch.testing.assert_close(info["losses/entropy"], entropy)
    # every ratio is r: approx KL (r - 1) - log r; every ratio is outside [0.8, 1.2], so all of them count as clipped
    torch.testing.assert_close(info["losses/approx_kl"], torch.tensor(ratio - 1 - math.log(ratio)), atol=1e-5, rtol=1e-4)
    assert info["losses/clipfrac"].item() == 1.0
    expected = (-a * kept).mean() + 0.5 * 0.5 * (values - ret).pow(2).mean() - 0.01 * entropy
    torch.testing.assert_close(loss, expected)


# ----- end to end -----


def test_collect_ppo_writes_integer_actions_that_replay(tiny_discrete_demos):
    with np.load(tiny_discrete_demos, allow_pickle=False) as f:
        data = {k: f[k] for k in f.files}
    assert data["actions"].dtype == np.int64 and data["actions"].ndim == 1
    assert json.loads(str(data["meta"]))["algo"] == "ppo"
    env = gym.make(DISCRETE_ENV)
    obs, _ = env.reset(seed=int(data["episode_seeds"][0]))
    total = 0.0
    for t in range(int(data["episode_lengths"][0])):
        np.testing.assert_array_equal(obs.astype(np.float32), data["obs"][t])
        obs, reward, *_ = env.step(int(data["actions"][t]))
        total += float(reward)
    assert total == pytest.approx(data["episode_returns"][0])
    assert torch.load(tiny_discrete_demos.replace(".npz", ".pt"), weights_only=True)["discrete"] is True


def test_collect_a2c_end_to_end(tmp_path):
    out = str(tmp_path / "a2c.npz")
    args = ("--env-id", DISCRETE_ENV, "--algo", "a2c", "--total-timesteps", "400", "--eval-freq", "200")
    run_script("collect_experts.py", *args, "--eval-episodes", "1", "--num-episodes", "1", "--output", out, cwd=str(tmp_path))
    ckpt = torch.load(out.replace(".npz", ".pt"), weights_only=True)
    assert ckpt["algo"] == "a2c" and ckpt["training_steps"] > 0
    with np.load(out, allow_pickle=False) as f:
        assert json.loads(str(f["meta"]))["algo"] == "a2c"


def test_collect_ppo_continuous_keeps_the_normaliser(tmp_path):
    out = str(tmp_path / "ip.npz")
    args = ("--env-id", "InvertedPendulum-v4", "--algo", "ppo", "--total-timesteps", "512", "--num-envs", "2")
    args += ("--num-steps", "256", "--update-epochs", "1", "--eval-freq", "512", "--eval-episodes", "1")
    proc = run_script("collect_experts.py", *args, "--num-episodes", "1", "--output", out, "--cuda", cwd=str(tmp_path))
    assert torch.cuda.is_available() or "note: --cuda, but this torch sees no CUDA device" in proc.stdout
    ckpt = torch.load(out.replace(".npz", ".pt"), weights_only=True)
    assert ckpt["normalize_obs"] is True and ckpt["actor"]["obs_count"] > 500  # every step updated the statistics


def test_vlbirl_ppo_end_to_end(tiny_discrete_demos, tmp_path):
    runs = tmp_path / "runs"
    args = ("--expert-data", tiny_discrete_demos, "--total-timesteps", "2100", "--num-envs", "2", "--num-steps", "256")
    args += ("--update-epochs", "2", "--eval-freq", "1024", "--eval-episodes", "1", "--final-eval-episodes", "3")
    proc = run_script(
        "vlbirl_ppo.py", *args, "--runs-dir", str(runs), "--cuda", "--irl-warmup", "100"
    )  # --cuda on this CPU build: a note
    assert torch.cuda.is_available() or "note: --cuda, but this torch sees no CUDA device" in proc.stdout
    assert "note: --total-timesteps 2100 is no whole number of rollouts of 512: 2048 steps" in proc.stdout  # said, not silent
    (run_dir,) = glob.glob(str(runs / "*"))
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    assert summary["total_timesteps"] == 2048 and summary["final_eval_episodes"] == 3
    for key in ("eval_return_mean", "best_eval_return", "expert_return_mean", "normalized_score", "ile", "sps"):
        assert key in summary
    tags = scalars(run_dir)
    for tag in ("irl/reverse_kl", "irl/expert_accuracy", "irl/reward_true_corr", "losses/policy_loss", "eval/return_mean"):
        assert tag in tags, tag
    for tag in ("losses/approx_kl", "losses/clipfrac", "losses/explained_variance"):  # CleanRL's PPO diagnostics
        assert len(tags[tag]) == 4 and all(np.isfinite(tags[tag])), tag
    assert len(tags["irl/reverse_kl"]) == 4  # one IRL round per rollout of 512 steps
    # after the warm-up's 100 updates C_theta tells the expert's pairs from B's (B's on both sides: a sum of exactly 1)
    assert tags["irl/expert_accuracy"][0] + tags["irl/learner_accuracy"][0] > 1.5
    assert {"agent", "classifier", "reward_net"} <= set(torch.load(os.path.join(run_dir, "best.pt"), weights_only=True))


def bad(*args: str) -> str:
    return error_line("vlbirl_ppo.py", *args)


def test_box_env_points_to_td3(tiny_discrete_demos):
    assert "vlbirl_td3.py" in bad("--env-id", "InvertedPendulum-v4", "--expert-data", tiny_discrete_demos)


def test_missing_demos_name_the_ppo_command(tmp_path):
    msg = bad("--expert-data", str(tmp_path / "none.npz"))
    assert f"python collect_experts.py --env-id {DISCRETE_ENV} --algo ppo" in msg


def test_continuous_demos_for_a_discrete_env(tiny_demos):
    msg = bad("--expert-data", tiny_demos)
    assert "(4,)" in msg and "(8,)" in msg and "Discrete(4)" in msg
