"""collect_experts.py and vlbirl_td3.py end to end, as a user runs them, on budgets of seconds."""

import glob
import json
import os

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import CONTINUOUS_ARM_ENV, DISCRETE_ENV, ROOT, TINY_ENV, error_line, run_script, scalars

import collect_experts

TINY_IRL = (
    *("--env-id", TINY_ENV, "--total-timesteps", "600", "--learning-starts", "200", "--rollout-steps", "200"),
    *("--gradient-steps", "20", "--irl-updates", "3", "--eval-freq", "200", "--eval-episodes", "2"),
    *("--final-eval-episodes", "5", "--hidden-sizes", "32", "32"),
)


def irl_run(tmp_path, demos: str, *extra: str) -> tuple[str, dict]:
    runs = tmp_path / "runs"
    run_script("vlbirl_td3.py", *TINY_IRL, "--expert-data", demos, "--runs-dir", str(runs), *extra)
    (run_dir,) = glob.glob(str(runs / "*"))
    with open(os.path.join(run_dir, "summary.json")) as f:
        return run_dir, json.load(f)


# ----- collect_experts.py and the demonstration format -----


def test_demo_file_has_the_documented_arrays(tiny_demos):
    with np.load(tiny_demos, allow_pickle=False) as f:
        data = {k: f[k] for k in f.files}
    n, episodes = len(data["obs"]), len(data["episode_returns"])
    assert episodes == 3
    for key in ("obs", "next_obs"):
        assert data[key].shape == (n, 4) and data[key].dtype == np.float32
    assert data["actions"].shape == (n, 1)
    for key in ("rewards", "terminations", "truncations"):
        assert data[key].shape == (n,)
    assert data["episode_lengths"].sum() == n and data["episode_seeds"].shape == (episodes,)
    # each episode ends exactly once, with a termination or a truncation
    ends = np.flatnonzero(data["terminations"] | data["truncations"])
    np.testing.assert_array_equal(ends + 1, np.cumsum(data["episode_lengths"]))
    meta = json.loads(str(data["meta"]))
    assert meta["env_id"] == TINY_ENV and meta["algo"] == "td3" and "gymnasium" in meta["versions"]
    assert len(meta["versions"]["git_commit"]) == 40 and isinstance(meta["versions"]["git_dirty"], bool)


def test_expert_checkpoint_loads_with_weights_only(tiny_demos):
    ckpt = torch.load(tiny_demos.replace(".npz", ".pt"), weights_only=True)
    assert ckpt["env_id"] == TINY_ENV and ckpt["obs_dim"] == 4 and ckpt["act_dim"] == 1


def test_stored_episode_replays_from_its_seed_and_actions(tiny_demos):
    with np.load(tiny_demos, allow_pickle=False) as f:
        data = {k: f[k] for k in f.files}
    env = gym.make(TINY_ENV)
    start = 0
    for seed, length, ret in zip(data["episode_seeds"], data["episode_lengths"], data["episode_returns"], strict=True):
        obs, _ = env.reset(seed=int(seed))
        total = 0.0
        for t in range(start, start + length):
            np.testing.assert_array_equal(obs.astype(np.float32), data["obs"][t])
            obs, reward, terminated, truncated, _ = env.step(data["actions"][t])
            np.testing.assert_array_equal(obs.astype(np.float32), data["next_obs"][t])
            assert (terminated, truncated) == (data["terminations"][t], data["truncations"][t])
            total += float(reward)
        assert total == pytest.approx(ret)
        start += length


def test_recollect_from_checkpoint_reproduces_the_demos(tiny_demos, tmp_path):
    out = str(tmp_path / "again.npz")
    ckpt = tiny_demos.replace(".npz", ".pt")
    run_script("collect_experts.py", "--env-id", TINY_ENV, "--from-checkpoint", ckpt, "--num-episodes", "3", "--output", out)
    with np.load(tiny_demos, allow_pickle=False) as a, np.load(out, allow_pickle=False) as b:
        for key in ("obs", "actions", "rewards", "episode_returns", "episode_seeds"):
            np.testing.assert_array_equal(a[key], b[key])


@pytest.mark.parametrize("demos", ["tiny_demos", "tiny_discrete_demos", "tiny_sac_demos"])
def test_the_recorded_actions_are_the_checkpoints_deterministic_ones(demos, request):
    """Each demonstration action is the shipped checkpoint's deterministic action at the recorded observation: TD3's
    actor, PPO's most likely action, SAC's tanh of the mean (never a sample, never with exploration noise)."""
    path = request.getfixturevalue(demos)
    policy, ckpt = collect_experts.load_expert(path.replace(".npz", ".pt"))
    with np.load(path, allow_pickle=False) as f:
        obs, actions = f["obs"], f["actions"]
    with torch.no_grad():
        expected = policy.act(torch.as_tensor(obs)).numpy()
    if ckpt.get("discrete"):
        np.testing.assert_array_equal(actions, expected)
    else:
        space = gym.make(ckpt["env_id"]).action_space
        np.testing.assert_allclose(actions, np.clip(expected, space.low, space.high), rtol=0, atol=1e-5)


def test_collect_refuses_to_overwrite(tiny_demos):
    before = os.path.getmtime(tiny_demos)
    ckpt = tiny_demos.replace(".npz", ".pt")
    proc = run_script(
        "collect_experts.py", "--env-id", TINY_ENV, "--from-checkpoint", ckpt, "--output", tiny_demos, check=False
    )
    assert proc.returncode != 0 and "--overwrite" in proc.stderr and "Traceback" not in proc.stderr
    assert os.path.getmtime(tiny_demos) == before


@pytest.mark.parametrize(
    "flags, message",
    [
        (("--env-id", "NoSuchEnv-v0"), "cannot make --env-id NoSuchEnv-v0"),
        (("--env-id", "LunarLander-v3", "--algo", "td3"), "--algo td3 needs a continuous (Box) action space"),
        (("--env-id", "FeedingSawyer-v1", "--algo", "ppo"), "FeedingSawyer-v1 is an Assistive Gym env: use --algo sac"),
    ],
)
def test_collect_rejects_an_env_it_cannot_train_before_making_a_run_folder(tmp_path, flags, message):
    runs = tmp_path / "runs"
    line = error_line("collect_experts.py", *flags, "--runs-dir", str(runs), "--output", str(tmp_path / "x.npz"))
    assert message in line
    assert not runs.exists() and not (tmp_path / "x.npz").exists()


def test_collect_resumes_from_its_last_checkpoint(tmp_path):
    common = ("--env-id", TINY_ENV, "--learning-starts", "100", "--checkpoint-freq", "200", "--eval-freq", "200")
    common += ("--eval-episodes", "1", "--log-freq", "100", "--hidden-sizes", "16", "--num-episodes", "1")
    first = ("--total-timesteps", "200", "--output", str(tmp_path / "a.npz"))
    run_script("collect_experts.py", *common, *first, cwd=str(tmp_path))
    (run_dir,) = glob.glob(str(tmp_path / "runs" / "*"))
    # a best checkpoint newer than resume.pt (as when a run is killed between the two) must not be replaced by a worse
    best_path = os.path.join(run_dir, "expert.pt")
    best = torch.load(best_path, weights_only=True)
    best["eval_return"] = 1e9
    torch.save(best, best_path)
    proc = run_script(
        "collect_experts.py", *common, "--total-timesteps", "400", "--resume", run_dir, "--output", str(tmp_path / "b.npz")
    )
    assert "resumed" in proc.stdout and "at step 200 (best evaluation so far 1000000000.0)" in proc.stdout
    assert torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)["global_step"] == 400
    assert torch.load(best_path, weights_only=True)["training_steps"] == 200
    assert not os.path.exists(os.path.join(run_dir, "evaluated"))  # only --keep-evaluated keeps every evaluation


def test_keep_evaluated_keeps_the_policy_of_every_evaluation(tmp_path):
    run_script(
        "collect_experts.py",
        *("--env-id", TINY_ENV, "--total-timesteps", "300", "--learning-starts", "100", "--eval-freq", "100"),
        *("--eval-episodes", "2", "--hidden-sizes", "16", "--num-episodes", "1", "--keep-evaluated"),
        *("--output", str(tmp_path / "a.npz")),
        cwd=str(tmp_path),
    )
    (run_dir,) = glob.glob(str(tmp_path / "runs" / "*"))
    paths = sorted(glob.glob(os.path.join(run_dir, "evaluated", "*.pt")))
    assert [os.path.basename(p) for p in paths] == ["100.pt", "200.pt", "300.pt"]
    kept = [torch.load(p, weights_only=True) for p in paths]
    assert [c["training_steps"] for c in kept] == [100, 200, 300]
    assert [c["eval_return"] for c in kept] == pytest.approx(scalars(run_dir)["eval/return_mean"])
    for path in paths:
        collect_experts.load_expert(path)  # each is an expert checkpoint that --from-checkpoint records from
    best = torch.load(os.path.join(run_dir, "expert.pt"), weights_only=True)
    first_best = max(kept, key=lambda c: c["eval_return"])  # max() keeps the earliest of equal returns, as training does
    assert best["training_steps"] == first_best["training_steps"]
    for key, value in best["actor"].items():
        torch.testing.assert_close(value, first_best["actor"][key])


def filled_buffer(capacity: int, steps: int) -> collect_experts.ReplayBuffer:
    """A replay buffer after `steps` adds; transition i has reward i, so a row says which transition it holds."""
    rb = collect_experts.ReplayBuffer(capacity, 1, 1, torch.device("cpu"))
    for i in range(steps):
        rb.add(np.array([i]), np.array([i]), float(i), np.array([i + 1]), False)
    return rb


@pytest.mark.parametrize("capacity", [3, 5, 8])
def test_resumed_buffer_keeps_the_newest_transitions_in_any_capacity(capacity):
    """8 steps into a 5-row buffer wrap its ring (ptr at the oldest row); resumed with a larger --total-timesteps the
    buffer is larger, with a smaller one (or --buffer-size) smaller, and either way holds the newest transitions."""
    saved = filled_buffer(5, 8).state_dict()  # holds transitions 3..7, the ring's oldest (3) at row 3
    rb = collect_experts.ReplayBuffer(capacity, 1, 1, torch.device("cpu"))
    rb.load_state_dict(saved)
    kept = list(range(max(3, 8 - capacity), 8))
    assert rb.rewards[: rb.size].tolist() == kept and rb.size == len(kept)
    rb.add(np.array([8]), np.array([8]), 8.0, np.array([9]), False)  # the next add replaces the oldest row, if full
    expected = kept[1:] + [8] if len(kept) == capacity else kept + [8]
    assert sorted(rb.rewards[: rb.size].tolist()) == expected
    np.testing.assert_array_equal(rb.next_obs[: rb.size, 0].numpy(), rb.obs[: rb.size, 0].numpy() + 1)


# ----- vlbirl_td3.py -----


def test_vlbirl_td3_end_to_end(tiny_demos, tmp_path):
    run_dir, summary = irl_run(tmp_path, tiny_demos, "--irl-warmup", "300")
    for key in (
        "env_id",
        "seed",
        "total_timesteps",
        "eval_return_mean",
        "eval_return_std",
        "best_eval_return",
        "expert_return_mean",
        "normalized_score",
        "ile",
        "sps",
        "args",
    ):
        assert key in summary, key
    assert summary["final_eval_episodes"] == 5 and summary["ile_episodes"] == 3
    # the score's two ends, computed here independently: the demonstrations' mean return, and uniformly random actions
    # from the final evaluation's starts (the 3 demonstration seeds, then fresh ones), the action space seeded by each
    with np.load(tiny_demos, allow_pickle=False) as f:
        expert, seeds = float(f["episode_returns"].mean()), [int(x) for x in f["episode_seeds"]]
    seeds += [max(seeds) + 1, max(seeds) + 2]
    env, random_returns = gym.make(TINY_ENV), []
    for seed in seeds:
        env.reset(seed=seed)
        env.action_space.seed(seed)
        done, ret = False, 0.0
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            ret, done = ret + float(reward), terminated or truncated
        random_returns.append(ret)
    rand = float(np.mean(random_returns))
    assert summary["expert_return_mean"] == pytest.approx(expert) and summary["random_return_mean"] == pytest.approx(rand)
    assert summary["normalized_score"] == pytest.approx((summary["eval_return_mean"] - rand) / (expert - rand))
    logged = scalars(run_dir)
    for tag in (
        "irl/classifier_loss",
        "irl/expert_accuracy",
        "irl/learner_accuracy",
        "irl/reverse_kl",
        "irl/reward_mean_expert",
        "irl/reward_mean_learner",
        "irl/reward_var",
        "irl/reward_true_corr",
        "irl/grad_penalty",
        "losses/reward_loss",
        "losses/qf_loss",
        "losses/actor_loss",
        "eval/return_mean",
        "eval/ile",
        "charts/episodic_return",
    ):
        assert tag in logged, tag
    # updates once per iteration from learning_starts on (steps 200, 400, 600), each followed by an evaluation
    assert len(logged["irl/reverse_kl"]) == 3 and len(logged["eval/return_mean"]) == 3
    assert all(np.isfinite(logged["irl/reverse_kl"]))
    # after the warm-up's 300 updates C_theta tells the expert's pairs from B's (about 1.5 here, from a barely trained
    # expert): a classifier given B's pairs on both sides scores the same pairs twice, its accuracies summing to 1
    assert logged["irl/expert_accuracy"][0] + logged["irl/learner_accuracy"][0] > 1.3
    best = torch.load(os.path.join(run_dir, "best.pt"), weights_only=True)
    assert {"actor", "qf", "classifier", "reward_net"} <= set(best)


@pytest.mark.parametrize("script", ["vlbirl_td3", "vlbirl_sac_assistive"])
def test_the_gradient_penalty_holds_the_classifiers_gradient_near_one_between_expert_and_learner(script, tiny_demos, tmp_path):
    """--grad-penalty pulls ||grad C_theta|| toward 1 between the expert's pairs and the learner's: after 100 updates
    the trained classifier's gradient there is near 1 (about 3 without the penalty; a penalty of the wrong sign, or
    of ||grad||^2, drives it away from 1)."""
    module = __import__(script)
    flags = ["--env-id", TINY_ENV, "--total-timesteps", "400", "--learning-starts", "200", "--rollout-steps", "200"]
    flags += ["--gradient-steps", "20", "--irl-updates", "100", "--grad-penalty", "10", "--hidden-sizes", "32", "32"]
    flags += ["--eval-freq", "200", "--eval-episodes", "1", "--final-eval-episodes", "1"]
    run_script(f"{script}.py", *flags, "--expert-data", tiny_demos, "--runs-dir", str(tmp_path), cwd=str(tmp_path))
    (best,) = glob.glob(str(tmp_path / "*" / "best.pt"))
    ckpt = torch.load(best, weights_only=True)
    classifier = module.Classifier(5, 1, tuple(ckpt["args"]["irl_hidden_sizes"]), absorbing=True)
    classifier.load_state_dict(ckpt["classifier"])
    with np.load(tiny_demos, allow_pickle=False) as f:
        e_obs, e_act = torch.as_tensor(module.with_indicator(f["obs"])), torch.as_tensor(f["actions"])
    torch.manual_seed(0)  # the learner's pairs of the random phase: the expert's states, nearby, with uniform actions
    l_obs, l_act = e_obs + 0.1 * torch.randn_like(e_obs) * torch.tensor([1.0] * 4 + [0.0]), torch.rand_like(e_act) * 6 - 3
    eps = torch.rand(len(e_obs), 1)
    obs, act = torch.lerp(l_obs, e_obs, eps).requires_grad_(True), torch.lerp(l_act, e_act, eps).requires_grad_(True)
    norms = torch.cat(torch.autograd.grad(classifier(obs, act).sum(), (obs, act)), -1).norm(dim=-1)
    assert 0.5 < norms.median().item() < 1.5, norms


def test_demonstrations_no_better_than_random_actions_end_the_run_with_a_warning(tiny_demos, tmp_path):
    """An untrained "expert" makes every normalized score meaningless (1.386 was reported for one): the run says so."""
    with np.load(tiny_demos, allow_pickle=False) as f:
        data = dict(f)
    path = str(tmp_path / "random.npz")
    np.savez(path, **{**data, "episode_returns": np.full_like(data["episode_returns"], -1e6)})
    proc = run_script("vlbirl_td3.py", *TINY_IRL, "--expert-data", path, "--runs-dir", str(tmp_path / "runs"))
    assert "warning: the demonstrations' return -1e+06 is not above random actions'" in proc.stderr


def test_vlbirl_td3_other_readings_run(tiny_demos, tmp_path):
    flags = ("--optimality", "reward", "--policy-reward", "classifier", "--save-model", "--termination", "ignore")
    flags += ("--grad-penalty", "10")
    run_dir, summary = irl_run(tmp_path, tiny_demos, *flags)
    assert summary["args"]["optimality"] == "reward" and summary["args"]["policy_reward"] == "classifier"
    assert all(g > 0 for g in scalars(run_dir)["irl/grad_penalty"])


def test_each_termination_handling_in_b(tiny_demos, tmp_path):
    """InvertedPendulum's pole falls often in 600 mostly random steps: with the paper's handling B marks those steps
    terminated; `ignore` bootstraps through them (so marks none); `absorbing` marks none either, and holds s_abs."""
    for name in ("paper", "ignore", "absorbing"):
        run_dir, _ = irl_run(tmp_path / name, tiny_demos, "--termination", name)
        b = torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)["buffer"]
        assert (b["terminations"].sum() > 0) == (name == "paper"), name
        assert b["obs"].shape[1] == (5 if name == "absorbing" else 4), name
        if name == "absorbing":
            assert (b["obs"][:, -1] == 1).sum() == (b["next_obs"][:, -1] == 1).sum() / 2 > 0  # each fall, then its loop


def test_same_seed_same_results(tiny_demos, tmp_path):
    run_a, a = irl_run(tmp_path / "a", tiny_demos)
    run_b, b = irl_run(tmp_path / "b", tiny_demos)
    for key in ("eval_return_mean", "best_eval_return", "ile", "random_return_mean"):
        assert a[key] == b[key]
    sa, sb = scalars(run_a), scalars(run_b)
    for tag in ("irl/reverse_kl", "irl/classifier_loss", "losses/qf_loss"):
        assert sa[tag] == sb[tag]


ECHO_FLAGS = {  # a few updates of each learner on SeedEcho, an evaluation every 100 steps
    "vlbirl_td3.py": ("--learning-starts", "100", "--rollout-steps", "100", "--gradient-steps", "2"),
    "vlbirl_sac_assistive.py": ("--learning-starts", "100", "--rollout-steps", "100", "--gradient-steps", "2"),
    "vlbirl_ppo.py": ("--num-envs", "1", "--num-steps", "100", "--update-epochs", "1"),
}


@pytest.mark.parametrize("script", list(ECHO_FLAGS))
def test_the_summary_figures_come_from_the_returns_by_their_formulas(script, tmp_path):
    """On SeedEcho a return is a number drawn from the reset seed, whatever the policy: every figure of the summary
    is known in advance. Demonstrations of returns 1, 2, 4 from seeds 10000-10002; the final evaluation on 10000-10004,
    the periodic one on 10005-10006, the periodic ILE on the first two demonstrations' starts."""
    import sys

    sys.path.insert(0, os.path.join(ROOT, "tests"))
    import toy_envs

    discrete = script == "vlbirl_ppo.py"
    env_id = f"toy_envs:SeedEcho{'-discrete' if discrete else ''}-v0"
    demos = toy_envs.seed_echo_demos(str(tmp_path / "demos.npz"), returns=(1.0, 2.0, 4.0), discrete=discrete)
    run_script(
        script, "--env-id", env_id, "--expert-data", demos, "--eval-episodes", "2", "--final-eval-episodes", "5",
        "--total-timesteps", "200", *ECHO_FLAGS[script], "--eval-freq", "100", "--hidden-sizes", "8", "8",
        "--runs-dir", str(tmp_path / "runs"), cwd=str(tmp_path), env={"PYTHONPATH": os.path.join(ROOT, "tests")},
    )  # fmt: skip
    (run_dir,) = glob.glob(str(tmp_path / "runs" / "*"))
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    env = gym.make(env_id)
    echo = np.array([env.reset(seed=seed)[0][0] for seed in range(10_000, 10_007)], np.float64)
    expert = np.array([1.0, 2.0, 4.0])
    assert summary["expert_return_mean"] == pytest.approx(7 / 3)
    assert summary["eval_return_mean"] == pytest.approx(echo[:5].mean()) and summary["ile_episodes"] == 3
    assert summary["ile"] == pytest.approx(np.linalg.norm(expert - echo[:3]), rel=1e-5)  # ||V^E - V^L||_2, shared starts
    assert summary["random_return_mean"] == pytest.approx(echo[:5].mean())  # the same starts, so normalized is 0
    assert summary["normalized_score"] == pytest.approx(0.0, abs=1e-6)
    assert summary["best_eval_return"] == pytest.approx(echo[5:7].mean())
    logged = scalars(run_dir)
    assert logged["eval/ile"] == pytest.approx([np.linalg.norm(expert[:2] - echo[:2])] * 2, rel=1e-5)


# ----- bad input: one line on stderr, a non-zero exit, no traceback -----


def bad(*args: str) -> str:
    return error_line("vlbirl_td3.py", *args)


def test_missing_demos_name_the_command_that_makes_them(tmp_path):
    msg = bad("--env-id", "Walker2d-v4", "--expert-data", str(tmp_path / "none.npz"))
    assert "python collect_experts.py --env-id Walker2d-v4" in msg


@pytest.mark.parametrize("script, env_id", [("td3", TINY_ENV), ("ppo", DISCRETE_ENV), ("sac", TINY_ENV)])
def test_run_from_another_folder_names_the_demos_beside_the_script(tmp_path, script, env_id):
    """The default experts/{env-id}.npz is relative to the working folder: from elsewhere, the error names the file
    shipped beside the script, and no run folder is made there."""
    name = {"td3": "vlbirl_td3.py", "ppo": "vlbirl_ppo.py", "sac": "vlbirl_sac_assistive.py"}[script]
    proc = run_script(name, "--env-id", env_id, cwd=str(tmp_path), check=False)
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert proc.returncode == 2 and len(errors) == 1 and "Traceback" not in proc.stderr, proc.stderr
    shipped = os.path.join(ROOT, "experts", f"{env_id}.npz")
    assert f"no demonstrations at experts/{env_id}.npz: give --expert-data {shipped} (beside this script)" in errors[0]
    assert os.listdir(tmp_path) == []


def test_demos_of_another_env_name_both_shapes(tiny_demos):
    msg = bad("--env-id", "Hopper-v4", "--expert-data", tiny_demos)
    assert "(4,)" in msg and "(11,)" in msg and "(1,)" in msg and "(3,)" in msg


@pytest.mark.parametrize("script", ["td3", "ppo", "sac"])
def test_demos_that_record_another_env_are_refused_though_their_shapes_fit(script, request, tmp_path):
    """A file records its env id (meta); Walker2d's demos fit HalfCheetah's shapes, and must not train it silently."""
    fixture, env_id = {"td3": ("tiny_demos", TINY_ENV), "ppo": ("tiny_discrete_demos", DISCRETE_ENV)}.get(
        script, ("tiny_sac_demos", CONTINUOUS_ARM_ENV)
    )
    with np.load(request.getfixturevalue(fixture), allow_pickle=False) as f:
        data = dict(f)
    meta = json.loads(str(data["meta"]))
    path = str(tmp_path / "other.npz")
    np.savez(path, **{**data, "meta": np.array(json.dumps({**meta, "env_id": "Other-v9"}))})
    msg = error_line(f"vlbirl_{script}{'_assistive' if script == 'sac' else ''}.py", "--env-id", env_id, "--expert-data", path)
    assert f"holds demonstrations of Other-v9, not of {env_id}" in msg and "--env-id Other-v9" in msg


@pytest.mark.parametrize("script", ["td3", "ppo", "sac"])
def test_bad_numbers_and_a_missing_wandb_are_one_line_before_any_run_folder(script, request, tmp_path):
    fixture, env_id, size = {
        "td3": ("tiny_demos", TINY_ENV, "--batch-size"),
        "ppo": ("tiny_discrete_demos", DISCRETE_ENV, "--minibatch-size"),
    }.get(script, ("tiny_sac_demos", CONTINUOUS_ARM_ENV, "--batch-size"))
    name = f"vlbirl_{script}{'_assistive' if script == 'sac' else ''}.py"
    runs = tmp_path / "runs"
    common = ("--env-id", env_id, "--expert-data", request.getfixturevalue(fixture), "--runs-dir", str(runs))
    assert error_line(name, *common, size, "-5") == f"error: {size} -5: each must be at least 1"
    assert error_line(name, *common, "--total-timesteps", "0", "--eval-episodes", "0") == (
        "error: --total-timesteps 0, --eval-episodes 0: each must be at least 1"
    )  # not --learning-starts, which the user never gave
    assert error_line(name, *common, "--irl-warmup", "-1") == "error: --irl-warmup -1 must be at least 0"
    try:
        import wandb  # noqa: F401
    except ImportError:
        assert "--track needs wandb" in error_line(name, *common, "--track")
    assert not runs.exists()


def test_walker2d_demos_do_not_train_halfcheetah_and_mujocos_settotalmass_note_is_not_shown(tmp_path):
    """The issue's case: the same shapes, (17,) and (6,), another env; and HalfCheetah's XML note, once per env made."""
    proc = run_script(
        "vlbirl_td3.py", "--env-id", "HalfCheetah-v4", "--expert-data", os.path.join(ROOT, "experts", "Walker2d-v4.npz"),
        "--runs-dir", str(tmp_path / "runs"), check=False,
    )  # fmt: skip
    assert proc.returncode == 2 and "settotalmass" not in proc.stderr + proc.stdout
    assert "holds demonstrations of Walker2d-v4, not of HalfCheetah-v4" in proc.stderr


def test_unreadable_demo_file(tmp_path):
    path = tmp_path / "junk.npz"
    path.write_text("not a zip file")
    assert "not a readable demonstration file" in bad("--env-id", TINY_ENV, "--expert-data", str(path))


def test_demo_file_missing_arrays(tmp_path):
    path = tmp_path / "partial.npz"
    np.savez(path, obs=np.zeros((3, 4), np.float32))
    assert "lacks" in bad("--env-id", TINY_ENV, "--expert-data", str(path))


def test_discrete_env_points_to_ppo(tiny_demos):
    assert "vlbirl_ppo.py" in bad("--env-id", "CartPole-v1", "--expert-data", tiny_demos)


@pytest.mark.parametrize("script", ["td3", "ppo", "sac", "baselines"])
def test_num_expert_episodes_keeps_exactly_the_first_episodes_and_their_returns_and_seeds(script, request):
    """--num-expert-episodes k (here 1): the first k episodes' rows, and their returns, lengths and seeds alone (the expert's
    return, the ILE and the final evaluation's starts are those of the k episodes the run learns from)."""
    import importlib.util

    import vlbirl_ppo
    import vlbirl_sac_assistive
    import vlbirl_td3

    if script == "baselines":
        spec = importlib.util.spec_from_file_location("baselines", os.path.join(ROOT, "benchmark", "baselines.py"))
        load = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(load)
        load = load.load_demos
    else:
        load = {"td3": vlbirl_td3, "ppo": vlbirl_ppo, "sac": vlbirl_sac_assistive}[script].load_demonstrations
    demos, env_id = (
        (request.getfixturevalue("tiny_discrete_demos"), DISCRETE_ENV)
        if script == "ppo"
        else (request.getfixturevalue("tiny_demos"), TINY_ENV)
    )
    env = gym.make(env_id)
    full, one = load(demos, env), load(demos, env, 1)
    rows = int(full["episode_lengths"][0])
    assert len(full["episode_lengths"]) > 1 and rows < len(full["obs"])
    for k in ("obs", "actions", "next_obs", "rewards", "terminations", "truncations"):
        np.testing.assert_array_equal(one[k], full[k][:rows], err_msg=k)
    for k in ("episode_returns", "episode_lengths", "episode_seeds"):
        np.testing.assert_array_equal(one[k], full[k][:1], err_msg=k)


def test_too_many_expert_episodes(tiny_demos):
    assert "holds 3 episodes" in bad("--env-id", TINY_ENV, "--expert-data", tiny_demos, "--num-expert-episodes", "9")


def test_capture_video_without_moviepy_says_how_to_install(tiny_demos):
    try:
        import moviepy  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("moviepy is installed: there is no error to show")
    assert "pip install moviepy" in bad("--env-id", TINY_ENV, "--expert-data", tiny_demos, "--capture-video")


@pytest.mark.parametrize("algo", ["ppo", "a2c"])
@pytest.mark.parametrize("kind", ["terminates", "truncates", "both"])
def test_collect_actor_critic_runs_through_every_way_an_episode_ends(algo, kind, tmp_path):
    """An episode that is terminated and truncated on the same step (a pole that falls at the time limit) crashed
    the PPO loop once (np.stack of an empty list)."""
    env = {"PYTHONPATH": os.path.join(ROOT, "tests")}
    out = str(tmp_path / "demos.npz")
    flags = ("--total-timesteps", "64", "--num-envs", "2", "--num-steps", "16", "--eval-freq", "64", "--eval-episodes", "1")
    run_script(
        "collect_experts.py", "--env-id", f"toy_envs:Countdown-{kind}-v0", "--algo", algo, *flags,
        "--num-episodes", "2", "--output", out, "--runs-dir", str(tmp_path / "runs"), cwd=str(tmp_path), env=env,
    )  # fmt: skip
    with np.load(out, allow_pickle=False) as f:
        terminations, truncations = f["terminations"], f["truncations"]
    assert len(terminations) == 10 and terminations[[4, 9]].all() == (kind != "truncates")
    assert truncations[[4, 9]].all() == (kind != "terminates")


def test_progress_lines_go_to_a_terminal_and_nowhere_else(tiny_demos, tmp_path):
    import pty
    import re
    import subprocess
    import sys

    flags = [*TINY_IRL, "--expert-data", tiny_demos, "--progress-freq", "0.001"]
    terminal, child = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, os.path.join(ROOT, "vlbirl_td3.py"), *flags, "--runs-dir", str(tmp_path / "tty")],
        stdout=child, stderr=subprocess.DEVNULL, cwd=str(tmp_path),
    )  # fmt: skip
    os.close(child)
    out = b""
    while True:
        try:
            chunk = os.read(terminal, 4096)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        out += chunk
    assert proc.wait() == 0
    text = out.decode()
    lines = re.findall(r"step +(\d+)/600 +SPS +(\d+) +ETA ([\d.]+) min", text)
    assert lines and "note: InvertedPendulum-v4, not the newer -v5" in text
    assert all(int(step) > 200 for step, _, _ in lines)  # none in the random phase (--learning-starts 200): training's rate
    # through a pipe, with every warning shown: no progress lines, and gymnasium's v4 warning not once per env made
    warnings_on = {"PYTHONWARNINGS": "default"}
    piped_flags = (*flags, "--runs-dir", str(tmp_path / "pipe"), "--cuda")  # --cuda on this CPU build: a note
    piped = run_script("vlbirl_td3.py", *piped_flags, cwd=str(tmp_path), env=warnings_on)
    assert "/600" not in piped.stdout and "out of date" not in piped.stderr
    assert torch.cuda.is_available() or "note: --cuda, but this torch sees no CUDA device" in piped.stdout


# ----- --help -----

HELP_SCRIPTS = ["vlbirl_td3.py", "vlbirl_ppo.py", "vlbirl_sac_assistive.py", "collect_experts.py", "benchmark/grid.py"]
HELP_SCRIPTS += ["benchmark/baselines.py", "benchmark/iq_learn.py"]


@pytest.mark.parametrize("script", HELP_SCRIPTS)
def test_help_shows_every_default_and_each_flag_in_one_docstring_line(script):
    """--help names a real default for every flag (never tyro's "None"), and each Args field has a one-line
    docstring (tyro keeps a docstring's line breaks, which would break --help's sentences mid-way)."""
    import ast

    proc = run_script(script, "--help", env={"COLUMNS": "200"})
    assert "None" not in proc.stdout, [line for line in proc.stdout.splitlines() if "None" in line]
    with open(os.path.join(ROOT, script)) as f:
        tree = ast.parse(f.read())
    assert ast.get_docstring(tree).splitlines()[0] in proc.stdout  # a description line: what the script is
    args = next(node for node in tree.body if isinstance(node, ast.ClassDef) and node.name == "Args")
    docs = [st for st in args.body if isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant)]
    fields = [st for st in args.body if isinstance(st, ast.AnnAssign)]
    assert len(docs) == len(fields)
    assert [d.lineno for d in docs] == [d.end_lineno for d in docs], [d.value.value for d in docs if d.end_lineno > d.lineno]


@pytest.mark.parametrize("script", ["vlbirl_td3", "vlbirl_ppo", "vlbirl_sac_assistive", "collect_experts"])
def test_runs_started_in_the_same_second_get_a_folder_each_and_never_an_existing_one(script, tmp_path, monkeypatch):
    """Two runs started in the same second (a grid's jobs, a test runner's processes) each get a folder of their own,
    even where the other run makes its folder between a look and the make (the race of a look-then-make)."""
    module = __import__(script)
    monkeypatch.setattr(module.time, "time", lambda: 1797000000.5)
    args = module.Args(env_id=TINY_ENV, runs_dir=str(tmp_path))
    name = f"{TINY_ENV}__{args.exp_name}{'_' + args.algo if script == 'collect_experts' else ''}__{args.seed}__1797000000"
    os.makedirs(os.path.join(tmp_path, name))
    with open(os.path.join(tmp_path, name, "summary.json"), "w") as f:
        f.write("a user's run")
    monkeypatch.setattr(module.os.path, "exists", lambda path: False)  # the other run's folder not seen when looked for
    made = [module.new_run_dir(args) for _ in range(3)]
    paths = [m if isinstance(m, str) else m[1] for m in made]
    assert [os.path.basename(p) for p in paths] == [name[:-1] + str(d) for d in (1, 2, 3)]
    assert all(os.path.isdir(p) and not os.listdir(p) for p in paths)
    with open(os.path.join(tmp_path, name, "summary.json")) as f:
        assert f.read() == "a user's run"


def test_no_tracked_file_names_a_folder_of_a_development_machine():
    """Results, docs and logs name paths relative to the repo: no absolute folder of the machine that made them (the
    development machines keep their checkouts and venvs under /work/), binary files included (a TensorBoard log
    records its run folder), and Assistive Gym's source by $ASSISTIVE_GYM_SRC, never by the development machines'
    ../shared (only .ci/run may look there)."""
    import subprocess

    def tracked_with(pattern: str) -> list[str]:
        proc = subprocess.run(
            ["git", "grep", "-l", "-F", pattern, "--", ".", ":!.ci/run", ":!tests/test_scripts.py"],
            cwd=ROOT, capture_output=True, text=True,
        )  # fmt: skip
        return proc.stdout.split()

    parent = os.path.dirname(os.path.abspath(ROOT)) + os.sep  # where this checkout lies, if not at the root
    assert tracked_with("/work/") == [] and (parent == os.sep or tracked_with(parent) == [])
    assert tracked_with("../shared") == []
