"""What the rollout loops of the three VLB-IRL scripts put in B, read back from the run's resume.pt, on the Countdown envs
of toy_envs.py, whose every transition is known: obs [t] -> next obs [t + 1], reward 1, the end at step 5."""

import glob
import os

import numpy as np
import pytest
import torch
from conftest import ROOT, assert_same, run_script

TOY_ENV = {"PYTHONPATH": os.path.join(ROOT, "tests")}
KINDS = ["terminates", "truncates", "both"]
OFF_POLICY = ("--rollout-steps", "500", "--gradient-steps", "10", "--learning-starts", "500")
LOOPS = {  # action kind, flags, env steps
    "vlbirl_td3.py": ("box-", OFF_POLICY, 1000),
    "vlbirl_sac_assistive.py": ("box-", OFF_POLICY, 1000),
    "vlbirl_ppo.py": ("", ("--num-envs", "2", "--num-steps", "256", "--update-epochs", "1"), 1024),
}


def countdown_demos(path: str, kind: str, box: bool, episodes: int = 2) -> str:
    """Demonstrations of Countdown written by hand, in collect_experts.py's format."""
    t = np.tile(np.arange(5), episodes)
    ends = t == 4
    actions = np.zeros((len(t), 1), np.float32) if box else np.zeros(len(t), np.int64)
    np.savez(
        path,
        obs=t[:, None].astype(np.float32),
        next_obs=(t + 1)[:, None].astype(np.float32),
        actions=actions,
        rewards=np.ones(len(t), np.float32),
        terminations=ends & (kind != "truncates"),
        truncations=ends & (kind != "terminates"),
        episode_returns=np.full(episodes, 5.0),
        episode_lengths=np.full(episodes, 5),
        episode_seeds=np.arange(episodes) + 10_000,
    )
    return path


def countdown_buffer(script: str, env_id: str, demos: str, flags, steps: int, tmp_path, *extra: str) -> dict:
    """B after `steps` env steps of `script` on a toy env, read from the run's resume.pt."""
    run_script(
        script, "--env-id", env_id, "--expert-data", demos, *flags, "--total-timesteps", str(steps),
        "--hidden-sizes", "16", "16", "--eval-freq", str(steps), "--eval-episodes", "1", "--final-eval-episodes", "1",
        "--runs-dir", str(tmp_path / "runs"), *extra, cwd=str(tmp_path), env=TOY_ENV,
    )  # fmt: skip
    (run_dir,) = glob.glob(str(tmp_path / "runs" / "*"))
    return torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)["buffer"]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("script", list(LOOPS))
def test_b_holds_the_real_last_observation_and_terminations_only(script, kind, tmp_path):
    prefix, flags, steps = LOOPS[script]
    env_id = f"toy_envs:Countdown-{prefix}{kind}-v0"
    demos = countdown_demos(str(tmp_path / "demos.npz"), kind, box=bool(prefix))
    b = countdown_buffer(script, env_id, demos, flags, steps, tmp_path, "--termination", "paper")
    obs, next_obs = b["obs"][:, 0], b["next_obs"][:, 0]
    assert len(obs) == steps
    # s' is the step's own next observation, never the next episode's first one: [t] -> [t + 1], up to [5]
    torch.testing.assert_close(next_obs, obs + 1)
    assert set(obs.tolist()) == {0.0, 1.0, 2.0, 3.0, 4.0}
    assert torch.equal(b["true_rewards"], torch.ones(steps))
    # terminated marks the step into [5] when the env terminates there; a time limit alone never does
    expected = (next_obs == 5).float() * (kind != "truncates")
    assert torch.equal(b["terminations"], expected)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("script", list(LOOPS))
def test_b_with_absorbing_states(script, kind, tmp_path):
    """--termination absorbing (the default): every observation carries the indicator 0; a true termination's s' is
    s_abs = [0, 1], followed by one self-loop row (s_abs, a_0, s_abs); nothing is marked terminated; a time limit
    keeps its real s'."""
    prefix, flags, steps = LOOPS[script]
    demos = countdown_demos(str(tmp_path / "demos.npz"), kind, box=bool(prefix))
    b = countdown_buffer(script, f"toy_envs:Countdown-{prefix}{kind}-v0", demos, flags, steps, tmp_path)
    obs, next_obs, actions = b["obs"], b["next_obs"], b["actions"]
    s_abs = torch.tensor([0.0, 1.0])
    real, loops = obs[:, 1] == 0, (obs == s_abs).all(1)
    assert obs.shape[1] == 2 and bool((real | loops).all()) and int(real.sum()) == steps
    ends = real & (obs[:, 0] == 4)  # the steps that end an episode, into [5]
    into_abs = (next_obs == s_abs).all(1)
    if kind == "truncates":  # no termination: exactly the rows of --termination paper, with the indicator 0
        assert not loops.any() and not into_abs.any()
        torch.testing.assert_close(next_obs, torch.stack([obs[:, 0] + 1, torch.zeros(steps)], 1))
    else:
        assert torch.equal(into_abs, ends | loops) and int(loops.sum()) == int(ends.sum()) > 0
        torch.testing.assert_close(next_obs[real & ~ends, 0], obs[real & ~ends, 0] + 1)
        assert torch.equal(actions[loops], torch.zeros_like(actions[loops]))
    assert not b["terminations"].any()  # every target bootstraps, V(s_abs) through the self-loop


def test_ppo_b_in_a_vector_env_where_only_some_envs_end(tmp_path):
    """Three envs whose episodes end at different steps: each row's s' is that env's own next observation (its real
    last one where its episode ended, while the others go on), and terminated marks exactly the ends."""
    t = np.tile(np.arange(4), 2)
    demos = str(tmp_path / "demos.npz")
    np.savez(
        demos, obs=np.stack([t, np.full_like(t, 4)], 1).astype(np.float32),
        next_obs=np.stack([t + 1, np.full_like(t, 4)], 1).astype(np.float32), actions=np.zeros(8, np.int64),
        rewards=np.ones(8, np.float32), terminations=t == 3, truncations=np.zeros(8, bool),
        episode_returns=np.full(2, 4.0), episode_lengths=np.full(2, 4), episode_seeds=np.arange(2) + 10_000,
    )  # fmt: skip
    run_script(
        "vlbirl_ppo.py", "--env-id", "toy_envs:Countdown-uneven-v0", "--expert-data", demos, "--num-envs", "3",
        "--num-steps", "100", "--update-epochs", "1", "--total-timesteps", "600", "--hidden-sizes", "16", "16",
        "--eval-freq", "600", "--eval-episodes", "1", "--final-eval-episodes", "1", "--runs-dir", str(tmp_path / "runs"),
        "--termination", "paper", cwd=str(tmp_path), env=TOY_ENV,
    )  # fmt: skip
    (run_dir,) = glob.glob(str(tmp_path / "runs" / "*"))
    b = torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)["buffer"]
    obs, next_obs = b["obs"], b["next_obs"]
    assert len(obs) == 600 and set(obs[:, 1].tolist()) == {3.0, 4.0, 5.0, 6.0}
    torch.testing.assert_close(next_obs[:, 0], obs[:, 0] + 1)
    torch.testing.assert_close(next_obs[:, 1], obs[:, 1])
    assert torch.equal(b["terminations"], (next_obs[:, 0] == obs[:, 1]).float())
    # the envs' episodes end at different steps: some steps end an episode in one env but not in the others
    ends = b["terminations"].view(200, 3)
    assert ((ends.sum(1) > 0) & (ends.sum(1) < 3)).any()


RESUME_LOOPS = {  # iterations that end on an episode's end (Countdown-both lasts 5 steps), so that a resumed run,
    # which starts a fresh episode, sees the same envs as one that never stopped
    "vlbirl_td3.py": ("box-", OFF_POLICY, 500),
    "vlbirl_sac_assistive.py": ("box-", OFF_POLICY, 500),
    "vlbirl_ppo.py": ("", ("--num-envs", "2", "--num-steps", "255", "--update-epochs", "1"), 510),
}


@pytest.mark.parametrize("script", list(RESUME_LOOPS))
def test_a_resumed_run_goes_on_exactly_as_one_that_never_stopped(script, tmp_path):
    prefix, flags, iteration = RESUME_LOOPS[script]
    demos = countdown_demos(str(tmp_path / "demos.npz"), "both", box=bool(prefix))

    def run(name: str, iterations: int, *extra: str) -> str:
        runs = str(tmp_path / name)
        run_script(
            script, "--env-id", f"toy_envs:Countdown-{prefix}both-v0", "--expert-data", demos, *flags,
            "--total-timesteps", str(iterations * iteration), "--hidden-sizes", "16", "16", "--eval-freq", str(iteration),
            "--checkpoint-freq", str(iteration), "--eval-episodes", "1", "--final-eval-episodes", "1",
            "--runs-dir", runs, *extra, cwd=str(tmp_path), env=TOY_ENV,
        )  # fmt: skip
        (run_dir,) = glob.glob(os.path.join(runs, "*"))
        return run_dir

    whole = run("whole", 3)
    stopped = run("stopped", 2)
    run_script(script, "--resume", stopped, "--total-timesteps", str(3 * iteration), cwd=str(tmp_path), env=TOY_ENV)
    a, b = (torch.load(os.path.join(d, "resume.pt"), weights_only=True) for d in (whole, stopped))
    assert b["resumed_at"] == [2 * iteration]
    kept_apart = {"wall_time_s", "resumed_at", "resumed_provenance", "args", "provenance"}  # what a sitting adds
    for key in a.keys() - kept_apart:  # networks, optimizers, B, RNG
        assert_same(a[key], b[key], key)
    assert {k: v for k, v in a["args"].items() if k not in ("runs_dir", "resume")} == {
        k: v for k, v in b["args"].items() if k not in ("runs_dir", "resume")
    }


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_collect_experts_replay_holds_the_real_last_observation_and_terminations_only(algo, kind, tmp_path):
    runs = tmp_path / "runs"
    run_script(
        "collect_experts.py", "--env-id", f"toy_envs:Countdown-box-{kind}-v0", "--algo", algo, "--total-timesteps", "300",
        "--learning-starts", "200", "--hidden-sizes", "16", "16", "--eval-freq", "300", "--eval-episodes", "1",
        "--num-episodes", "1", "--output", str(tmp_path / "demos.npz"), "--runs-dir", str(runs), cwd=str(tmp_path),
        env=TOY_ENV,
    )  # fmt: skip
    (run_dir,) = glob.glob(str(runs / "*"))
    b = torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)["buffer"]
    obs, next_obs = b["obs"][:, 0], b["next_obs"][:, 0]
    assert len(obs) == 300
    torch.testing.assert_close(next_obs, obs + 1)
    assert torch.equal(b["rewards"], torch.ones(300))
    assert torch.equal(b["terminations"], (next_obs == 5).float() * (kind != "truncates"))
