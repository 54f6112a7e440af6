"""benchmark/iq_learn.py: the inverse soft-Q loss against its closed form, the SAC actor's log-probability, which
networks learn from which loss, bad input, and a tiny cell through benchmark/grid.py."""

import glob
import importlib.util
import json
import os
from types import SimpleNamespace

import pytest
import torch
from conftest import ROOT, error_line, run_script

spec = importlib.util.spec_from_file_location("iq_learn", os.path.join(ROOT, "benchmark", "iq_learn.py"))
iq = importlib.util.module_from_spec(spec)
spec.loader.exec_module(iq)

OBS, ACT = 3, 2


def constant_q(*values: float) -> "iq.SoftQ":
    """A SoftQ whose networks output the given constants everywhere (two values: double Q)."""
    qf = iq.SoftQ(OBS, ACT, (8,), double=len(values) == 2)
    with torch.no_grad():
        for net, value in zip(qf.nets, values, strict=True):
            net[-1].weight.zero_()
            net[-1].bias.fill_(value)
    return qf


def batch(n: int, terminated_rows: int = 0, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    terminations = torch.zeros(n)
    terminations[:terminated_rows] = 1.0
    return [
        torch.randn(n, OBS, generator=g),
        torch.rand(n, ACT, generator=g) * 2 - 1,
        torch.randn(n, OBS, generator=g),
        terminations,
    ]


def args(value_loss: str, alpha: float = 0.0) -> SimpleNamespace:
    return SimpleNamespace(value_loss=value_loss, alpha=alpha, gamma=0.9, chi2_alpha=0.5)


def test_iq_loss_is_its_closed_form():
    r_e, r_l = torch.tensor([1.0, 3.0]), torch.tensor([-2.0, 0.0, 2.0])
    loss = iq.iq_loss(r_e, r_l, torch.tensor(0.7), chi2_alpha=0.25)
    assert loss.item() == pytest.approx(-2.0 + 0.7 + (1 + 9 + 4 + 0 + 4) / 5)


@pytest.mark.parametrize("value_loss", ["v0", "value"])
def test_critic_loss_of_constant_q_functions_is_its_closed_form(value_loss):
    """Two Qs, 5 and 2; target Q = 4 (the smaller of 4 and 9), alpha = 0, so V = min Q = 2 and V' = 4. Each Q has its
    own reward r_i = Q_i - 0.9 (1 - d) 4 and loss, and the loss is their mean; the value term is one for both: v0,
    (1 - 0.9) V on the expert's states = 0.2; value, the mean of V(s) - 0.9 (1 - d) V'(s') over both batches."""
    qf, qf_target = constant_q(5.0, 2.0), constant_q(4.0, 9.0)
    actor = iq.Actor(OBS, ACT, (8,), -torch.ones(ACT).numpy(), torch.ones(ACT).numpy())
    expert, learner = batch(4, terminated_rows=1), batch(6, terminated_rows=3, seed=1)
    loss, info = iq.critic_loss(qf, qf_target, actor, expert, learner, args(value_loss))
    d_e, d_l = torch.tensor([1.0, 0, 0, 0]), torch.tensor([1.0, 1, 1, 0, 0, 0])
    r = {q: (q - 0.9 * (1 - d_e) * 4, q - 0.9 * (1 - d_l) * 4) for q in (5.0, 2.0)}
    value = 0.1 * 2.0 if value_loss == "v0" else torch.cat(r[2.0]).mean().item()  # V = min Q = 2: Q2's rewards
    expected = sum(-r_e.mean() + value + torch.cat([r_e, r_l]).pow(2).mean() / (4 * 0.5) for r_e, r_l in r.values()) / 2
    assert loss.item() == pytest.approx(expected.item(), rel=1e-6)
    assert info["irl/reward_mean_expert"].item() == pytest.approx((r[5.0][0].mean() + r[2.0][0].mean()).item() / 2)


def test_v0_takes_the_expert_minibatchs_states_as_s0():
    """(1 - gamma) E[V(s)] over the expert batch's states alone (not the learner's), with V = Q(s, a ~ pi) at alpha 0."""
    torch.manual_seed(0)
    qf, actor = (
        iq.SoftQ(OBS, ACT, (8,), double=False),
        iq.Actor(OBS, ACT, (8,), -torch.ones(ACT).numpy(), torch.ones(ACT).numpy()),
    )
    expert, learner = batch(4), batch(6, seed=1)
    torch.manual_seed(1)
    obs = torch.cat([expert[0], learner[0]])
    term = iq.value_term(qf, actor, obs, torch.zeros(10), torch.zeros(10), 4, args("v0"))
    torch.manual_seed(1)
    assert term.item() == pytest.approx(0.1 * qf(expert[0], actor.sample(expert[0])[0]).mean().item(), rel=1e-6)


def test_the_critic_loss_trains_q_alone_and_the_actor_loss_the_actor_alone():
    torch.manual_seed(0)
    qf, qf_target = iq.SoftQ(OBS, ACT, (8,), double=True), iq.SoftQ(OBS, ACT, (8,), double=True)
    actor = iq.Actor(OBS, ACT, (8,), -torch.ones(ACT).numpy(), torch.ones(ACT).numpy())
    loss, _ = iq.critic_loss(qf, qf_target, actor, batch(4), batch(4, seed=1), args("value", 0.01))
    loss.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in qf.parameters())
    assert all(p.grad is None for p in [*actor.parameters(), *qf_target.parameters()])  # V's actions: pi held fixed
    qf.zero_grad(set_to_none=True)
    iq.actor_loss(actor, qf, batch(4)[0], alpha=0.01).backward()
    assert all(p.grad is not None for p in actor.parameters())
    assert all(p.grad is None and p.requires_grad for p in qf.parameters())  # Q's weights: no gradient, and left trainable


def test_an_update_steps_q_and_the_actor_and_moves_the_target_q_by_tau():
    """After one update the target Q is lerp(its old weights, Q's new ones, tau), and Q and the actor have moved."""
    torch.manual_seed(0)
    qf, qf_target = iq.SoftQ(OBS, ACT, (8,), double=False), iq.SoftQ(OBS, ACT, (8,), double=False)
    actor = iq.Actor(OBS, ACT, (8,), -torch.ones(ACT).numpy(), torch.ones(ACT).numpy())
    before = [[p.detach().clone() for p in m.parameters()] for m in (qf, qf_target, actor)]
    optimizers = torch.optim.Adam(qf.parameters(), 1e-2), torch.optim.Adam(actor.parameters(), 1e-2)
    figures = iq.update(
        qf, qf_target, actor, *optimizers, batch(4), batch(4, seed=1), SimpleNamespace(**vars(args("v0", 0.01)), tau=0.25)
    )
    assert {"losses/iq_loss", "losses/actor_loss", "irl/reward_mean_expert"} <= figures.keys()
    for old_target, new_q, new_target in zip(before[1], qf.parameters(), qf_target.parameters(), strict=True):
        torch.testing.assert_close(new_target, torch.lerp(old_target, new_q.detach(), 0.25))
    assert all(not torch.equal(old, new) for old, new in zip(before[0], qf.parameters(), strict=True))
    assert all(not torch.equal(old, new) for old, new in zip(before[2], actor.parameters(), strict=True))


def test_the_actors_log_probability_is_the_squashed_gaussians():
    """Against torch's own tanh-transformed Normal, scaled to the box [-3, 1]."""
    torch.manual_seed(0)
    low, high = torch.tensor([-3.0, -3.0]).numpy(), torch.tensor([1.0, 1.0]).numpy()
    actor = iq.Actor(OBS, ACT, (8,), low, high)
    obs = torch.randn(16, OBS)
    actions, log_prob = actor.sample(obs)
    mean, log_std = actor.body(obs).chunk(2, -1)
    dist = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mean, (-5 + 3.5 * (torch.tanh(log_std) + 1)).exp()),
        [torch.distributions.TanhTransform(), torch.distributions.AffineTransform(-1.0, 2.0)],
    )
    torch.testing.assert_close(log_prob, dist.log_prob(actions.clamp(-3 + 1e-4, 1 - 1e-4)).sum(-1), atol=5e-3, rtol=1e-3)
    assert actions.min() >= -3 and actions.max() <= 1
    torch.testing.assert_close(actor(obs), 2 * torch.tanh(mean) - 1)  # called: the deterministic action


def test_a_saturated_actions_log_probability_is_exact_and_the_layers_start_orthogonal():
    """At u near 30, log(1 - tanh(u)^2) = log 4 - 2u + O(e^-60), where a 1e-6 floor would give -13.8; the initial weights
    are orthogonal (W W^T = I on the smaller side) with zero biases."""
    actor = iq.Actor(OBS, ACT, (8,), -torch.ones(ACT).numpy(), torch.ones(ACT).numpy())
    with torch.no_grad():
        actor.body[-1].weight.zero_()
        actor.body[-1].bias.copy_(torch.tensor([30.0] * ACT + [-1e3] * ACT))  # mean 30, log std at its floor -5
    obs = torch.randn(1, OBS)
    torch.manual_seed(0)
    actions, log_prob = actor.sample(obs)
    torch.manual_seed(0)
    eps = torch.randn(1, ACT)
    gaussian = (-0.5 * eps.pow(2) + 5.0 - 0.5 * torch.log(torch.tensor(2 * torch.pi))).sum()
    u = 30.0 + torch.exp(torch.tensor(-5.0)) * eps
    assert log_prob.item() == pytest.approx(gaussian.item() - (torch.log(torch.tensor(4.0)) - 2 * u).sum().item(), rel=1e-5)
    for layer in (m for m in iq.SoftQ(OBS, ACT, (8, 16), double=False).modules() if isinstance(m, torch.nn.Linear)):
        w = layer.weight if layer.weight.shape[0] <= layer.weight.shape[1] else layer.weight.T
        torch.testing.assert_close(w @ w.T, torch.eye(len(w)), atol=1e-5, rtol=0)
        assert not layer.bias.any()


def test_missing_or_mismatched_demonstrations_are_one_line(tmp_path, tiny_demos):
    msg = error_line("benchmark/iq_learn.py", "--env-id", "Hopper-v4", "--expert-data", str(tmp_path / "none.npz"))
    assert "python collect_experts.py --env-id Hopper-v4" in msg
    msg = error_line("benchmark/iq_learn.py", "--env-id", "Hopper-v4", "--expert-data", tiny_demos)
    assert "(4,)" in msg and "(11,)" in msg


def test_a_tiny_iq_learn_cell_through_the_grid_writes_the_common_summary(tmp_path):
    out = str(tmp_path / "grid")
    flags = ("--envs", "Hopper-v4", "--methods", "iq_learn", "--demos", "optimal", "--seeds", "1", "--steps", "1500")
    run_script("benchmark/grid.py", *flags, "--out", out, "--tables", str(tmp_path / "tables"))
    (summary_path,) = glob.glob(os.path.join(out, "**", "summary.json"), recursive=True)
    with open(summary_path) as f:
        summary = json.load(f)
    assert summary["total_timesteps"] == 1500 and summary["final_eval_episodes"] == 50
    assert summary["args"]["value_loss"] == "v0" and summary["args"]["double_q"] is False  # Hopper's settings (and all's)
    expert, rand = summary["expert_return_mean"], summary["random_return_mean"]
    assert summary["normalized_score"] == pytest.approx((summary["eval_return_mean"] - rand) / (expert - rand))
    assert -1 <= summary["reward_pearson"] <= 1 and summary["reward_transitions"] > 0


def test_best_pt_holds_the_q_of_the_step_that_chose_its_policy(tmp_path, tiny_demos):
    """best.pt's Q (whose implicit reward the summary judges) is the one of the best evaluation's step, not the last
    step's: with the actor frozen (--actor-lr 0) the evaluation at 600 ties the one at 300, which stays best, while Q
    learns on; resume.pt, written at 300 alone, holds that step's Q."""
    flags = ("--env-id", "InvertedPendulum-v4", "--expert-data", tiny_demos, "--total-timesteps", "600", "--seed", "1")
    flags = (
        *flags,
        "--learning-starts",
        "100",
        "--eval-freq",
        "300",
        "--checkpoint-freq",
        "300",
        "--actor-lr",
        "0",
        "--batch-size",
        "8",
    )
    run_script(
        "benchmark/iq_learn.py", *flags, "--eval-episodes", "2", "--final-eval-episodes", "2", "--runs-dir", str(tmp_path)
    )
    (run_dir,) = glob.glob(str(tmp_path / "*"))
    best, at_300 = (torch.load(os.path.join(run_dir, f), weights_only=True) for f in ("best.pt", "resume.pt"))
    assert best["global_step"] == at_300["global_step"] == 300
    for name in ("actor", "qf"):
        assert best[name].keys() == at_300[name].keys()
        assert all(torch.equal(best[name][k], at_300[name][k]) for k in best[name])
    assert not all(torch.equal(at_300["qf"][k], v) for k, v in at_300["qf_target"].items())  # Q had learned by 300


def test_episode_correlation_gives_both_figures_and_the_summarys_per_transition_one(tmp_path, tiny_demos):
    """benchmark/results/iq-learn-check/episode_correlation.py on a run's best.pt: a line per set of episodes, with
    the per-transition and the episode-sum Pearson, the demonstrations' return that of the file."""
    flags = ("--env-id", "InvertedPendulum-v4", "--expert-data", tiny_demos, "--total-timesteps", "300", "--seed", "1")
    flags = (*flags, "--learning-starts", "100", "--batch-size", "8", "--eval-episodes", "2", "--final-eval-episodes", "3")
    run_script("benchmark/iq_learn.py", *flags, "--runs-dir", str(tmp_path))
    (run_dir,) = glob.glob(str(tmp_path / "*"))
    script = "benchmark/results/iq-learn-check/episode_correlation.py"
    lines = run_script(script, os.path.join(run_dir, "best.pt"), "--episodes", "3").stdout.strip().splitlines()
    assert lines[0].endswith("best.pt: step 300") and len(lines) == 5
    with open(os.path.join(run_dir, "summary.json")) as f:
        expert_return = json.load(f)["expert_return_mean"]
    assert lines[1].split()[:3] == ["demonstrations:", "3", "episodes"] and f"(return {expert_return:7.1f}" in lines[1]
    for line, name in zip(lines[1:], ("demonstrations:", "random:", "policy:", "three:"), strict=True):
        assert line.split()[0 if name != "three:" else 1] == name and "Pearson per transition" in line


def test_a_resume_pt_of_another_version_is_refused_in_one_line_naming_its_commit(tmp_path, tiny_demos):
    """Other settings, or a best checkpoint of the actor alone (best.pt before it kept its Q): one line, no traceback."""
    flags = ("--env-id", "InvertedPendulum-v4", "--expert-data", tiny_demos, "--total-timesteps", "600", "--seed", "1")
    flags = (*flags, "--learning-starts", "100", "--batch-size", "8", "--checkpoint-freq", "300", "--eval-episodes", "2")
    run_script("benchmark/iq_learn.py", *flags, "--final-eval-episodes", "2", "--runs-dir", str(tmp_path))
    (run_dir,) = glob.glob(str(tmp_path / "*"))
    os.remove(os.path.join(run_dir, "summary.json"))  # as if stopped after its resume.pt at 300
    path = os.path.join(run_dir, "resume.pt")
    state = torch.load(path, weights_only=True)
    for old in ({**state, "best_state": state["best_state"]["actor"]}, {**state, "args": {**state["args"], "gone": 1}}):
        torch.save(old, path)
        msg = error_line("benchmark/iq_learn.py", "--resume", run_dir)
        assert (
            msg
            == f"error: {run_dir} was made by another version of iq_learn.py: resume it at {state['provenance']['git_commit']}"
        )


def test_sigterm_writes_resume_pt_of_the_steps_done_in_one_line_and_resume_finishes_the_run(tmp_path, tiny_demos):
    """SIGTERM (a scheduler, a session's end, the grid's submitit checkpoint) after the first resume.pt stops the run
    at its next env step with resume.pt of the steps done, exit status 143 and one line; --resume ends the run with
    one TensorBoard history."""
    import re
    import signal

    from conftest import TINY_ENV, scalars, start_until_checkpoint

    runs = str(tmp_path / "runs")
    flags = ("--env-id", TINY_ENV, "--expert-data", tiny_demos, "--total-timesteps", "1500", "--learning-starts", "100")
    flags += ("--batch-size", "8", "--hidden-sizes", "16", "16", "--checkpoint-freq", "500", "--eval-freq", "1000")
    flags += ("--eval-episodes", "1", "--final-eval-episodes", "2", "--runs-dir", runs)
    proc = start_until_checkpoint("benchmark/iq_learn.py", *flags, runs=runs, cwd=str(tmp_path))
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "Traceback" not in err, err
    (run_dir,) = glob.glob(os.path.join(runs, "*"))
    saved_step = torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)["global_step"]
    assert 500 <= saved_step < 1500 and not os.path.exists(os.path.join(run_dir, "summary.json"))
    last = err.strip().splitlines()[-1]
    assert re.fullmatch(rf"SIGTERM at step {saved_step}: `python \S*iq_learn.py --resume {run_dir}` goes on", last), last
    assert f"resumed {run_dir} at step {saved_step} of 1500" in run_script("benchmark/iq_learn.py", "--resume", run_dir).stdout
    with open(os.path.join(run_dir, "summary.json")) as f:
        assert json.load(f)["resumed_at"] == [saved_step]
    steps = [step for step, _ in scalars(run_dir, steps=True)["eval/return_mean"]]
    assert steps == sorted(set(steps)) and steps[-1] == 1500  # one TensorBoard history


def test_a_killed_iq_learn_run_resumes_from_its_last_checkpoint_and_the_grid_resumes_its_cell(tmp_path, tiny_demos):
    """SIGKILL after the first resume.pt: --resume takes the run to its end with one TensorBoard history and the steps
    it resumed at; a finished run is not resumed again; the grid's command for the stopped cell is that --resume."""
    import signal

    from conftest import TINY_ENV, scalars, start_until_checkpoint

    grid_spec = importlib.util.spec_from_file_location("grid", os.path.join(ROOT, "benchmark", "grid.py"))
    grid = importlib.util.module_from_spec(grid_spec)
    grid_spec.loader.exec_module(grid)
    out = str(tmp_path / "grid")
    runs = grid.cell_dir(out, TINY_ENV, "optimal", "iq_learn", 1)
    flags = ("--env-id", TINY_ENV, "--expert-data", tiny_demos, "--total-timesteps", "1500", "--learning-starts", "100")
    flags += ("--batch-size", "8", "--hidden-sizes", "16", "16", "--checkpoint-freq", "500", "--eval-freq", "500")
    flags += ("--eval-episodes", "1", "--final-eval-episodes", "2", "--runs-dir", runs)
    proc = start_until_checkpoint("benchmark/iq_learn.py", *flags, runs=runs, cwd=str(tmp_path))
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    (run_dir,) = glob.glob(os.path.join(runs, "*"))
    saved_step = torch.load(os.path.join(run_dir, "resume.pt"), weights_only=True)["global_step"]
    assert saved_step in (500, 1000) and not os.path.exists(os.path.join(run_dir, "summary.json"))
    cmd = grid.command(SimpleNamespace(out=out, budget="medium"), TINY_ENV, "optimal", "iq_learn", 1, 1500)
    assert cmd[1:] == ["benchmark/iq_learn.py", "--resume", run_dir]
    msg = error_line("benchmark/iq_learn.py", "--resume", run_dir, "--batch-size", "16")
    assert msg == "error: --resume goes on with the run's own settings; --batch-size cannot change (only --torch-threads can)"

    assert f"resumed {run_dir} at step {saved_step} of 1500" in run_script(*cmd[1:], cwd=ROOT).stdout
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    assert summary["total_timesteps"] == 1500 and summary["resumed_at"] == [saved_step]
    assert summary["args"]["batch_size"] == 8  # the run's own settings
    steps = [step for step, _ in scalars(run_dir, steps=True)["eval/return_mean"]]
    assert steps == sorted(set(steps)) and steps[-1] == 1500 and saved_step in steps
    assert "has finished" in error_line("benchmark/iq_learn.py", "--resume", run_dir)
