# ruff: noqa: E501  (the mutations are lines of vlbirl_td3.py, kept whole)
"""Benchmark of the tests (not a test): break vlbirl_td3.py on purpose, one mutation at a time, and report which
mutations the test suite catches.

    python benchmark/mutations.py                                   # the unit tests: about 20 min here
    python benchmark/mutations.py tests/test_learning.py -k td3     # the learning test

Each mutation is applied to a copy of the repository in a temporary folder (this checkout is never touched), and
pytest runs there with -x; "caught" means some test failed.
"""

import os
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# fmt: off
MUTATIONS = [
    ("advantage sign", "return r + gamma * (1.0 - terminations) * v_next.detach() - v.detach()", "return r + gamma * (1.0 - terminations) * v_next.detach() + v.detach()"),
    ("no discount in q", "return r + gamma * (1.0 - terminations) * v_next.detach() - v.detach()", "return r + (1.0 - terminations) * v_next.detach() - v.detach()"),
    ("classifier labels swapped", "labels = torch.cat([torch.ones_like(expert_logits), torch.zeros_like(learner_logits)])", "labels = torch.cat([torch.zeros_like(expert_logits), torch.ones_like(learner_logits)])"),
    ("forward KL", "return q * (log_q - log_p) + (1.0 - q) * (log_1mq - log_1mp)", "p = torch.sigmoid(p_logits)\n    return p * (log_p - log_q) + (1.0 - p) * (log_1mp - log_1mq)"),
    ("td3 target ignores terminations", "return rewards + args.gamma * (1.0 - terminations) * next_q", "return rewards + args.gamma * next_q"),
    ("td3 target max", "qf_target(next_obs, next_actions).min(0).values", "qf_target(next_obs, next_actions).max(0).values"),
    ("V(s_abs) no 1/(1-gamma)", "reward_net.out_absorbing[0] / (1.0 - gamma)", "reward_net.out_absorbing[0]"),
    ("var penalty off", "return kl + var_coef * var + mean_coef * penalty", "return kl + mean_coef * penalty"),
    ("variance not sigma^2", "var = sigma.pow(2).mean()", "var = sigma.mean()"),
    ("bounded: no upper clamp", "mu_abs.clamp(worst, best.clamp(min=worst))", "mu_abs.clamp(min=worst)"),
    ("reward from env in target", "rewards = learned_reward(reward_net, obs, actions, args.policy_reward)", "rewards = learned_reward(reward_net, obs, actions, args.policy_reward) * 0"),
    ("self-loop index off by one", "ends = np.flatnonzero(terminated) + 1", "ends = np.flatnonzero(terminated)"),
    ("gp: no minus one", "penalty = (torch.cat(grads, -1).norm(dim=-1) - 1.0).pow(2)", "penalty = torch.cat(grads, -1).norm(dim=-1).pow(2)"),
    ("reparam without noise", "return mu + sigma * torch.randn_like(mu), mu, sigma", "return mu, mu, sigma"),
    ("policy noise unclipped", "(torch.randn_like(actions) * args.policy_noise).clamp(-args.noise_clip, args.noise_clip)", "(torch.randn_like(actions) * args.policy_noise)"),
    ("actor follows -Q (ascent lost)", "actor_loss = -qf.q1(b_obs, actor(b_obs)).mean()", "actor_loss = qf.q1(b_obs, actor(b_obs)).mean()"),
    ("IRL on learner pairs only as expert", "e_obs, e_actions, e_next_obs, e_terminations = (expert[k][idx] for k in expert_data)", "e_obs, e_actions, e_next_obs, e_terminations = l_obs, l_actions, l_next_obs, l_terminations"),
    ("self-loops kept in TD3 batch", "real = obs[:, -1] == 0", "real = obs[:, -1] >= 0"),
]
# fmt: on

if __name__ == "__main__":
    tests = sys.argv[1:] or ["tests/test_losses.py", "tests/test_absorbing.py"]
    original = open(os.path.join(ROOT, "vlbirl_td3.py")).read()
    with tempfile.TemporaryDirectory() as tmp:
        copy = os.path.join(tmp, "repo")
        shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns("runs", ".git", "__pycache__", ".venv*"))
        for name, old, new in MUTATIONS:
            if original.count(old) != 1:
                print(f"skipped  {name}: its line is not in vlbirl_td3.py once", flush=True)
                continue
            with open(os.path.join(copy, "vlbirl_td3.py"), "w") as f:
                f.write(original.replace(old, new))
            cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]
            proc = subprocess.run(cmd, cwd=copy, capture_output=True, text=True)
            print(f"{'caught' if proc.returncode else 'MISSED'}  {name}", flush=True)
