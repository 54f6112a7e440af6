"""vlbirl_sac_assistive.py: the Assistive Gym adapter against a test double, SAC's pieces against their closed forms,
and the script and collect_experts.py --algo sac end to end on budgets of seconds."""

import glob
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
import types
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import CONTINUOUS_ARM_ENV, assert_same, error_line, run_script, scalars, start_until, start_until_checkpoint

import collect_experts
import vlbirl_sac_assistive as v

OBS, ACT = 5, 2


class FakeAssistiveEnv:
    """Behaves as the measured Assistive Gym envs do under gym 0.21: reset() returns only a float64 observation,
    step() returns (obs, reward, done, info) with done at exactly step 200, seeding is seed(), and info counts
    task successes. Its observations are a function of the seed and the step, so that seeding can be checked."""

    def __init__(self, obs_dim: int = 25, act_dim: int = 7):
        bound = np.full(obs_dim, 1e9, np.float32)
        self.observation_space = SimpleNamespace(low=-bound, high=bound)
        self.action_space = SimpleNamespace(low=-np.ones(act_dim, np.float32), high=np.ones(act_dim, np.float32))
        self.obs_dim, self.rng, self.t, self.closed = obs_dim, np.random.default_rng(), 0, False

    def seed(self, seed):
        self.rng = np.random.default_rng(seed)
        return [seed]

    def reset(self):
        self.t = 0
        return self.rng.normal(size=self.obs_dim)  # float64, as Assistive Gym returns

    def step(self, action):
        assert action.shape == (7,)
        self.t += 1
        reward = -1.0 + (10.0 if self.t == 150 else 0.0)
        return self.rng.normal(size=self.obs_dim), reward, self.t >= 200, {"task_success": int(self.t >= 150)}

    def close(self):
        self.closed = True


def test_adapter_gives_float32_observations_and_truncates_at_200_steps():
    env = v.AssistiveGymAdapter(FakeAssistiveEnv(), "FeedingSawyer-v1")
    assert env.observation_space.dtype == np.float32 and env.observation_space.shape == (25,)
    assert env.action_space.shape == (7,) and env.spec.id == "FeedingSawyer-v1"
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and info == {}
    assert env.observation_space.contains(obs)
    for t in range(1, 201):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs.dtype == np.float32 and isinstance(reward, float)
        assert terminated is False  # Assistive Gym's done is its time limit, never a terminal state
        assert truncated is (t == 200)
    assert info["task_success"] == 1
    env.close()
    assert env.env.closed


def test_adapter_seeds_through_the_old_seed_method():
    env = v.AssistiveGymAdapter(FakeAssistiveEnv(), "FeedingSawyer-v1")
    first, _ = env.reset(seed=7)
    step_a = env.step(np.zeros(7, np.float32))[0]
    other, _ = env.reset(seed=8)
    again, _ = env.reset(seed=7)
    step_b = env.step(np.zeros(7, np.float32))[0]
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(step_a, step_b)
    assert not np.array_equal(first, other)
    assert env.elapsed_steps == 1  # a reset restarts the 200-step count


@pytest.fixture
def fake_assistive_gym(monkeypatch):
    """`import assistive_gym` and the old `gym.make('assistive_gym:...')`, as the installed packages would give."""
    made = []

    def make(env_id):
        made.append(env_id)
        return FakeAssistiveEnv()

    monkeypatch.setitem(sys.modules, "assistive_gym", types.ModuleType("assistive_gym"))
    monkeypatch.setitem(sys.modules, "gym", SimpleNamespace(make=make))
    return made


def test_make_env_builds_assistive_envs_through_the_adapter(fake_assistive_gym):
    env = v.make_env("FeedingSawyer-v1", seed=1)
    assert fake_assistive_gym == ["assistive_gym:FeedingSawyer-v1"]
    env.reset(seed=1)
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
    assert truncated and not terminated
    assert info["episode"]["l"] == 200 and info["episode"]["r"] == pytest.approx(-190.0)
    # the evaluation reads the task success of each episode's last step
    returns, successes = v.episode_returns("FeedingSawyer-v1", [1, 2], lambda obs, env: np.zeros(7, np.float32))
    np.testing.assert_allclose(returns, [-190.0, -190.0])
    np.testing.assert_array_equal(successes, [1.0, 1.0])


def test_collect_experts_uses_the_same_adapter(fake_assistive_gym):
    env = collect_experts.make_env("assistive_gym:ScratchItchSawyer-v1", seed=1)
    assert fake_assistive_gym == ["assistive_gym:ScratchItchSawyer-v1"]
    assert env.reset(seed=0)[0].dtype == np.float32


def test_gymnasium_envs_report_no_task_success():
    returns, successes = v.episode_returns(CONTINUOUS_ARM_ENV, [0], lambda obs, env: np.zeros(2, np.float32))
    assert returns.shape == (1,) and np.isnan(successes).all()


# ----- SAC -----


def test_actor_log_prob_is_the_squashed_gaussian_density():
    torch.manual_seed(0)
    low, high = np.array([-2.0, 0.0]), np.array([2.0, 1.0])
    actor = v.Actor(OBS, ACT, (16,), low, high)
    obs = torch.randn(256, OBS)
    torch.manual_seed(1)
    actions, log_prob = actor.sample(obs)
    mean, log_std = actor.head(actor.trunk(obs)).chunk(2, -1)
    dist = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mean, log_std.clamp(-5, 2).exp()),
        [torch.distributions.TanhTransform(), torch.distributions.AffineTransform(actor.action_bias, actor.action_scale)],
    )
    # away from the box's edges, where float32 atanh is exact enough to invert the sample
    inside = ((actions - actor.action_bias).abs() < 0.99 * actor.action_scale).all(-1)
    assert inside.sum() > 100
    expected = dist.log_prob(actions).sum(-1)
    torch.testing.assert_close(log_prob[inside], expected[inside], rtol=1e-4, atol=1e-3)
    assert ((actions >= actor.action_bias - actor.action_scale) & (actions <= actor.action_bias + actor.action_scale)).all()
    # called, the actor gives the deterministic action tanh(mean), inside the box
    torch.testing.assert_close(actor(obs), torch.tanh(mean) * actor.action_scale + actor.action_bias)


def test_soft_value_is_min_q_minus_alpha_log_pi():
    torch.manual_seed(0)
    actor, qf = v.Actor(OBS, ACT, (16,), -np.ones(ACT), np.ones(ACT)), v.TwinQ(OBS, ACT, (16,))
    obs, alpha = torch.randn(32, OBS), torch.tensor(0.3)
    torch.manual_seed(5)
    value = v.soft_value(actor, qf, obs, alpha)
    torch.manual_seed(5)
    actions, log_prob = actor.sample(obs)
    q = qf(obs, actions)
    torch.testing.assert_close(value, torch.minimum(q[0], q[1]) - 0.3 * log_prob)


def test_sac_actor_loss_is_alpha_log_pi_minus_min_q_and_trains_the_actor_only():
    torch.manual_seed(0)
    actor, qf = v.Actor(OBS, ACT, (16,), -np.ones(ACT), np.ones(ACT)), v.TwinQ(OBS, ACT, (16,))
    obs, alpha = torch.randn(32, OBS), torch.tensor(0.3)
    torch.manual_seed(5)
    loss, log_prob = v.sac_actor_loss(actor, qf, obs, alpha)
    loss.backward()
    torch.manual_seed(5)
    actions, reference_log_prob = actor.sample(obs)
    q = qf(obs, actions)
    torch.testing.assert_close(loss, (0.3 * reference_log_prob - torch.minimum(q[0], q[1])).mean())
    torch.testing.assert_close(log_prob, reference_log_prob)
    assert all(p.grad is None for p in qf.parameters()) and all(p.requires_grad for p in qf.parameters())
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.parameters())


@pytest.mark.parametrize("entropy_gap, direction", [(+1.0, +1), (-1.0, -1)])
def test_alpha_rises_when_entropy_is_below_target_and_falls_above(entropy_gap, direction):
    target_entropy = -2.0
    # log pi = -(entropy); entropy below the target by 1 means log pi = -target + 1
    log_prob = torch.full((64,), -target_entropy + entropy_gap)
    log_alpha = torch.tensor(math.log(0.2), requires_grad=True)
    optimizer = torch.optim.Adam([log_alpha], lr=0.1)
    for _ in range(10):
        loss = v.alpha_loss(log_alpha, log_prob, target_entropy)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert direction * (log_alpha.item() - math.log(0.2)) > 0.5
    # and only alpha learns from it: log pi is detached
    log_prob = log_prob.clone().requires_grad_()
    v.alpha_loss(log_alpha, log_prob, target_entropy).backward()
    assert log_prob.grad is None


def test_sac_target_uses_the_learned_reward_and_stops_at_termination():
    torch.manual_seed(0)
    actor, qf = v.Actor(OBS, ACT, (16,), -np.ones(ACT), np.ones(ACT)), v.TwinQ(OBS, ACT, (16,))
    reward_net = v.RewardNet(OBS, ACT, (16,))
    obs, actions, next_obs = torch.randn(8, OBS), torch.rand(8, ACT) * 2 - 1, torch.randn(8, OBS)
    terminations = torch.tensor([1.0, 0.0] * 4)
    args = SimpleNamespace(gamma=0.97, policy_reward="reward")
    nets = (reward_net, v.Classifier(OBS, ACT, (8,)), actor, qf)
    target = v.sac_target(nets, torch.tensor(0.1), obs, actions, next_obs, terminations, torch.zeros(len(obs)), args)
    mu = reward_net(obs, actions)[0]
    torch.testing.assert_close(target[terminations == 1], mu[terminations == 1])
    assert not torch.allclose(target[terminations == 0], mu[terminations == 0])
    assert not target.requires_grad


def test_sac_target_is_r_plus_gamma_times_min_q_minus_alpha_log_pi():
    torch.manual_seed(0)
    actor, qf = v.Actor(OBS, ACT, (16,), -np.ones(ACT), np.ones(ACT)), v.TwinQ(OBS, ACT, (16,))
    reward_net = v.RewardNet(OBS, ACT, (16,))
    with torch.no_grad():  # Q'_1 = 10 and Q'_2 = 4 everywhere
        for p in qf.parameters():
            p.zero_()
        qf.layers[-1].bias.copy_(torch.tensor([10.0, 4.0]).view(2, 1, 1))
    obs, actions, next_obs = torch.randn(8, OBS), torch.rand(8, ACT) * 2 - 1, torch.randn(8, OBS)
    args = SimpleNamespace(gamma=0.9, policy_reward="reward")
    nets = (reward_net, v.Classifier(OBS, ACT, (8,)), actor, qf)
    torch.manual_seed(3)  # the same next actions in the target and below
    target = v.sac_target(nets, torch.tensor(0.5), obs, actions, next_obs, torch.zeros(8), torch.zeros(8), args)
    torch.manual_seed(3)
    _, next_log_prob = actor.sample(next_obs)
    with torch.no_grad():
        expected = reward_net(obs, actions)[0] + 0.9 * (4.0 - 0.5 * next_log_prob)
    torch.testing.assert_close(target, expected)


# ----- the script and collect_experts.py --algo sac, end to end -----

TINY_SAC = (
    *("--env-id", CONTINUOUS_ARM_ENV, "--total-timesteps", "600", "--learning-starts", "200", "--rollout-steps", "200"),
    *("--gradient-steps", "20", "--irl-updates", "3", "--eval-freq", "200", "--eval-episodes", "2"),
    *("--final-eval-episodes", "4", "--hidden-sizes", "32", "32", "--irl-hidden-sizes", "16", "16"),
)


def test_vlbirl_sac_end_to_end(tiny_sac_demos, tmp_path):
    runs = tmp_path / "runs"
    flags = ("--expert-data", tiny_sac_demos, "--runs-dir", str(runs), "--save-model", "--cuda", "--irl-warmup", "100")
    proc = run_script("vlbirl_sac_assistive.py", *TINY_SAC, *flags)
    assert torch.cuda.is_available() or "note: --cuda, but this torch sees no CUDA device" in proc.stdout
    (run_dir,) = glob.glob(str(runs / "*"))
    assert os.path.basename(run_dir).startswith(f"{CONTINUOUS_ARM_ENV}__vlbirl_sac_assistive__1__")  # exp_name: the file's
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    assert summary["final_eval_episodes"] == 4 and summary["ile_episodes"] == 3
    assert summary["task_success_mean"] is None  # Reacher reports no task success
    expert, rand = summary["expert_return_mean"], summary["random_return_mean"]
    assert summary["normalized_score"] == pytest.approx((summary["eval_return_mean"] - rand) / (expert - rand))
    logged = scalars(run_dir)
    for tag in ("irl/reverse_kl", "irl/expert_accuracy", "irl/reward_true_corr", "losses/qf_loss", "losses/actor_loss"):
        assert tag in logged, tag
    for tag in ("losses/alpha", "losses/alpha_loss", "losses/entropy", "eval/return_mean", "eval/ile"):
        assert tag in logged, tag
    # one IRL and SAC round per iteration from learning_starts on (steps 200, 400, 600), each with an evaluation
    assert len(logged["irl/reverse_kl"]) == 3 and len(logged["eval/return_mean"]) == 3
    # after the warm-up's 100 updates C_theta tells the expert's pairs from B's (B's on both sides: a sum of exactly 1)
    assert logged["irl/expert_accuracy"][0] + logged["irl/learner_accuracy"][0] > 1.5
    # autotuning moved the temperature away from its initial 0.2, towards the target entropy -dim(A) = -2: the last
    # update's loss -alpha (log pi + target) = alpha (entropy - target), its alpha one Adam step (3e-4) from the logged
    assert logged["losses/alpha"][-1] != pytest.approx(0.2)
    target = logged["losses/entropy"][-1] - logged["losses/alpha_loss"][-1] / logged["losses/alpha"][-1]
    assert target == pytest.approx(-2.0, abs=0.01)
    best = torch.load(os.path.join(run_dir, "best.pt"), weights_only=True)
    assert {"actor", "qf", "qf_target", "classifier", "reward_net", "log_alpha"} <= set(best)
    final = torch.load(os.path.join(run_dir, "final.pt"), weights_only=True)
    assert {"actor_optimizer", "qf_optimizer", "alpha_optimizer", "reward_optimizer"} <= set(final)


def bad(*args: str) -> str:
    return error_line("vlbirl_sac_assistive.py", *args)


def test_assistive_env_without_assistive_gym_says_how_to_install():
    try:
        import assistive_gym  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("assistive_gym is installed: there is no error to show")
    msg = bad()  # the default env, FeedingSawyer-v1
    assert "FeedingSawyer-v1 is an Assistive Gym env" in msg and "not installed" in msg
    assert "bash scripts/install_assistive_gym.sh" in msg


@pytest.mark.parametrize("module", [v, collect_experts], ids=["vlbirl_sac_assistive", "collect_experts"])
@pytest.mark.parametrize(
    "failure",
    [ModuleNotFoundError("No module named 'keras'"), OSError("Cannot load URDF file.\n(pybullet says more)")],
    ids=["keras-missing", "mesh-missing"],
)
def test_an_assistive_env_that_fails_to_build_is_one_line_naming_the_installer(monkeypatch, module, failure, capsys):
    """What an Assistive Gym installed without our compatibility edits raises inside gym.make (Keras imported at
    module level; a URDF whose mesh is missing): one line that names the error and the installer, no traceback."""

    def make(env_id):
        raise failure

    monkeypatch.setitem(sys.modules, "assistive_gym", types.ModuleType("assistive_gym"))
    monkeypatch.setitem(sys.modules, "gym", SimpleNamespace(make=make))
    with pytest.raises((v.EnvError, SystemExit)) as caught:
        module.make_base_env("FeedingSawyer-v1")
    # the SAC script raises its EnvError for its caller to print; collect_experts prints its line and exits 2
    msg = str(caught.value) if caught.type is v.EnvError else capsys.readouterr().err.removesuffix("\n")
    assert caught.type is v.EnvError or (caught.value.code == 2 and msg.startswith("error: "))
    assert "\n" not in msg and type(failure).__name__ in msg and str(failure).splitlines()[0] in msg
    assert "could not make FeedingSawyer-v1" in msg and "bash scripts/install_assistive_gym.sh" in msg


def test_missing_demos_name_the_sac_command(tmp_path):
    msg = bad("--env-id", CONTINUOUS_ARM_ENV, "--expert-data", str(tmp_path / "none.npz"))
    assert f"python collect_experts.py --env-id {CONTINUOUS_ARM_ENV} --algo sac" in msg


def test_discrete_env_points_to_ppo(tiny_sac_demos):
    assert "vlbirl_ppo.py" in bad("--env-id", "CartPole-v1", "--expert-data", tiny_sac_demos)


def test_demos_of_another_env_name_both_shapes(tiny_sac_demos):
    msg = bad("--env-id", "Pusher-v5", "--expert-data", tiny_sac_demos)
    assert "(11,)" in msg and "(23,)" in msg and "(2,)" in msg and "(7,)" in msg


def test_collect_sac_writes_demos_that_replay(tiny_sac_demos):
    with np.load(tiny_sac_demos, allow_pickle=False) as f:
        data = {k: f[k] for k in f.files}
    meta = json.loads(str(data["meta"]))
    assert meta["algo"] == "sac" and meta["num_episodes"] == 3 and meta["collect_args"]["exploration_noise"] == 0.2
    assert data["obs"].shape == (150, 11) and data["actions"].shape == (150, 2) and data["actions"].dtype == np.float32
    assert data["truncations"].sum() == 3 and not data["terminations"].any()  # Reacher ends only by its time limit
    env = gym.make(CONTINUOUS_ARM_ENV)
    obs, _ = env.reset(seed=int(data["episode_seeds"][0]))
    total = 0.0
    for t in range(int(data["episode_lengths"][0])):
        np.testing.assert_array_equal(obs.astype(np.float32), data["obs"][t])
        obs, reward, *_ = env.step(data["actions"][t])
        total += float(reward)
    assert total == pytest.approx(data["episode_returns"][0])
    # the expert checkpoint holds the squashed Gaussian policy; its deterministic action made the demonstrations
    policy, ckpt = collect_experts.load_expert(tiny_sac_demos.replace(".npz", ".pt"))
    assert ckpt["algo"] == "sac" and isinstance(policy, collect_experts.GaussianActor)
    with torch.no_grad():
        np.testing.assert_allclose(policy.act(torch.as_tensor(data["obs"][:5])).numpy(), data["actions"][:5], atol=1e-6)


def test_collect_sac_resumes_from_its_last_checkpoint(tmp_path):
    common = ("--env-id", CONTINUOUS_ARM_ENV, "--algo", "sac", "--learning-starts", "100", "--checkpoint-freq", "200")
    common += ("--eval-freq", "200", "--eval-episodes", "1", "--log-freq", "100", "--hidden-sizes", "16")
    common += ("--num-episodes", "1")
    first = ("--total-timesteps", "200", "--output", str(tmp_path / "a.npz"))
    run_script("collect_experts.py", *common, *first, cwd=str(tmp_path))
    (run_dir,) = glob.glob(str(tmp_path / "runs" / "*"))
    state = torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)
    assert {"temperature", "alpha_optimizer", "qf_target", "buffer"} <= set(state)
    proc = run_script(
        "collect_experts.py", *common, "--total-timesteps", "400", "--resume", run_dir, "--output", str(tmp_path / "b.npz")
    )
    assert "resumed" in proc.stdout and "at step 200" in proc.stdout
    assert torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)["global_step"] == 400
    other = [a if a != "16" else "32" for a in common]  # another network than the one resume.pt holds
    msg = error_line("collect_experts.py", *other, "--total-timesteps", "600", "--resume", run_dir, "--output", "c.npz")
    assert "was trained with --hidden-sizes 16, not --hidden-sizes 32: give its flags" in msg


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_collect_async_env_trains_exactly_as_the_env_in_process(algo, tmp_path):
    """--async-env only moves the env into its own process: the same random actions before learning starts (the
    action space's seeded RNG crosses over), the same updates, the same replay and networks at the end."""
    common = ("--env-id", CONTINUOUS_ARM_ENV, "--algo", algo, "--total-timesteps", "300", "--learning-starts", "150")
    common += ("--checkpoint-freq", "300", "--eval-freq", "300", "--eval-episodes", "1", "--hidden-sizes", "16")
    common += ("--num-episodes", "1")
    states = []
    for name, flags in (("sync", ()), ("async", ("--async-env",))):
        runs = tmp_path / name
        run_script("collect_experts.py", *common, *flags, "--runs-dir", str(runs), "--output", str(tmp_path / f"{name}.npz"))
        (run_dir,) = glob.glob(str(runs / "*"))
        states.append(torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True))
    for state in states:
        del state["wall_time_s"], state["versions"], state["args"]  # where and how it ran
    assert_same(*states)
    assert len(states[0]["buffer"]["obs"]) == 300


def assert_process_group_ends(pgid: int):
    """The env's process, and multiprocessing's helper, go with the learner's (within 10 s: a zombie is reaped)."""
    deadline = time.time() + 10
    while time.time() < deadline and subprocess.run(["pgrep", "-g", str(pgid)], capture_output=True).returncode == 0:
        time.sleep(0.1)
    assert subprocess.run(["pgrep", "-a", "-g", str(pgid)], capture_output=True, text=True).stdout == ""


def test_ctrl_c_stops_a_collect_with_async_env_in_one_line_and_takes_the_env_process_along(tmp_path):
    runs = str(tmp_path / "runs")
    proc = start_until_checkpoint(
        "collect_experts.py",
        *("--env-id", CONTINUOUS_ARM_ENV, "--algo", "sac", "--async-env", "--total-timesteps", "100000"),
        *("--learning-starts", "100", "--checkpoint-freq", "200", "--hidden-sizes", "16", "--runs-dir", runs),
        *("--output", str(tmp_path / "x.npz")),
        runs=runs,
        cwd=str(tmp_path),
    )
    os.killpg(proc.pid, signal.SIGINT)  # a Ctrl-C at the terminal: the learner's process and the env's
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err  # from neither process
    (run_dir,) = glob.glob(os.path.join(runs, "*"))
    saved_step = torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)["global_step"]
    assert re.fullmatch(
        rf"stopped; `python \S*collect_experts.py .* --resume {run_dir}` goes on from step {saved_step}",
        err.strip().splitlines()[-1],
    )
    assert_process_group_ends(proc.pid)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_env_process_starts_is_the_learners_alone(signum, tmp_path):
    """Ctrl-C or SIGTERM to the process group while --async-env's env process is still starting (importing torch):
    that process inherits them ignored from its first instant, so no traceback from either process; Ctrl-C stops at once
    (nothing to resume yet), SIGTERM at training's first step with resume.pt of step 0."""
    runs = str(tmp_path / "runs")
    flags = ("--env-id", CONTINUOUS_ARM_ENV, "--algo", "sac", "--async-env", "--total-timesteps", "100000")
    flags += ("--hidden-sizes", "16", "--runs-dir", runs, "--output", str(tmp_path / "x.npz"))
    proc = start_until("collect_experts.py", *flags, until=os.path.join(runs, "*", "events.out.*"), cwd=str(tmp_path))
    group = lambda: subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True, text=True).stdout.split()
    deadline = time.time() + 60
    while len(group()) < 2 and time.time() < deadline:  # the env's process has started
        time.sleep(0.01)
    os.killpg(proc.pid, signum)
    _, err = proc.communicate(timeout=120)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    (run_dir,) = glob.glob(os.path.join(runs, "*"))
    if signum == signal.SIGINT:
        assert proc.returncode == 130 and err.strip().splitlines()[-1].startswith("stopped before the first resume.pt")
    else:
        assert proc.returncode == 143 and err.strip().splitlines()[-1].endswith("goes on from step 0"), err
        assert torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)["global_step"] == 0
    assert_process_group_ends(proc.pid)


@pytest.mark.parametrize("algo", ["sac", "ppo"])
def test_sigterm_stops_a_collect_with_resume_pt_of_its_steps_and_resume_goes_on_from_there(algo, tmp_path):
    """SIGTERM to the process group (the learner's and, with --async-env, the env's), as a scheduler or a session's
    end sends it: training stops at its next step (PPO: rollout) with resume.pt of the steps done (no periodic one
    comes before 100000), exit status 143 and one line, the env's process goes with it, and --resume goes on there."""
    if algo == "sac":
        flags = (
            "--env-id",
            CONTINUOUS_ARM_ENV,
            "--algo",
            "sac",
            "--async-env",
            "--learning-starts",
            "100",
            "--eval-freq",
            "100",
        )
    else:
        flags = ("--env-id", "LunarLander-v3", "--algo", "ppo", "--num-envs", "2", "--num-steps", "64", "--eval-freq", "128")
    flags += ("--hidden-sizes", "16", "--checkpoint-freq", "100000", "--eval-episodes", "1", "--num-episodes", "1")
    runs = str(tmp_path / "runs")
    flags += ("--keep-evaluated", "--runs-dir", runs)  # its first evaluated/*.pt: training is under way
    proc = start_until(
        "collect_experts.py",
        *flags,
        *("--total-timesteps", "100000", "--output", str(tmp_path / "x.npz")),
        until=os.path.join(runs, "*", "evaluated", "*.pt"),
        cwd=str(tmp_path),
    )
    os.killpg(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "Traceback" not in err, err  # from neither process
    (run_dir,) = glob.glob(os.path.join(runs, "*"))
    saved_step = torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)["global_step"]
    assert saved_step >= 100 and (algo == "sac" or saved_step % 128 == 0)  # after the first evaluation, on a step's end
    assert re.fullmatch(
        rf"stopped by SIGTERM; `python \S*collect_experts.py .* --resume {run_dir}` goes on from step {saved_step}",
        err.strip().splitlines()[-1],
    )
    assert_process_group_ends(proc.pid)
    total = str(saved_step + 256)
    out = run_script(
        "collect_experts.py", *flags, "--total-timesteps", total, "--resume", run_dir, "--output", str(tmp_path / "y.npz")
    )
    assert f"resumed {run_dir} at step {saved_step}" in out.stdout
    assert torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)["global_step"] == int(total)


def test_collect_says_once_why_v4_and_hides_gymnasiums_warning_in_both_processes(tmp_path):
    flags = ("--env-id", CONTINUOUS_ARM_ENV, "--algo", "sac", "--async-env", "--total-timesteps", "300")
    flags += ("--learning-starts", "150", "--eval-freq", "300", "--eval-episodes", "1", "--hidden-sizes", "16")
    flags += ("--num-episodes", "1", "--runs-dir", str(tmp_path / "runs"), "--output", str(tmp_path / "x.npz"))
    proc = run_script("collect_experts.py", *flags, cwd=str(tmp_path), env={"PYTHONWARNINGS": "default"})
    assert proc.stdout.count(f"note: {CONTINUOUS_ARM_ENV}, not the newer -v5") == 1
    assert "out of date" not in proc.stderr  # made four times here: to train, in the env's process, to evaluate, to record


def test_async_env_steps_as_the_env_does_and_passes_on_its_failure(capsys):
    env, local = collect_experts.SubprocessEnv(CONTINUOUS_ARM_ENV, 3), collect_experts.make_env(CONTINUOUS_ARM_ENV, 3)
    try:
        np.testing.assert_array_equal(env.reset(seed=5)[0], local.reset(seed=5)[0])
        action = env.action_space.sample()
        np.testing.assert_array_equal(action, local.action_space.sample())  # the seeded RNG came across
        env.step_async(action)
        for got, want in zip(env.step_wait(), local.step(action), strict=True):
            np.testing.assert_array_equal(got, want)
    finally:
        env.close()
    with pytest.raises(SystemExit) as stop:
        collect_experts.SubprocessEnv("NoSuchEnv-v0", 1)
    assert stop.value.code == 2
    assert capsys.readouterr().err.startswith("error: the env process of --async-env failed: NameNotFound")


def test_collect_refuses_the_flags_it_cannot_honour(tmp_path):
    msg = error_line("collect_experts.py", "--env-id", CONTINUOUS_ARM_ENV, "--algo", "sac", "--learning-starts", "0",
                     "--runs-dir", str(tmp_path / "runs"), "--output", str(tmp_path / "x.npz"))  # fmt: skip
    assert "--learning-starts must be at least 1" in msg
    msg = error_line("collect_experts.py", "--env-id", CONTINUOUS_ARM_ENV, "--algo", "ppo", "--async-env",
                     "--runs-dir", str(tmp_path / "runs"), "--output", str(tmp_path / "x.npz"))  # fmt: skip
    assert "--async-env is for --algo td3 and sac" in msg
    msg = error_line("collect_experts.py", "--env-id", CONTINUOUS_ARM_ENV, "--algo", "td3", "--total-timesteps", "6000",
                     "--runs-dir", str(tmp_path / "runs"), "--output", str(tmp_path / "x.npz"))  # fmt: skip
    assert "--total-timesteps 6000 is not above --learning-starts 10000" in msg and "never train" in msg
    assert not os.path.exists(tmp_path / "runs") and not os.path.exists(tmp_path / "x.npz")  # no random "expert" recorded


def test_runs_on_the_shipped_reacher_demos(tmp_path):
    """`python vlbirl_sac_assistive.py --env-id Reacher-v4` on a fresh clone: the shipped demos, a short budget."""
    runs = tmp_path / "runs"
    proc = run_script("vlbirl_sac_assistive.py", *TINY_SAC, "--runs-dir", str(runs))
    assert "normalized_score: " in proc.stdout
    (run_dir,) = glob.glob(str(runs / "*"))
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    assert summary["args"]["expert_data"] == f"experts/{CONTINUOUS_ARM_ENV}.npz" and summary["ile_episodes"] == 4


def test_collect_experts_without_assistive_gym_says_how_to_install(tmp_path):
    try:
        import assistive_gym  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("assistive_gym is installed: there is no error to show")
    out = str(tmp_path / "feeding.npz")
    runs = tmp_path / "runs"
    flags = ("--env-id", "FeedingSawyer-v1", "--algo", "sac", "--runs-dir", str(runs), "--output", out)
    proc = run_script("collect_experts.py", *flags, check=False)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert "FeedingSawyer-v1 is an Assistive Gym env" in proc.stderr
    assert "bash scripts/install_assistive_gym.sh" in proc.stderr
    assert not os.path.exists(out) and not runs.exists()
