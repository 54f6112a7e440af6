"""The learned reward judged on its own, in all three scripts: agreement with the true reward (Pearson, Spearman) and
reward transfer (--reward-checkpoint: a fresh learner on a frozen R_phi)."""

import glob
import json
import os

import numpy as np
import pytest
import torch
from conftest import CONTINUOUS_ARM_ENV, DISCRETE_ENV, ROOT, TINY_ENV, error_line, run_script, scalars
from scipy.stats import pearsonr, spearmanr

import vlbirl_ppo
import vlbirl_sac_assistive
import vlbirl_td3

MODULES = (vlbirl_td3, vlbirl_ppo, vlbirl_sac_assistive)

TD3 = (
    *("--env-id", TINY_ENV, "--total-timesteps", "400", "--learning-starts", "200", "--rollout-steps", "200"),
    *("--gradient-steps", "10", "--irl-updates", "3", "--eval-freq", "200", "--eval-episodes", "2"),
    *("--final-eval-episodes", "3", "--hidden-sizes", "32", "32"),
)
PPO = (
    *("--env-id", DISCRETE_ENV, "--total-timesteps", "1024", "--num-envs", "2", "--num-steps", "256"),
    *("--update-epochs", "1", "--eval-freq", "512", "--eval-episodes", "1", "--final-eval-episodes", "2"),
)
SAC = (
    *("--env-id", CONTINUOUS_ARM_ENV, "--total-timesteps", "400", "--learning-starts", "200", "--rollout-steps", "200"),
    *("--gradient-steps", "10", "--irl-updates", "3", "--eval-freq", "200", "--eval-episodes", "2"),
    *("--final-eval-episodes", "2", "--hidden-sizes", "32", "32", "--irl-hidden-sizes", "8", "8"),
)
SCRIPTS = {"td3": ("vlbirl_td3.py", TD3, "tiny_demos"), "ppo": ("vlbirl_ppo.py", PPO, "tiny_discrete_demos")}
SCRIPTS["sac"] = ("vlbirl_sac_assistive.py", SAC, "tiny_sac_demos")


def load_tool():
    import importlib.util

    spec = importlib.util.spec_from_file_location("reward_agreement", os.path.join(ROOT, "benchmark", "reward_agreement.py"))
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool


@pytest.mark.parametrize("module", [*MODULES, "benchmark/reward_agreement.py"], ids=lambda m: getattr(m, "__name__", m))
def test_correlations_match_scipy(module):
    """Pearson's (each script's irl/reward_true_corr) and, in the agreement tool, Spearman's, against scipy's."""
    module = load_tool() if isinstance(module, str) else module
    rng = np.random.default_rng(0)
    x = rng.integers(0, 5, 200).astype(float)  # many ties
    y = x + rng.normal(0, 2, 200)
    x_given, y_given = x.copy(), y.copy()
    assert module.correlation(x, y) == pytest.approx(pearsonr(x, y)[0], abs=1e-12)
    assert module.correlation(np.exp(3 * y), y) < 0.9
    assert np.isnan(module.correlation(np.ones(5), np.arange(5.0)))  # a constant true reward (InvertedPendulum)
    if module.__name__ == "reward_agreement":
        assert module.correlation(x, y, rank=True) == pytest.approx(spearmanr(x, y)[0], abs=1e-12)
        assert np.array_equal(x, x_given) and np.array_equal(y, y_given)  # the caller's arrays, not their ranks
        # a monotone but nonlinear learned reward agrees perfectly in rank, not linearly
        assert module.correlation(np.exp(3 * y), y, rank=True) == pytest.approx(1.0)
        assert np.isnan(module.correlation(np.arange(5.0), np.ones(5), rank=True))


def run(script: str, flags: tuple, demos: str, runs, *extra: str) -> tuple[str, dict]:
    run_script(script, *flags, "--expert-data", demos, "--runs-dir", str(runs), *extra)
    (run_dir,) = glob.glob(str(runs / "*"))
    with open(os.path.join(run_dir, "summary.json")) as f:
        return run_dir, json.load(f)


@pytest.mark.parametrize("learner", ["td3", "ppo", "sac"])
def test_reward_transfer_trains_a_fresh_learner_on_the_frozen_reward(learner, request, tmp_path):
    script, flags, fixture = SCRIPTS[learner]
    demos = request.getfixturevalue(fixture)
    source_dir, source = run(script, flags, demos, tmp_path / "irl")
    source_reward = torch.load(os.path.join(source_dir, "best.pt"), weights_only=True)["reward_net"]
    ckpt = os.path.join(source_dir, "best.pt")
    run_dir, summary = run(script, flags, demos, tmp_path / "transfer", "--reward-checkpoint", ckpt, "--seed", "2")
    assert summary["args"]["reward_checkpoint"] == ckpt
    transferred = torch.load(os.path.join(run_dir, "best.pt"), weights_only=True)
    for name, tensor in source_reward.items():  # no reward updates: R_phi is the checkpoint's, bit for bit
        torch.testing.assert_close(transferred["reward_net"][name], tensor, rtol=0, atol=0)
    tags = scalars(run_dir)
    assert "eval/return_mean" in tags and "irl/reward_true_corr" in tags
    assert "irl/reverse_kl" not in tags and "irl/classifier_loss" not in tags  # Algorithm 1, lines 5-8 left out
    # a transfer run's own best.pt transfers again
    run(script, flags, demos, tmp_path / "again", "--reward-checkpoint", os.path.join(run_dir, "best.pt"))


def test_reward_checkpoint_errors(tiny_demos, tiny_sac_demos, tmp_path):
    base = (*TD3, "--expert-data", tiny_demos, "--runs-dir", str(tmp_path / "runs"))
    line = error_line("vlbirl_td3.py", *base, "--reward-checkpoint", str(tmp_path / "none.pt"))
    assert "does not exist" in line and "best.pt" in line
    line = error_line("vlbirl_td3.py", *base, "--reward-checkpoint", os.path.join(os.path.dirname(__file__), "conftest.py"))
    assert "not a torch checkpoint" in line
    expert_ckpt = tiny_demos.replace(".npz", ".pt")  # an expert checkpoint of collect_experts.py: no reward in it
    assert "holds no reward_net" in error_line("vlbirl_td3.py", *base, "--reward-checkpoint", expert_ckpt)
    source_dir, _ = run("vlbirl_td3.py", TD3, tiny_demos, tmp_path / "irl")
    sac = (*SAC, "--expert-data", tiny_sac_demos, "--runs-dir", str(tmp_path / "runs"))
    line = error_line("vlbirl_sac_assistive.py", *sac, "--reward-checkpoint", os.path.join(source_dir, "best.pt"))
    assert f"learned on {TINY_ENV}, not on {CONTINUOUS_ARM_ENV}" in line
    assert not os.path.exists(tmp_path / "runs")  # bad input makes no run folder


@pytest.mark.parametrize("learner", ["td3", "ppo", "sac"])
def test_the_agreement_tool_scores_a_runs_best_reward_on_the_demonstrations_random_and_learner_episodes(
    learner, request, tmp_path
):
    """benchmark/reward_agreement.py RUN_DIR: R_phi of best.pt against the true reward over the demonstrations, one
    random-action episode and one best-policy episode from each final start; written once to
    RUN_DIR/reward_agreement.json and read back, never overwritten."""
    script, flags, fixture = SCRIPTS[learner]
    demos = request.getfixturevalue(fixture)
    run_dir, summary = run(script, flags, demos, tmp_path)
    tool = load_tool()
    agreement = tool.reward_agreement(run_dir)
    with np.load(demos, allow_pickle=False) as f:
        demo_rows, final_episodes = len(f["obs"]), summary["final_eval_episodes"]
    assert agreement["reward_transitions"] >= demo_rows + 2 * final_episodes and agreement["best_step"] > 0
    for key in ("reward_pearson", "reward_spearman"):
        if learner == "td3":  # InvertedPendulum's true reward is 1 at every step: no correlation is defined
            assert np.isnan(agreement[key]), key
        else:  # LunarLander's and Reacher's vary: a correlation, of some sign
            assert np.isfinite(agreement[key]) and -1.0 <= agreement[key] <= 1.0, key
    run_script("benchmark/reward_agreement.py", run_dir)
    out = os.path.join(run_dir, "reward_agreement.json")
    with open(out) as f:
        assert json.load(f)["reward_transitions"] == agreement["reward_transitions"]
    with open(out, "w") as f:
        json.dump({"reward_pearson": 0.5}, f)
    assert "reward_pearson 0.5" in run_script("benchmark/reward_agreement.py", run_dir).stdout  # read, not overwritten
    assert "holds no best.pt" in error_line("benchmark/reward_agreement.py", str(tmp_path))
