"""The expert learners of collect_experts.py (TD3, SAC, PPO, A2C) against hand-worked cases: targets that tell min from
max and use the right gamma and entropy term, and the actor-critic loss where clipping acts and where it does not."""

import math

import numpy as np
import pytest
import torch

import collect_experts as ce

OBS, ACT = 5, 2


def learner(algo: str, **overrides):
    args = ce.resolve_defaults(ce.Args(algo=algo, hidden_sizes=(8,), **overrides))
    return (ce.TD3 if algo == "td3" else ce.SAC)(args, OBS, ACT, -np.ones(ACT), np.ones(ACT), torch.device("cpu"))


def critics_of_value(qf: ce.TwinQ, q1: float, q2: float):
    """Make the twin critics constant: Q1 = q1 and Q2 = q2 everywhere."""
    with torch.no_grad():
        for p in qf.parameters():
            p.zero_()
        qf.layers[-1].bias.copy_(torch.tensor([q1, q2]).view(2, 1, 1))


def test_td3_target_is_r_plus_gamma_times_the_smaller_target_critic_unless_terminated():
    td3 = learner("td3", gamma=0.9)
    critics_of_value(td3.qf_target, 10.0, 4.0)
    rewards, next_obs, terminations = torch.full((8,), 3.0), torch.randn(8, OBS), torch.tensor([0.0, 1.0] * 4)
    torch.testing.assert_close(td3.target(rewards, next_obs, terminations), 3.0 + 0.9 * 4.0 * (1 - terminations))


def test_sac_target_is_r_plus_gamma_times_min_q_minus_alpha_log_pi_unless_terminated():
    sac = learner("sac", gamma=0.9)
    critics_of_value(sac.qf_target, 10.0, 4.0)
    rewards, next_obs, terminations = torch.full((8,), 3.0), torch.randn(8, OBS), torch.tensor([0.0, 1.0] * 4)
    torch.manual_seed(3)
    target = sac.target(rewards, next_obs, terminations, torch.tensor(0.5))
    torch.manual_seed(3)
    _, next_log_prob = sac.actor.sample(next_obs)
    torch.testing.assert_close(target, 3.0 + 0.9 * (1 - terminations) * (4.0 - 0.5 * next_log_prob.detach()))


def test_the_updates_follow_their_targets():
    """One critic step moves both critics toward the target that `target` computes (the update uses it)."""
    for algo in ("td3", "sac"):
        agent = learner(algo, gamma=0.9, learning_rate=1e-2)
        torch.manual_seed(0)
        obs, actions, next_obs = torch.randn(64, OBS), torch.rand(64, ACT) * 2 - 1, torch.randn(64, OBS)
        batch = (obs, actions, torch.full((64,), 5.0), next_obs, torch.zeros(64))
        before = agent.qf(obs, actions).mean(1)
        agent.update(batch, step=0)
        after = agent.qf(obs, actions).mean(1)
        assert (after > before).all(), algo  # toward r = 5 + gamma Q' from critics near 0


def actor_critic(discrete: bool = True):
    torch.manual_seed(0)
    agent = ce.ActorCritic(8, 4, (16,), discrete=discrete, normalize_obs=False)
    obs, actions = torch.randn(32, 8), torch.randint(0, 4, (32,))
    return agent, obs, actions


@pytest.mark.parametrize("ratio", [1.5, 0.5])
def test_ppo_loss_clips_where_it_helps_and_adds_value_and_entropy_terms(ratio):
    agent, obs, actions = actor_critic()
    args = ce.resolve_defaults(ce.Args(algo="ppo", clip_coef=0.2, vf_coef=0.5, ent_coef=0.01))
    with torch.no_grad():
        old_logp = agent.dist(obs).log_prob(actions) - math.log(ratio)
        values, entropy = agent.value(obs), agent.dist(obs).entropy().mean()
    adv, ret = torch.linspace(-1.0, 1.0, 32), torch.randn(32)
    loss, pg_loss, v_loss, ent = ce.actor_critic_loss(agent, obs, actions, old_logp, adv, ret, args)
    a = adv / adv.std()
    kept = torch.where(a > 0, torch.full_like(a, min(ratio, 1.2)), torch.full_like(a, max(ratio, 0.8)))
    torch.testing.assert_close(pg_loss, (-a * kept).mean())
    torch.testing.assert_close(v_loss, 0.5 * (values - ret).pow(2).mean())
    torch.testing.assert_close(ent, entropy)
    torch.testing.assert_close(loss, pg_loss + 0.5 * v_loss - 0.01 * entropy)


def test_a2c_loss_is_the_plain_policy_gradient_on_unnormalized_advantages():
    agent, obs, actions = actor_critic()
    args = ce.resolve_defaults(ce.Args(algo="a2c", vf_coef=0.5, ent_coef=0.0))
    with torch.no_grad():
        logp = agent.dist(obs).log_prob(actions)
    adv, ret = torch.linspace(0.0, 3.0, 32), torch.randn(32)
    # the stored log-probabilities play no part: A2C takes no ratio
    _, pg_loss, _, _ = ce.actor_critic_loss(agent, obs, actions, logp - 5.0, adv, ret, args)
    torch.testing.assert_close(pg_loss, -(adv * logp).mean())


def test_continuous_actor_critic_sums_log_probs_and_entropies_over_action_dims():
    agent, obs, _ = actor_critic(discrete=False)
    actions = torch.rand(32, 4) * 2 - 1
    args = ce.resolve_defaults(ce.Args(algo="a2c", ent_coef=0.0))
    adv, ret = torch.ones(32), torch.zeros(32)
    _, pg_loss, _, ent = ce.actor_critic_loss(agent, obs, actions, torch.zeros(32), adv, ret, args)
    with torch.no_grad():
        dist = agent.dist(obs)
        torch.testing.assert_close(pg_loss, -dist.log_prob(actions).sum(-1).mean())
        torch.testing.assert_close(ent, dist.entropy().sum(-1).mean())
