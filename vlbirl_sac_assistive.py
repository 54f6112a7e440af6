"""VLB-IRL with a SAC learner, for Assistive Gym (FeedingSawyer, BedBathingSawyer, ScratchItchSawyer, Sec. 5.2).

Gui and Doshi, "A Novel Variational Lower Bound for Inverse Reinforcement Learning": docs/paper.md maps Algorithm 1 and
each equation to the code and says what we add to the paper (each a flag that --paper-exact undoes).
Assistive Gym (old gym 0.21 API: docs/assistive_gym.md) is adapted to gymnasium; any gymnasium Box-action env works too.

    python vlbirl_sac_assistive.py --env-id FeedingSawyer-v1
    python vlbirl_sac_assistive.py --env-id Reacher-v4
    python vlbirl_sac_assistive.py --resume runs/Reacher-v4__vlbirl_sac__1__1797400000   # go on after a stop
"""

import contextlib
import copy
import importlib.metadata
import importlib.util
import itertools
import json
import math
import os
import platform
import shutil
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace
from typing import Annotated, Literal

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro
from torch.utils.tensorboard import SummaryWriter


def shown(text: str, metavar: str):
    """--help's "(default: ...)" for a flag whose default follows from others (tyro would print None)."""
    return tyro.conf.arg(metavar=metavar, help_behavior_hint=f"(default: {text})")


@dataclass
class Args:
    env_id: str = "FeedingSawyer-v1"
    """an Assistive Gym env (FeedingSawyer-v1, BedBathingSawyer-v1, ScratchItchSawyer-v1, ...) or a gymnasium id"""
    expert_data: Annotated[str | None, shown("experts/{env-id}.npz", "PATH")] = None
    """the demonstration file, written by collect_experts.py"""
    num_expert_episodes: Annotated[int | None, shown("all", "INT")] = None
    """use only the first this many demonstration episodes"""
    total_timesteps: int = 1_000_000
    """environment steps of the learner"""
    seed: int = 1
    """seed of torch, the env and its action space"""
    exp_name: str = os.path.basename(__file__).removesuffix(".py")
    """the experiment name, part of the run folder"""
    runs_dir: str = "runs"
    """where run folders runs/{env}__{exp}__{seed}__{time} are made"""
    cuda: bool = False
    """train on CUDA when it is available"""
    torch_threads: int = 1
    """torch CPU threads (one is fastest and steadiest for these small networks)"""
    track: bool = False
    """log to Weights & Biases (needs `pip install wandb`)"""
    wandb_project_name: str = "vlbirl"
    """the W&B project"""
    wandb_entity: Annotated[str | None, shown("your own", "STR")] = None
    """the W&B entity (team)"""
    capture_video: bool = False
    """record the first episode of the final evaluation (needs `pip install moviepy`)"""
    save_model: bool = False
    """also save the last networks and optimizers (runs/.../final.pt); the best checkpoint is always saved"""
    resume: Annotated[str | None, shown("off", "RUN_DIR")] = None
    """continue a stopped run from its folder's resume.pt, to the same or a larger --total-timesteps"""
    checkpoint_freq: int = 20_000
    """write resume.pt (everything --resume needs) every this many env steps, and at the end"""
    progress_freq: float = 10.0
    """seconds between progress lines (step, training's SPS and ETA) when stdout is a terminal; 0 for none"""

    # VLB-IRL (docs/paper.md; the Appendix tables for the reward and classifier networks)
    optimality: Literal["advantage", "reward"] = "advantage"
    """q(O|r): sigmoid(r + gamma V(s') - V(s)) (Eq. (10)) or sigmoid(r) (Eq. (8))"""
    var_coef: float = 0.01
    """lambda: weight of the Var(r) penalty of Eq. (11)"""
    termination: Literal["absorbing", "paper", "ignore"] = "absorbing"
    """at a true termination: absorbing (a learned absorbing state, as DAC; ours), paper (stop bootstrapping), ignore"""
    mean_coef: float = 0.1
    """weight of the mean penalty E[mu^2] on R_phi's mu (ours; 0: the paper's, and the reward drifts without end)"""
    grad_penalty: float = 10.0
    """weight of DAC's gradient penalty E[(||grad C_theta|| - 1)^2] on expert-learner interpolates (ours; 0: paper)"""
    absorbing_reward: Literal["average", "learned", "classifier"] = "average"
    """R_phi(s_abs)'s mean: the learner pairs' mean reward of each IRL batch (ours), by Eq. (11), or C_theta's logit there"""
    paper_exact: bool = False
    """the paper as written: --termination paper --mean-coef 0 --grad-penalty 0 (overrides those flags)"""
    policy_reward: Literal["reward", "classifier", "env"] = "reward"
    """SAC's reward: R_phi's mean (VLB-IRL), C_theta's logit (DAC, Kostrikov et al. 2019: the ablation), the env's (ceiling)"""
    irl_hidden_sizes: tuple[int, ...] = (64, 64)
    """hidden sizes of classifier and reward net (the paper's Assistive Gym tables: [64,64])"""
    classifier_lr: float = 1e-3
    """Adam learning rate of the classifier C_theta"""
    reward_lr: float = 1e-3
    """Adam learning rate of the reward network R_phi"""
    irl_batch_size: int = 256
    """expert and learner minibatch size of each classifier and reward update (each side)"""
    irl_updates: int = 100
    """classifier and reward updates per iteration (Algorithm 1, lines 5-8)"""
    irl_warmup: int = 900
    """more classifier and reward updates in the first iteration, before the learner's first (docs/paper.md, "warm-up")"""
    reward_checkpoint: Annotated[str | None, shown("off", "PATH")] = None
    """reward transfer: a fresh learner on the frozen R_phi of a VLB-IRL run's best.pt (Algorithm 1 without 5-8)"""

    # SAC learner (paper, Appendix table "learner policy for Assistive Gym")
    rollout_steps: int = 1000
    """environment steps per iteration of Algorithm 1 (lines 3-4)"""
    gradient_steps: int = 1000
    """SAC gradient steps per iteration (Algorithm 1, line 9)"""
    learning_starts: Annotated[int | None, shown("10k, or half of a shorter run", "INT")] = None
    """steps of uniformly random actions before the first update"""
    hidden_sizes: tuple[int, ...] = (512, 512)
    """hidden layer sizes of actor and critics"""
    learning_rate: float = 3e-4
    """Adam learning rate of actor, critics and the entropy temperature"""
    gamma: float = 0.97
    """discount factor"""
    tau: float = 0.005
    """target network Polyak rate"""
    batch_size: int = 256
    """SAC minibatch size"""
    buffer_size: int = 1_000_000
    """replay buffer B capacity"""
    alpha: float = 0.2
    """entropy temperature, the initial one when --autotune"""
    autotune: bool = True
    """tune the temperature to keep the policy's entropy at --target-entropy (Haarnoja et al., 2018b)"""
    target_entropy: Annotated[float | None, shown("-dim(A)", "FLOAT")] = None
    """the entropy that autotuning aims at"""
    exploration_noise: float = 0.2
    """std of Gaussian noise on the policy's sampled actions, in half action ranges (the paper's 0.2; 0: plain SAC)"""

    # evaluation (paper, Sec. 5: best-return checkpoint, 50 test episodes)
    eval_freq: int = 10_000
    """evaluate the deterministic policy on the true reward every this many steps"""
    eval_episodes: int = 10
    """episodes per periodic evaluation, which picks the best checkpoint on starts that the final one never uses"""
    final_eval_episodes: int = 50
    """episodes of the final evaluation of the best checkpoint (from the demonstrations' starts first)"""


# the flags that count something (steps, sizes, episodes): each must be at least 1, checked before a run folder is made
POSITIVE = (
    "total_timesteps torch_threads checkpoint_freq irl_hidden_sizes irl_batch_size irl_updates rollout_steps "
    "gradient_steps hidden_sizes batch_size buffer_size eval_freq eval_episodes final_eval_episodes"
).split()


def resolve_defaults(args: Args) -> Args:
    if args.paper_exact:  # the paper's objective and termination handling as written
        args = replace(args, termination="paper", mean_coef=0.0, grad_penalty=0.0)
    args.expert_data = args.expert_data or f"experts/{args.env_id}.npz"
    if args.learning_starts is None:
        args.learning_starts = min(10_000, args.total_timesteps // 2)
    return args


ASSISTIVE_TASKS = ("Feeding", "BedBathing", "ScratchItch", "Drinking", "Dressing", "ArmManipulation")
ASSISTIVE_EPISODE_STEPS = 200  # every Assistive Gym episode lasts exactly this long
ASSISTIVE_INSTALL = "install it with `bash scripts/install_assistive_gym.sh` (docs/assistive_gym.md)"


class EnvError(RuntimeError):
    """An env id that cannot be made here."""


class AssistiveGymAdapter(gym.Env):
    """An Assistive Gym env, written for the old `gym` 0.21 API, as a gymnasium env.

    Old API: reset() returns only the observation, step() returns (obs, reward, done, info), seeding is env.seed().
    Here: reset(seed=...) seeds through env.seed(); observations are float32 (Assistive Gym returns float64 under a
    float32 space); and the fixed 200-step end, which Assistive Gym flags as `done`, is a truncation, never a
    termination: it is a time limit, so the learner bootstraps through it. Assistive Gym has no terminal states."""

    metadata = {"render_modes": []}

    def __init__(self, env, env_id: str, max_episode_steps: int = ASSISTIVE_EPISODE_STEPS):
        self.env, self.max_episode_steps, self.elapsed_steps = env, max_episode_steps, 0
        spaces = (env.observation_space, env.action_space)  # old gym's, with float64 bounds
        self.observation_space, self.action_space = (gym.spaces.Box(np.float32(s.low), np.float32(s.high)) for s in spaces)
        self.spec = gym.envs.registration.EnvSpec(env_id, max_episode_steps=max_episode_steps)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env.seed(seed)
        self.elapsed_steps = 0
        return np.asarray(self.env.reset(), dtype=np.float32), {}

    def step(self, action):
        obs, reward, done, info = self.env.step(np.asarray(action, dtype=np.float32))
        self.elapsed_steps += 1
        truncated = bool(done) or self.elapsed_steps >= self.max_episode_steps
        return np.asarray(obs, dtype=np.float32), float(reward), False, truncated, dict(info)

    def close(self):
        self.env.close()


def is_assistive(env_id: str) -> bool:
    return env_id.removeprefix("assistive_gym:").startswith(ASSISTIVE_TASKS)


def make_base_env(env_id: str, render_mode: str | None = None) -> gym.Env:
    """A gymnasium env for a gymnasium id, or an Assistive Gym env through AssistiveGymAdapter."""
    if not is_assistive(env_id):
        return gym.make(env_id, render_mode=render_mode)
    if render_mode is not None:
        raise EnvError(f"--capture-video works with gymnasium envs only, not the Assistive Gym env {env_id}")
    try:
        import assistive_gym  # noqa: F401  (registers its envs with the old gym)
        import gym as old_gym
    except ImportError as e:
        raise EnvError(f"{env_id} is an Assistive Gym env, and {e.name} is not installed: {ASSISTIVE_INSTALL}") from None
    name = env_id.removeprefix("assistive_gym:")
    try:
        env = old_gym.make(f"assistive_gym:{name}")
    except Exception as e:  # a dependency it imports late (Keras, ray), a missing mesh, an id it does not know
        message = str(e).splitlines()[0] if str(e) else ""
        raise EnvError(f"Assistive Gym could not make {name} ({type(e).__name__}: {message}): {ASSISTIVE_INSTALL}") from None
    return AssistiveGymAdapter(env, name)


def make_env(env_id: str, seed: int) -> gym.Env:
    """One environment that records episode statistics; its action space is seeded too."""
    env = make_base_env(env_id)
    env = gym.wrappers.RecordEpisodeStatistics(env)
    env.action_space.seed(seed)
    return env


class AbsorbingIndicator(gym.ObservationWrapper):
    """--termination absorbing: the absorbing indicator as one more feature, 0 in the env's states; s_abs
    is all zeros but this 1 (Kostrikov et al. 2019, Sec. 4.2; docs/paper.md, "Where episodes end")."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.observation_space
        low, high = np.append(space.low, 0.0).astype(space.dtype), np.append(space.high, 1.0).astype(space.dtype)
        self.observation_space = gym.spaces.Box(low, high, dtype=space.dtype)  # bounds in its dtype: no warning

    def observation(self, obs: np.ndarray) -> np.ndarray:
        return with_indicator(obs)


def with_indicator(obs: np.ndarray) -> np.ndarray:
    """Observations (..., obs_dim) of the env with the absorbing indicator 0 appended."""
    return np.concatenate([obs, np.zeros((*obs.shape[:-1], 1), obs.dtype)], -1)


def absorbing_state(obs_dim: int) -> np.ndarray:
    """s_abs in the widened observation space of AbsorbingIndicator (obs_dim counts the indicator)."""
    return np.eye(obs_dim, dtype=np.float32)[-1]


def expert_transitions(demos: dict[str, np.ndarray], termination: str) -> dict[str, np.ndarray]:
    """The expert pairs of Algorithm 1, line 6 (obs, actions, next_obs, terminations). With absorbing states,
    each termination's s' is s_abs, followed by the self-loop (s_abs, a_0, s_abs), as the learner's are in B."""
    obs, actions, next_obs, terminated = demos["obs"], demos["actions"], demos["next_obs"], demos["terminations"] > 0
    if termination != "absorbing":
        return dict(obs=obs, actions=actions, next_obs=next_obs, terminations=terminated & (termination == "paper"))
    s_abs = absorbing_state(obs.shape[1])
    next_obs = np.where(terminated[:, None], s_abs, next_obs)
    ends = np.flatnonzero(terminated) + 1  # a self-loop row after each terminating row
    return dict(
        obs=np.insert(obs, ends, s_abs, axis=0),
        actions=np.insert(actions, ends, 0.0, axis=0),
        next_obs=np.insert(next_obs, ends, s_abs, axis=0),
        terminations=np.zeros(len(obs) + len(ends), dtype=bool),
    )


def env_features(obs: torch.Tensor, absorbing: bool) -> torch.Tensor:
    """The observation as the networks read it: without the absorbing indicator (a copy: envs that never end train alike)."""
    return obs[..., :-1].contiguous() if absorbing else obs


def with_absorbing_value(values: torch.Tensor, obs: torch.Tensor, reward_net, classifier, args) -> torch.Tensor:
    """V(s), with V(s_abs) = r(s_abs) / (1 - gamma) at s_abs: the exact value of its self-loop, never learned, from the
    reward that `policy_reward` earns there (R_phi's mu_abs, C_theta's logit_abs or the env's 0) for ever after an end."""
    if not reward_net.absorbing:
        return values
    r_abs = {"reward": reward_net.out_absorbing[0], "classifier": classifier.logit_absorbing}.get(args.policy_reward, 0.0)
    return torch.where(obs[..., -1] == 1, r_abs / (1.0 - args.gamma), values)


def mlp(sizes: list[int], activation=nn.ReLU) -> nn.Sequential:
    layers = []
    for i in range(len(sizes) - 1):
        layers += [nn.Linear(sizes[i], sizes[i + 1]), activation()]
    return nn.Sequential(*layers[:-1])


class Actor(nn.Module):
    """pi_psi: squashed Gaussian policy a = scale * tanh(u) + bias, u ~ N(m(s), s(s)^2), bounded to the action box.
    Called, it gives the deterministic action scale * tanh(m(s)) + bias (evaluation, demonstrations)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], low, high, absorbing: bool = False):
        super().__init__()
        self.absorbing = absorbing
        self.trunk = nn.Sequential(mlp([obs_dim - absorbing, *hidden]), nn.ReLU())
        self.head = nn.Linear(hidden[-1], 2 * act_dim)  # mean and log std
        self.register_buffer("action_scale", torch.as_tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("action_bias", torch.as_tensor((high + low) / 2.0, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        mean, _ = self.head(self.trunk(env_features(obs, self.absorbing))).chunk(2, -1)
        return torch.tanh(mean) * self.action_scale + self.action_bias

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action a ~ pi(. | s) and its log-density log pi(a | s), with the tanh's change of
        variables: log pi(a|s) = log N(u; m, s^2) - sum log(scale (1 - tanh(u)^2))."""
        mean, log_std = self.head(self.trunk(env_features(obs, self.absorbing))).chunk(2, -1)
        std = log_std.clamp(-5.0, 2.0).exp()
        u = mean + std * torch.randn_like(mean)
        log_prob = torch.distributions.Normal(mean, std).log_prob(u)
        # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), exact and finite for large |u|
        log_prob = log_prob - 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u)) - torch.log(self.action_scale)
        return torch.tanh(u) * self.action_scale + self.action_bias, log_prob.sum(-1)


class EnsembleLinear(nn.Module):
    """`n` independent linear layers applied in one batched matmul: x (n, B, in) -> (n, B, out)."""

    def __init__(self, n: int, in_features: int, out_features: int):
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)  # nn.Linear's default initialisation
        self.weight = nn.Parameter(torch.empty(n, in_features, out_features).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n, 1, out_features).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class TwinQ(nn.Module):
    """SAC's two critics Q1, Q2 as one ensemble: returns (2, B)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], absorbing: bool = False):
        super().__init__()
        sizes = [obs_dim - absorbing + act_dim, *hidden, 1]
        self.layers = nn.ModuleList(EnsembleLinear(2, sizes[i], sizes[i + 1]) for i in range(len(sizes) - 1))
        self.absorbing = absorbing  # rows at s_abs never reach the critics (see `with_absorbing_value`)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.cat([env_features(obs, self.absorbing), act], -1).expand(2, -1, -1)
        for layer in self.layers[:-1]:
            x = layer(x).relu_()  # in place: the same values, and ~15% faster updates than F.relu's new tensor
        return self.layers[-1](x).squeeze(-1)


class Classifier(nn.Module):
    """C_theta(s, a): the logit of p(O=1 | s, a), "is this pair the expert's?" (Eq. (7)). At s_abs, C_theta and R_phi
    have parameters of their own, which no real state or gradient penalty constrains (docs/paper.md, "Where episodes end")."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], absorbing: bool = False):
        super().__init__()
        self.net = mlp([obs_dim - absorbing + act_dim, *hidden, 1], activation=nn.LeakyReLU)
        self.absorbing, self.logit_absorbing = absorbing, nn.Parameter(torch.zeros(())) if absorbing else None

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        logits = self.net(torch.cat([env_features(obs, self.absorbing), act], -1)).squeeze(-1)
        return torch.where(obs[..., -1] == 1, self.logit_absorbing, logits) if self.absorbing else logits


class RewardNet(nn.Module):
    """R_phi(s, a) = N(mu, sigma^2): returns (mu, log sigma), two heads on one LeakyReLU trunk."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], absorbing: bool = False):
        super().__init__()
        self.hidden, self.absorbing = tuple(hidden), absorbing
        self.trunk = nn.Sequential(mlp([obs_dim - absorbing + act_dim, *hidden], activation=nn.LeakyReLU), nn.LeakyReLU())
        self.head = nn.Linear(hidden[-1], 2)
        self.out_absorbing = nn.Parameter(torch.zeros(2)) if absorbing else None  # mu, log sigma at s_abs

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.head(self.trunk(torch.cat([env_features(obs, self.absorbing), act], -1)))
        if self.absorbing:
            out = torch.where(obs[..., -1:] == 1, self.out_absorbing, out)
        mu, log_sigma = out.unbind(-1)
        return mu, log_sigma.clamp(-10.0, 2.0)

    def sample(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """r = mu + sigma * eps, eps ~ N(0, 1) (the reparameterisation of Sec. 3.3); returns (r, mu, sigma)."""
        mu, log_sigma = self(obs, act)
        sigma = log_sigma.exp()
        return mu + sigma * torch.randn_like(mu), mu, sigma


class ReplayBuffer:
    """B of Algorithm 1, and the learner's replay: (s, a, s', terminated) and the true reward, kept only for logging."""

    KEYS = ("obs", "actions", "true_rewards", "next_obs", "terminations")

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, device: torch.device):
        self.capacity, self.ptr, self.size = capacity, 0, 0
        for key, shape in zip(self.KEYS, ((obs_dim,), (act_dim,), (), (obs_dim,), ()), strict=True):
            setattr(self, key, torch.zeros(capacity, *shape, device=device))

    def add(self, obs, action, true_reward: float, next_obs, terminated: bool):
        for key, value in zip(self.KEYS, (obs, action, true_reward, next_obs, float(terminated)), strict=True):
            getattr(self, key)[self.ptr] = torch.as_tensor(value)
        self.ptr = (self.ptr + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int):
        idx = torch.randint(0, self.size, (batch_size,), device=self.obs.device)
        return self.obs[idx], self.actions[idx], self.next_obs[idx], self.terminations[idx], self.true_rewards[idx]

    def state_dict(self) -> dict:
        """The stored rows, oldest first (on the CPU, for resume.pt)."""
        order = (torch.arange(self.size) + (self.ptr if self.size == self.capacity else 0)) % self.capacity
        return {k: getattr(self, k)[order.to(self.obs.device)].cpu() for k in self.KEYS}

    def load_state_dict(self, state: dict):
        """Rows oldest first, the newest `capacity` of them (a resumed run's capacity may be larger)."""
        n = min(len(state["obs"]), self.capacity)
        for k in self.KEYS:
            getattr(self, k)[:n] = state[k][len(state[k]) - n :].to(self.obs.device)
        self.size, self.ptr = n, n % self.capacity


# Losses: small functions, so that tests can check each one against its closed form.


def bernoulli_reverse_kl(q_logits: torch.Tensor, p_logits: torch.Tensor) -> torch.Tensor:
    """KL(Bernoulli(q) || Bernoulli(p)) elementwise, from logits, through log-sigmoids (finite for q, p near 0 or 1)."""
    q = torch.sigmoid(q_logits)
    log_q, log_1mq = F.logsigmoid(q_logits), F.logsigmoid(-q_logits)
    log_p, log_1mp = F.logsigmoid(p_logits), F.logsigmoid(-p_logits)
    return q * (log_q - log_p) + (1.0 - q) * (log_1mq - log_1mp)


def classifier_loss(expert_logits: torch.Tensor, learner_logits: torch.Tensor) -> torch.Tensor:
    """Algorithm 1, line 7: binary logistic regression, expert pairs labelled 1, pairs from B labelled 0."""
    logits = torch.cat([expert_logits, learner_logits])
    labels = torch.cat([torch.ones_like(expert_logits), torch.zeros_like(learner_logits)])
    return F.binary_cross_entropy_with_logits(logits, labels)


def reward_loss(reward_net: RewardNet, classifier: Classifier, value, obs, actions, next_obs, terminations, args):
    """Algorithm 1, line 8, Eq. (11): mean KL(Bernoulli(q(O|r)) || Bernoulli(p(O|s,a))) + lambda Var(r) (--var-coef),
    plus --mean-coef E[mu^2] (ours: docs/paper.md). r is a reparameterised sample of R_phi, so the KL reaches mu and
    sigma, and Var(r) = sigma^2 in closed form; C_theta and the learner's V are held fixed. Returns loss, KL, Var, mu."""
    with torch.no_grad():
        p_logits, v, v_next = classifier(obs, actions), value(obs), value(next_obs)
    r, mu, sigma = reward_net.sample(obs, actions)
    # Eq. (10): q(O=1 | r) = sigmoid(r + gamma V(s') - V(s)); with --optimality reward, Eq. (8): q = sigmoid(r)
    q_logits = r + args.gamma * (1.0 - terminations) * v_next - v if args.optimality == "advantage" else r
    kl, var = bernoulli_reverse_kl(q_logits, p_logits).mean(), sigma.pow(2).mean()
    return kl + args.var_coef * var + args.mean_coef * mu.pow(2).mean(), kl, var, mu


def gradient_penalty(classifier: Classifier, expert_obs, expert_actions, learner_obs, learner_actions) -> torch.Tensor:
    """DAC's E[(||grad C_theta(x)|| - 1)^2] at x = eps x_E + (1 - eps) x_L, eps ~ U(0, 1) a pair (Gulrajani
    et al. 2017), leaving out the pairs with s_abs on either side (no point of the env's state space)."""
    eps = torch.rand(len(expert_obs), 1, device=expert_obs.device)
    obs = torch.lerp(learner_obs, expert_obs, eps).requires_grad_(True)
    actions = torch.lerp(learner_actions, expert_actions, eps).requires_grad_(True)
    grads = torch.autograd.grad(classifier(obs, actions).sum(), (obs, actions), create_graph=True)
    penalty = (torch.cat(grads, -1).norm(dim=-1) - 1.0).pow(2)
    if not classifier.absorbing:
        return penalty.mean()
    real = (expert_obs[:, -1] == 0) & (learner_obs[:, -1] == 0)
    return (penalty * real).sum() / real.sum().clamp(min=1)


@torch.no_grad()
def set_absorbing_reward(reward_net: RewardNet, classifier: Classifier, learner_mu, learner_obs, kind: str):
    """R_phi's mean at s_abs after a reward step: `average`, the learner pairs' mean mu (those not at s_abs; masked,
    not indexed, so that no update waits on the device); `classifier`, C_theta's logit there (Eq. (8) at s_abs);
    `learned`, left to Eq. (11)."""
    if reward_net.absorbing and kind == "average":
        real = learner_obs[:, -1] == 0
        reward_net.out_absorbing[0].copy_((learner_mu * real).sum() / real.sum().clamp(min=1))
    elif reward_net.absorbing and kind == "classifier":
        reward_net.out_absorbing[0].copy_(classifier.logit_absorbing)


def optimize(optimizer: torch.optim.Optimizer, loss: torch.Tensor):
    """One gradient step of the optimizer's parameters on the loss."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()


def policy_batch(rb: ReplayBuffer, batch_size: int, absorbing: bool) -> tuple[torch.Tensor, ...]:
    """A minibatch (s, a, s', terminated, true reward) from B for Algorithm 1, line 9: without the self-loops at
    s_abs, which teach C_theta and R_phi only (V(s_abs) is computed)."""
    batch = rb.sample(batch_size)
    if not absorbing:
        return batch
    real = batch[0][:, -1] == 0
    return tuple(x[real] for x in batch)


def sac_critic_loss(qf: TwinQ, obs, actions, target_q) -> torch.Tensor:
    """Both critics regress on the one soft target: sum over the two of their mean squared errors."""
    return F.mse_loss(qf(obs, actions), target_q.expand(2, -1), reduction="none").mean(1).sum()


def soft_value(actor: Actor, qf: TwinQ, obs: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """SAC's V(s) = min_i Q_i(s, a) - alpha log pi(a | s), a ~ pi(. | s), one sample: the V of
    Eq. (10) (with the online critics), and of the soft target (with the target critics)."""
    actions, log_prob = actor.sample(obs)
    return qf(obs, actions).min(0).values - alpha * log_prob


def sac_actor_loss(actor: Actor, qf: TwinQ, obs: torch.Tensor, alpha: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The policy loss E[alpha log pi(a|s) - min_i Q_i(s, a)], a ~ pi reparameterised; also returns log pi(a|s)."""
    actions, log_prob = actor.sample(obs)
    qf.requires_grad_(False)  # gradients reach the actor through a, not the critics' weights (a third fewer FLOPs)
    q = qf(obs, actions).min(0).values
    qf.requires_grad_(True)
    return (alpha * log_prob - q).mean(), log_prob


def alpha_loss(log_alpha: torch.Tensor, log_prob: torch.Tensor, target_entropy: float) -> torch.Tensor:
    """Temperature loss -alpha E[log pi(a|s) + target entropy]: alpha rises while the policy's entropy
    -E[log pi] is below the target, and falls while it is above."""
    return -(log_alpha.exp() * (log_prob.detach() + target_entropy)).mean()


@torch.no_grad()
def policy_reward(reward_net: RewardNet, classifier: Classifier, obs, actions, true_rewards, kind: str) -> torch.Tensor:
    """Algorithm 1, line 9's reward, recomputed at each update: R_phi's mean, C_theta's logit (DAC) or the env's."""
    if kind == "reward":
        return reward_net(obs, actions)[0]
    return classifier(obs, actions) if kind == "classifier" else true_rewards


@torch.no_grad()
def sac_target(
    nets: tuple[RewardNet, Classifier, Actor, TwinQ], alpha, obs, actions, next_obs, terminations, true_rewards, args
):
    """Soft target r + gamma (1 - terminated) V'(s'), V' the soft value under the target critics, with r of
    `policy_reward`, recomputed now, and never the environment's reward but for the ceiling (--policy-reward env)."""
    reward_net, classifier, actor, qf_target = nets
    rewards = policy_reward(reward_net, classifier, obs, actions, true_rewards, args.policy_reward)
    next_v = soft_value(actor, qf_target, next_obs, alpha)
    next_v = with_absorbing_value(next_v, next_obs, reward_net, classifier, args)
    return rewards + args.gamma * (1.0 - terminations) * next_v


# ---------------------------------------------------------------------------------------------------------------
# Not the algorithm: the reward's figures and transfer, demonstrations, evaluation, run folders, signals, provenance,
# --resume. A reader who stops here has read VLB-IRL.
# ---------------------------------------------------------------------------------------------------------------


def correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson's correlation; NaN where either side is constant (InvertedPendulum's true reward is always 1)."""
    return math.nan if np.ptp(x) == 0 or np.ptp(y) == 0 else float(np.corrcoef(x, y)[0, 1])


def load_reward_net(path: str, args: Args, obs_dim: int, act_dim: int, device: torch.device) -> RewardNet:
    """R_phi of --reward-checkpoint (a VLB-IRL run's best.pt or final.pt), frozen; one line and exit 2 if it is none."""
    if not os.path.exists(path):
        fail(f"--reward-checkpoint {path} does not exist; give the best.pt of a VLB-IRL run (runs/.../best.pt)")
    try:
        ckpt = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:
        fail(f"--reward-checkpoint {path} is not a torch checkpoint ({type(e).__name__}); give a run's best.pt")
    if not isinstance(ckpt, dict) or not {"reward_net", "args"} <= set(ckpt):
        fail(f"--reward-checkpoint {path} holds no reward_net and args: give a VLB-IRL run's best.pt or final.pt")
    if (env_id := ckpt["args"]["env_id"]) != args.env_id:
        fail(f"--reward-checkpoint {path} holds a reward learned on {env_id}, not on {args.env_id}")
    if (termination := ckpt["args"]["termination"]) != args.termination:
        fail(f"--reward-checkpoint {path} was learned with --termination {termination}: train on it with the same")
    reward_net = RewardNet(obs_dim, act_dim, tuple(ckpt["args"]["irl_hidden_sizes"]), termination == "absorbing").to(device)
    reward_net.load_state_dict(ckpt["reward_net"])
    return reward_net.requires_grad_(False)


def load_demonstrations(path: str, env: gym.Env, num_episodes: int | None = None) -> dict[str, np.ndarray]:
    """A demonstration file of collect_experts.py, checked (one line and exit 2 if unfit), cut to its first `num_episodes`."""
    env_id = env.spec.id if env.spec else "ENV"
    if not os.path.exists(path):
        beside = os.path.join(os.path.dirname(os.path.abspath(__file__)), path)  # a relative path, run from elsewhere
        where = f"--expert-data {beside} (beside this script) or PATH" if os.path.exists(beside) else "--expert-data PATH"
        fail(
            f"no demonstrations at {path}: give {where}, or make them with "
            f"`python collect_experts.py --env-id {env_id} --algo sac --output {path}`"
        )
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except Exception as e:
        fail(f"{path} is not a readable demonstration file (.npz of collect_experts.py): {e}")
    keys = "obs actions rewards terminations truncations episode_returns episode_lengths episode_seeds".split()
    missing = [k for k in keys if k not in data] + ([] if {"next_obs", "final_obs"} & set(data) else ["next_obs"])
    if missing:
        fail(f"{path} is not a demonstration file of collect_experts.py: it lacks {', '.join(missing)}")
    obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
    if data["obs"].shape[1:] != obs_shape or data["actions"].shape[1:] != act_shape:
        fail(
            f"{path} holds observations of shape {data['obs'].shape[1:]} and actions of shape {data['actions'].shape[1:]}, "
            f"but {env_id} has observations of shape {obs_shape} and actions of shape {act_shape}; "
            f"use the demonstrations of this env (--expert-data) or its --env-id"
        )
    recorded = json.loads(str(data["meta"])).get("env_id") if "meta" in data else None
    if recorded and recorded != env_id:
        fail(f"{path} holds demonstrations of {recorded}, not of {env_id}: give {env_id}'s or --env-id {recorded}")
    lengths = data["episode_lengths"]
    if lengths.sum() != len(data["obs"]):
        fail(f"{path} is inconsistent: episode_lengths add up to {lengths.sum()}, not {len(data['obs'])} rows")
    if "next_obs" not in data:
        if data["final_obs"].shape != (len(lengths), *obs_shape):
            fail(f"{path} is inconsistent: final_obs has shape {data['final_obs'].shape}, not one row per episode")
        # the compact layout (experts/README.md): next_obs is obs one row on within each episode, then its final_obs
        data["next_obs"] = np.concatenate([data["obs"][1:], data["obs"][:1]])
        data["next_obs"][np.cumsum(lengths) - 1] = data["final_obs"]
    if num_episodes is not None:
        if not 1 <= num_episodes <= len(lengths):
            fail(f"--num-expert-episodes {num_episodes}: {path} holds {len(lengths)} episodes")
        rows = int(lengths[:num_episodes].sum())  # the run's demonstrations: the first episodes alone
        for k in ("obs", "actions", "next_obs", "rewards", "terminations", "truncations"):
            data[k] = data[k][:rows]
        for k in ("episode_returns", "episode_lengths", "episode_seeds", "episode_success"):
            if k in data:  # the expert's return, the ILE's and the final evaluation's starts: of those episodes
                data[k] = data[k][:num_episodes]
    return data


def evaluation_seeds(demo_seeds: np.ndarray, args: Args) -> tuple[list[int], list[int], list[int]]:
    """Reset seeds of the final evaluation (the demonstrations' starts first), of the periodic evaluation
    that picks best.pt (never a final start) and of the periodic ILE (demonstration starts; docs/metrics.md)."""
    demo_seeds = [int(s) for s in demo_seeds]
    final = demo_seeds[: args.final_eval_episodes]
    fresh = max(demo_seeds) + 1
    final += list(range(fresh, fresh + args.final_eval_episodes - len(final)))
    first = max(final) + 1
    return final, list(range(first, first + args.eval_episodes)), demo_seeds[: args.eval_episodes]


@torch.no_grad()
def episode_returns(env_id: str, seeds: list[int], act, absorbing: bool = False, video_folder: str | None = None):
    """True return of one episode from each reset seed (its action space seeded by it too) with the actions
    act(obs, env), and its task success (Assistive Gym's info["task_success"] at its end, NaN where none); with a
    video folder, the first is recorded."""
    env = make_base_env(env_id, render_mode="rgb_array" if video_folder else None)
    if video_folder:
        env = gym.wrappers.RecordVideo(env, video_folder, episode_trigger=lambda i: i == 0)
    if absorbing:
        env = AbsorbingIndicator(env)
    returns, successes = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        done, ret = False, 0.0
        while not done:
            obs, reward, terminated, truncated, info = env.step(act(obs, env))
            ret += float(reward)
            done = terminated or truncated
        returns.append(ret)
        successes.append(float(info.get("task_success", math.nan)))
    env.close()
    return np.array(returns), np.array(successes)


def new_run_dir(args: Args) -> tuple[str, str]:
    """A new runs/{env}__{exp}__{seed}__{time} folder, never an existing one (two in one second: the next second's name)."""
    for stamp in itertools.count(int(time.time())):
        run_name = f"{args.env_id}__{args.exp_name}__{args.seed}__{stamp}"
        with contextlib.suppress(FileExistsError):
            os.makedirs(os.path.join(args.runs_dir, run_name))
            return run_name, os.path.join(args.runs_dir, run_name)


def fail(message: str):
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def handle_signals(stopped: Callable[[], str]) -> Callable[[], bool]:
    """Ctrl-C prints stopped() and exits 130 without a traceback (left alone where SIGINT is ignored, as in a shell's
    background job); SIGTERM (`timeout`, Slurm) sets the flag returned, on which the loop writes resume.pt and exits."""

    def ctrl_c(signum, frame):
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C is ignored
        print(f"\n{stopped()}", file=sys.stderr, flush=True)
        raise SystemExit(130)

    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, ctrl_c)
    received = []
    signal.signal(signal.SIGTERM, lambda signum, frame: received.append(signum))
    return lambda: bool(received)


def provenance() -> dict:
    """What made a result: this script's git commit (and whether its checkout had uncommitted changes), the CPU (a seed
    repeats exactly only on one CPU model) and the versions of Python and of the libraries installed."""
    git = ["git", "-C", os.path.dirname(os.path.abspath(__file__))]
    run = lambda *cmd: subprocess.run([*git, *cmd], capture_output=True, text=True).stdout
    commit = (run("rev-parse", "HEAD").strip() or None) if shutil.which("git") else None
    versions = {"python": platform.python_version()}
    for package in ("numpy", "torch", "gymnasium", "mujoco", "gym", "pybullet", "assistive_gym"):
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            versions[package] = importlib.metadata.version(package)
    cpu = platform.processor() or platform.machine()
    if os.path.exists("/proc/cpuinfo"):
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    dirty = bool(run("status", "--porcelain", "-uno")) if commit else None
    return {"git_commit": commit, "git_dirty": dirty, **versions, "cpu": cpu}


def save_atomic(state: dict, path: str):
    """Write through a temporary file, then rename: a kill mid-write leaves the previous file whole."""
    torch.save(state, path + ".tmp")
    os.replace(path + ".tmp", path)


# flags that --resume may change; every other flag is the run's own
RESUMABLE = ("resume", "total_timesteps", "checkpoint_freq", "save_model", "progress_freq", "torch_threads", "cuda")


def resumed_args(cli: Args) -> tuple[Args, dict]:
    """The stopped run's Args and resume.pt, with the command line's RESUMABLE flags on top."""
    path = os.path.join(cli.resume, "resume.pt")
    if not os.path.exists(path):
        fail(f"--resume {cli.resume} holds no resume.pt; give the folder of a run of this script (runs/...)")
    state = torch.load(path, map_location="cpu", weights_only=True)
    if state["args"].keys() != Args.__dataclass_fields__.keys():  # another version's settings
        commit = state["provenance"]["git_commit"]
        fail(f"{cli.resume} was made by another version of this script; resume it at its commit {commit}")
    saved = replace(Args(**state["args"]), resume=cli.resume)
    # the command line again, now over the run's own settings
    args = tyro.cli(Args, default=saved, description=__doc__.splitlines()[0])
    changed = [f.name for f in fields(Args) if f.name not in RESUMABLE and getattr(args, f.name) != getattr(saved, f.name)]
    if changed:
        flags, allowed = (", ".join("--" + name.replace("_", "-") for name in names) for names in (changed, RESUMABLE[1:]))
        fail(f"--resume continues a run with its own settings; {flags} cannot change (only {allowed} can)")
    if args.total_timesteps < state["global_step"]:
        fail(f"--total-timesteps {args.total_timesteps} is below the {state['global_step']} steps that {cli.resume} has done")
    if os.path.exists(os.path.join(cli.resume, "summary.json")) and args.total_timesteps <= saved.total_timesteps:
        fail(f"{cli.resume} has finished its --total-timesteps {saved.total_timesteps}; give a larger one to take it on")
    return args, state


if __name__ == "__main__":
    warnings.filterwarnings("ignore", message=".*is out of date.*")  # gymnasium's per-env-made v4 warning: see the note
    args = tyro.cli(Args, description=__doc__.splitlines()[0])
    args, resume = resumed_args(args) if args.resume else (resolve_defaults(args), None)
    global_step, run_dir = (resume["global_step"] if resume else 0), args.resume

    def stopped() -> str:
        """What Ctrl-C prints: where the run stopped, and the step of the resume.pt on disk, read there."""
        if not run_dir or not os.path.exists(path := os.path.join(run_dir, "resume.pt")):
            return f"stopped at step {global_step}, before its first resume.pt: nothing to resume"
        saved_step = torch.load(path, mmap=True, weights_only=True)["global_step"]
        return f"stopped at step {global_step}; `python {sys.argv[0]} --resume {run_dir}` goes on from step {saved_step}"

    sigterm = handle_signals(stopped)
    if small := [f"--{k.replace('_', '-')} {getattr(args, k)}" for k in POSITIVE if min(np.atleast_1d(getattr(args, k))) < 1]:
        fail(f"{', '.join(small)}: each must be at least 1")
    if args.irl_warmup < 0:
        fail(f"--irl-warmup {args.irl_warmup} must be at least 0")
    if not 0 <= args.learning_starts < args.total_timesteps:
        fail(f"--learning-starts {args.learning_starts} must be at least 0 and below --total-timesteps {args.total_timesteps}")
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.torch_threads)
    torch.set_flush_denormal(True)  # denormal floats in Adam's moments made each update about 2x slower on CPUs
    device = torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")
    if args.cuda and device.type == "cpu":
        print("note: --cuda, but this torch sees no CUDA device (requirements.txt installs the CPU build): on the CPU")

    try:
        env = make_env(args.env_id, args.seed)
    except EnvError as e:
        fail(str(e))
    except gym.error.Error as e:
        fail(f"cannot make --env-id {args.env_id}: {e}")
    if not isinstance(env.action_space, gym.spaces.Box):
        fail(f"{args.env_id} has a {type(env.action_space).__name__} action space; SAC needs a Box: use vlbirl_ppo.py")
    if args.env_id.endswith("-v4") and "mujoco" in str(env.spec.entry_point):
        print(f"note: {args.env_id}, not the newer -v5: gymnasium's v4 MuJoCo envs are the closest to the paper's v3")
    demos = load_demonstrations(args.expert_data, env, args.num_expert_episodes)
    absorbing = args.termination == "absorbing"
    if absorbing:  # every observation gets the absorbing indicator, the demonstrations' too
        env = AbsorbingIndicator(env)
        demos.update(obs=with_indicator(demos["obs"]), next_obs=with_indicator(demos["next_obs"]))
    if args.capture_video and is_assistive(args.env_id):
        fail(f"--capture-video works with gymnasium envs only, not the Assistive Gym env {args.env_id}")
    obs_dim, act_dim = int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape))
    if args.reward_checkpoint:
        reward_net = load_reward_net(args.reward_checkpoint, args, obs_dim, act_dim, device)
        args.irl_hidden_sizes = reward_net.hidden  # the checkpoint's, so that this run's own checkpoints reload
    for flag, package in (("capture_video", "moviepy"), ("track", "wandb")):  # RecordVideo writes through moviepy
        if getattr(args, flag) and importlib.util.find_spec(package) is None:
            fail(f"--{flag.replace('_', '-')} needs {package}: `pip install {package}`")

    run_name, run_dir = (os.path.basename(os.path.normpath(args.resume)), args.resume) if resume else new_run_dir(args)
    if args.track:
        import wandb

        tracked = dict(project=args.wandb_project_name, entity=args.wandb_entity, name=run_name, config=vars(args))
        wandb.init(**tracked, sync_tensorboard=True, save_code=True)
    # on resume, TensorBoard drops what the stopped run logged after its resume.pt, and goes on from there
    writer = SummaryWriter(run_dir, purge_step=resume["global_step"] + 1 if resume else None)
    writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in vars(args).items()))
    run_provenance = resume["provenance"] if resume else provenance()  # the commit that started the run

    low, high = env.action_space.low, env.action_space.high
    action_low, action_high = (torch.as_tensor(b, dtype=torch.float32, device=device) for b in (low, high))

    # Algorithm 1, line 1: initialise the learner policy, the buffer B, the classifier and the reward function
    actor = Actor(obs_dim, act_dim, args.hidden_sizes, low, high, absorbing).to(device)
    qf = TwinQ(obs_dim, act_dim, args.hidden_sizes, absorbing).to(device)
    qf_target = copy.deepcopy(qf)
    online, targets = list(qf.parameters()), list(qf_target.parameters())
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=args.learning_rate, fused=True)  # fused: one kernel, +6%
    qf_optimizer = torch.optim.Adam(qf.parameters(), lr=args.learning_rate, fused=True)
    # the entropy temperature alpha = exp(log_alpha), tuned towards the target entropy (or fixed)
    log_alpha = torch.tensor(math.log(args.alpha), device=device, requires_grad=args.autotune)
    alpha_optimizer = torch.optim.Adam([log_alpha], lr=args.learning_rate)
    target_entropy = -float(act_dim) if args.target_entropy is None else args.target_entropy
    rows = args.total_timesteps * (2 if absorbing else 1)  # with absorbing states, up to one self-loop row per step
    rb = ReplayBuffer(min(args.buffer_size, rows), obs_dim, act_dim, device)
    classifier = Classifier(obs_dim, act_dim, args.irl_hidden_sizes, absorbing).to(device)
    if not args.reward_checkpoint:
        reward_net = RewardNet(obs_dim, act_dim, args.irl_hidden_sizes, absorbing).to(device)

    classifier_optimizer = torch.optim.Adam(classifier.parameters(), lr=args.classifier_lr)
    reward_optimizer = torch.optim.Adam(reward_net.parameters(), lr=args.reward_lr)
    nets = dict(actor=actor, qf=qf, qf_target=qf_target, classifier=classifier, reward_net=reward_net)
    optimizers = dict(actor_optimizer=actor_optimizer, qf_optimizer=qf_optimizer, alpha_optimizer=alpha_optimizer)
    optimizers.update(classifier_optimizer=classifier_optimizer, reward_optimizer=reward_optimizer)
    resumable = {**nets, **optimizers}  # what resume.pt saves and --resume loads, by name

    expert_data = expert_transitions(demos, args.termination)
    expert = {k: torch.as_tensor(v, dtype=torch.float32, device=device) for k, v in expert_data.items()}
    num_expert = len(expert["obs"])
    s_abs = torch.as_tensor(absorbing_state(obs_dim), device=device)
    a_0 = np.zeros(act_dim, dtype=np.float32)  # the absorbing state's one action (the nets read none there)

    def value(obs: torch.Tensor) -> torch.Tensor:
        """SAC's soft V(s) = min(Q1, Q2)(s, a) - alpha log pi(a|s), a ~ pi, the V of Eq. (10) (computed
        at s_abs from SAC's reward there)."""
        return with_absorbing_value(soft_value(actor, qf, obs, log_alpha.exp()), obs, reward_net, classifier, args)

    def checkpoint(step: int) -> dict:
        """Everything needed to evaluate the learner or reuse the learned reward, loadable with weights_only=True."""
        state = {k: copy.deepcopy(m.state_dict()) for k, m in nets.items()}
        state["log_alpha"] = log_alpha.detach().clone()
        return {**state, "global_step": step, "args": asdict(args), "provenance": run_provenance}

    final_seeds, selection_seeds, ile_seeds = evaluation_seeds(demos["episode_seeds"], args)
    policy = lambda obs, env: actor(torch.as_tensor(obs, dtype=torch.float32, device=device)).cpu().numpy()
    expert_returns = demos["episode_returns"].astype(np.float64)

    def ile(returns: np.ndarray) -> float:
        """Inverse Learning Error ||V^piE - V^piL||_2 over the starts shared with the demonstrations."""
        n = min(len(returns), len(expert_returns))
        return float(np.linalg.norm(expert_returns[:n] - returns[:n]))

    best_path, resume_path = os.path.join(run_dir, "best.pt"), os.path.join(run_dir, "resume.pt")
    best_return, best = -math.inf, checkpoint(0)
    next_eval, wall_time_before, resumed_at, resumed_provenance = args.eval_freq, 0.0, [], []
    if resume:  # --resume: everything resume.pt holds (see `resume_state` below) back in place
        for name, obj in resumable.items():
            obj.load_state_dict(resume[name])
        rb.load_state_dict(resume["buffer"])
        with torch.no_grad():
            log_alpha.copy_(resume["log_alpha"])
        torch.set_rng_state(resume["rng"]["torch"])
        torch.cuda.set_rng_state_all(resume["rng"]["cuda"])
        env.action_space.np_random.bit_generator.state = json.loads(resume["rng"]["action_space"])
        next_eval, wall_time_before = resume["next_eval"], resume["wall_time_s"]
        resumed_at = [*resume["resumed_at"], global_step]
        resumed_provenance = [*resume["resumed_provenance"], provenance()]  # and the commit that goes on from there
        for stem, ext in (("summary", ".json"), ("final", ".pt")):  # a finished run taken on: its first end is kept
            if os.path.exists(path := os.path.join(run_dir, stem + ext)):
                os.replace(path, kept := os.path.join(run_dir, f"{stem}_{global_step}{ext}"))
                print(f"kept the {global_step}-step run's {stem}{ext} as {kept}", flush=True)
        if os.path.exists(best_path):  # the best so far, which may have been evaluated after resume.pt was written
            best = torch.load(best_path, map_location=device, weights_only=True)
            best_return = best["eval_return"]
        print(f"resumed {run_dir} at step {global_step} of {args.total_timesteps}", flush=True)
    # the first resume.pt at the end of the random phase, then every --checkpoint-freq steps
    next_checkpoint = global_step + args.checkpoint_freq if global_step >= args.learning_starts else args.learning_starts

    def resume_state() -> dict:
        """All that --resume needs, except the env's mid-episode state: a resumed run starts a new episode."""
        state = {name: obj.state_dict() for name, obj in resumable.items()}
        # the random streams that the resumed run goes on drawing from: torch's and the action space's
        rng = dict(torch=torch.get_rng_state(), cuda=torch.cuda.get_rng_state_all())
        rng.update(action_space=json.dumps(env.action_space.np_random.bit_generator.state))
        state.update(buffer=rb.state_dict(), rng=rng, global_step=global_step, next_eval=next_eval)
        state.update(log_alpha=log_alpha.detach().clone(), wall_time_s=time.time() - start_time, resumed_at=resumed_at)
        return {**state, "args": asdict(args), "provenance": run_provenance, "resumed_provenance": resumed_provenance}

    obs, _ = env.reset(seed=args.seed + global_step)
    start_time = time.time() - wall_time_before
    tty, line_at, trained_from = sys.stdout.isatty() and args.progress_freq > 0, time.time(), None
    while global_step < args.total_timesteps:  # Algorithm 1, line 2: for each iteration
        if sigterm():  # the iteration before has ended whole: resume.pt goes on exactly from here
            save_atomic(resume_state(), resume_path)
            print(f"SIGTERM at step {global_step}: `python {sys.argv[0]} --resume {run_dir}` goes on", file=sys.stderr)
            sys.exit(143)
        if trained_from is None and global_step >= args.learning_starts:
            trained_from = (time.time(), global_step)  # the progress line's SPS and ETA: of training, not the random phase
        # Algorithm 1, lines 3-4: collect learner trajectories with pi_psi (a sample, plus the paper's action noise)
        episode_lengths = []
        for _ in range(min(args.rollout_steps, args.total_timesteps - global_step)):
            if global_step < args.learning_starts:
                action = env.action_space.sample()
            else:
                with torch.no_grad():
                    a, _ = actor.sample(torch.as_tensor(obs, dtype=torch.float32, device=device))
                    noise = torch.randn_like(a) * args.exploration_noise * actor.action_scale
                    action = (a + noise).clamp(action_low, action_high).cpu().numpy()
            next_obs, true_reward, terminated, truncated, info = env.step(action)
            if terminated and absorbing:  # (s, a, s_abs) and the self-loop (s_abs, a_0, s_abs), both bootstrapped
                rb.add(obs, action, float(true_reward), s_abs, False)
                rb.add(s_abs, a_0, 0.0, s_abs, False)
            else:  # with the paper's handling a termination ends bootstrapping; a time limit never does (s' is real)
                rb.add(obs, action, float(true_reward), next_obs, terminated and args.termination == "paper")
            obs = next_obs

            global_step += 1
            if terminated or truncated:
                writer.add_scalar("charts/episodic_return", float(info["episode"]["r"]), global_step)
                writer.add_scalar("charts/episodic_length", int(info["episode"]["l"]), global_step)
                episode_lengths.append(int(info["episode"]["l"]))
                if "task_success" in info:  # Assistive Gym's count of the goal reached
                    writer.add_scalar("charts/task_success", float(info["task_success"]), global_step)
                obs, _ = env.reset()
        if global_step < args.learning_starts:
            continue

        first = global_step - args.rollout_steps < max(args.learning_starts, 1)  # the first iteration: R_phi's warm-up
        if args.reward_checkpoint:  # reward transfer: R_phi is frozen, and Algorithm 1, lines 5-8 are left out
            l_obs, l_actions, _, _, l_true_rewards = rb.sample(args.irl_batch_size)
            l_mu = reward_net(l_obs, l_actions)[0]
        for _ in range(0 if args.reward_checkpoint else args.irl_updates + (args.irl_warmup if first else 0)):
            # Algorithm 1, line 5: a random minibatch of learner pairs from B
            l_obs, l_actions, l_next_obs, l_terminations, l_true_rewards = rb.sample(args.irl_batch_size)
            # Algorithm 1, line 6: a random minibatch of expert pairs
            idx = torch.randint(0, num_expert, (args.irl_batch_size,), device=device)
            e_obs, e_actions, e_next_obs, e_terminations = (expert[k][idx] for k in expert_data)
            # Algorithm 1, line 7: C_theta learns to tell expert (1) from learner (0) pairs, Eq. (7)
            e_logits, l_logits = classifier(e_obs, e_actions), classifier(l_obs, l_actions)
            gp = gradient_penalty(classifier, e_obs, e_actions, l_obs, l_actions) if args.grad_penalty > 0 else torch.zeros(())
            c_loss = classifier_loss(e_logits, l_logits)
            optimize(classifier_optimizer, c_loss + args.grad_penalty * gp)
            # Algorithm 1, line 8: R_phi learns by Eq. (11) on the expert and the learner pairs together
            pairs = ((e_obs, l_obs), (e_actions, l_actions), (e_next_obs, l_next_obs), (e_terminations, l_terminations))
            r_loss, kl, var, mu = reward_loss(reward_net, classifier, value, *(torch.cat(x) for x in pairs), args)
            optimize(reward_optimizer, r_loss)
            l_mu = mu.detach()[len(e_obs) :]
            set_absorbing_reward(reward_net, classifier, l_mu, l_obs, args.absorbing_reward)

        # Algorithm 1, line 9: update pi_psi by SAC on the learned reward, recomputed from R_phi at each step
        for _ in range(args.gradient_steps):
            b_obs, b_actions, b_next_obs, b_terminations, b_true = policy_batch(rb, args.batch_size, absorbing)
            alpha = log_alpha.detach().exp()
            target_nets = (reward_net, classifier, actor, qf_target)
            target_q = sac_target(target_nets, alpha, b_obs, b_actions, b_next_obs, b_terminations, b_true, args)
            qf_loss = sac_critic_loss(qf, b_obs, b_actions, target_q)
            optimize(qf_optimizer, qf_loss)
            actor_loss, log_prob = sac_actor_loss(actor, qf, b_obs, alpha)
            optimize(actor_optimizer, actor_loss)
            if args.autotune:
                a_loss = alpha_loss(log_alpha, log_prob, target_entropy)
                optimize(alpha_optimizer, a_loss)
            with torch.no_grad():
                for target, param in zip(targets, online, strict=True):  # Polyak: target += tau (param - target)
                    target.lerp_(param, args.tau)

        # once an iteration: a line on a terminal every --progress-freq seconds (none in logs), the last updates' figures
        if tty and trained_from and time.time() - line_at >= args.progress_freq:
            line_at, sps = time.time(), (global_step - trained_from[1]) / (time.time() - trained_from[0])
            eta = (args.total_timesteps - global_step) / sps / 60
            print(f"step {global_step:>8d}/{args.total_timesteps}  SPS {sps:5.0f}  ETA {eta:.1f} min", flush=True)
        metrics = {"irl/reward_true_corr": correlation(l_mu.cpu().numpy(), l_true_rewards.cpu().numpy())}
        metrics["irl/learner_episode_length"] = np.mean(episode_lengths) if episode_lengths else math.nan
        if not args.reward_checkpoint:  # the last IRL update's
            irl = dict(classifier_loss=c_loss, grad_penalty=gp, reverse_kl=kl, reward_var=var, reward_mean_learner=l_mu.mean())
            irl.update(expert_accuracy=(e_logits > 0).float().mean(), learner_accuracy=(l_logits < 0).float().mean())
            metrics |= {f"irl/{k}": v.item() for k, v in irl.items()}
            metrics |= {"losses/reward_loss": r_loss.item(), "irl/reward_mean_expert": mu[: len(e_obs)].mean().item()}
        if absorbing:  # what R_phi and C_theta make of s_abs: their own parameters there
            metrics["irl/reward_absorbing"] = reward_net.out_absorbing[0].item()
            metrics["irl/classifier_logit_absorbing"] = classifier.logit_absorbing.item()
        metrics["losses/qf_loss"], metrics["losses/actor_loss"] = qf_loss.item(), actor_loss.item()
        metrics["losses/alpha"], metrics["losses/entropy"] = log_alpha.exp().item(), -log_prob.mean().item()
        if args.autotune:
            metrics["losses/alpha_loss"] = a_loss.item()
        metrics["charts/SPS"] = global_step / (time.time() - start_time)
        for key, val in metrics.items():
            writer.add_scalar(key, val, global_step)

        if global_step >= next_eval or global_step >= args.total_timesteps:
            next_eval += args.eval_freq
            returns, successes = episode_returns(args.env_id, selection_seeds, policy, absorbing)
            writer.add_scalar("eval/return_mean", returns.mean(), global_step)
            writer.add_scalar("eval/return_std", returns.std(), global_step)
            writer.add_scalar("eval/ile", ile(episode_returns(args.env_id, ile_seeds, policy, absorbing)[0]), global_step)
            if not np.isnan(successes).all():
                writer.add_scalar("eval/task_success", successes.mean(), global_step)
            line = f"step {global_step:>8d}  eval return {returns.mean():9.2f} +- {returns.std():7.2f}  "
            line += f"SPS {metrics['charts/SPS']:5.0f}"
            if not args.reward_checkpoint:
                line += f"  classifier acc E/L {metrics['irl/expert_accuracy']:.2f}/{metrics['irl/learner_accuracy']:.2f}"
            print(f"{line}  reward-true corr {metrics['irl/reward_true_corr']:+.2f}", flush=True)
            if returns.mean() > best_return:  # the paper keeps each seed's best-return model
                best_return = float(returns.mean())
                best = {**checkpoint(global_step), "eval_return": best_return}
                save_atomic(best, best_path)
        if global_step >= next_checkpoint or global_step >= args.total_timesteps:
            next_checkpoint = global_step + args.checkpoint_freq
            save_atomic(resume_state(), resume_path)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # from here, --resume of the last resume.pt redoes the end
    sps = global_step / (time.time() - start_time)
    if args.save_model:
        final = {**checkpoint(global_step), **{name: opt.state_dict() for name, opt in optimizers.items()}}
        save_atomic(final, os.path.join(run_dir, "final.pt"))

    # Final evaluation of the best checkpoint (paper, Sec. 5): 50 episodes from the demonstrations' starts
    actor.load_state_dict(best["actor"])
    video_folder = os.path.join(run_dir, "videos") if args.capture_video else None
    returns, successes = episode_returns(args.env_id, final_seeds, policy, absorbing, video_folder)
    random_returns = episode_returns(args.env_id, final_seeds, lambda obs, env: env.action_space.sample(), absorbing)[0]
    expert_mean, random_mean = float(expert_returns.mean()), float(random_returns.mean())
    mean, normalized = float(returns.mean()), math.nan  # the normalized score: undefined without an expert
    if expert_mean != random_mean:
        normalized = (mean - random_mean) / (expert_mean - random_mean)
    summary = dict(env_id=args.env_id, seed=args.seed, total_timesteps=args.total_timesteps, eval_return_mean=mean)
    summary.update(eval_return_std=float(returns.std()), best_eval_return=best_return, best_step=best["global_step"])
    summary.update(expert_return_mean=expert_mean, expert_return_std=float(expert_returns.std()))
    summary.update(random_return_mean=random_mean, normalized_score=normalized, ile=ile(returns))
    summary.update(ile_episodes=min(len(returns), len(expert_returns)), final_eval_episodes=len(returns))
    # Assistive Gym's goal: the share of final-evaluation episodes that reached it (None: the env reports none)
    summary.update(task_success_mean=None if np.isnan(successes).all() else float(successes.mean()))
    summary.update(sps=sps, wall_time_s=time.time() - start_time, resumed_at=resumed_at, resumed_provenance=resumed_provenance)
    summary.update(provenance=run_provenance, args=asdict(args))
    with open(os.path.join(run_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    writer.close()
    env.close()
    print(f"run folder: {run_dir}")
    for key, val in summary.items():  # summary.json keeps every digit; the terminal, four significant ones
        if key != "args":
            print(f"{key}: {val:.4g}" if isinstance(val, float) else f"{key}: {val}")
    if expert_mean <= random_mean:  # no expert: the normalized score and the ILE measure nothing
        warning = f"the demonstrations' return {expert_mean:.4g} is not above random actions' {random_mean:.4g}"
        print(f"warning: {warning}: the normalized score and the ILE say nothing; are they an expert's?", file=sys.stderr)
