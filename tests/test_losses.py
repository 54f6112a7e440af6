"""The losses of the three VLB-IRL scripts (each its own copy) against their closed forms, and where their gradients go."""

import copy
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch.distributions import Bernoulli, kl_divergence

import collect_experts
import vlbirl_ppo
import vlbirl_sac_assistive
import vlbirl_td3 as v

IRL_MODULES = [v, vlbirl_ppo, vlbirl_sac_assistive]  # the IRL core's tests run on each script's own copy
IRL_IDS = ["td3", "ppo", "sac"]

OBS, ACT = 5, 2


def loss_args(gamma: float, var_coef: float, optimality: str, mean_coef: float) -> SimpleNamespace:
    """The settings that reward_loss reads from a script's Args."""
    return SimpleNamespace(gamma=gamma, var_coef=var_coef, optimality=optimality, mean_coef=mean_coef)


def loss_of(m, reward_net, obs, act, p_logits, val, v_next, term, args):
    """m.reward_loss with C_theta's logits and the values given (V(s) = val, V(s') = v_next), as (loss, figures)."""
    next_obs = obs.clone()  # the value stub tells s' from s by identity
    value = lambda x: val if x is obs else v_next  # noqa: E731
    loss, kl, var, mu = m.reward_loss(reward_net, lambda o, a: p_logits, value, obs, act, next_obs, term, args)
    return loss, {"reverse_kl": kl, "reward_var": var, "mu": mu}


def nets(seed: int = 0, module=v):
    """A classifier and reward net of `module` (the IRL core of any of the three scripts), and TD3's actor and critics."""
    torch.manual_seed(seed)
    return (
        module.Classifier(OBS, ACT, (16, 16)),
        module.RewardNet(OBS, ACT, (16, 16)),
        v.Actor(OBS, ACT, (32, 32), -np.ones(ACT), np.ones(ACT)),
        v.TwinQ(OBS, ACT, (32, 32)),
    )


def batch(n: int = 64, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, OBS, generator=g), torch.rand(n, ACT, generator=g) * 2 - 1, torch.randn(n, OBS, generator=g)


@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
def test_reverse_kl_matches_torch_distributions(m):
    g = torch.Generator().manual_seed(1)
    q, p = torch.randn(1000, generator=g) * 3, torch.randn(1000, generator=g) * 3
    expected = kl_divergence(Bernoulli(logits=q), Bernoulli(logits=p))
    torch.testing.assert_close(m.bernoulli_reverse_kl(q, p), expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
def test_reverse_kl_is_reverse_not_forward(m):
    q, p = torch.tensor([2.0]), torch.tensor([-1.0])
    forward = kl_divergence(Bernoulli(logits=p), Bernoulli(logits=q))
    reverse = kl_divergence(Bernoulli(logits=q), Bernoulli(logits=p))
    assert not torch.allclose(reverse, forward)
    torch.testing.assert_close(m.bernoulli_reverse_kl(q, p), reverse)


@pytest.mark.parametrize("q", [-100.0, -30.0, 0.0, 30.0, 100.0])
@pytest.mark.parametrize("p", [-100.0, -30.0, 0.0, 30.0, 100.0])
@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
def test_reverse_kl_is_finite_and_nonnegative_at_the_edges(q, p, m):
    q_logit = torch.tensor([q], requires_grad=True)
    kl = m.bernoulli_reverse_kl(q_logit, torch.tensor([p]))
    kl.sum().backward()
    assert torch.isfinite(kl).all() and kl.item() >= -1e-6
    assert torch.isfinite(q_logit.grad).all()
    # closed form with q, p as probabilities, in float64, where it is representable
    qq, pp = 1 / (1 + math.exp(-q)), 1 / (1 + math.exp(-p))
    if 1e-12 < pp < 1 - 1e-12 and 1e-12 < qq < 1 - 1e-12:
        exact = qq * math.log(qq / pp) + (1 - qq) * math.log((1 - qq) / (1 - pp))
        assert kl.item() == pytest.approx(exact, rel=1e-4, abs=1e-5)


@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
def test_reverse_kl_is_zero_when_equal(m):
    x = torch.linspace(-20, 20, 41)
    torch.testing.assert_close(m.bernoulli_reverse_kl(x, x), torch.zeros_like(x), atol=1e-6, rtol=0)


@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
def test_classifier_loss_labels_expert_one_learner_zero(m):
    big = torch.full((8,), 20.0)
    assert m.classifier_loss(big, -big).item() < 1e-6  # expert says 1, learner says 0: right
    assert m.classifier_loss(-big, big).item() > 10.0  # swapped: wrong
    e, lrn = torch.tensor([0.3, -1.2]), torch.tensor([0.7])
    manual = -(torch.log(torch.sigmoid(e)).sum() + torch.log(1 - torch.sigmoid(lrn)).sum()) / 3
    torch.testing.assert_close(m.classifier_loss(e, lrn), manual)


@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
@pytest.mark.parametrize("optimality", ["advantage", "reward"])
def test_q_of_eq_10_and_eq_8_by_their_closed_forms(m, optimality):
    """q(O=1 | r) = sigmoid(r + gamma (1 - terminated) V(s') - V(s)) (Eq. (10)) or sigmoid(r) (Eq. (8)): with sigma ~ 0,
    r = mu, and the KL against p must be the one of those logits."""
    _, reward_net, _, _ = nets(module=m)
    with torch.no_grad():
        reward_net.head.weight.zero_()
        reward_net.head.bias.copy_(torch.tensor([1.0, -10.0]))  # mu = 1, sigma = e^-10
    obs, act, _ = batch(2)
    val, v_next, term, p = torch.tensor([2.0, 2.0]), torch.tensor([3.0, 3.0]), torch.tensor([0.0, 1.0]), torch.zeros(2)
    _, info = loss_of(m, reward_net, obs, act, p, val, v_next, term, loss_args(0.9, 0.0, optimality, 0.0))
    q = torch.tensor([1.0 + 0.9 * 3.0 - 2.0, 1.0 - 2.0]) if optimality == "advantage" else torch.ones(2)
    expected = kl_divergence(Bernoulli(logits=q), Bernoulli(logits=p)).mean()
    torch.testing.assert_close(info["reverse_kl"], expected, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
def test_reward_loss_sends_gradients_to_the_reward_net_only(m):
    classifier, reward_net, actor, qf = nets(module=m)
    obs, act, next_obs = batch()
    term = torch.zeros(len(obs))
    value = lambda o: qf(o, actor(o)).min(0).values  # noqa: E731  (with gradients on, as the loop's V is)
    loss, *_ = m.reward_loss(reward_net, classifier, value, obs, act, next_obs, term, loss_args(0.99, 0.1, "advantage", 0.0))
    loss.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in reward_net.parameters())
    for module in (classifier, actor, qf):
        assert all(p.grad is None for p in module.parameters())


@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
def test_reward_loss_value_matches_its_parts(m):
    classifier, reward_net, actor, qf = nets(module=m)
    obs, act, next_obs = batch()
    term = torch.zeros(len(obs))
    with torch.no_grad():
        p_logits = classifier(obs, act)
        val, v_next = torch.randn(len(obs)), torch.randn(len(obs))
    torch.manual_seed(5)
    loss, info = loss_of(m, reward_net, obs, act, p_logits, val, v_next, term, loss_args(0.99, 0.5, "advantage", 0.0))
    torch.manual_seed(5)
    r, _, sigma = reward_net.sample(obs, act)
    kl = kl_divergence(Bernoulli(logits=r + 0.99 * v_next - val), Bernoulli(logits=p_logits)).mean()
    torch.testing.assert_close(loss, kl + 0.5 * sigma.pow(2).mean(), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(info["reverse_kl"], kl, rtol=1e-5, atol=1e-6)


def train_sigma(var_coef: float, m) -> float:
    classifier, reward_net, _, _ = nets(module=m)
    opt = torch.optim.SGD(reward_net.parameters(), lr=0.05)  # plain SGD: step size follows the gradient
    obs, act, _ = batch(256)
    zeros = torch.zeros(len(obs))
    with torch.no_grad():
        p_logits = classifier(obs, act)
    for _ in range(30):
        loss, _ = loss_of(m, reward_net, obs, act, p_logits, zeros, zeros, zeros, loss_args(0.99, var_coef, "reward", 0.0))
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return reward_net(obs, act)[1].exp().mean().item()


@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
def test_variance_penalty_shrinks_sigma(m):
    with torch.no_grad():
        sigma0 = nets(module=m)[1](*batch(256)[:2])[1].exp().mean().item()
    penalised, free = train_sigma(10.0, m), train_sigma(0.0, m)
    assert penalised < 0.5 * sigma0  # the penalty drives sigma down...
    assert penalised < 0.8 * free  # ...faster than the KL alone (whose sampling noise also prefers a small sigma)


@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
def test_policy_reward_is_r_phis_mean_the_classifiers_logit_or_the_env_reward_and_so_is_the_end(m):
    """--policy-reward reward: R_phi's mu (VLB-IRL); classifier: C_theta's logit log D - log(1 - D) (DAC); env: the
    true reward. At s_abs each earns its own value there for ever: mu_abs, the classifier's logit_abs, and 0."""
    torch.manual_seed(0)
    classifier, reward_net = m.Classifier(OBS + 1, ACT, (8,), True), m.RewardNet(OBS + 1, ACT, (8,), True)
    torch.nn.init.normal_(reward_net.out_absorbing), torch.nn.init.normal_(classifier.logit_absorbing)
    obs, act, true = torch.cat([torch.randn(5, OBS), torch.zeros(5, 1)], 1), torch.randn(5, ACT), torch.randn(5)
    d = torch.sigmoid(classifier(obs, act))
    expected = {"reward": reward_net(obs, act)[0], "classifier": torch.log(d) - torch.log(1 - d), "env": true}
    at_end = {"reward": reward_net.out_absorbing[0], "classifier": classifier.logit_absorbing, "env": torch.tensor(0.0)}
    for kind in ("reward", "classifier", "env"):
        r = m.policy_reward(reward_net, classifier, obs, act, true, kind)
        torch.testing.assert_close(r, expected[kind].detach(), rtol=1e-4, atol=1e-5)
        # V(s_abs) = r(s_abs) / (1 - gamma) with that end's reward; V of the env's states as given
        at_abs, values = torch.cat([torch.zeros(2, OBS), torch.tensor([[0.0], [1.0]])], 1), torch.tensor([5.0, 7.0])
        args = SimpleNamespace(policy_reward=kind, gamma=0.9)
        v_abs = m.with_absorbing_value(values, at_abs, reward_net, classifier, args)
        torch.testing.assert_close(v_abs, torch.stack([torch.tensor(5.0), at_end[kind].detach() / 0.1]))
    plain = m.RewardNet(OBS, ACT, (8,)), m.Classifier(OBS, ACT, (8,))
    for kind in ("reward", "classifier", "env"):  # no absorbing states: the values unchanged, whatever the last feature
        args = SimpleNamespace(policy_reward=kind, gamma=0.9)
        assert torch.equal(m.with_absorbing_value(torch.tensor([5.0, 7.0]), at_abs, *plain, args), torch.tensor([5.0, 7.0]))


def test_td3_target_uses_the_learned_reward_and_stops_at_termination():
    classifier, reward_net, actor, qf = nets()
    obs, act, next_obs = batch(16)
    with torch.no_grad():  # Q' = 0 everywhere, mu = 3.0 everywhere
        for p in qf.parameters():
            p.zero_()
        reward_net.head.weight.zero_()
        reward_net.head.bias.copy_(torch.tensor([3.0, -5.0]))
    args = SimpleNamespace(policy_reward="reward", policy_noise=0.2, noise_clip=0.5, gamma=0.99)
    target = v.td3_target((reward_net, classifier, actor, qf), obs, act, next_obs, torch.zeros(16), torch.zeros(16), args)
    torch.testing.assert_close(target, torch.full((16,), 3.0))
    with torch.no_grad():
        qf.layers[-1].bias.fill_(10.0)  # now Q' = 10: bootstrapping adds 0.99 * 10 unless the step terminated
    term = torch.tensor([0.0, 1.0]).repeat(8)
    target = v.td3_target((reward_net, classifier, actor, qf), obs, act, next_obs, term, torch.zeros(16), args)
    torch.testing.assert_close(target, 3.0 + 9.9 * (1 - term))


def test_twin_q_is_two_independent_critics():
    qf = v.TwinQ(OBS, ACT, (8,))
    obs, act, _ = batch(4)
    q = qf(obs, act)
    assert q.shape == (2, 4) and not torch.allclose(q[0], q[1])
    q[0].sum().backward()
    assert qf.layers[0].weight.grad[1].abs().sum() == 0 and qf.layers[0].weight.grad[0].abs().sum() > 0


@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
def test_the_irl_steps_train_classifier_and_reward_and_leave_the_learner_alone(m):
    classifier, reward_net, actor, qf = nets(module=m)
    c_opt = torch.optim.Adam(classifier.parameters(), lr=1e-2)
    r_opt = torch.optim.Adam(reward_net.parameters(), lr=1e-2)
    learner_before = [p.clone() for p in [*actor.parameters(), *qf.parameters()]]
    obs, act, next_obs = batch(128)
    expert_batch = (obs + 2.0, act * 0.1, next_obs + 2.0, torch.zeros(128))  # a separable "expert"
    learner_batch = (obs, act, next_obs, torch.zeros(128))
    args = SimpleNamespace(gamma=0.99, var_coef=0.01, optimality="advantage", mean_coef=0.0, grad_penalty=0.0)

    def value(o):
        return qf(o, actor(o)).min(0).values

    def update() -> dict:  # Algorithm 1, lines 7-8 as the loop takes them
        e_logits, l_logits = classifier(*expert_batch[:2]), classifier(*learner_batch[:2])
        c_loss = m.classifier_loss(e_logits, l_logits)
        m.optimize(c_opt, c_loss)
        pairs = [torch.cat(x) for x in zip(expert_batch, learner_batch, strict=True)]
        r_loss, kl, _, mu = m.reward_loss(reward_net, classifier, value, *pairs, args)
        m.optimize(r_opt, r_loss)
        accuracy = {
            "irl/expert_accuracy": (e_logits > 0).float().mean(),
            "irl/learner_accuracy": (l_logits < 0).float().mean(),
        }
        mu = {"irl/reward_mean_expert": mu[:128].mean(), "irl/reward_mean_learner": mu[128:].mean()}
        return {"irl/classifier_loss": c_loss.item(), "irl/reverse_kl": kl.item(), **accuracy, **mu}

    first = update()
    for _ in range(100):
        last = update()
    assert last["irl/classifier_loss"] < 0.5 * first["irl/classifier_loss"]
    assert last["irl/expert_accuracy"] == 1.0 and last["irl/learner_accuracy"] == 1.0
    assert last["irl/reverse_kl"] < first["irl/reverse_kl"]
    assert last["irl/reward_mean_expert"] > last["irl/reward_mean_learner"]  # the expert's pairs earn more
    for before, after in zip(learner_before, [*actor.parameters(), *qf.parameters()], strict=True):
        assert torch.equal(before, after)


@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
def test_mean_penalty_adds_its_closed_form(m):
    classifier, reward_net, _, _ = nets(module=m)
    obs, act, _ = batch()
    zeros = torch.zeros(len(obs))
    with torch.no_grad():
        p_logits = classifier(obs, act)
    torch.manual_seed(3)
    plain, _ = loss_of(m, reward_net, obs, act, p_logits, zeros, zeros, zeros, loss_args(0.99, 0.0, "advantage", 0.0))
    torch.manual_seed(3)
    pinned, _ = loss_of(m, reward_net, obs, act, p_logits, zeros, zeros, zeros, loss_args(0.99, 0.0, "advantage", 0.5))
    mu = reward_net(obs, act)[0]
    torch.testing.assert_close(pinned - plain, 0.5 * mu.pow(2).mean())


def drift(mean_coef: float, m) -> float:
    """Learner pairs that the classifier rejects (p = 0.05) and a value that catches up with the reward, as the
    learner's critic does: V = r / (1 - gamma) for a constant reward. Returns the mean reward after 300 updates."""
    _, reward_net, _, _ = nets(module=m)
    opt = torch.optim.Adam(reward_net.parameters(), lr=1e-2)
    obs, act, _ = batch(256)
    p_logits = torch.full((256,), math.log(0.05 / 0.95))
    zeros, gamma = torch.zeros(256), 0.9
    for _ in range(300):
        with torch.no_grad():
            val = reward_net(obs, act)[0] / (1 - gamma)  # the critic, caught up
        loss, _ = loss_of(m, reward_net, obs, act, p_logits, val, val, zeros, loss_args(gamma, 0.0, "advantage", mean_coef))
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return reward_net(obs, act)[0].mean().item()


@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
def test_mean_penalty_stops_the_reward_drift(m):
    free, pinned = drift(0.0, m), drift(0.1, m)
    assert free < -100.0  # with V detached, the reward runs away on pairs that q cannot match
    assert -5.0 < pinned < 0.0  # the KL's constant push balances the penalty's 2 * mean_coef * mu


@pytest.mark.parametrize("module", [v, collect_experts], ids=["vlbirl_td3", "collect_experts"])
def test_q1_alone_gives_the_actor_the_gradient_of_both_critics_first_head_and_the_critics_none(module):
    torch.manual_seed(0)
    actor = module.Actor(OBS, ACT, (32, 32), -np.ones(ACT), np.ones(ACT))
    qf = module.TwinQ(OBS, ACT, (32, 32))
    obs, _, _ = batch(16)
    torch.testing.assert_close(qf.q1(obs, actor(obs)), qf(obs, actor(obs))[0])
    (-qf(obs, actor(obs))[0].mean()).backward()  # what the actor loss was: both critics forward, Q1 used
    reference = [p.grad.clone() for p in actor.parameters()]
    actor.zero_grad(set_to_none=True)
    qf.zero_grad(set_to_none=True)
    (-qf.q1(obs, actor(obs)).mean()).backward()
    for p, g in zip(actor.parameters(), reference, strict=True):
        torch.testing.assert_close(p.grad, g)
    assert all(p.grad is None for p in qf.parameters())  # no critic weight gradients computed at all


def test_fused_adam_takes_the_same_steps_as_the_default_one():
    torch.manual_seed(0)
    qf = v.TwinQ(OBS, ACT, (32, 32))
    fused, default = copy.deepcopy(qf), copy.deepcopy(qf)
    optimizers = torch.optim.Adam(fused.parameters(), lr=1e-3, fused=True), torch.optim.Adam(default.parameters(), lr=1e-3)
    for step in range(5):
        obs, act, _ = batch(32, seed=step)
        for net, opt in zip((fused, default), optimizers, strict=True):
            opt.zero_grad()
            net(obs, act).pow(2).mean().backward()
            opt.step()
    for a, b in zip(fused.parameters(), default.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def definitions(module) -> dict[str, str]:
    """Each top-level function, class and constant of a script, by name, as written."""
    import ast
    import inspect

    source = inspect.getsource(module)
    lines, found = source.splitlines(), {}
    for node in ast.parse(source).body:
        names = [node.name] if hasattr(node, "name") else [t.id for t in getattr(node, "targets", []) if hasattr(t, "id")]
        start = min([node.lineno] + [d.lineno for d in getattr(node, "decorator_list", [])])
        found |= {name: "\n".join(lines[start - 1 : node.end_lineno]) for name in names}
    return found


# a script's own version of a name that the others have too: its learner, settings, env, and evaluation of its policy
OWN_DEFINITIONS = {"Args", "POSITIVE", "resolve_defaults", "make_env", "Actor", "TwinQ"}
OWN_DEFINITIONS |= {"load_demonstrations", "episode_returns"}  # the next test compares them


def test_every_definition_the_scripts_share_is_the_same_text_in_each():
    """The IRL core (losses, classifier, reward net, absorbing states), the demonstrations' and the evaluation's
    protocol and the plumbing (errors, signals, provenance, resume) are copies, each script standing alone; the tests
    exercise vlbirl_td3.py's, so no copy may drift. A name of two scripts is one text in both, unless it is their own."""
    import vlbirl_ppo
    import vlbirl_sac_assistive

    ours = definitions(v)
    for module in (vlbirl_ppo, vlbirl_sac_assistive):
        theirs = definitions(module)
        for name in sorted((ours.keys() & theirs.keys()) - OWN_DEFINITIONS):
            assert theirs[name] == ours[name], f"{name} of {module.__name__} differs from vlbirl_td3's"
    shared = ours.keys() & definitions(vlbirl_ppo).keys() & definitions(vlbirl_sac_assistive).keys()
    assert {"reward_loss", "Classifier", "RewardNet", "set_absorbing_reward", "provenance", "resumed_args"} <= shared


def loop_part(module, first: str, last: str) -> str:
    """The lines of a script's main loop from the one that starts with `first` to the one before `last`."""
    import inspect

    source = inspect.getsource(module)
    start = source.index(first)
    return source[start : source.index(last, start)]


def test_algorithm_1_lines_5_to_8_and_the_irl_figures_are_the_same_text_in_the_three_loops():
    """The loop's classifier and reward steps (Algorithm 1, lines 5-8) and the IRL figures it logs are written out in
    each script's loop, to be read there beside the paper: the copies must not drift."""
    parts = [("        if args.reward_checkpoint:  # reward transfer", "        # Algorithm 1, line 9")]
    parts += [('        metrics = {"irl/reward_true_corr"', '            metrics["irl/classifier_logit_absorbing"]')]
    for first, last in parts:
        ours = loop_part(v, first, last)
        assert "Algorithm 1, line 8" in ours or "classifier_loss=c_loss" in ours
        for module in (vlbirl_ppo, vlbirl_sac_assistive):
            assert loop_part(module, first, last) == ours, f"{module.__name__}'s loop differs from vlbirl_td3's at {first!r}"


def main_part(module, first: str, last: str) -> str:
    """A script's lines from the one that starts with `first` to the end of the one, after it, that holds `last`."""
    import inspect

    source = inspect.getsource(module)
    assert first in source, f"{module.__name__} has no line that starts with {first!r}"
    start = source.index(first)
    return source[start : source.index("\n", source.index(last, start))]


# The main blocks' parts that are not the learner's: the input checks, the set-up, --resume, SIGTERM, the progress line,
# the checkpoints, the final evaluation and summary (each from the line that starts with the first text to the line
# with the second)
MAIN_PLUMBING = [
    ("    args = tyro.cli(Args, description", 'fail(f"--irl-warmup {args.irl_warmup} must be at least 0")'),
    ("    torch.manual_seed(args.seed)", 'print("note: --cuda, but this torch sees no CUDA device'),
    ("        args.irl_hidden_sizes = reward_net.hidden", "    run_provenance = resume"),
    ("    resumable = {**nets, **optimizers}", "    expert = {k: torch.as_tensor(v, dtype=torch.float32"),
    ('    expert_returns = demos["episode_returns"]', "return float(np.linalg.norm(expert_returns[:n] - returns[:n]))"),
    ("    best_path, resume_path = ", '        rb.load_state_dict(resume["buffer"])'),
    ('        next_eval, wall_time_before = resume["next_eval"]', '        print(f"resumed {run_dir} at step'),
    ('        torch.set_rng_state(resume["rng"]["torch"])', '        torch.cuda.set_rng_state_all(resume["rng"]["cuda"])'),
    ("        state = {name: obj.state_dict() for name, obj in resumable.items()}", "cuda=torch.cuda.get_rng_state_all())"),
    ("        state.update(buffer=rb.state_dict(), rng=rng", "global_step=global_step, next_eval=next_eval)"),
    ("        if sigterm():", "            sys.exit(143)"),
    ("        # once an iteration: a line on a terminal", '            metrics |= {"losses/reward_loss"'),
    ("            next_checkpoint = global_step + args.checkpoint_freq", "    # Final evaluation of the best checkpoint"),
    ("    expert_mean, random_mean = ", "        normalized = (mean - random_mean)"),
    ("    summary.update(eval_return_std=", "    summary.update(ile_episodes="),
    ("    summary.update(sps=sps", "    writer.close()"),
    ('    print(f"run folder: {run_dir}")', "the normalized score and the ILE say nothing"),
    ("    except gym.error.Error as e:", 'fail(f"cannot make --env-id {args.env_id}: {e}")'),
    ("    if absorbing:  # every observation gets the absorbing indicator", "next_obs=with_indicator(demos["),
    ("    classifier_optimizer = torch.optim.Adam(", "    reward_optimizer = torch.optim.Adam("),
    ('    num_expert = len(expert["obs"])', "    s_abs = torch.as_tensor(absorbing_state(obs_dim)"),
    ("    def checkpoint(step: int) -> dict:", "        state = {k: copy.deepcopy(m.state_dict()) for k, m in nets.items()}"),
    ("    start_time = time.time() - wall_time_before", "    tty, line_at, trained_from = "),
    ('        metrics["charts/SPS"] = ', "            writer.add_scalar(key, val, global_step)"),
    ("            line += f\"SPS {metrics['charts/SPS']", "reward-true corr {metrics['irl/reward_true_corr']:+.2f}\""),
    (
        '                best = {**checkpoint(global_step), "eval_return": best_return}',
        "                save_atomic(best, best_path)",
    ),
    (
        "        if absorbing:  # what R_phi and C_theta make of s_abs",
        'metrics["irl/classifier_logit_absorbing"] = classifier.',
    ),
    ('    warnings.filterwarnings("ignore", message=".*is out of date.*")', "see the note"),
    ("    demos = load_demonstrations(args.expert_data, env", "args.num_expert_episodes)"),
    ("    final_seeds, selection_seeds, ile_seeds = ", 'evaluation_seeds(demos["episode_seeds"], args)'),
    ("            next_eval += args.eval_freq", "next_eval += args.eval_freq"),
    ('    video_folder = os.path.join(run_dir, "videos")', "if args.capture_video else None"),
]


@pytest.mark.parametrize("first, last", MAIN_PLUMBING, ids=[first.strip()[:40] for first, _ in MAIN_PLUMBING])
def test_the_plumbing_of_the_three_main_blocks_is_the_same_text(first, last):
    """What the loop and its set-up do besides the learner's own updates is written out in each script's main block:
    the copies must not drift, as the shared definitions and Algorithm 1's lines 5-8 must not."""
    ours = main_part(v, first, last)
    for module in (vlbirl_ppo, vlbirl_sac_assistive):
        assert main_part(module, first, last) == ours, f"{module.__name__}'s main block differs from vlbirl_td3's"


def fields_of(module) -> dict[str, str]:
    """Each field of a script's Args: its line (name, type, default) and its docstring, as written."""
    import inspect

    lines = inspect.getsource(module.Args).splitlines()
    fields = {}
    for i, line in enumerate(lines):
        name = line.strip().split(":")[0]
        if line.startswith("    ") and not line.startswith("     ") and name.isidentifier() and ":" in line:
            fields[name] = line + "\n" + lines[i + 1]
    return fields


# Settings of a learner's own, or a per-script choice the docs explain (docs/paper.md, the Appendix tables)
OWN_SETTINGS = {"env_id", "exp_name", "grad_penalty", "policy_reward", "irl_hidden_sizes", "irl_batch_size", "irl_updates"}
OWN_SETTINGS |= {"hidden_sizes", "learning_rate", "gamma", "buffer_size", "rollout_steps", "gradient_steps", "learning_starts"}
WORDED = {"seed", "eval_freq", "batch_size", "exploration_noise"}  # one default, a learner's own words


def test_the_settings_all_scripts_share_are_the_same_text_in_each():
    """A flag the three scripts share (the IRL defaults, the protocol, the plumbing) has the same default and the same
    --help line in each, unless it is one of a learner's own settings."""
    td3, ppo, sac = (fields_of(m) for m in (v, vlbirl_ppo, vlbirl_sac_assistive))
    shared = (td3.keys() & ppo.keys()) | (td3.keys() & sac.keys())
    assert {"optimality", "var_coef", "mean_coef", "absorbing_reward", "eval_episodes", "final_eval_episodes"} <= shared
    for name in sorted(shared - OWN_SETTINGS):
        for other, fields in (("vlbirl_ppo", ppo), ("vlbirl_sac_assistive", sac)):
            if name in fields:
                ours, theirs = (f.splitlines()[0] if name in WORDED else f for f in (td3[name], fields[name]))
                assert theirs == ours, f"--{name.replace('_', '-')} of {other} differs from vlbirl_td3's"


def test_the_demonstration_loader_and_the_evaluation_protocol_are_the_same_text():
    """The loader differs only in the --algo of the command it names (and PPO's in its discrete actions' check); the
    episodes of an evaluation are run alike (SAC's also read the task success of Assistive Gym)."""
    import inspect

    source = lambda module, name: inspect.getsource(getattr(module, name))  # noqa: E731
    algo = lambda module, name: source(module, name).replace("--algo sac", "--algo td3")  # noqa: E731
    assert algo(vlbirl_sac_assistive, "load_demonstrations") == source(v, "load_demonstrations")
    assert source(vlbirl_ppo, "episode_returns") == source(v, "episode_returns")


def test_td3_target_takes_the_smaller_of_the_two_target_critics():
    classifier, reward_net, actor, qf = nets()
    obs, act, next_obs = batch(16)
    with torch.no_grad():  # mu = 3 everywhere; Q'_1 = 10 and Q'_2 = 4 everywhere
        for p in qf.parameters():
            p.zero_()
        qf.layers[-1].bias.copy_(torch.tensor([10.0, 4.0]).view(2, 1, 1))
        reward_net.head.weight.zero_()
        reward_net.head.bias.copy_(torch.tensor([3.0, -5.0]))
    args = SimpleNamespace(policy_reward="reward", policy_noise=0.2, noise_clip=0.5, gamma=0.9)
    target = v.td3_target((reward_net, classifier, actor, qf), obs, act, next_obs, torch.zeros(16), torch.zeros(16), args)
    torch.testing.assert_close(target, torch.full((16,), 3.0 + 0.9 * 4.0))


@pytest.mark.parametrize("m", IRL_MODULES, ids=IRL_IDS)
def test_the_kl_term_alone_trains_mu_and_sigma_through_the_reparameterised_sample(m):
    """Without the variance and mean penalties, the gradient of Eq. (11) must still reach both heads of R_phi:
    a sample that were detached from mu and sigma would leave them without any."""
    classifier, reward_net, _, _ = nets(module=m)
    obs, act, next_obs = batch(64)
    p_logits = classifier(obs, act).detach()
    v_s, v_next = torch.randn(64), torch.randn(64)
    loss, _ = loss_of(m, reward_net, obs, act, p_logits, v_s, v_next, torch.zeros(64), loss_args(0.99, 0.0, "advantage", 0.0))
    loss.backward()
    mu_row, log_sigma_row = reward_net.head.weight.grad
    assert mu_row.abs().sum() > 0 and log_sigma_row.abs().sum() > 0
