"""benchmark/: the baselines, the grid runner, the aggregator and the expert ranking, on budgets of seconds."""

import contextlib
import glob
import importlib.util
import json
import math
import os
import signal
import sys
import time
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import ROOT, TINY_ENV, error_line, run_script, start_until
from torch.utils.tensorboard import SummaryWriter

import collect_experts


def load(name: str):
    spec = importlib.util.spec_from_file_location(name, os.path.join(ROOT, "benchmark", f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


baselines, grid, aggregate, bench_run = load("baselines"), load("grid"), load("aggregate"), load("run")

# what the tables read, in the summary.json of every method
SUMMARY_KEYS = {"env_id", "seed", "total_timesteps", "eval_return_mean", "eval_return_std", "best_eval_return"}
SUMMARY_KEYS |= {"expert_return_mean", "random_return_mean", "normalized_score", "ile", "reward_pearson", "reward_spearman"}
SUMMARY_KEYS |= {"wall_time_s", "provenance", "args"}
TINY_BASELINE = (
    *("--env-id", TINY_ENV, "--total-timesteps", "512", "--num-envs", "2", "--num-steps", "128", "--batch-size", "64"),
    *("--n-epochs", "1", "--demo-batch-size", "8", "--eval-freq", "256", "--eval-episodes", "1"),
    *("--final-eval-episodes", "2", "--bc-steps", "4", "--bc-eval-freq", "2", "--bc-batch-size", "8"),
)
TINY_BC = ("--method", "bc", *TINY_BASELINE, "--hidden-sizes", "8")  # (the PPO generator keeps SB3's sizes)


# ----- benchmark/baselines.py -----


def test_baselines_choose_and_test_on_the_seeds_of_the_vlbirl_scripts():
    import vlbirl_td3

    args = SimpleNamespace(final_eval_episodes=50, eval_episodes=10)
    demo_seeds = np.arange(25) + 10_000
    final, selection, ile = baselines.evaluation_seeds(demo_seeds, args)
    assert (final, selection, ile) == vlbirl_td3.evaluation_seeds(demo_seeds, args)
    assert not set(selection) & set(final)


needs_imitation = pytest.mark.skipif(
    baselines.MISSING is not None, reason=f"imitation is not installed (requirements-imitation.txt): {baselines.MISSING}"
)


@needs_imitation
def test_transitions_are_the_demonstrations_with_terminations_as_dones(tiny_demos, tmp_path):
    env = gym.make(TINY_ENV)
    transitions, data = baselines.load_transitions(tiny_demos, env)
    np.testing.assert_array_equal(transitions.obs, data["obs"])
    np.testing.assert_array_equal(transitions.acts, data["actions"])
    np.testing.assert_array_equal(transitions.next_obs, data["next_obs"])
    np.testing.assert_array_equal(transitions.dones, data["terminations"].astype(bool))  # not the time-limit ends
    # the compact layout (no next_obs, one final_obs per episode) gives the same transitions
    compact = {k: v for k, v in data.items() if k != "next_obs"}
    compact["final_obs"] = data["next_obs"][np.cumsum(data["episode_lengths"]) - 1]
    np.savez(tmp_path / "compact.npz", **compact)
    again, _ = baselines.load_transitions(str(tmp_path / "compact.npz"), env)
    np.testing.assert_array_equal(again.next_obs, transitions.next_obs)


def summary_of(runs) -> tuple[str, dict]:
    (run_dir,) = glob.glob(str(runs / "*"))
    with open(os.path.join(run_dir, "summary.json")) as f:
        return run_dir, json.load(f)


@needs_imitation
@pytest.mark.parametrize("method", ["gail", "bc"])
def test_baseline_runs_write_the_vlbirl_summary(method, tiny_demos, tmp_path):
    runs = tmp_path / "runs"
    flags = TINY_BC if method == "bc" else ("--method", method, *TINY_BASELINE)
    run_script("benchmark/baselines.py", *flags, "--expert-data", tiny_demos, "--runs-dir", str(runs))
    run_dir, summary = summary_of(runs)
    assert SUMMARY_KEYS <= set(summary) and summary["final_eval_episodes"] == 2
    assert len(summary["provenance"]["git_commit"]) == 40
    assert summary["provenance"].get("imitation") == ("1.0.1" if method == "gail" else None)  # our BC needs no imitation
    expert, rand = summary["expert_return_mean"], summary["random_return_mean"]
    assert summary["normalized_score"] == pytest.approx((summary["eval_return_mean"] - rand) / (expert - rand))
    assert summary["total_timesteps"] == (512 if method == "gail" else 0)  # BC takes no env steps
    assert (summary["reward_pearson"] is None) == (method == "bc")  # BC learns no reward
    logged = aggregate.scalars(run_dir, "eval/return_mean")
    assert list(logged[0]) == ([256, 512] if method == "gail" else [2, 4])  # gail: env steps; bc: every --bc-eval-freq updates


def test_bc_normalises_by_the_demonstrations_and_outputs_actions_in_the_box():
    rng = np.random.default_rng(0)
    obs = rng.normal(5.0, 100.0, (500, 3)).astype(np.float32)  # far from unit scale
    space = gym.spaces.Box(np.array([-1.0, 0.0], np.float32), np.array([3.0, 1.0], np.float32))
    policy = baselines.BCPolicy(obs, space, (8,), normalize=True)
    np.testing.assert_allclose(policy.obs_mean.numpy(), obs.mean(0), rtol=1e-5)
    np.testing.assert_allclose(policy.obs_std.numpy(), obs.std(0) + 1e-6, rtol=1e-5)
    x = torch.as_tensor(obs)
    with torch.no_grad():
        first = policy.net[0](torch.as_tensor((obs - obs.mean(0)) / (obs.std(0) + 1e-6)))
        torch.testing.assert_close(policy.net[0]((x - policy.obs_mean) / policy.obs_std), first)
        actions = policy(x)
    assert (actions[:, 0] >= -1).all() and (actions[:, 0] <= 3).all() and (actions[:, 1] >= 0).all()
    raw = baselines.BCPolicy(obs, space, (8,), normalize=False)
    assert (raw.obs_mean == 0).all() and (raw.obs_std == 1).all()


def test_bc_loss_is_mse_on_actions_or_cross_entropy_on_discrete_ones_and_it_learns_the_expert():
    torch.manual_seed(0)
    obs = np.random.default_rng(1).normal(size=(256, 4)).astype(np.float32)
    box = gym.spaces.Box(-np.ones(2, np.float32), np.ones(2, np.float32))
    policy = baselines.BCPolicy(obs, box, (32,), normalize=True)
    x, target = torch.as_tensor(obs), torch.tanh(torch.as_tensor(obs[:, :2]) - torch.as_tensor(obs[:, 2:]))
    with torch.no_grad():
        assert baselines.bc_loss(policy, x, target).item() == pytest.approx(((policy(x) - target) ** 2).mean().item())
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    for _ in range(300):
        loss = baselines.bc_loss(policy, x, target)
        optimizer.zero_grad(), loss.backward(), optimizer.step()
    assert loss.item() < 0.01 and np.abs(policy.act(obs) - target.numpy()).max() < 0.5
    discrete = baselines.BCPolicy(obs, gym.spaces.Discrete(3), (8,), normalize=True)
    labels = torch.tensor([0, 2, 1, 2])
    logits = discrete(x[:4])
    expected = -torch.log_softmax(logits, -1)[torch.arange(4), labels].mean()
    torch.testing.assert_close(baselines.bc_loss(discrete, x[:4], labels.float()), expected)
    assert (discrete.act(obs[:4]) == logits.argmax(-1).numpy()).all()


def test_bc_holds_out_validation_episodes_and_logs_their_loss(tiny_demos, tmp_path):
    runs = tmp_path / "runs"
    flags = (*TINY_BC, "--expert-data", tiny_demos, "--bc-val-episodes", "1")
    run_script("benchmark/baselines.py", *flags, "--runs-dir", str(runs))
    run_dir, _ = summary_of(runs)
    steps, values = aggregate.scalars(run_dir, "losses/bc_val_loss")
    assert list(steps) == [2, 4] and all(np.isfinite(values))
    episodes = len(np.load(tiny_demos)["episode_lengths"])
    line = error_line("benchmark/baselines.py", *flags[:-1], str(episodes), "--runs-dir", str(runs))
    assert f"--bc-val-episodes {episodes}" in line and f"holds {episodes} episodes" in line


@needs_imitation
def test_airl_reward_transfers_to_a_fresh_learner(tiny_demos, tmp_path):
    flags = (*TINY_BASELINE, "--expert-data", tiny_demos)
    run_script("benchmark/baselines.py", "--method", "airl", *flags, "--runs-dir", str(tmp_path / "airl"))
    airl_dir, _ = summary_of(tmp_path / "airl")
    reward = os.path.join(airl_dir, "reward.pt")
    run_script(
        "benchmark/baselines.py",
        "--method",
        "airl_transfer",
        *flags,
        "--reward-checkpoint",
        reward,
        "--runs-dir",
        str(tmp_path / "tr"),
    )
    _, summary = summary_of(tmp_path / "tr")
    assert summary["args"]["reward_checkpoint"] == reward and summary["total_timesteps"] >= 512
    line = error_line("benchmark/baselines.py", "--method", "airl_transfer", *flags, "--runs-dir", str(tmp_path / "x"))
    assert "--reward-checkpoint" in line and "reward.pt" in line


@needs_imitation
def test_the_papers_off_policy_generators_take_the_td3_scripts_settings_for_the_env():
    args = baselines.Args(method="gail", learner="td3", env_id="Walker2d-v4", total_timesteps=300_000)
    venv = baselines.make_venv(args.env_id, 1, 0)
    td3 = baselines.make_learner(args, venv, True, None)
    assert (td3.gamma, td3.buffer_size, td3.learning_starts, td3.batch_size) == (0.98, 200_000, 10_000, 256)  # Walker2d's
    assert (td3.train_freq.frequency, td3.gradient_steps, td3.policy_delay) == (1000, 1000, 2)
    assert [m.out_features for m in td3.actor.mu if isinstance(m, torch.nn.Linear)] == [400, 300, 6]
    np.testing.assert_array_equal(td3.action_noise._sigma, np.full(6, 0.2))
    assert (td3.target_policy_noise, td3.target_noise_clip, td3.learning_rate) == (0.2, 0.5, 1e-3)
    sac = baselines.make_learner(baselines.Args(method="airl", learner="sac", env_id="Walker2d-v4"), venv, True, None)
    assert (sac.gamma, sac.train_freq.frequency, sac.gradient_steps, sac.batch_size) == (0.98, 1000, 1000, 256)
    assert [m.out_features for m in sac.critic.qf0 if isinstance(m, torch.nn.Linear)] == [400, 300, 1]
    small = baselines.make_learner(baselines.Args(method="gail", learner="td3", hidden_sizes=(32,)), venv, True, None)
    assert [m.out_features for m in small.critic.qf1 if isinstance(m, torch.nn.Linear)] == [32, 1]  # --hidden-sizes 32


BASELINE_CELLS = {"gail_td3": "td3", "airl_sac": "sac"}  # the paper's GAIL and AIRL setups: grid method, learner


@needs_imitation
def test_the_papers_gail_with_td3_and_airl_with_sac_are_grid_cells_and_gail_td3_runs_its_command(tmp_path):
    """The grid's gail_td3 and airl_sac cells are baselines.py with the paper's learners; gail_td3's command runs to
    the common summary (at --hidden-sizes 32 32: the test of AIRL-SAC below runs that learner to its end)."""
    out = str(tmp_path / "grid")
    cmds = {method: grid.command(grid.Args(out=out), TINY_ENV, "optimal", method, 1, 1000) for method in BASELINE_CELLS}
    for method, learner in BASELINE_CELLS.items():
        assert cmds[method][1:6] == ["benchmark/baselines.py", "--method", method.split("_")[0], "--learner", learner]
    run_script(*cmds["gail_td3"][1:], "--hidden-sizes", "32", "32")
    (path,) = glob.glob(os.path.join(grid.cell_dir(out, TINY_ENV, "optimal", "gail_td3", 1), "*", "summary.json"))
    with open(path) as f:
        summary = json.load(f)
    assert summary["args"]["learner"] == "td3" and summary["args"]["method"] == "gail"
    assert summary["total_timesteps"] == 1000 and SUMMARY_KEYS <= set(summary)  # one round of 1000 env steps
    assert summary["reward_transitions"] > 0  # (InvertedPendulum's true reward is constant: no correlation)
    assert list(aggregate.scalars(os.path.dirname(path), "eval/return_mean")[0]) == [1000]


@needs_imitation
def test_sigterm_stops_a_gail_run_at_the_next_round_with_resume_pt_in_one_line_and_resume_finishes_it(tiny_demos, tmp_path):
    """What `timeout`, Slurm and the grid's submitit checkpoint send: the run writes resume.pt at the end of the round
    it is in (exit status 143, one line that says how to go on), and --resume takes it to the end, one history."""
    from conftest import scalars, start_until_checkpoint

    runs = str(tmp_path / "runs")
    flags = ("--method", "gail", "--env-id", TINY_ENV, "--expert-data", tiny_demos, "--runs-dir", runs, "--num-envs", "2")
    flags += ("--num-steps", "128", "--batch-size", "64", "--n-epochs", "1", "--demo-batch-size", "8", "--eval-episodes", "1")
    flags += ("--total-timesteps", "5120", "--checkpoint-freq", "512", "--eval-freq", "1024", "--final-eval-episodes", "2")
    proc = start_until_checkpoint("benchmark/baselines.py", *flags, runs=runs, cwd=str(tmp_path))
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    (run_dir,) = glob.glob(os.path.join(runs, "*"))
    saved_step = torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)["global_step"]
    assert 512 <= saved_step < 5120 and saved_step % 256 == 0 and not os.path.exists(os.path.join(run_dir, "summary.json"))
    last = err.strip().splitlines()[-1]
    script = os.path.join(ROOT, "benchmark/baselines.py")
    assert last == f"SIGTERM at step {saved_step}: `python {script} --resume {run_dir}` goes on"
    assert f"resumed {run_dir} at step {saved_step}" in run_script("benchmark/baselines.py", "--resume", run_dir).stdout
    with open(os.path.join(run_dir, "summary.json")) as f:
        assert json.load(f)["resumed_at"] == [saved_step]
    steps = [step for step, _ in scalars(run_dir, steps=True)["eval/return_mean"]]
    assert steps == sorted(set(steps)) and steps[-1] == 5120


@needs_imitation
def test_a_killed_airl_sac_run_resumes_from_its_last_checkpoint_and_the_grid_resumes_its_cell(tmp_path):
    """SIGKILL after the first resume.pt (an AIRL-SAC cell takes longer than a session here): --resume takes the run
    to its end with one TensorBoard history and the step it resumed at, past its random phase; the grid's command
    for the stopped cell is that --resume; a finished run is not resumed again."""
    from conftest import scalars, start_until_checkpoint

    out = str(tmp_path / "grid")
    runs = grid.cell_dir(out, TINY_ENV, "optimal", "airl_sac", 1)
    flags = ("--method", "airl", "--learner", "sac", "--env-id", TINY_ENV, "--expert-data", "experts/InvertedPendulum-v4.npz")
    flags += ("--total-timesteps", "3000", "--checkpoint-freq", "1000", "--eval-freq", "1000", "--eval-episodes", "1")
    flags += ("--final-eval-episodes", "2", "--hidden-sizes", "32", "32", "--runs-dir", runs)
    proc = start_until_checkpoint("benchmark/baselines.py", *flags, runs=runs, cwd=ROOT)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    (run_dir,) = glob.glob(os.path.join(runs, "*"))
    saved = torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)
    assert saved["global_step"] == saved["num_timesteps"] == len(saved["buffer"]["actions"]) == 1000
    assert "log_ent_coef" in saved
    cmd = grid.command(SimpleNamespace(out=out, budget="medium"), TINY_ENV, "optimal", "airl_sac", 1, 3000)
    assert cmd[1:] == ["benchmark/baselines.py", "--resume", run_dir]
    msg = error_line("benchmark/baselines.py", "--resume", run_dir, "--total-timesteps", "5000", "--seed", "2")
    assert msg.endswith("own settings; --total-timesteps, --seed cannot change (only --torch-threads can)")

    assert f"resumed {run_dir} at step 1000 of 3000" in run_script(*cmd[1:]).stdout
    later = torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)  # the resumed run's, at 2000
    assert later["global_step"] == later["num_timesteps"] == len(later["buffer"]["actions"]) == 2000  # its counter went on
    assert not torch.equal(later["learner"]["policy"]["actor.mu.weight"], saved["learner"]["policy"]["actor.mu.weight"])
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    assert summary["total_timesteps"] == 3000 and summary["resumed_at"] == [1000]
    assert summary["args"]["learner"] == "sac" and summary["args"]["checkpoint_freq"] == 1000  # the run's own settings
    steps = [step for step, _ in scalars(run_dir, steps=True)["eval/return_mean"]]
    assert steps == [1000, 2000, 3000]
    assert "has finished" in error_line("benchmark/baselines.py", "--resume", run_dir)


@needs_imitation
def test_baseline_bad_input(tiny_demos, tmp_path):
    line = error_line("benchmark/baselines.py", "--env-id", TINY_ENV, "--expert-data", str(tmp_path / "none.npz"))
    assert "collect_experts.py --env-id InvertedPendulum-v4" in line
    line = error_line("benchmark/baselines.py", "--env-id", TINY_ENV, "--expert-data", tiny_demos, "--runs-dir", str(tmp_path))
    assert "fewer than a batch (1024)" in line
    line = error_line(
        "benchmark/baselines.py", "--env-id", "Hopper-v4", "--expert-data", tiny_demos, "--runs-dir", str(tmp_path)
    )
    assert "(4,)" in line and "(11,)" in line  # both shapes
    line = error_line("benchmark/baselines.py", "--method", "airl", "--learner", "td3", "--expert-data", tiny_demos)
    assert "TD3's policy is deterministic: --learner sac" in line
    line = error_line("benchmark/baselines.py", "--learner", "td3", "--env-id", "LunarLander-v3")
    assert "needs continuous actions" in line and "--learner ppo" in line
    line = error_line("benchmark/baselines.py", "--method", "gail", "--hidden-sizes", "32", "--expert-data", tiny_demos)
    assert "--hidden-sizes" in line and "ppo keeps SB3's [64,64]" in line
    line = error_line("benchmark/baselines.py", "--method", "bc", "--hidden-sizes", "0", "--expert-data", tiny_demos)
    assert "sizes of at least 1" in line


# ----- benchmark/run.py -----


def test_run_reads_a_finished_run_whose_flags_match_and_fills_in_flags_newer_than_the_run(tmp_path):
    learned = ["--env-id", "Hopper-v4", "--seed", "2", "--absorbing-reward", "learned"]
    wanted, defaults = bench_run.effective_args("vlbirl_td3.py", learned)
    assert wanted["gamma"] == 0.99 and wanted["irl_hidden_sizes"] == [16, 16]  # the per-env defaults, resolved
    older = {k: v for k, v in wanted.items() if k != "absorbing_reward"}  # a run made before the flag existed
    os.makedirs(tmp_path / "runs" / "a")
    with open(tmp_path / "runs" / "a" / "summary.json", "w") as f:
        json.dump({"args": {**older, "exp_name": "x", "runs_dir": "elsewhere"}}, f)
    # it did what --absorbing-reward learned does (BEFORE_FLAG), not what today's default, average, does
    assert bench_run.find_summary(str(tmp_path / "runs"), wanted, defaults)["run_dir"].endswith("a")
    today = bench_run.effective_args("vlbirl_td3.py", ["--env-id", "Hopper-v4", "--seed", "2"])
    assert today[0]["absorbing_reward"] == "average" and bench_run.find_summary(str(tmp_path / "runs"), *today) is None
    other = bench_run.effective_args("vlbirl_td3.py", [*learned[:2], "--seed", "3", *learned[4:]])
    assert bench_run.find_summary(str(tmp_path / "runs"), *other) is None
    # made before --irl-warmup: it had no warm-up, so it is a run of --irl-warmup 0 and not of today's default, 900
    no_warmup = bench_run.effective_args("vlbirl_td3.py", [*learned, "--irl-warmup", "0"])
    os.makedirs(tmp_path / "older" / "b")
    with open(tmp_path / "older" / "b" / "summary.json", "w") as f:
        json.dump({"args": {k: v for k, v in no_warmup[0].items() if k != "irl_warmup"}}, f)
    assert bench_run.find_summary(str(tmp_path / "older"), *no_warmup)["run_dir"].endswith("b")
    assert bench_run.find_summary(str(tmp_path / "older"), wanted, defaults) is None


def test_run_reads_a_run_with_a_removed_flag_only_at_the_setting_that_todays_code_does(tmp_path):
    wanted, defaults = bench_run.effective_args("vlbirl_td3.py", ["--env-id", "Hopper-v4", "--seed", "2"])
    assert "mean_penalty" not in wanted  # removed; its setting "each" is what the mean penalty now always is
    for name, setting in (("each", "each"), ("mean", "mean"), ("unknown", None)):
        os.makedirs(tmp_path / name / "a")
        ran = {**wanted, "mean_penalty": setting} if setting else {**wanted, "no_such_flag": 1}
        with open(tmp_path / name / "a" / "summary.json", "w") as f:
            json.dump({"args": ran}, f)
    assert bench_run.find_summary(str(tmp_path / "each"), wanted, defaults) is not None
    assert bench_run.find_summary(str(tmp_path / "mean"), wanted, defaults) is None
    assert bench_run.find_summary(str(tmp_path / "unknown"), wanted, defaults) is None
    os.makedirs(tmp_path / "deterministic" / "a")  # --torch-deterministic, removed: every run had it on (its default)
    with open(tmp_path / "deterministic" / "a" / "summary.json", "w") as f:
        json.dump({"args": {**wanted, "torch_deterministic": True}}, f)
    assert bench_run.find_summary(str(tmp_path / "deterministic"), wanted, defaults) is not None


def test_run_reads_a_resumed_run_as_the_run_it_finished(tmp_path):
    wanted, defaults = bench_run.effective_args("vlbirl_td3.py", ["--env-id", "Hopper-v4", "--seed", "2"])
    os.makedirs(tmp_path / "runs" / "a")
    with open(tmp_path / "runs" / "a" / "summary.json", "w") as f:  # stopped, resumed with its folder, finished
        json.dump({"args": {**wanted, "resume": "runs/a", "checkpoint_freq": 5000, "progress_freq": 60.0}}, f)
    assert bench_run.find_summary(str(tmp_path / "runs"), wanted, defaults)["run_dir"].endswith("a")


def test_run_goes_on_with_a_stopped_run_of_the_same_flags(tmp_path):
    wanted, defaults = bench_run.effective_args("vlbirl_td3.py", ["--env-id", "Hopper-v4", "--seed", "2"])
    shorter = {**wanted, "total_timesteps": wanted["total_timesteps"] // 2}
    for name, args, summary in (("same", wanted, None), ("seed3", {**wanted, "seed": 3}, None), ("done", wanted, wanted)):
        os.makedirs(tmp_path / "runs" / name)
        torch.save({"args": {**args, "runs_dir": "elsewhere"}}, tmp_path / "runs" / name / "resume.pt")
        if summary:
            (tmp_path / "runs" / name / "summary.json").write_text(json.dumps({"args": summary}))
        time.sleep(0.01)  # the newest folder is the one taken on
    assert bench_run.find_stopped(str(tmp_path / "runs"), wanted, defaults).endswith("same")
    os.remove(tmp_path / "runs" / "same" / "resume.pt")
    assert bench_run.find_stopped(str(tmp_path / "runs"), wanted, defaults) is None
    # a run taken on from a shorter budget (--resume --total-timesteps) and stopped again: its summary is the shorter one's
    (tmp_path / "runs" / "done" / "summary.json").write_text(json.dumps({"args": shorter}))
    assert bench_run.find_stopped(str(tmp_path / "runs"), wanted, defaults).endswith("done")


def test_ctrl_c_stops_a_benchmark_run_in_one_line(tmp_path):
    runs = str(tmp_path / "runs")
    flags = ("--script", "vlbirl_td3.py", "--envs", TINY_ENV, "--steps", "100000", "--seeds", "1", "--runs-dir", runs)
    proc = start_until("benchmark/run.py", *flags, until=os.path.join(runs, "*", "events.out.*"))
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert err.strip().splitlines() == [
        f"stopped; `python {os.path.join(ROOT, 'benchmark', 'run.py')} {' '.join(flags)}` goes on: finished runs are read, "
        "a stopped one resumes"
    ]


# ----- benchmark/grid.py -----


def test_grid_skips_finished_cells_and_chains_transfers(tmp_path):
    out = str(tmp_path / "grid")
    flags = ("--envs", TINY_ENV, "--seeds", "1", "--steps", "1000", "--out", out, "--dry-run")
    proc = run_script("benchmark/grid.py", *flags)
    assert proc.stdout.splitlines()[0] == f"12 runs to go in {out}"  # 6 methods x 2 demo kinds
    assert (
        f"vlbirl_td3.py --env-id {TINY_ENV} --expert-data experts/{TINY_ENV}-noisy.npz --total-timesteps 1000" in proc.stdout
    )
    assert "after its vlbirl run" in proc.stdout and "after its airl run" in proc.stdout
    # a finished vlbirl run of other env steps (another budget's) does not count: its cell still runs
    cell = grid.cell_dir(out, TINY_ENV, "optimal", "vlbirl", 1)
    for name, steps in (("run_a", 500), ("run_b", 1000)):
        os.makedirs(os.path.join(cell, name))
        with open(os.path.join(cell, name, "summary.json"), "w") as f:
            json.dump({"total_timesteps": steps - 24, "args": {"total_timesteps": steps}}, f)  # PPO rounds to rollouts
        proc = run_script("benchmark/grid.py", *flags)
        assert proc.stdout.splitlines()[0] == f"{12 if steps == 500 else 11} runs to go in {out}", name
    # one of the cell's steps: the cell is skipped, and its transfer cell takes that run's best.pt
    assert f"--reward-checkpoint {os.path.join(cell, 'run_b', 'best.pt')}" in proc.stdout


def test_grid_resumes_stopped_vlbirl_and_gail_cells_from_their_newest_resume_pt_of_the_cells_steps(tmp_path):
    out = str(tmp_path / "grid")
    flags = ("--envs", TINY_ENV, "--demos", "optimal", "--seeds", "1", "--steps", "1000", "--out", out, "--dry-run")
    runs = (("vlbirl", "old", 1000, None), ("vlbirl", "other_budget", 500, None), ("vlbirl", "extended", 1000, 500))
    for method, name, steps, finished_at in (*runs, ("gail", "stopped", 1000, None)):
        run_dir = os.path.join(grid.cell_dir(out, TINY_ENV, "optimal", method, 1), name)
        os.makedirs(run_dir)
        torch.save({"args": {"total_timesteps": steps}, "global_step": 100}, os.path.join(run_dir, "resume.pt"))
        if finished_at:  # a summary of a shorter budget: taken on from it with --resume, then stopped
            with open(os.path.join(run_dir, "summary.json"), "w") as f:
                json.dump({"args": {"total_timesteps": finished_at}}, f)
        time.sleep(0.01)  # the newest folder is the one resumed
    proc = run_script("benchmark/grid.py", *flags, "--methods", "vlbirl", "gail")
    cell = grid.cell_dir(out, TINY_ENV, "optimal", "vlbirl", 1)
    assert proc.stdout.splitlines()[0] == f"2 runs to go in {out}"
    # the vlbirl cell goes on from the newest stopped run of its own budget, with that run's own settings, here one
    # taken on from 500 steps; without it, from the older one
    assert f"vlbirl_td3.py --resume {os.path.join(cell, 'extended')}\n" in proc.stdout
    os.remove(os.path.join(cell, "extended", "resume.pt"))
    proc = run_script("benchmark/grid.py", *flags, "--methods", "vlbirl", "gail")
    assert f"vlbirl_td3.py --resume {os.path.join(cell, 'old')}\n" in proc.stdout
    # a stopped gail run goes on too (baselines.py's --resume)
    assert (
        f"benchmark/baselines.py --resume {os.path.join(grid.cell_dir(out, TINY_ENV, 'optimal', 'gail', 1), 'stopped')}\n"
        in proc.stdout
    )


def test_ctrl_c_stops_a_grid_and_its_running_cell_in_one_line_each(tmp_path):
    """A Ctrl-C at the terminal reaches the grid and its local cells: the grid waits for the cell, records that it
    stopped, says in one line how to go on and exits with 130; the cell leaves its own line in its log.txt."""
    out = str(tmp_path / "grid")
    flags = ("--envs", TINY_ENV, "--methods", "vlbirl", "--demos", "optimal", "--seeds", "1", "--steps", "100000")
    flags = (*flags, "--out", out, "--tables", str(tmp_path / "tables"))
    cell = grid.cell_dir(out, TINY_ENV, "optimal", "vlbirl", 1)
    proc = start_until("benchmark/grid.py", *flags, until=os.path.join(cell, "*", "events.out.*"))  # the cell's run began
    os.killpg(proc.pid, signal.SIGINT)
    for _ in range(10):  # more Ctrl-Cs while the grid waits for its cell to stop (an impatient user) change nothing
        time.sleep(0.05)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert err.strip().splitlines() == [
        f"stopped with 1 of 1 runs to go (the local runs stopped); `python {os.path.join(ROOT, 'benchmark', 'grid.py')} "
        f"{' '.join(flags)}` goes on: finished runs are skipped and stopped ones resume from their resume.pt"
    ]
    with open(os.path.join(cell, "log.txt")) as f:
        assert f.read().strip().splitlines()[-1].startswith("stopped at step ")
    (record,) = glob.glob(os.path.join(out, "grid_*.json"))
    with open(record) as f:
        assert json.load(f)["stopped"] is True
    assert "stopped (Ctrl-C) after" in aggregate.grid_record(out)  # the tables do not list it as a finished grid


def test_a_cell_stopped_by_sigterm_is_recorded_as_stopped_not_failed_and_the_same_command_finishes_it(tmp_path):
    """`kill PID` of a cell's run (how a long cell is paused): the run writes resume.pt and exits 143 (an IQ-Learn
    cell, the cheapest that does: it stops at its next env step; the VLB-IRL scripts' own tests stop theirs); the
    grid counts the cell as stopped, not failed (its record, the tables' list of grids), and the same command goes on."""
    out = str(tmp_path / "grid")
    flags = ("--envs", TINY_ENV, "--methods", "iq_learn", "--demos", "optimal", "--seeds", "1", "--steps", "1400")
    flags = (*flags, "--out", out, "--tables", str(tmp_path / "tables"))
    cell = grid.cell_dir(out, TINY_ENV, "optimal", "iq_learn", 1)
    proc = start_until("benchmark/grid.py", *flags, until=os.path.join(cell, "*", "events.out.*"))  # SIGTERM is handled
    with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as f:
        (run_pid,) = map(int, f.read().split())
    os.kill(run_pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1 and "Traceback" not in err, err
    (record,) = glob.glob(os.path.join(out, "grid_*.json"))
    with open(record) as f:
        assert {k: v for k, v in json.load(f).items() if k.startswith("runs_")} == {
            "runs_done": 0,
            "runs_failed": 0,
            "runs_stopped": 1,
        }
    assert "0 runs (1 more stopped by SIGTERM, resumable)" in aggregate.grid_record(out)
    proc = run_script("benchmark/grid.py", *flags)
    assert f"1 runs to go in {out}" in proc.stdout and "optimal iq_learn 1: done" in proc.stdout, proc.stdout
    with open(os.path.join(cell, "log.txt")) as f:
        assert [line for line in f if line.startswith("$ ")][-1].split()[-2] == "--resume"


def test_grid_medium_stages_name_their_cells():
    flags = ("--budget", "medium", "--out", "/nonexistent/grid", "--dry-run")
    stage1 = run_script("benchmark/grid.py", *flags, "--stage", "1").stdout
    assert stage1.splitlines()[0] == "20 runs to go in /nonexistent/grid"  # 5 envs x VLB-IRL, GAIL, AIRL, BC x seed 1
    assert "vlbirl_td3.py --env-id Walker2d-v4 --expert-data experts/Walker2d-v4.npz --total-timesteps 300000" in stage1
    assert "--method gail --env-id LunarLander-v3 --expert-data experts/LunarLander-v3.npz --total-timesteps 1000000" in stage1
    stage4 = run_script("benchmark/grid.py", *flags, "--stage", "4").stdout
    assert "experts/Ant-v4-noisy.npz --total-timesteps 300000 --seed 3" in stage4 and "--paper-exact" in stage4
    stage5 = run_script("benchmark/grid.py", *flags, "--stage", "5").stdout
    assert stage5.splitlines()[0] == "24 runs to go in /nonexistent/grid"  # 2 envs x 2 demo counts x 2 methods x 3
    assert "experts/Hopper-v4.npz --total-timesteps 300000 --seed 1" in stage5 and "--num-expert-episodes 1" in stage5
    assert "no --stage 9" in error_line("benchmark/grid.py", *flags, "--stage", "9")
    assert "--slurm-partition" in error_line("benchmark/grid.py", *flags, "--executor", "slurm")


@pytest.mark.skipif(
    importlib.util.find_spec("submitit") is None, reason="submitit is not installed (requirements-baselines.txt)"
)
def test_grid_runs_a_cell_through_submitits_local_executor_and_resumes(tmp_path):
    out = str(tmp_path / "grid")
    env_id = "LunarLander-v3"  # the cheapest VLB-IRL cell (one PPO rollout), and a true reward that varies
    flags = ("--envs", env_id, "--methods", "vlbirl", "--demos", "optimal", "--seeds", "1", "--steps", "2048")
    flags += ("--out", out, "--tables", str(tmp_path / "tables"), "--executor", "submitit-local")
    proc = run_script("benchmark/grid.py", *flags)
    assert "optimal vlbirl 1: done" in proc.stdout and "0 failed" in proc.stdout
    (summary,) = glob.glob(os.path.join(grid.cell_dir(out, env_id, "optimal", "vlbirl", 1), "*", "summary.json"))
    with open(summary) as f:
        assert json.load(f)["total_timesteps"] == 2048
    with open(os.path.join(os.path.dirname(summary), "reward_agreement.json")) as f:  # R_phi's agreement, after the run
        agreement = json.load(f)
    (run,) = aggregate.load_runs(out)  # the tables read it
    assert run["reward_transitions"] == agreement["reward_transitions"] > 0
    assert run["reward_pearson"] == agreement["reward_pearson"] and -1 <= run["reward_pearson"] <= 1
    assert glob.glob(os.path.join(out, "submitit", "*_result.pkl"))  # it went through submitit's job machinery
    assert run_script("benchmark/grid.py", *flags).stdout.splitlines()[0] == f"0 runs to go in {out}"


@pytest.mark.skipif(
    importlib.util.find_spec("submitit") is None, reason="submitit is not installed (requirements-baselines.txt)"
)
def test_a_cell_checkpointed_by_submitit_stops_its_run_and_requeues_as_its_resume(tmp_path):
    """What Slurm's warning before the time limit (or a preemption) does to a grid job: submitit calls the job's
    `checkpoint`, which stops the run by SIGTERM (resume.pt) and returns the job to requeue; that job resumes it."""
    import threading

    args = grid.Args(envs=[TINY_ENV], steps=1400, out=str(tmp_path / "grid"), budget="reduced")
    cell = (TINY_ENV, "optimal", "iq_learn", 1)  # the cheapest cell that writes resume.pt on SIGTERM
    folder = grid.cell_dir(args.out, *cell)
    os.makedirs(folder)
    log_path = os.path.join(folder, "log.txt")
    job = grid.Cell(args, cell, 1400, log_path, {**os.environ, "PYTHONWARNINGS": "ignore::DeprecationWarning"})
    status = []
    thread = threading.Thread(target=lambda: status.append(job()))
    thread.start()
    deadline = time.time() + 120
    while not glob.glob(os.path.join(folder, "*", "events.out.*")) and time.time() < deadline:  # SIGTERM is handled
        time.sleep(0.05)
    requeued = job.checkpoint()
    thread.join(timeout=120)
    assert status == [143]  # the run's own exit on SIGTERM, its resume.pt written
    (run_dir,) = (os.path.dirname(path) for path in glob.glob(os.path.join(folder, "*", "resume.pt")))
    assert not os.path.exists(os.path.join(run_dir, "summary.json"))
    assert requeued.result() == 0  # the requeued job: made anew, it resumes the stopped run
    with open(os.path.join(run_dir, "summary.json")) as f:
        assert json.load(f)["total_timesteps"] == 1400
    with open(log_path) as f:
        commands = [line.rstrip() for line in f if line.startswith("$ ")]
    assert len(commands) == 2 and commands[1].endswith(f"--resume {run_dir}")


def test_grid_runs_the_ablation_and_the_ceiling_as_the_vlbirl_script_one_flag_apart(tmp_path):
    out = str(tmp_path / "grid")
    flags = ("--envs", TINY_ENV, "--methods", "dac", "oracle", "bc", "--demos", "optimal", "--seeds", "1", "--steps", "1000")
    proc = run_script("benchmark/grid.py", *flags, "--out", out, "--dry-run")
    lines = proc.stdout.splitlines()
    assert lines[0] == f"3 runs to go in {out}"
    (dac,) = [line for line in lines if "--exp-name dac" in line]
    (oracle,) = [line for line in lines if "--exp-name oracle" in line]
    assert "vlbirl_td3.py" in dac and dac.endswith("--policy-reward classifier")
    assert "vlbirl_td3.py" in oracle and oracle.endswith("--policy-reward env")
    assert any("benchmark/baselines.py --method bc" in line for line in lines)
    proc = run_script("benchmark/grid.py", *flags[:1], "LunarLander-v3", *flags[2:], "--out", out, "--dry-run")
    (dac,) = [line for line in proc.stdout.splitlines() if "--exp-name dac" in line]  # PPO's too
    assert "vlbirl_ppo.py" in dac and dac.endswith("--policy-reward classifier")


def test_grid_bad_input():
    assert "unknown --methods dagger" in error_line("benchmark/grid.py", "--methods", "vlbirl", "dagger", "--dry-run")
    assert "give --steps" in error_line("benchmark/grid.py", "--envs", "Walker2d-v4", "--dry-run")
    assert "make them with collect_experts.py" in error_line(
        "benchmark/grid.py", "--envs", "Pusher-v5", "--steps", "9", "--dry-run"
    )


def test_script_for_env():
    assert grid.script_for("LunarLander-v3") == "vlbirl_ppo.py"
    assert grid.script_for("FeedingSawyer-v1") == "vlbirl_sac_assistive.py"
    assert grid.script_for("Hopper-v4") == "vlbirl_td3.py"


# ----- benchmark/aggregate.py -----


def fake_run(out: str, env_id: str, demos: str, method: str, seed: int, ret: float, curve: list[float]):
    run_dir = os.path.join(grid.cell_dir(out, env_id, demos, method, seed), f"{env_id}__{method}__{seed}__0")
    writer = SummaryWriter(run_dir)
    for i, value in enumerate(curve):
        writer.add_scalar("eval/return_mean", value, 1000 * (i + 1))
        writer.add_scalar("eval/ile", 100.0 - value, 1000 * (i + 1))
    writer.close()
    summary = {"env_id": env_id, "seed": seed, "total_timesteps": 2000, "eval_return_mean": ret, "eval_return_std": 1.0}
    summary |= {"best_eval_return": ret, "best_step": 2000, "expert_return_mean": 100.0, "expert_return_std": 0.0}
    summary |= {"random_return_mean": 0.0, "normalized_score": ret / 100.0, "ile": 1.0, "reward_pearson": 0.5}
    summary |= {"reward_spearman": 0.4, "sps": 1.0, "wall_time_s": 60.0}
    with open(os.path.join(run_dir, "summary.json"), "w") as f:
        json.dump(summary, f)


def test_aggregate_marks_the_best_and_the_methods_welch_cannot_tell_apart(tmp_path):
    gdir, out = str(tmp_path / "grid"), str(tmp_path / "results")
    returns = {"vlbirl": [90.0, 91.0, 92.0], "gail": [89.0, 92.0, 93.5], "airl": [10.0, 11.0, 12.0], "bc": [50, 51, 52]}
    returns["dac"] = [40.0]  # one run: untested
    for method, values in returns.items():
        for seed, ret in enumerate(values, 1):
            fake_run(gdir, TINY_ENV, "optimal", method, seed, ret, [ret / 2, ret])
    proc = run_script("benchmark/aggregate.py", "--grid", gdir, "--out", out)
    assert "from 13 runs" in proc.stdout
    with open(os.path.join(out, "tables.md")) as f:
        text = f.read()
    returns_table = text.split("### True return")[1].split("###")[0]
    rows = {line.split(" | ")[0][2:]: line for line in returns_table.splitlines() if line.startswith("| ")}
    best = np.mean(returns["gail"])
    assert f"**{best:.1f} +- {np.std(returns['gail'], ddof=1):.1f}**" in rows["GAIL"]  # the sample std
    assert rows["VLB-IRL"].rstrip(" |").endswith("†")  # p ~ 0.7: not told apart from GAIL
    assert "†" not in rows["AIRL"] and "†" not in rows["BC"]  # far below: different at p < 0.01
    assert rows["DAC (TD3/SAC/PPO on C_theta's logit)"].endswith("| 40.0 ‡ (1) |") and "‡" not in rows["BC"]
    assert "| random | 0.0 |" in text and "| expert | 100.0 +- 0.0 |" in text  # one random value: no spread shown
    assert "## Noisy demonstrations" not in text  # no noisy runs, no noisy table
    with open(os.path.join(out, "runs.csv")) as f:
        assert len(f.read().splitlines()) == 14
    for png in ("curves_optimal.png", "ile_optimal.png"):
        assert os.path.getsize(os.path.join(out, png)) > 5000


def test_aggregate_gives_the_iqm_and_the_probability_of_improvement_with_their_intervals(tmp_path):
    gdir, out = str(tmp_path / "grid"), str(tmp_path / "results")
    scores = {  # normalized scores by method, env and seed
        "vlbirl": {"Hopper-v4": [0.90, 0.91, 0.92], "Ant-v4": [0.80, 0.85, 0.95]},
        "gail": {"Hopper-v4": [0.20, 0.30, 0.10], "Ant-v4": [0.50, 0.40, 0.60]},  # below every VLB-IRL run
        "bc": {"Hopper-v4": [0.905, 0.95, 0.99], "Ant-v4": [0.90, 0.70]},  # two runs on Ant: seeds 1-2 count on both
        "airl": {"Hopper-v4": [0.5], "Ant-v4": [0.6]},  # one run: no interval
        "dac": {"Hopper-v4": [0.9, 0.9, 0.9]},  # not run on Ant
    }
    for method, by_env in scores.items():
        for env_id, values in by_env.items():
            for seed, score in enumerate(values, 1):
                fake_run(gdir, env_id, "optimal", method, seed, 100 * score, [100 * score])
    run_script("benchmark/aggregate.py", "--grid", gdir, "--out", out, "--iqm-envs", "Hopper-v4", "Ant-v4")
    with open(os.path.join(out, "tables.md")) as f:
        section = f.read().split("### Over Hopper-v4, Ant-v4")[1].split("###")[0]
    rows = {line.split(" | ")[0][2:]: line.split(" | ")[1:] for line in section.splitlines() if line.startswith("| ")}
    assert "P(VLB-IRL > method) [95% CI] |" in section and "P(VLB-IRL --irl-warmup 0" not in section  # no such runs
    runs, iqm, _ = rows["VLB-IRL"]
    middle = sorted([0.90, 0.91, 0.92, 0.80, 0.85, 0.95])[1:-1]  # the IQM of 6 runs x envs: the mean of the middle 4
    assert runs == "3" and iqm.startswith(f"{np.mean(middle):.3f} [")
    low, high = map(float, iqm.split("[")[1].rstrip("]").split(", "))
    assert 0.80 <= low < np.mean(middle) < high <= 0.95
    assert rows["GAIL"][2] == "1.00 [1.00, 1.00] |"  # every resample of runs keeps VLB-IRL ahead
    # BC on seeds 1-2: on Hopper 2 of VLB-IRL's 6 pairs are ahead (0.91, 0.92 > 0.905), on Ant 4 of 6: (1/3 + 2/3) / 2
    assert rows["BC"][0] == "2" and rows["BC"][2].startswith("0.50 [")
    assert rows["AIRL"][0] == "1" and rows["AIRL"][1].endswith("‡") and rows["AIRL"][2] == "1.00 ‡ |"
    assert rows["DAC (TD3/SAC/PPO on C_theta's logit)"] == ["none on Ant-v4", "-", "- |"]
    x = np.random.default_rng(1).random((3, 4))  # the same scores, the same interval: the tables repeat exactly
    assert aggregate.interval(x, aggregate.metrics.aggregate_iqm) == aggregate.interval(x, aggregate.metrics.aggregate_iqm)


def test_aggregate_shows_the_papers_figures_and_the_steps_to_reach_the_expert(tmp_path):
    gdir, out = str(tmp_path / "grid"), str(tmp_path / "results")
    fake_run(gdir, "Hopper-v4", "optimal", "vlbirl", 1, 95.0, [10.0, 89.0, 95.0])  # 0.9 of the expert at step 3000
    fake_run(gdir, "Hopper-v4", "optimal", "vlbirl", 2, 92.0, [50.0, 92.0, 91.0])  # at step 2000
    fake_run(gdir, "Hopper-v4", "optimal", "gail", 1, 60.0, [20.0, 60.0, 40.0])  # never
    fake_run(gdir, "Hopper-v4", "optimal-1", "vlbirl", 1, 30.0, [10.0, 30.0])
    run_script("benchmark/aggregate.py", "--grid", gdir, "--out", out)
    with open(os.path.join(out, "tables.md")) as f:
        text = f.read()
    optimal = text.split("## Optimal demonstrations")[1].split("## Optimal, first 1 demonstrations")[0]
    assert "| paper: VLB-IRL | 3588.4 +- 6.2 |" in optimal and "| paper: expert | 3606.2 +- 4.1 |" in optimal
    assert f"| paper: VLB-IRL normalized | {(3588.41 - 21.94) / (3606.22 - 21.94):.3f} |" in optimal
    efficiency = optimal.split("### Sample efficiency")[1].split("###")[0]
    assert "| VLB-IRL | 2,500 (2/2) |" in efficiency and "| GAIL | not reached (0/1) |" in efficiency
    assert "## Optimal, first 1 demonstrations" in text  # the few-demonstration cells get their own tables


def test_aggregate_plots_a_method_in_one_colour_in_every_panel(tmp_path, monkeypatch):
    gdir = str(tmp_path / "grid")
    fake_run(gdir, "Hopper-v4", "optimal", "vlbirl", 1, 90.0, [45.0, 90.0])
    fake_run(gdir, "Hopper-v4", "optimal", "gail", 1, 80.0, [40.0, 80.0])
    fake_run(gdir, "Ant-v4", "optimal", "gail", 1, 70.0, [35.0, 70.0])  # no VLB-IRL run here
    figures = []
    monkeypatch.setattr(aggregate.plt, "close", figures.append)
    aggregate.plot(
        aggregate.load_runs(gdir), ["Hopper-v4", "Ant-v4"], "optimal", "eval/return_mean", "return", str(tmp_path / "c.png")
    )
    (fig,) = figures
    colours = [{line.get_label(): line.get_color() for line in ax.get_lines()} for ax in fig.axes]
    assert colours[0]["GAIL (1)"] == colours[1]["GAIL (1)"] != colours[0]["VLB-IRL (1)"]
    assert all(ax.get_legend() is not None for ax in fig.axes)


def test_welch_p():
    assert aggregate.welch_p([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]) == pytest.approx(1.0)
    assert aggregate.welch_p([1.0, 1.1, 0.9], [9.0, 9.1, 8.9]) < 1e-4
    assert np.isnan(aggregate.welch_p([1.0], [2.0, 3.0]))  # one run: no test
    assert aggregate.welch_p([5.0, 5.0], [5.0, 5.0]) == 1.0 and aggregate.welch_p([5.0, 5.0], [6.0, 6.0]) == 0.0


def test_aggregate_without_runs(tmp_path):
    assert "run benchmark/grid.py first" in error_line("benchmark/aggregate.py", "--grid", str(tmp_path))


def test_grids_started_in_the_same_second_into_one_folder_each_keep_their_record(tmp_path):
    """Two grids launched together (one a core) into one --out: the second's record is a new file, never the first's."""
    with open(tmp_path / "grid_1798118952.json", "w") as f:
        f.write("the first grid's record")
    second, third = (grid.new_record(str(tmp_path), 1798118952.7) for _ in range(2))
    assert [os.path.basename(p) for p in (second, third)] == ["grid_1798118953.json", "grid_1798118954.json"]
    with open(tmp_path / "grid_1798118952.json") as f:
        assert f.read() == "the first grid's record"


def test_aggregate_lists_a_grid_killed_before_any_run_ended_with_none_done(tmp_path):
    """A grid killed mid-run (a session's end) leaves its first record: no wall time, no runs_done; the tables say so."""
    machine = dict(cpu_count=2, processor="CPU", platform="Linux", python="3.11", torch="2.13.0", cuda=False)
    with open(tmp_path / "grid_1.json", "w") as f:
        json.dump({"command": "python benchmark/grid.py --seeds 1", "machine": machine, "started": 1.0}, f)
    assert "`python benchmark/grid.py --seeds 1`: stopped before its end, 0 runs; 2 CPUs" in aggregate.grid_record(tmp_path)


def test_python_is_the_same_for_the_grid_runs():
    assert grid.command(grid.Args(out="/nonexistent"), TINY_ENV, "optimal", "gail", 1, 100)[0] == sys.executable


# ----- benchmark/rank_experts.py -----


def test_rank_experts_orders_checkpoints_by_their_return_on_fresh_starts(tiny_demos, tmp_path):
    trained = tiny_demos.replace(".npz", ".pt")
    ckpt = torch.load(trained, weights_only=True)
    ckpt["actor"] = {k: torch.zeros_like(v) for k, v in ckpt["actor"].items()}  # always pushes 0: the pole falls at once
    still = str(tmp_path / "still.pt")
    torch.save(ckpt, still)
    proc = run_script("benchmark/rank_experts.py", still, trained, "--episodes", "3", "--seed", "20000")
    rows = [line for line in proc.stdout.splitlines() if line.startswith("| `")]
    means = [float(row.split("|")[4].split("+-")[0]) for row in rows]
    assert means == sorted(means, reverse=True) and len(rows) == 2
    for row in rows:
        path = row.split("`")[1]
        returns, _ = collect_experts.evaluate(collect_experts.load_expert(path)[0], TINY_ENV, [20000, 20001, 20002], "cpu")
        assert float(row.split("|")[4].split("+-")[0]) == pytest.approx(returns.mean(), abs=0.01)
        assert int(row.split("|")[6]) == int((returns < 1000).sum())  # InvertedPendulum: return = steps until it falls


def test_rank_experts_says_when_every_checkpoint_is_skipped(tiny_demos):
    line = error_line("benchmark/rank_experts.py", tiny_demos.replace(".npz", ".pt"), "--min-eval-return", "1e9")
    assert "no checkpoint has a training evaluation of at least 1000000000.0" in line


def test_rank_experts_without_checkpoints_says_what_to_pass():
    assert "no checkpoints given" in error_line("benchmark/rank_experts.py")


# ----- one protocol for the baselines and the VLB-IRL scripts -----

TOY_ENV = {"PYTHONPATH": os.path.join(ROOT, "tests")}


@needs_imitation
def test_baselines_and_the_learners_evaluate_on_the_same_starts(tmp_path):
    """SeedEcho's return is a number drawn from the reset seed, whatever the policy does: equal returns mean equal seeds.
    Both sides: the final evaluation on the demonstrations' seeds (10000-10002), then fresh ones (10003, 10004); the
    periodic one, which picks the best checkpoint, on the seeds after those (10005, 10006), never a final one."""
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    import toy_envs  # noqa: F401  (registers SeedEcho-v0)

    demos = toy_envs.seed_echo_demos(str(tmp_path / "demos.npz"))
    common = ("--env-id", "toy_envs:SeedEcho-v0", "--expert-data", demos, "--eval-episodes", "2", "--final-eval-episodes", "5")
    run_script(
        "vlbirl_td3.py", *common, "--total-timesteps", "200", "--learning-starts", "100", "--rollout-steps", "100",
        "--gradient-steps", "2", "--eval-freq", "100", "--hidden-sizes", "8", "8", "--runs-dir", str(tmp_path / "td3"),
        cwd=str(tmp_path), env=TOY_ENV,
    )  # fmt: skip
    run_script(
        "benchmark/baselines.py", "--method", "bc", *common, "--bc-steps", "1", "--bc-batch-size", "2",
        "--runs-dir", str(tmp_path / "bc"), cwd=str(tmp_path), env=TOY_ENV,
    )  # fmt: skip
    env = gym.make("toy_envs:SeedEcho-v0")
    echo = {seed: float(env.reset(seed=seed)[0][0]) for seed in range(10_000, 10_007)}
    for name in ("td3", "bc"):
        _, summary = summary_of(tmp_path / name)
        assert summary["eval_return_mean"] == pytest.approx(np.mean([echo[s] for s in range(10_000, 10_005)])), name
        assert summary["random_return_mean"] == pytest.approx(summary["eval_return_mean"]), name
        assert summary["best_eval_return"] == pytest.approx(np.mean([echo[10_005], echo[10_006]])), name


@needs_imitation
def test_baseline_dones_are_the_terminations_of_demos_that_also_have_truncations(tmp_path):
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    import test_rollouts

    for kind in ("truncates", "both"):
        path = test_rollouts.countdown_demos(str(tmp_path / f"{kind}.npz"), kind, box=False)
        transitions, data = baselines.load_transitions(path, gym.make(f"toy_envs:Countdown-{kind}-v0"))
        assert data["truncations"].sum() == 2
        np.testing.assert_array_equal(transitions.dones, data["terminations"])
        assert transitions.dones.sum() == (2 if kind == "both" else 0)


def test_same_numbers_tells_two_runs_apart_by_any_number_but_their_timing(tmp_path):
    """benchmark/same_numbers.py: identical runs pass (NaN equal to NaN, SPS and wall time left out); a changed
    summary figure or scalar point fails, named."""
    for name, ret, point in (("a", 1.5, 0.25), ("b", 1.5, 0.25), ("c", 1.5, 0.5), ("d", 2.5, 0.25)):
        os.makedirs(tmp_path / name)
        with open(tmp_path / name / "summary.json", "w") as f:
            json.dump({"eval_return_mean": ret, "reward_pearson": math.nan, "sps": len(name) * ret, "args": {}}, f)
        with SummaryWriter(str(tmp_path / name)) as writer:
            writer.add_scalar("irl/reverse_kl", point, 1000)
            writer.add_scalar("irl/reward_true_corr", math.nan, 1000)
            writer.add_scalar("charts/SPS", 100 * point, 1000)
    same = run_script("benchmark/same_numbers.py", str(tmp_path / "a"), str(tmp_path / "b"))
    assert "no number differs" in same.stdout and "summary numbers in both: 2; scalar tags in both: 2, 2 points" in same.stdout
    scalar = run_script("benchmark/same_numbers.py", str(tmp_path / "a"), str(tmp_path / "c"), check=False)
    assert scalar.returncode == 1 and "scalar irl/reverse_kl differs" in scalar.stdout
    summary = run_script("benchmark/same_numbers.py", str(tmp_path / "a"), str(tmp_path / "d"), check=False)
    assert summary.returncode == 1 and "summary eval_return_mean: 1.5 -> 2.5" in summary.stdout
