"""Absorbing terminal states (--termination absorbing, Kostrikov et al. 2019), the gradient penalty, the mean penalty
variants, --paper-exact and the evaluation seeds, in the three VLB-IRL scripts, against hand-worked examples."""

import copy
import glob
import os
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from conftest import ROOT, run_script, scalars

import vlbirl_ppo
import vlbirl_sac_assistive
import vlbirl_td3

SCRIPTS = [vlbirl_td3, vlbirl_sac_assistive, vlbirl_ppo]
IDS = ["td3", "sac", "ppo"]
TOY_ENV = {"PYTHONPATH": os.path.join(ROOT, "tests")}


def loss_args(gamma: float, var_coef: float, optimality: str, mean_coef: float) -> SimpleNamespace:
    """The settings that reward_loss reads from a script's Args."""
    return SimpleNamespace(gamma=gamma, var_coef=var_coef, optimality=optimality, mean_coef=mean_coef)


def demos_with_one_termination() -> dict[str, np.ndarray]:
    """Two episodes of 2 steps, 1-d observations: the first ends by termination, the second by a time limit."""
    return dict(
        obs=np.array([[1.0], [2.0], [5.0], [6.0]], np.float32),
        actions=np.array([[0.1], [0.2], [0.5], [0.6]], np.float32),
        next_obs=np.array([[2.0], [3.0], [6.0], [7.0]], np.float32),
        terminations=np.array([False, True, False, False]),
    )


@pytest.mark.parametrize("v", SCRIPTS, ids=IDS)
def test_expert_transitions_with_absorbing_states_by_hand(v):
    demos = demos_with_one_termination()
    demos.update(obs=v.with_indicator(demos["obs"]), next_obs=v.with_indicator(demos["next_obs"]))
    out = v.expert_transitions(demos, "absorbing")
    s_abs = [0.0, 1.0]
    np.testing.assert_array_equal(out["obs"], [[1, 0], [2, 0], s_abs, [5, 0], [6, 0]])
    np.testing.assert_array_equal(out["next_obs"], [[2, 0], s_abs, s_abs, [6, 0], [7, 0]])
    np.testing.assert_array_equal(out["actions"], demos["actions"][[0, 1, 0, 2, 3]] * [[1], [1], [0], [1], [1]])
    np.testing.assert_array_equal(out["terminations"], [False] * 5)  # every target bootstraps


@pytest.mark.parametrize("v", SCRIPTS, ids=IDS)
def test_expert_transitions_paper_and_ignore_by_hand(v):
    demos = demos_with_one_termination()
    paper, ignore = v.expert_transitions(demos, "paper"), v.expert_transitions(demos, "ignore")
    for out in (paper, ignore):
        np.testing.assert_array_equal(out["obs"], demos["obs"])
        np.testing.assert_array_equal(out["next_obs"], demos["next_obs"])
    np.testing.assert_array_equal(paper["terminations"], [False, True, False, False])
    np.testing.assert_array_equal(ignore["terminations"], [False] * 4)


@pytest.mark.parametrize("v", SCRIPTS, ids=IDS)
def test_the_indicator_and_the_absorbing_state(v):
    np.testing.assert_array_equal(v.with_indicator(np.array([[3.0, 4.0]])), [[3.0, 4.0, 0.0]])
    np.testing.assert_array_equal(v.absorbing_state(3), [0.0, 0.0, 1.0])


@pytest.mark.parametrize("v", SCRIPTS, ids=IDS)
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_indicator_widens_the_space_in_its_own_dtype_without_a_warning(v, dtype):
    """LunarLander's and Assistive Gym's spaces are float32: bounds appended in float64 made gymnasium warn on each run."""
    import warnings

    import gymnasium as gym

    env = gym.make("MountainCarContinuous-v0")
    env.observation_space = gym.spaces.Box(np.array([-1.2, -0.07], dtype), np.array([0.6, 0.07], dtype), dtype=dtype)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        space = v.AbsorbingIndicator(env).observation_space
    assert space.dtype == dtype and space.low.dtype == dtype
    np.testing.assert_array_equal(space.low, np.array([-1.2, -0.07, 0.0], dtype))
    np.testing.assert_array_equal(space.high, np.array([0.6, 0.07, 1.0], dtype))


@pytest.mark.parametrize("v", SCRIPTS, ids=IDS)
def test_classifier_and_reward_at_the_absorbing_state_are_its_own_parameters(v):
    torch.manual_seed(0)
    nets = [v.Classifier(3, 2, (8,), absorbing=True), v.RewardNet(3, 2, (8,), absorbing=True)]
    for net in nets:  # away from their zero start
        torch.nn.init.normal_(net.logit_absorbing if hasattr(net, "logit_absorbing") else net.out_absorbing)
    s_abs = torch.tensor([[0.0, 0.0, 1.0]]).expand(4, -1)
    real = torch.tensor([[0.3, -0.2, 0.0]]).expand(4, -1)
    actions = torch.randn(4, 2)
    for net in nets:
        at_abs = net(s_abs, actions)
        at_abs = at_abs[0] if isinstance(at_abs, tuple) else at_abs
        assert torch.allclose(at_abs, at_abs[..., :1].expand_as(at_abs)), type(net).__name__  # one value, any action
        at_real = net(real, actions)
        at_real = at_real[0] if isinstance(at_real, tuple) else at_real
        assert not torch.allclose(at_real, at_real[..., :1].expand_as(at_real)), type(net).__name__


def test_td3_target_bootstraps_from_the_computed_value_of_the_absorbing_state():
    """(s, a, s_abs), not terminated: r + gamma V(s_abs), V(s_abs) = R_phi(s_abs, a_0) / (1 - gamma), whatever the
    target critics or policy say there."""
    v = vlbirl_td3
    torch.manual_seed(0)
    reward_net, qf = v.RewardNet(3, 1, (8,), absorbing=True), v.TwinQ(3, 1, (8,), absorbing=True)
    torch.nn.init.normal_(reward_net.out_absorbing)
    actor = v.Actor(3, 1, (8,), -np.ones(1), np.ones(1), absorbing=True)
    obs, actions = torch.tensor([[0.5, 0.1, 0.0], [0.2, 0.3, 0.0]]), torch.tensor([[0.3], [-0.2]])
    next_obs = torch.tensor([[0.0, 0.0, 1.0], [0.4, 0.1, 0.0]])  # the first step ends in s_abs, the second goes on
    args = SimpleNamespace(policy_reward="reward", policy_noise=0.0, noise_clip=0.5, gamma=0.9)
    classifier = v.Classifier(3, 1, (8,), absorbing=True)
    target = v.td3_target((reward_net, classifier, actor, qf), obs, actions, next_obs, torch.zeros(2), torch.zeros(2), args)
    with torch.no_grad():
        r = reward_net(obs, actions)[0]
        v_abs = reward_net.out_absorbing[0] / (1 - 0.9)
        v_next = qf(next_obs[1:], actor(next_obs[1:])).min(0).values
    torch.testing.assert_close(target, torch.stack([r[0] + 0.9 * v_abs, r[1] + 0.9 * v_next[0]]))


def test_sac_target_bootstraps_from_the_computed_value_of_the_absorbing_state():
    v = vlbirl_sac_assistive
    torch.manual_seed(0)
    reward_net, qf = v.RewardNet(3, 2, (8,), absorbing=True), v.TwinQ(3, 2, (8,), absorbing=True)
    torch.nn.init.normal_(reward_net.out_absorbing)
    actor = v.Actor(3, 2, (8,), -np.ones(2), np.ones(2), absorbing=True)
    obs, actions, s_abs = torch.tensor([[0.5, 0.1, 0.0]]), torch.tensor([[0.3, 0.1]]), torch.tensor([[0.0, 0.0, 1.0]])
    args = SimpleNamespace(policy_reward="reward", gamma=0.97)
    nets = (reward_net, v.Classifier(3, 2, (8,), absorbing=True), actor, qf)
    target = v.sac_target(nets, torch.tensor(5.0), obs, actions, s_abs, torch.zeros(1), torch.zeros(1), args)
    with torch.no_grad():
        expected = reward_net(obs, actions)[0] + 0.97 * reward_net.out_absorbing[0] / (1 - 0.97)
    torch.testing.assert_close(target, expected)


@pytest.mark.parametrize("v", [vlbirl_td3, vlbirl_sac_assistive], ids=["td3", "sac"])
def test_the_policy_update_never_sees_the_self_loops_at_the_absorbing_state(v):
    """B holds (s, a, s_abs) and the self-loop (s_abs, a_0, s_abs) at each termination; the policy's minibatch keeps
    the first (its target bootstraps from V(s_abs)) and drops the second."""
    rb = v.ReplayBuffer(8, 3, 1, torch.device("cpu"))
    s_abs = v.absorbing_state(3)
    for i in range(4):
        rb.add(np.array([i, 1.0, 0.0]), np.array([0.5]), 1.0, s_abs, False)
        rb.add(s_abs, np.zeros(1), 0.0, s_abs, False)
    torch.manual_seed(0)
    obs, actions, next_obs, terminations, true_rewards = v.policy_batch(rb, 64, absorbing=True)
    assert 0 < len(obs) < 64 and (obs[:, -1] == 0).all() and (next_obs == torch.as_tensor(s_abs)).all()
    assert len(actions) == len(terminations) == len(obs) and (true_rewards == 1.0).all()
    assert len(v.policy_batch(rb, 64, absorbing=False)[0]) == 64  # without absorbing states, nothing is dropped


def test_td3_target_smoothing_noise_is_clipped():
    """TD3's target policy smoothing: pi'(s') + clip(N(0, policy_noise), -noise_clip, noise_clip), however large the
    noise's std (a target critic that returns max |a| shows the action it was given)."""
    v = vlbirl_td3
    torch.manual_seed(0)
    reward_net = v.RewardNet(3, 2, (8,))
    actor = v.Actor(3, 2, (8,), -np.ones(2) * 4, np.ones(2) * 4)  # action scale 4: the clip is in its units
    with torch.no_grad():
        actor.net[-1].weight.zero_(), actor.net[-1].bias.zero_()  # pi'(s') = 0 everywhere

    class LargestAction(torch.nn.Module):
        def forward(self, obs, act):
            return act.abs().amax(-1).expand(2, -1)

    obs, actions, next_obs = torch.randn(256, 3), torch.zeros(256, 2), torch.randn(256, 3)
    args = SimpleNamespace(policy_reward="reward", policy_noise=100.0, noise_clip=0.1, gamma=1.0)
    nets = (reward_net, v.Classifier(3, 2, (8,)), actor, LargestAction())
    target = v.td3_target(nets, obs, actions, next_obs, torch.zeros(256), torch.zeros(256), args)
    largest = target - reward_net(obs, actions)[0].detach()  # |a'| largest component
    assert largest.max() <= 0.1 * 4 + 1e-5 and largest.min() > 0.1 * 4 * 0.99  # std 100 clipped to 0.1, times scale 4


@pytest.mark.parametrize("v", SCRIPTS, ids=IDS)
def test_gradient_penalty_of_a_linear_classifier_is_its_closed_form(v):
    """C(x) = w.x + b has gradient w everywhere: the penalty is (||w|| - 1)^2 at every interpolate."""
    torch.manual_seed(0)
    classifier = v.Classifier(3, 2, ())
    (linear,) = [m for m in classifier.modules() if isinstance(m, torch.nn.Linear)]
    e_obs, e_act, l_obs, l_act = torch.randn(16, 3), torch.randn(16, 2), torch.randn(16, 3), torch.randn(16, 2)
    penalty = v.gradient_penalty(classifier, e_obs, e_act, l_obs, l_act)
    torch.testing.assert_close(penalty, (linear.weight.norm() - 1.0).pow(2))
    penalty.backward()  # it trains C_theta: its gradient reaches the weights
    assert linear.weight.grad is not None and linear.weight.grad.abs().sum() > 0


class HalfSquaredNorm(torch.nn.Module):
    """C(x) = ||x||^2 / 2 over x = (s, a): its gradient is x itself, so the penalty tells where it was taken."""

    absorbing = False

    def forward(self, obs, actions):
        return 0.5 * torch.cat([obs, actions], -1).pow(2).sum(-1)


@pytest.mark.parametrize("v", SCRIPTS, ids=IDS)
def test_gradient_penalty_of_a_nonlinear_classifier_is_taken_between_expert_and_learner_pairs(v):
    """At x = eps x_E + (1 - eps) x_L, eps ~ U(0, 1) a pair: the penalty is mean((||x|| - 1)^2), not the one at the
    expert's pairs, the learner's, or their midpoints."""
    e_obs, e_act, l_obs, l_act = torch.randn(16, 3), torch.randn(16, 2), torch.randn(16, 3) + 2.0, torch.randn(16, 2)
    torch.manual_seed(0)
    penalty = v.gradient_penalty(HalfSquaredNorm(), e_obs, e_act, l_obs, l_act)
    torch.manual_seed(0)
    eps = torch.rand(16, 1)
    x = eps * torch.cat([e_obs, e_act], -1) + (1 - eps) * torch.cat([l_obs, l_act], -1)
    torch.testing.assert_close(penalty, (x.norm(dim=-1) - 1.0).pow(2).mean())


@pytest.mark.parametrize("v", SCRIPTS, ids=IDS)
def test_gradient_penalty_leaves_out_pairs_with_the_absorbing_state(v):
    torch.manual_seed(0)
    classifier = v.Classifier(3, 1, (8,), absorbing=True)
    e_obs, e_act, l_act = torch.randn(8, 3), torch.randn(8, 1), torch.randn(8, 1)
    e_obs[:, -1] = 0.0
    l_obs = torch.randn(8, 3)
    l_obs[:, -1] = 0.0
    l_obs[4:] = torch.tensor([0.0, 0.0, 1.0])  # half the learner rows are s_abs
    torch.manual_seed(1)
    mixed = v.gradient_penalty(classifier, e_obs, e_act, l_obs, l_act)
    torch.manual_seed(1)
    real_only = v.gradient_penalty(classifier, e_obs[:4], e_act[:4], l_obs[:4], l_act[:4])
    torch.testing.assert_close(mixed, real_only)


@pytest.mark.parametrize("v", SCRIPTS, ids=IDS)
@pytest.mark.parametrize("kind", ["learned", "average", "classifier"])
def test_absorbing_reward_average_classifier_and_learned_by_their_definitions(v, kind):
    """After a reward step, --absorbing-reward average sets R_phi(s_abs)'s mean to the mean mu of the learner pairs that
    are not at s_abs (the s_abs rows do not count); classifier, to C_theta's logit at s_abs; learned leaves it where
    Eq. (11)'s step put it."""
    torch.manual_seed(0)
    classifier, reward_net = v.Classifier(3, 2, (8,), absorbing=True), v.RewardNet(3, 2, (8,), absorbing=True)
    torch.nn.init.normal_(classifier.logit_absorbing)
    s_abs = torch.tensor([[0.0, 0.0, 1.0]])
    l_obs = torch.cat([torch.cat([torch.randn(6, 2), torch.zeros(6, 1)], 1), s_abs, s_abs])  # two self-loops
    l_mu = torch.cat([torch.randn(6), torch.full((2,), 100.0)])  # the s_abs rows' far from the others'
    with torch.no_grad():
        reward_net.out_absorbing[0] = -10.0
    v.set_absorbing_reward(reward_net, classifier, l_mu, l_obs, kind)
    expected = {"average": l_mu[:6].mean().item(), "classifier": classifier.logit_absorbing.item(), "learned": -10.0}
    assert reward_net.out_absorbing[0].item() == pytest.approx(expected[kind], abs=1e-6)
    plain = v.RewardNet(3, 2, (8,))  # without absorbing states there is nothing to set
    v.set_absorbing_reward(plain, v.Classifier(3, 2, (8,)), l_mu, l_obs, kind)


@pytest.mark.parametrize("v", SCRIPTS, ids=IDS)
def test_the_mean_penalty_by_its_closed_form(v):
    torch.manual_seed(0)
    reward_net = v.RewardNet(3, 2, (8,))
    obs, act, zeros = torch.randn(32, 3), torch.randn(32, 2), torch.zeros(32)
    p_logits = torch.randn(32)

    def loss(coef: float) -> torch.Tensor:
        torch.manual_seed(3)
        args = loss_args(0.99, 0.0, "advantage", coef)
        return v.reward_loss(reward_net, lambda o, a: p_logits, lambda o: zeros, obs, act, obs, zeros, args)[0]

    mu = reward_net(obs, act)[0]
    torch.testing.assert_close(loss(0.5) - loss(0.0), 0.5 * mu.pow(2).mean())  # E[mu^2], not (E[mu])^2
    assert not torch.isclose(0.5 * mu.pow(2).mean(), 0.5 * mu.mean().pow(2))


@pytest.mark.parametrize("v", SCRIPTS, ids=IDS)
def test_selection_seeds_are_apart_from_the_final_ones(v):
    demo_seeds = np.array([10_003, 10_000, 10_001])  # a user's file need not be in order
    args = SimpleNamespace(final_eval_episodes=50, eval_episodes=10)
    final, selection, ile = v.evaluation_seeds(demo_seeds, args)
    assert final[:3] == [10_003, 10_000, 10_001] and len(final) == len(set(final)) == 50  # the demos' starts first
    assert len(selection) == 10 and not set(selection) & set(final)
    assert ile == [10_003, 10_000, 10_001]  # the periodic ILE compares the demonstrations' own starts


@pytest.mark.parametrize("v", SCRIPTS, ids=IDS)
def test_paper_exact_sets_the_papers_objective_and_handling(v):
    args = v.resolve_defaults(v.Args(env_id="Hopper-v4", paper_exact=True, mean_coef=0.5, grad_penalty=3.0))
    assert args.termination == "paper" and args.mean_coef == 0.0 and args.grad_penalty == 0.0
    defaults = v.resolve_defaults(v.Args(env_id="Hopper-v4"))
    assert defaults.termination == "absorbing"


NO_TERMINATION = {  # action kind, flags, env steps
    "vlbirl_td3.py": ("box-", ("--rollout-steps", "250", "--gradient-steps", "10", "--learning-starts", "250"), 750),
    "vlbirl_sac_assistive.py": ("box-", ("--rollout-steps", "250", "--gradient-steps", "10", "--learning-starts", "250"), 750),
    "vlbirl_ppo.py": ("", ("--num-envs", "2", "--num-steps", "128", "--update-epochs", "1"), 768),
}


@pytest.mark.parametrize("script", list(NO_TERMINATION))
def test_absorbing_is_a_no_op_where_nothing_terminates(script, tmp_path):
    """An env without terminations (as HalfCheetah): --termination absorbing trains exactly as --termination paper, the
    same networks, optimizers, buffer rows (but for the indicator column, all 0) and logged losses."""
    prefix, flags, steps = NO_TERMINATION[script]
    t = np.tile(np.arange(5), 2)
    demos = str(tmp_path / "demos.npz")
    np.savez(
        demos, obs=t[:, None].astype(np.float32), next_obs=(t + 1)[:, None].astype(np.float32),
        actions=np.zeros((10, 1), np.float32) if prefix else np.zeros(10, np.int64), rewards=np.ones(10, np.float32),
        terminations=np.zeros(10, bool), truncations=t == 4, episode_returns=np.full(2, 5.0),
        episode_lengths=np.full(2, 5), episode_seeds=np.arange(2) + 10_000,
    )  # fmt: skip
    runs = {}
    for mode in ("paper", "absorbing"):
        run_script(
            script, "--env-id", f"toy_envs:Countdown-{prefix}truncates-v0", "--expert-data", demos, *flags,
            "--total-timesteps", str(steps), "--hidden-sizes", "16", "16", "--eval-freq", str(steps), "--eval-episodes",
            "1", "--final-eval-episodes", "1", "--termination", mode, "--runs-dir", str(tmp_path / mode),
            cwd=str(tmp_path), env=TOY_ENV,
        )  # fmt: skip
        (runs[mode],) = glob.glob(str(tmp_path / mode / "*"))
    paper, absorbing = (torch.load(os.path.join(runs[m], "resume.pt"), weights_only=True) for m in ("paper", "absorbing"))
    for name, state in paper.items():
        if name != "buffer" and isinstance(state, dict) and all(isinstance(x, torch.Tensor) for x in state.values()):
            for key, tensor in state.items():
                assert torch.equal(absorbing[name][key], tensor), f"{name}.{key}"
    for key in ("obs", "next_obs"):
        wide = absorbing["buffer"][key]
        assert torch.equal(wide[:, :-1], paper["buffer"][key]) and not wide[:, -1].any(), key
    logged = {m: scalars(runs[m]) for m in runs}
    for tag in ("irl/reverse_kl", "irl/classifier_loss", "losses/reward_loss"):
        assert logged["absorbing"][tag] == logged["paper"][tag], tag


@pytest.mark.parametrize("script", ["vlbirl_td3.py", "vlbirl_ppo.py"])
def test_absorbing_figures_are_logged(script, tmp_path):
    """R_phi and C_theta at s_abs and the learner's episode length, once an iteration."""
    box = script == "vlbirl_td3.py"
    t = np.tile(np.arange(5), 2)
    demos = str(tmp_path / "demos.npz")
    np.savez(
        demos, obs=t[:, None].astype(np.float32), next_obs=(t + 1)[:, None].astype(np.float32),
        actions=np.zeros((10, 1), np.float32) if box else np.zeros(10, np.int64), rewards=np.ones(10, np.float32),
        terminations=t == 4, truncations=np.zeros(10, bool), episode_returns=np.full(2, 5.0),
        episode_lengths=np.full(2, 5), episode_seeds=np.arange(2) + 10_000,
    )  # fmt: skip
    flags = (
        ("--rollout-steps", "250", "--gradient-steps", "5", "--learning-starts", "250")
        if box
        else ("--num-envs", "1", "--num-steps", "250")
    )
    run_script(
        script, "--env-id", f"toy_envs:Countdown-{'box-' if box else ''}terminates-v0", "--expert-data", demos, *flags,
        "--total-timesteps", "750", "--hidden-sizes", "16", "16", "--eval-freq", "750", "--eval-episodes", "1",
        "--final-eval-episodes", "1", "--gamma", "0.9", "--runs-dir", str(tmp_path / "runs"), cwd=str(tmp_path),
        env=TOY_ENV,
    )  # fmt: skip
    (run_dir,) = glob.glob(str(tmp_path / "runs" / "*"))
    logged = scalars(run_dir)
    for tag in ("irl/reward_absorbing", "irl/classifier_logit_absorbing", "irl/learner_episode_length"):
        assert len(logged[tag]) >= 2 and all(np.isfinite(logged[tag])), tag
    assert all(x == 5 for x in logged["irl/learner_episode_length"])  # Countdown always lasts 5 steps


def test_reward_transfer_needs_the_same_termination(tmp_path, capsys):
    """A reward learned with absorbing states takes the indicator as an input: a run with another handling is told."""
    v = vlbirl_td3
    ckpt = tmp_path / "best.pt"
    net = v.RewardNet(5, 1, (8,), absorbing=True)
    torch.save(
        {"reward_net": net.state_dict(), "args": {"env_id": "X-v0", "termination": "absorbing", "irl_hidden_sizes": [8]}}, ckpt
    )
    args = copy.copy(v.Args(env_id="X-v0", termination="paper"))
    with pytest.raises(SystemExit):
        v.load_reward_net(str(ckpt), args, 4, 1, torch.device("cpu"))
    assert "was learned with --termination absorbing" in capsys.readouterr().err
    args.termination = "absorbing"
    loaded = v.load_reward_net(str(ckpt), args, 5, 1, torch.device("cpu"))
    assert loaded.absorbing and not any(p.requires_grad for p in loaded.parameters())
