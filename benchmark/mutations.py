# ruff: noqa: E501  (the mutations are lines of vlbirl_td3.py, kept whole)
"""Benchmark of the tests (not a test): break a VLB-IRL script on purpose, one mutation at a time, and report which
mutations the test suite catches.

    python benchmark/mutations.py                                          # vlbirl_td3.py, its unit tests
    python benchmark/mutations.py --script vlbirl_sac_assistive.py          # or vlbirl_ppo.py
    python benchmark/mutations.py --part learner --script vlbirl_ppo.py     # only the learner's own mutations
    python benchmark/mutations.py -- tests/test_learning.py -k td3          # other tests (after --)
    python benchmark/mutations.py --only Polyak                             # the mutations named so
    python benchmark/mutations.py --script collect_experts.py               # the expert trainer's recording policy

The IRL core (the four losses, the gradient penalty, R_phi at s_abs) is the same text in the three scripts, so its
mutations apply to each; every script adds its learner's own. Each mutation is applied to a copy of the repository in
a temporary folder (this checkout is never touched), and pytest runs there with -x; "caught" means some test failed
(the tests run once unmutated first, and must pass: a test that fails anyway would catch every mutation).
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# fmt: off
IRL_CORE = [
    ("advantage sign", 'q_logits = r + args.gamma * (1.0 - terminations) * v_next - v if args.optimality == "advantage" else r', 'q_logits = r + args.gamma * (1.0 - terminations) * v_next + v if args.optimality == "advantage" else r'),
    ("no discount in q", 'q_logits = r + args.gamma * (1.0 - terminations) * v_next - v if args.optimality == "advantage" else r', 'q_logits = r + (1.0 - terminations) * v_next - v if args.optimality == "advantage" else r'),
    ("classifier labels swapped", "labels = torch.cat([torch.ones_like(expert_logits), torch.zeros_like(learner_logits)])", "labels = torch.cat([torch.zeros_like(expert_logits), torch.ones_like(learner_logits)])"),
    ("forward KL", "return q * (log_q - log_p) + (1.0 - q) * (log_1mq - log_1mp)", "p = torch.sigmoid(p_logits)\n    return p * (log_p - log_q) + (1.0 - p) * (log_1mp - log_1mq)"),
    ("V(s_abs) no 1/(1-gamma)", "absorbing_reward / (1.0 - gamma)", "absorbing_reward"),
    ("var penalty off", "return kl + args.var_coef * var + args.mean_coef * mu.pow(2).mean(), kl, var, mu", "return kl + args.mean_coef * mu.pow(2).mean(), kl, var, mu"),
    ("mean penalty (E[mu])^2", "return kl + args.var_coef * var + args.mean_coef * mu.pow(2).mean(), kl, var, mu", "return kl + args.var_coef * var + args.mean_coef * mu.mean().pow(2), kl, var, mu"),
    ("variance not sigma^2", "kl, var = bernoulli_reverse_kl(q_logits, p_logits).mean(), sigma.pow(2).mean()", "kl, var = bernoulli_reverse_kl(q_logits, p_logits).mean(), sigma.mean()"),
    ("average: s_abs rows counted", "reward_net.out_absorbing[0].copy_((learner_mu * real).sum() / real.sum().clamp(min=1))", "reward_net.out_absorbing[0].copy_(learner_mu.mean())"),
    ("self-loop index off by one", "ends = np.flatnonzero(terminated) + 1", "ends = np.flatnonzero(terminated)"),
    ("gp: no minus one", "penalty = (torch.cat(grads, -1).norm(dim=-1) - 1.0).pow(2)", "penalty = torch.cat(grads, -1).norm(dim=-1).pow(2)"),
    ("reparam without noise", "return mu + sigma * torch.randn_like(mu), mu, sigma", "return mu, mu, sigma"),
    # the gradient penalty: where it is taken, what it differentiates, which way it weighs
    ("gp at the expert pairs", "obs = torch.lerp(learner_obs, expert_obs, eps).requires_grad_(True)", "obs = expert_obs.clone().requires_grad_(True)"),
    ("gp without the actions", "grads = torch.autograd.grad(classifier(obs, actions).sum(), (obs, actions), create_graph=True)", "grads = torch.autograd.grad(classifier(obs, actions).sum(), (obs,), create_graph=True)"),
    ("gp rewarded, not penalised", "optimize(classifier_optimizer, c_loss + args.grad_penalty * gp)", "optimize(classifier_optimizer, c_loss - args.grad_penalty * gp)"),
    ("warm-up in every iteration", "args.irl_updates + (args.irl_warmup if first else 0)", "args.irl_updates + args.irl_warmup"),
    # the reported figures and the options that feed them
    ("ILE: mean absolute error", "return float(np.linalg.norm(expert_returns[:n] - returns[:n]))", "return float(np.abs(expert_returns[:n] - returns[:n]).mean())"),
    ("normalized without the random return", "normalized = (mean - random_mean) / (expert_mean - random_mean)", "normalized = mean / expert_mean"),
    ("--num-expert-episodes keeps every return", 'for k in ("episode_returns", "episode_lengths", "episode_seeds", "episode_success"):', 'for k in ("episode_lengths", "episode_seeds", "episode_success"):'),
    ("IRL on learner pairs only as expert", "e_obs, e_actions, e_next_obs, e_terminations = (expert[k][idx] for k in expert_data)", "e_obs, e_actions, e_next_obs, e_terminations = l_obs, l_actions, l_next_obs, l_terminations"),
    ("one IRL update more per iteration", "args.irl_updates + (args.irl_warmup if first else 0)", "args.irl_updates + 1 + (args.irl_warmup if first else 0)"),
    # the options and the copies: the demonstrations a run reads, and one default of the three scripts
    ("--num-expert-episodes keeps every row", "rows = int(lengths[:num_episodes].sum())", 'rows = len(data["obs"])'),
    ("compact layout: next_obs is obs", "next_obs[:-1] = obs[1:]", "next_obs[:-1] = obs[:-1]"),
    ("compact layout: final_obs at the episodes' starts", "next_obs[np.cumsum(lengths) - 1] = final_obs", "next_obs[np.cumsum(lengths) - lengths] = final_obs"),
    ("an IRL default drifts in one script", "var_coef: float = 0.01", "var_coef: float = 0.02"),
]
LEARNER = {
    "vlbirl_td3.py": [
        ("td3 target ignores terminations", "return rewards + args.gamma * (1.0 - terminations) * next_q", "return rewards + args.gamma * next_q"),
        ("td3 target max", "qf_target(next_obs, next_actions).min(0).values", "qf_target(next_obs, next_actions).max(0).values"),
        ("reward from env in target", "rewards = policy_reward(reward_net, classifier, obs, actions, true_rewards, args.policy_reward)", "rewards = policy_reward(reward_net, classifier, obs, actions, true_rewards, args.policy_reward) * 0"),
        ("policy noise unclipped", "(torch.randn_like(actions) * args.policy_noise).clamp(-args.noise_clip, args.noise_clip)", "(torch.randn_like(actions) * args.policy_noise)"),
        ("actor follows -Q (ascent lost)", "actor_loss = -qf.q1(b_obs, actor(b_obs)).mean()", "actor_loss = qf.q1(b_obs, actor(b_obs)).mean()"),
        ("actor updated at every step", "if gradient_step % args.policy_frequency == 0:", "if True:"),
        ("one gradient step fewer", "for gradient_step in range(args.gradient_steps):", "for gradient_step in range(args.gradient_steps - 1):"),
        ("Polyak toward the targets", "target.lerp_(param, args.tau)", "param.lerp_(target, args.tau)"),
        ("Polyak at rate 1 - tau", "target.lerp_(param, args.tau)", "target.lerp_(param, 1 - args.tau)"),
        ("targets never move", "target.lerp_(param, args.tau)", "pass"),
        ("final figure of the last policy", 'actor.load_state_dict(best["actor"])', "pass"),
        ("best checkpoint: the worst", "if returns.mean() > best_return:", "if returns.mean() < best_return or best_return == -math.inf:"),
        ("ceiling: learned reward in place of the env's", "return classifier(obs, actions) if kind == \"classifier\" else true_rewards", "return classifier(obs, actions)"),
        ("self-loops kept in the policy batch", "real = batch[0][:, -1] == 0", "real = batch[0][:, -1] >= 0"),
    ],
    "vlbirl_sac_assistive.py": [
        ("sac target ignores terminations", "return rewards + args.gamma * (1.0 - terminations) * next_v", "return rewards + args.gamma * next_v"),
        ("soft value: max of the critics", "return qf(obs, actions).min(0).values - alpha * log_prob", "return qf(obs, actions).max(0).values - alpha * log_prob"),
        ("soft value: entropy sign", "return qf(obs, actions).min(0).values - alpha * log_prob", "return qf(obs, actions).min(0).values + alpha * log_prob"),
        ("reward from env in target", "rewards = policy_reward(reward_net, classifier, obs, actions, true_rewards, args.policy_reward)", "rewards = policy_reward(reward_net, classifier, obs, actions, true_rewards, args.policy_reward) * 0"),
        ("actor follows -Q (ascent lost)", "return (alpha * log_prob - q).mean(), log_prob", "return (alpha * log_prob + q).mean(), log_prob"),
        ("temperature loss sign", "return -(log_alpha.exp() * (log_prob.detach() + target_entropy)).mean()", "return (log_alpha.exp() * (log_prob.detach() + target_entropy)).mean()"),
        ("Polyak toward the targets", "target.lerp_(param, args.tau)", "param.lerp_(target, args.tau)"),
        ("Polyak at rate 1 - tau", "target.lerp_(param, args.tau)", "target.lerp_(param, 1 - args.tau)"),
        ("targets never move", "target.lerp_(param, args.tau)", "pass"),
        ("self-loops kept in the policy batch", "real = batch[0][:, -1] == 0", "real = batch[0][:, -1] >= 0"),
        ("one gradient step fewer", "for _ in range(args.gradient_steps):", "for _ in range(args.gradient_steps - 1):"),
        ("target entropy +dim(A)", "target_entropy = -float(act_dim) if", "target_entropy = float(act_dim) if"),
        ("target entropy halved", "target_entropy = -float(act_dim) if", "target_entropy = -float(act_dim) / 2 if"),
        ("temperature loss trains the actor", "return -(log_alpha.exp() * (log_prob.detach() + target_entropy)).mean()", "return -(log_alpha.exp() * (log_prob + target_entropy)).mean()"),
        ("final figure of the last policy", 'actor.load_state_dict(best["actor"])', "pass"),
    ],
    "vlbirl_ppo.py": [
        ("gae: no bootstrap through truncation", "delta = rewards[t] + gamma * (1.0 - terminations[t]) * next_values[t] - values[t]", "delta = rewards[t] + gamma * (1.0 - torch.maximum(terminations[t], truncations[t])) * next_values[t] - values[t]"),
        ("gae: trace not cut at truncation", "last = delta + gamma * lam * (1.0 - torch.maximum(terminations[t], truncations[t])) * last", "last = delta + gamma * lam * (1.0 - terminations[t]) * last"),
        ("gae: lambda ignored", "last = delta + gamma * lam * (1.0", "last = delta + gamma * (1.0"),
        ("gae: returns are the advantages", "return advantages, advantages + values", "return advantages, advantages"),
        ("ppo: ratio unclipped", "-adv * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)", "-adv * ratio"),
        ("ppo: optimistic bound", "pg_loss = torch.max(-adv * ratio,", "pg_loss = torch.min(-adv * ratio,"),
        ("ppo: one epoch", "for _ in range(args.update_epochs):", "for _ in range(1):"),
        ("ppo: the last minibatch left out", "for start in range(0, batch_size, args.minibatch_size):", "for start in range(0, batch_size - args.minibatch_size, args.minibatch_size):"),
        ("ppo: entropy bonus sign", "loss = pg_loss + args.vf_coef * v_loss - args.ent_coef * entropy", "loss = pg_loss + args.vf_coef * v_loss + args.ent_coef * entropy"),
        ("final figure of the last policy", 'agent.load_state_dict(best["agent"])', "pass"),
        ("best checkpoint: the worst", "if eval_returns.mean() > best_return:", "if eval_returns.mean() < best_return or best_return == -math.inf:"),
        ("reward from env in advantages", "rewards = policy_reward(reward_net, classifier, obs, actions, true_rewards, args.policy_reward)", "rewards = policy_reward(reward_net, classifier, obs, actions, true_rewards, args.policy_reward) * 0"),
        ("ceiling: learned reward in place of the env's", "return classifier(obs, actions) if kind == \"classifier\" else true_rewards", "return classifier(obs, actions)"),
    ],
    "collect_experts.py": [  # the recording policy: the checkpoint's deterministic action
        ("recording: exploration noise on the actions", "return np.clip(action, env.action_space.low, env.action_space.high)", "return np.clip(action + np.random.normal(0.0, 0.1, action.shape), env.action_space.low, env.action_space.high)"),
        ("recording: SAC's sampled action", "        mean, _ = self.head(self.trunk(obs)).chunk(2, -1)\n        return torch.tanh(mean) * self.action_scale + self.action_bias", "        return self.sample(obs)[0]"),
        ("recording: PPO's sampled action", "return out.argmax(-1) if self.discrete else out", "return self.dist(obs).sample() if self.discrete else out"),
    ],
}
SCHEDULES = "tests/test_resume.py::test_each_optimizer_steps_as_often_as_its_schedule_says"
TARGETS = "tests/test_resume.py::test_the_targets_move_toward_the_online_nets_by_tau"
LEARNING = "tests/test_learning.py"  # Mimic, TD3 on each --policy-reward too
FIGURES = ["tests/test_resume.py::test_the_final_figures_are_the_best_checkpoints_and_not_the_last_policys"]
FIGURES += ["tests/test_scripts.py::test_the_summary_figures_come_from_the_returns_by_their_formulas"]
FIGURES += ["tests/test_scripts.py::test_num_expert_episodes_keeps_exactly_the_first_episodes_and_their_returns_and_seeds"]
END_TO_END = "tests/test_scripts.py::test_vlbirl_td3_end_to_end"  # C_theta's accuracies on the expert's pairs and B's
GRAD_PENALTY = "tests/test_scripts.py::test_the_gradient_penalty_holds_the_classifiers_gradient_near_one_between_expert_and_learner"
COMPACT = "tests/test_shipped_demos.py::test_compact_layout_loads_as_the_full_one"
TESTS = {  # each script's unit tests, and the runs that see its schedules, targets, options and reported figures
    "vlbirl_td3.py": ["tests/test_losses.py", "tests/test_absorbing.py", SCHEDULES, TARGETS, GRAD_PENALTY, COMPACT, *FIGURES, END_TO_END, LEARNING],
    "vlbirl_sac_assistive.py": ["tests/test_losses.py", "tests/test_absorbing.py", "tests/test_sac.py", SCHEDULES, TARGETS, GRAD_PENALTY, COMPACT, *FIGURES],
    "vlbirl_ppo.py": ["tests/test_losses.py", "tests/test_absorbing.py", "tests/test_ppo.py", SCHEDULES, COMPACT, *FIGURES],
    "collect_experts.py": ["tests/test_scripts.py::test_the_recorded_actions_are_the_checkpoints_deterministic_ones"],
}
# fmt: on

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--script", choices=list(LEARNER), default="vlbirl_td3.py")
    parser.add_argument("--part", choices=["all", "core", "learner"], default="all", help="the IRL core's, the learner's")
    parser.add_argument("--only", default="", help="only the mutations whose name has this text")
    parser.add_argument("tests", nargs="*", help="pytest arguments (default: the script's unit tests)")
    cli = parser.parse_args()
    tests = cli.tests or TESTS[cli.script]
    original = open(os.path.join(ROOT, cli.script)).read()
    with tempfile.TemporaryDirectory() as tmp:
        copy = os.path.join(tmp, "repo")
        shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns("runs", ".git", "__pycache__", ".venv*"))
        core = IRL_CORE if cli.script != "collect_experts.py" else []  # the expert trainer has no IRL core
        mutations = {"all": core + LEARNER[cli.script], "core": core, "learner": LEARNER[cli.script]}[cli.part]
        cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]
        clean = subprocess.run(cmd, cwd=copy, capture_output=True, text=True)  # a test that fails unmutated catches nothing
        if clean.returncode:
            sys.exit(f"error: the tests fail before any mutation; fix them first:\n{clean.stdout[-2000:]}")
        for name, old, new in (m for m in mutations if cli.only in m[0]):
            if original.count(old) != 1:
                print(f"skipped  {name}: its line is not in {cli.script} once", flush=True)
                continue
            with open(os.path.join(copy, cli.script), "w") as f:
                f.write(original.replace(old, new))
            proc = subprocess.run(cmd, cwd=copy, capture_output=True, text=True)
            print(f"{'caught' if proc.returncode else 'MISSED'}  {name}", flush=True)
