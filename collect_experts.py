"""Train an expert on the true reward and record its demonstrations, the data that the VLB-IRL scripts learn from.

Paper: "A Novel Variational Lower Bound for Inverse Reinforcement Learning" (Gui and Doshi), Sec. 5 and Appendix
("Expert Policy"): optimal demonstrations come from TD3 experts (continuous actions); the noisy ones from weaker
experts; the Assistive Gym ones from SAC experts (Sec. 5.2), through the same Assistive Gym adapter as
`vlbirl_sac_assistive.py`. This file holds its own learners (TD3 and SAC share one off-policy loop, PPO and A2C
one on-policy loop), so that it depends on no other script of the project.

    python collect_experts.py --env-id Hopper-v4 --algo td3 --total-timesteps 1000000 --output experts/Hopper-v4.npz
    python collect_experts.py --env-id Hopper-v4 --from-checkpoint experts/Hopper-v4.pt --num-episodes 25 --overwrite
    python collect_experts.py --env-id Hopper-v4 --total-timesteps 1000000 --resume runs/Hopper-v4__expert_td3__1__1765700000
    python collect_experts.py --env-id Reacher-v4 --algo sac --total-timesteps 100000 --hidden-sizes 256 256

A training run keeps the best deterministic checkpoint seen at its evaluations and records the demonstrations from
it. The demonstration file format is documented in experts/README.md ("Demonstration files").
"""

import contextlib
import copy
import itertools
import json
import math
import multiprocessing
import os
import platform
import random
import shlex
import shutil
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Annotated, Literal

import gymnasium as gym
import mujoco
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
    env_id: str = "Hopper-v4"
    """the gymnasium environment id, or an Assistive Gym one (FeedingSawyer-v1, ...; docs/assistive_gym.md)"""
    algo: Literal["td3", "sac", "ppo", "a2c"] = "td3"
    """td3: optimal continuous experts; sac: Assistive Gym; ppo: optimal discrete, noisy continuous; a2c: noisy discrete"""
    total_timesteps: int = 1_000_000
    """environment steps of expert training"""
    learning_starts: int = 10_000
    """steps of uniformly random actions before the first update"""
    num_episodes: Annotated[int | None, shown("25, sac 50 as in the paper's Assistive Gym experiments", "INT")] = None
    """demonstration episodes to record"""
    output: Annotated[str | None, shown("experts/{env-id}.npz", "PATH")] = None
    """the demonstration file; the expert checkpoint goes beside it as .pt"""
    compact: bool = False
    """store next_obs only at each episode's end (final_obs): half the file; the VLB-IRL scripts read both layouts"""
    from_checkpoint: Annotated[str | None, shown("off", "PATH")] = None
    """record demonstrations from this expert checkpoint (.pt) instead of training"""
    from_minari: Annotated[str | None, shown("off", "ID")] = None
    """write the episodes of a local Minari dataset (its id or its folder) as demonstrations, instead of training"""
    minari_id: Annotated[str | None, shown("off", "ID")] = None
    """also write the recorded demonstrations as a local Minari dataset of this id (namespace/name-v0)"""
    resume: Annotated[str | None, shown("off", "RUN_DIR")] = None
    """a run folder (runs/...) whose last training checkpoint to resume from"""
    overwrite: bool = False
    """allow replacing an existing demonstration file and its checkpoint"""
    seed: int = 1
    """seed of the training run (torch, numpy, env, action space)"""
    demo_seed: int = 10_000
    """reset seed of the first demonstration episode; episode i uses demo_seed + i"""
    exp_name: str = "expert"
    """the experiment name, part of the run folder"""
    runs_dir: str = "runs"
    """where run folders runs/{env}__{exp}_{algo}__{seed}__{time} are made"""
    cuda: bool = False
    """train on CUDA when it is available"""
    torch_threads: int = 1
    """torch CPU threads (one is fastest and steadiest for these small networks)"""
    async_env: bool = False
    """td3, sac: step the env in a process of its own while the learner updates (faster where a core is free)"""
    eval_freq: int = 10_000
    """evaluate the deterministic policy every this many steps; the best one is kept"""
    eval_episodes: int = 10
    """episodes per evaluation"""
    keep_evaluated: bool = False
    """keep every evaluation's policy as evaluated/{step}.pt, to rank them on more episodes (rank_experts.py)"""
    checkpoint_freq: int = 50_000
    """write a resumable training checkpoint every this many steps, and on SIGTERM"""
    log_freq: int = 5_000
    """print progress every this many steps"""

    # shared by the learners; None takes the --algo's default (ALGO_DEFAULTS)
    hidden_sizes: Annotated[
        tuple[int, ...] | None, shown("td3 [256,256], sac [512,512] as the paper's, ppo and a2c [64,64]", "INT [INT ...]")
    ] = None
    """hidden layer sizes"""
    learning_rate: Annotated[float | None, shown("td3 and sac 3e-4, ppo 3e-4, a2c 7e-4", "FLOAT")] = None
    """learning rate"""
    gamma: Annotated[float | None, shown("td3 and sac 0.99, ppo 0.999, a2c 0.995", "FLOAT")] = None
    """discount factor"""

    # TD3, with the settings of Fujimoto et al.'s reference code (about twice as fast on a CPU as [400, 300]),
    # and SAC, with Stable-Baselines3's, as the paper's Assistive Gym experts
    tau: float = 0.005
    """target network Polyak rate"""
    batch_size: int = 256
    """minibatch size of each update"""
    buffer_size: int = 1_000_000
    """replay buffer capacity"""
    exploration_noise: Annotated[float | None, shown("td3 0.1; sac 0.2, the paper's action noise", "FLOAT")] = None
    """std of the Gaussian exploration noise, in half action ranges (sac: added to the policy's sample)"""
    policy_noise: float = 0.2
    """std of the target policy smoothing noise"""
    noise_clip: float = 0.5
    """clip of the target policy smoothing noise"""
    policy_frequency: int = 2
    """TD3's delayed policy updates: one actor update per this many critic updates"""
    alpha: float = 0.2
    """SAC's entropy temperature, the initial one when --autotune"""
    autotune: bool = True
    """SAC: tune the temperature to keep the policy's entropy at -dim(A)"""

    # PPO and A2C (RL Baselines3 Zoo's LunarLander settings), over a vector of environments
    num_envs: Annotated[int | None, shown("ppo 16, a2c 8", "INT")] = None
    """parallel environments"""
    num_steps: Annotated[int | None, shown("ppo 1024, a2c 5", "INT")] = None
    """steps per environment per rollout"""
    gae_lambda: Annotated[float | None, shown("ppo 0.98, a2c 1.0", "FLOAT")] = None
    """GAE lambda"""
    update_epochs: int = 4
    """PPO epochs over each rollout (A2C: one gradient step per rollout)"""
    minibatch_size: int = 64
    """PPO minibatch size (A2C: the whole rollout)"""
    clip_coef: float = 0.2
    """PPO's clipping of the probability ratio"""
    ent_coef: Annotated[float | None, shown("ppo 0.01, a2c 1e-5", "FLOAT")] = None
    """entropy bonus coefficient"""
    vf_coef: float = 0.5
    """value loss coefficient"""
    max_grad_norm: float = 0.5
    """gradient norm clip"""
    normalize_obs: Annotated[bool | None, shown("on for continuous actions", "{True,False}")] = None
    """normalise observations by running statistics, kept in the checkpoint"""
    normalize_reward: Annotated[bool | None, shown("on for continuous actions", "{True,False}")] = None
    """scale value targets by a running std of the discounted return, as RL Zoo's PPO (returns stay true)"""


ALGO_DEFAULTS = {
    "td3": dict(hidden_sizes=(256, 256), learning_rate=3e-4, gamma=0.99, exploration_noise=0.1),
    "sac": dict(hidden_sizes=(512, 512), learning_rate=3e-4, gamma=0.99, exploration_noise=0.2, num_episodes=50),
    "ppo": dict(hidden_sizes=(64, 64), learning_rate=3e-4, gamma=0.999, num_envs=16, num_steps=1024, gae_lambda=0.98),
    "a2c": dict(hidden_sizes=(64, 64), learning_rate=7e-4, gamma=0.995, num_envs=8, num_steps=5, gae_lambda=1.0),
}
ALGO_DEFAULTS["ppo"]["ent_coef"], ALGO_DEFAULTS["a2c"]["ent_coef"] = 0.01, 1e-5


def resolve_defaults(args: Args) -> Args:
    for key, value in {"num_episodes": 25, **ALGO_DEFAULTS[args.algo]}.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    return args


ASSISTIVE_TASKS = ("Feeding", "BedBathing", "ScratchItch", "Drinking", "Dressing", "ArmManipulation")
ASSISTIVE_EPISODE_STEPS = 200  # every Assistive Gym episode lasts exactly this long
ASSISTIVE_INSTALL = "install it with `bash scripts/install_assistive_gym.sh` (docs/assistive_gym.md)"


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


def make_base_env(env_id: str) -> gym.Env:
    """A gymnasium env for a gymnasium id, or an Assistive Gym env through AssistiveGymAdapter."""
    if not is_assistive(env_id):
        return gym.make(env_id)
    try:
        import assistive_gym  # noqa: F401  (registers its envs with the old gym)
        import gym as old_gym
    except ImportError as e:
        fail(f"{env_id} is an Assistive Gym env, and {e.name} is not installed: {ASSISTIVE_INSTALL}")
    name = env_id.removeprefix("assistive_gym:")
    try:
        env = old_gym.make(f"assistive_gym:{name}")
    except Exception as e:  # a dependency it imports late (Keras, ray), a missing mesh, an id it does not know
        message = str(e).splitlines()[0] if str(e) else ""
        fail(f"Assistive Gym could not make {name} ({type(e).__name__}: {message}): {ASSISTIVE_INSTALL}")
    return AssistiveGymAdapter(env, name)


def make_env(env_id: str, seed: int) -> gym.Env:
    """One environment that records episode statistics; its action space is seeded too."""
    env = make_base_env(env_id)
    env = gym.wrappers.RecordEpisodeStatistics(env)
    env.action_space.seed(seed)
    return env


class SubprocessEnv:
    """make_env(env_id, seed) in a process of its own (--async-env). step_async sends the action and returns at once,
    so that the env's physics runs while the learner updates; step_wait returns what env.step would have."""

    def __init__(self, env_id: str, seed: int):
        context = multiprocessing.get_context("spawn")
        self.conn, child_conn = context.Pipe()
        self.process = context.Process(target=env_worker, args=(child_conn, env_id, seed), daemon=True)
        # Ctrl-C and SIGTERM are the learner's: the env's process inherits them ignored, from its first instant (a signal
        # to the process group while it imports is no traceback), while this process holds any that come meanwhile
        signals = (signal.SIGINT, signal.SIGTERM)
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, signals)
        handlers = {signum: signal.signal(signum, signal.SIG_IGN) for signum in signals}
        self.process.start()
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        child_conn.close()
        self.observation_space, self.action_space = self.receive()  # copies; the action space's seeded RNG too

    def receive(self):
        kind, value = self.conn.recv()
        if kind == "error":  # None: the env process has printed its one line (make_base_env's fail)
            fail(value) if value else sys.exit(2)
        return value

    def reset(self, **kwargs):
        self.conn.send(("reset", kwargs))
        return self.receive()

    def step_async(self, action):
        self.conn.send(("step", action))

    def step_wait(self):
        return self.receive()

    def close(self):
        self.conn.send(("close", None))
        self.process.join()


def env_worker(conn, env_id: str, seed: int):
    """The loop of SubprocessEnv's process: make the env, then reset, step or close it on request. Ctrl-C and SIGTERM
    are the learner's to handle (this process starts with them ignored), and a learner that has gone (a closed pipe) ends
    this process without a word."""
    warnings.filterwarnings("ignore", message=".*is out of date.*")  # as in the learner's process (a spawned one starts anew)
    try:
        env = make_env(env_id, seed)
        conn.send(("ok", (env.observation_space, env.action_space)))
        while (request := conn.recv())[0] != "close":
            command, arg = request
            conn.send(("ok", env.reset(**arg) if command == "reset" else env.step(arg)))
        env.close()
    except (EOFError, BrokenPipeError, ConnectionResetError):
        return
    except SystemExit:  # make_base_env's one-line error, printed
        conn.send(("error", None))
    except Exception as e:
        conn.send(("error", f"the env process of --async-env failed: {type(e).__name__}: {e}"))


def mlp(sizes: list[int], activation=nn.ReLU) -> nn.Sequential:
    layers = []
    for i in range(len(sizes) - 1):
        layers += [nn.Linear(sizes[i], sizes[i + 1]), activation()]
    return nn.Sequential(*layers[:-1])


class Actor(nn.Module):
    """Deterministic policy a = scale * tanh(f(s)) + bias, bounded to the action box."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], low: np.ndarray, high: np.ndarray):
        super().__init__()
        self.net = mlp([obs_dim, *hidden, act_dim])
        self.register_buffer("action_scale", torch.as_tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("action_bias", torch.as_tensor((high + low) / 2.0, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs)) * self.action_scale + self.action_bias

    act = forward  # the deterministic action, the interface every expert policy has


class GaussianActor(nn.Module):
    """SAC's squashed Gaussian policy a = scale * tanh(u) + bias, u ~ N(m(s), s(s)^2); `act` gives tanh(m(s))."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], low: np.ndarray, high: np.ndarray):
        super().__init__()
        self.trunk = nn.Sequential(mlp([obs_dim, *hidden]), nn.ReLU())
        self.head = nn.Linear(hidden[-1], 2 * act_dim)  # mean and log std
        self.register_buffer("action_scale", torch.as_tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("action_bias", torch.as_tensor((high + low) / 2.0, dtype=torch.float32))

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        mean, _ = self.head(self.trunk(obs)).chunk(2, -1)
        return torch.tanh(mean) * self.action_scale + self.action_bias

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action a ~ pi(. | s) and log pi(a | s), with the tanh's change of variables."""
        mean, log_std = self.head(self.trunk(obs)).chunk(2, -1)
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
    """TD3's two critics Q1, Q2 as one ensemble: returns (2, B)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        sizes = [obs_dim + act_dim, *hidden, 1]
        self.layers = nn.ModuleList(EnsembleLinear(2, sizes[i], sizes[i + 1]) for i in range(len(sizes) - 1))

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, act], -1).expand(2, -1, -1)
        for layer in self.layers[:-1]:
            x = layer(x).relu_()  # in place: the same values, and ~15% faster updates than F.relu's new tensor
        return self.layers[-1](x).squeeze(-1)

    def q1(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Q1 alone, its weights held fixed: the actor's loss needs nothing else (half the FLOPs of both critics)."""
        x = torch.cat([obs, act], -1)
        for i, layer in enumerate(self.layers):
            x = torch.addmm(layer.bias[0].detach(), x, layer.weight[0].detach())
            x = x.relu_() if i < len(self.layers) - 1 else x
        return x.squeeze(-1)


class ActorCritic(nn.Module):
    """PPO's and A2C's policy and value networks (Tanh MLPs), for Discrete or Box actions, with the running
    observation statistics as buffers, so that a checkpoint holds the normaliser with the weights."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], discrete: bool, normalize_obs: bool):
        super().__init__()
        self.discrete, self.normalize_obs = discrete, normalize_obs
        self.actor = mlp([obs_dim, *hidden, act_dim], activation=nn.Tanh)
        self.critic = mlp([obs_dim, *hidden, 1], activation=nn.Tanh)
        self.log_std = nn.Parameter(torch.zeros(act_dim))  # unused by Discrete actions
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_var", torch.ones(obs_dim))
        self.register_buffer("obs_count", torch.tensor(1e-4))

    @torch.no_grad()
    def update_obs_stats(self, obs: torch.Tensor):
        """Chan et al.'s parallel update of the running mean and variance by a batch."""
        batch_mean, batch_var, n = obs.mean(0), obs.var(0, unbiased=False), obs.shape[0]
        delta, total = batch_mean - self.obs_mean, self.obs_count + n
        self.obs_var.copy_((self.obs_var * self.obs_count + batch_var * n + delta.pow(2) * self.obs_count * n / total) / total)
        self.obs_mean.add_(delta * n / total)
        self.obs_count.copy_(total)

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        if not self.normalize_obs:
            return obs
        return ((obs - self.obs_mean) / torch.sqrt(self.obs_var + 1e-8)).clamp(-10.0, 10.0)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(self.normalize(obs)).squeeze(-1)

    def dist(self, obs: torch.Tensor) -> torch.distributions.Distribution:
        out = self.actor(self.normalize(obs))
        if self.discrete:
            return torch.distributions.Categorical(logits=out)
        return torch.distributions.Normal(out, self.log_std.exp())

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action: the most likely one (Discrete) or the mean (Box, clipped by the env's caller)."""
        out = self.actor(self.normalize(obs))
        return out.argmax(-1) if self.discrete else out


class ReplayBuffer:
    """Uniform replay of (s, a, r, s', terminated), preallocated on the training device."""

    KEYS = ("obs", "actions", "rewards", "next_obs", "terminations")

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, device: torch.device):
        self.capacity, self.ptr, self.size = capacity, 0, 0
        for key, shape in zip(self.KEYS, ((obs_dim,), (act_dim,), (), (obs_dim,), ()), strict=True):
            setattr(self, key, torch.zeros(capacity, *shape, device=device))

    def add(self, obs, action, reward: float, next_obs, terminated: bool):
        for key, value in zip(self.KEYS, (obs, action, reward, next_obs, float(terminated)), strict=True):
            getattr(self, key)[self.ptr] = torch.as_tensor(value)
        self.ptr = (self.ptr + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int):
        idx = torch.randint(0, self.size, (batch_size,), device=self.obs.device)
        return self.obs[idx], self.actions[idx], self.rewards[idx], self.next_obs[idx], self.terminations[idx]

    def state_dict(self) -> dict:
        return dict(ptr=self.ptr, size=self.size, **{key: getattr(self, key)[: self.size].cpu() for key in self.KEYS})

    def load_state_dict(self, state: dict):
        """Rows oldest first, the newest `capacity` of them: the capacity may differ from the saved buffer's, as
        when a run that filled min(buffer_size, total_timesteps) rows is resumed with a larger --total-timesteps."""
        n = state["size"]
        order = (torch.arange(n) + state["ptr"]) % max(n, 1)  # a full ring's oldest row is at ptr, else ptr == n
        order = order[max(0, n - self.capacity) :]
        for key in self.KEYS:
            getattr(self, key)[: len(order)] = state[key][order]
        self.size = len(order)
        self.ptr = self.size % self.capacity


def expert_checkpoint(policy: nn.Module, args: Args, env: gym.Env, global_step: int, wall_time_s: float, eval_return: float):
    """Everything needed to run the expert, in types that `torch.load(..., weights_only=True)` accepts."""
    discrete = isinstance(env.action_space, gym.spaces.Discrete)
    ckpt = {
        "algo": args.algo,
        "env_id": args.env_id,
        "obs_dim": int(np.prod(env.observation_space.shape)),
        "act_dim": int(env.action_space.n) if discrete else int(np.prod(env.action_space.shape)),
        "hidden_sizes": list(args.hidden_sizes),
        "actor": {k: v.cpu() for k, v in policy.state_dict().items()},
        "training_steps": global_step,
        "wall_time_s": wall_time_s,  # of training up to this checkpoint, resumed runs' earlier parts included
        "eval_return": eval_return,  # the mean return of its evaluation (for the best expert: the one that made it so)
        "versions": library_versions(),  # the commit and libraries that trained it
    }
    if not discrete:
        ckpt.update(action_low=env.action_space.low.tolist(), action_high=env.action_space.high.tolist())
    if args.algo in ("ppo", "a2c"):
        ckpt.update(discrete=discrete, normalize_obs=bool(args.normalize_obs))
    return ckpt


def load_expert(path: str) -> tuple[nn.Module, dict]:
    """The expert policy of a checkpoint written by this script; its `act` gives the deterministic action."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        hidden = tuple(ckpt["hidden_sizes"])
        if ckpt["algo"] in ("td3", "sac"):
            low, high = np.array(ckpt["action_low"]), np.array(ckpt["action_high"])
            policy = (Actor if ckpt["algo"] == "td3" else GaussianActor)(ckpt["obs_dim"], ckpt["act_dim"], hidden, low, high)
        else:
            policy = ActorCritic(ckpt["obs_dim"], ckpt["act_dim"], hidden, ckpt["discrete"], ckpt["normalize_obs"])
        policy.load_state_dict(ckpt["actor"])
    except FileNotFoundError:
        fail(f"no expert checkpoint at {path}; train one with `python collect_experts.py --env-id ENV`")
    except Exception as e:  # a corrupt file or another program's checkpoint
        fail(f"{path} is not an expert checkpoint of collect_experts.py ({type(e).__name__}: {e})")
    return policy.eval(), ckpt


def best_so_far(best_path: str, resumed_best: float) -> float:
    """On resume: the best evaluation so far, which the saved best checkpoint may hold if it came after resume.pt."""
    if not os.path.exists(best_path):
        return resumed_best
    return max(resumed_best, torch.load(best_path, map_location="cpu", weights_only=True)["eval_return"])


RESUME_MUST_MATCH = ("env_id", "algo", "hidden_sizes", "num_envs")  # what a resumed training shares with its start


def load_resume(resume_path: str, args: Args, device: torch.device) -> dict:
    """A stopped training's resume.pt, refused with one line if this command line trains another env, learner or
    network than the one it holds."""
    state = torch.load(resume_path, map_location=device, weights_only=True)
    saved = state["args"]
    differ = [k for k in RESUME_MUST_MATCH if json.dumps(saved[k]) != json.dumps(getattr(args, k))]
    if differ:
        was, now = as_flags({k: saved[k] for k in differ}), as_flags({k: getattr(args, k) for k in differ})
        fail(f"{resume_path} was trained with {was}, not {now}: give its flags to resume it")
    return state


def as_flags(values: dict) -> str:
    """{"hidden_sizes": (256, 256)} as the command line writes it: --hidden-sizes 256 256."""
    parts = []
    for key, value in values.items():
        value = " ".join(map(str, value)) if isinstance(value, (list, tuple)) else value
        parts.append(f"--{key.replace('_', '-')} {value}")
    return " ".join(parts)


def env_action(policy: nn.Module, obs: np.ndarray, env: gym.Env, device: torch.device):
    """The policy's deterministic action for one observation, as env.step takes it."""
    action = policy.act(torch.as_tensor(obs, dtype=torch.float32, device=device)).cpu().numpy()
    if isinstance(env.action_space, gym.spaces.Discrete):
        return int(action)
    return np.clip(action, env.action_space.low, env.action_space.high)


@torch.no_grad()
def evaluate(policy: nn.Module, env_id: str, seeds: list[int], device: torch.device) -> tuple[np.ndarray, np.ndarray | None]:
    """True undiscounted return of the deterministic policy, one episode from each reset seed, and each episode's
    task success (Assistive Gym's `info["task_success"]` at its last step; None for envs without it)."""
    env = make_base_env(env_id)
    returns, successes = [], []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        done, ret = False, 0.0
        while not done:
            obs, reward, terminated, truncated, info = env.step(env_action(policy, obs, env, device))
            ret += float(reward)
            done = terminated or truncated
        returns.append(ret)
        successes.append(info.get("task_success"))
    env.close()
    return np.array(returns), (None if None in successes else np.array(successes, dtype=np.float64))


def report_progress(step: int, total: int, sps: float, recent_returns: list[float], best_return: float):
    """One progress line of a long training: steps, SPS, recent return, best evaluation, time left."""
    recent = f"{np.mean(recent_returns):9.1f}" if recent_returns else "      n/a"
    print(
        f"step {step:>9d}/{total}  SPS {sps:5.0f}  recent return {recent}  "
        f"best eval {best_return:9.1f}  time left {max(0, total - step) / sps / 60:6.1f} min",
        flush=True,
    )


def evaluate_and_keep_best(
    policy, args: Args, env: gym.Env, step: int, best_return: float, best_path: str, wall_time_s, writer, device
):
    """Evaluate the deterministic policy on fresh starts; save it as the best expert if it beats best_return, which
    is returned updated (and, with --keep-evaluated, as evaluated/{step}.pt either way)."""
    seeds = list(range(args.seed * 100_000 + step, args.seed * 100_000 + step + args.eval_episodes))
    returns, successes = evaluate(policy, args.env_id, seeds, device)
    mean_return = float(returns.mean())
    writer.add_scalar("eval/return_mean", mean_return, step)
    writer.add_scalar("eval/return_std", returns.std(), step)
    if successes is not None:
        writer.add_scalar("eval/task_success", successes.mean(), step)
        print(f"step {step:>9d}  eval return {mean_return:9.1f}  task success {successes.mean():.2f}", flush=True)
    ckpt = expert_checkpoint(policy, args, env, step, wall_time_s, mean_return)
    if args.keep_evaluated:
        evaluated_dir = os.path.join(os.path.dirname(best_path), "evaluated")
        os.makedirs(evaluated_dir, exist_ok=True)
        torch.save(ckpt, os.path.join(evaluated_dir, f"{step}.pt"))
    if mean_return > best_return:
        torch.save(ckpt, best_path)
        best_return = mean_return
    return best_return


def fail(message: str):
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def save_atomic(state: dict, path: str):
    """Write through a temporary file: a kill mid-write leaves the previous checkpoint whole."""
    torch.save(state, path + ".tmp")
    os.replace(path + ".tmp", path)


def twin_q_loss(qf: TwinQ, obs, actions, target_q) -> torch.Tensor:
    """Both critics regress on the one target: sum over the two of their mean squared errors."""
    return F.mse_loss(qf(obs, actions), target_q.expand(2, -1), reduction="none").mean(1).sum()


def optimize(optimizer: torch.optim.Optimizer, loss: torch.Tensor):
    """One gradient step of the optimizer's parameters on the loss."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()


@torch.no_grad()
def polyak(targets: list[torch.Tensor], online: list[torch.Tensor], tau: float):
    """target += tau (online - target), each target network's parameter towards its online one."""
    for target, param in zip(targets, online, strict=True):
        target.lerp_(param, tau)


def with_action_noise(actions: torch.Tensor, std: float, actor: nn.Module, low, high) -> torch.Tensor:
    """Gaussian exploration noise of `std` half action ranges, clipped to the action box."""
    return (actions + torch.randn_like(actions) * std * actor.action_scale).clamp(low, high)


class TD3:
    """TD3 (Fujimoto et al., 2018): deterministic actor, clipped double-Q, target policy smoothing, delayed updates."""

    state_keys = ("actor", "qf", "actor_target", "qf_target", "actor_optimizer", "qf_optimizer")

    def __init__(self, args: Args, obs_dim: int, act_dim: int, low: np.ndarray, high: np.ndarray, device: torch.device):
        self.args = args
        self.actor = Actor(obs_dim, act_dim, args.hidden_sizes, low, high).to(device)
        self.qf = TwinQ(obs_dim, act_dim, args.hidden_sizes).to(device)
        self.actor_target, self.qf_target = copy.deepcopy(self.actor), copy.deepcopy(self.qf)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=args.learning_rate, fused=True)  # +6%
        self.qf_optimizer = torch.optim.Adam(self.qf.parameters(), lr=args.learning_rate, fused=True)
        self.online = [*self.actor.parameters(), *self.qf.parameters()]
        self.targets = [*self.actor_target.parameters(), *self.qf_target.parameters()]
        self.low, self.high = (torch.as_tensor(b, dtype=torch.float32, device=device) for b in (low, high))

    @torch.no_grad()
    def explore(self, obs: torch.Tensor) -> torch.Tensor:
        return with_action_noise(self.actor(obs), self.args.exploration_noise, self.actor, self.low, self.high)

    @torch.no_grad()
    def target(self, rewards, next_obs, terminations) -> torch.Tensor:
        """Clipped double-Q target r + gamma (1 - terminated) min_i Q'_i(s', pi'(s') + clipped noise)."""
        args, next_actions = self.args, self.actor_target(next_obs)
        noise = (torch.randn_like(next_actions) * args.policy_noise).clamp(-args.noise_clip, args.noise_clip)
        next_actions = (next_actions + noise * self.actor.action_scale).clamp(self.low, self.high)
        return rewards + args.gamma * (1.0 - terminations) * self.qf_target(next_obs, next_actions).min(0).values

    def update(self, batch, step: int) -> dict[str, torch.Tensor]:
        args, (obs, actions, rewards, next_obs, terminations) = self.args, batch
        qf_loss = twin_q_loss(self.qf, obs, actions, self.target(rewards, next_obs, terminations))
        optimize(self.qf_optimizer, qf_loss)
        losses = {"losses/qf_loss": qf_loss}
        if step % args.policy_frequency == 0:
            actor_loss = -self.qf.q1(obs, self.actor(obs)).mean()  # TD3's actor follows Q1 only
            optimize(self.actor_optimizer, actor_loss)
            polyak(self.targets, self.online, args.tau)
            losses["losses/actor_loss"] = actor_loss
        return losses


class Temperature(nn.Module):
    """SAC's entropy temperature alpha = exp(log_alpha), a module so that checkpoints hold it like the networks."""

    def __init__(self, alpha: float):
        super().__init__()
        self.log_alpha = nn.Parameter(torch.tensor(math.log(alpha)))


class SAC:
    """SAC (Haarnoja et al., 2018) with twin soft critics and automatic entropy tuning; the paper's Assistive Gym
    experts add Gaussian action noise to the policy's samples in rollouts."""

    state_keys = ("actor", "qf", "qf_target", "temperature", "actor_optimizer", "qf_optimizer", "alpha_optimizer")

    def __init__(self, args: Args, obs_dim: int, act_dim: int, low: np.ndarray, high: np.ndarray, device: torch.device):
        self.args = args
        self.actor = GaussianActor(obs_dim, act_dim, args.hidden_sizes, low, high).to(device)
        self.qf = TwinQ(obs_dim, act_dim, args.hidden_sizes).to(device)
        self.qf_target = copy.deepcopy(self.qf)
        self.temperature = Temperature(args.alpha).to(device)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=args.learning_rate, fused=True)  # +6%
        self.qf_optimizer = torch.optim.Adam(self.qf.parameters(), lr=args.learning_rate, fused=True)
        self.alpha_optimizer = torch.optim.Adam(self.temperature.parameters(), lr=args.learning_rate)
        self.target_entropy = -float(act_dim)
        self.online, self.targets = list(self.qf.parameters()), list(self.qf_target.parameters())
        self.low, self.high = (torch.as_tensor(b, dtype=torch.float32, device=device) for b in (low, high))

    @torch.no_grad()
    def explore(self, obs: torch.Tensor) -> torch.Tensor:
        return with_action_noise(self.actor.sample(obs)[0], self.args.exploration_noise, self.actor, self.low, self.high)

    @torch.no_grad()
    def target(self, rewards, next_obs, terminations, alpha) -> torch.Tensor:
        """Soft target r + gamma (1 - terminated) (min_i Q'_i(s', a') - alpha log pi(a'|s')), a' ~ pi(.|s')."""
        next_actions, next_log_prob = self.actor.sample(next_obs)
        next_v = self.qf_target(next_obs, next_actions).min(0).values - alpha * next_log_prob
        return rewards + self.args.gamma * (1.0 - terminations) * next_v

    def update(self, batch, step: int) -> dict[str, torch.Tensor]:
        args, (obs, actions, rewards, next_obs, terminations) = self.args, batch
        alpha = self.temperature.log_alpha.detach().exp()
        qf_loss = twin_q_loss(self.qf, obs, actions, self.target(rewards, next_obs, terminations, alpha))
        optimize(self.qf_optimizer, qf_loss)
        new_actions, log_prob = self.actor.sample(obs)
        self.qf.requires_grad_(False)  # gradients reach the actor through a, not the critics' weights (a third fewer FLOPs)
        actor_loss = (alpha * log_prob - self.qf(obs, new_actions).min(0).values).mean()
        self.qf.requires_grad_(True)
        optimize(self.actor_optimizer, actor_loss)
        losses = {"losses/qf_loss": qf_loss, "losses/actor_loss": actor_loss, "losses/alpha": alpha}
        if args.autotune:
            alpha_loss = -(self.temperature.log_alpha.exp() * (log_prob.detach() + self.target_entropy)).mean()
            optimize(self.alpha_optimizer, alpha_loss)
            losses["losses/alpha_loss"] = alpha_loss
        polyak(self.targets, self.online, args.tau)
        return losses


def new_run_dir(args: Args) -> str:
    """A new runs/{env}__{exp}_{algo}__{seed}__{time} folder, made, not looked for: never an existing one, and a
    training that starts in the same second as another takes the next second's name."""
    for stamp in itertools.count(int(time.time())):
        run_dir = os.path.join(args.runs_dir, f"{args.env_id}__{args.exp_name}_{args.algo}__{args.seed}__{stamp}")
        with contextlib.suppress(FileExistsError):
            os.makedirs(run_dir)
            return run_dir


def train_off_policy(
    args: Args, run_dir: str, writer: SummaryWriter, device: torch.device, sigterm: Callable[[], bool]
) -> str | None:
    """TD3 or SAC on the true reward, one update per env step; returns the path of the best expert checkpoint, or None
    where sigterm() stopped it (resume.pt then holds the steps done)."""
    env = SubprocessEnv(args.env_id, args.seed) if args.async_env else make_env(args.env_id, args.seed)
    obs_dim, act_dim = int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape))
    learner = (TD3 if args.algo == "td3" else SAC)(args, obs_dim, act_dim, env.action_space.low, env.action_space.high, device)
    rb = ReplayBuffer(min(args.buffer_size, args.total_timesteps), obs_dim, act_dim, device)

    start_step, best_return, time_before = 0, -math.inf, 0.0  # best: of the deterministic policy at an evaluation
    resume_path = os.path.join(run_dir, "resume.pt")
    best_path = os.path.join(run_dir, "expert.pt")
    if os.path.exists(resume_path):
        state = load_resume(resume_path, args, device)
        for key in learner.state_keys:
            getattr(learner, key).load_state_dict(state[key])
        rb.load_state_dict(state["buffer"])
        start_step, time_before = state["global_step"], state["wall_time_s"]
        best_return = best_so_far(best_path, state["best_return"])
        print(f"resumed {run_dir} at step {start_step} (best evaluation so far {best_return:.1f})", flush=True)

    def resume_state(step: int) -> dict:
        """All that --resume needs, except the env's mid-episode state: a resumed run starts a new episode."""
        state = {key: getattr(learner, key).state_dict() for key in learner.state_keys}
        state.update(buffer=rb.state_dict(), global_step=step, best_return=best_return, args=asdict(args))
        return {**state, "wall_time_s": time_before + time.time() - start_time, "versions": library_versions()}

    obs, _ = env.reset(seed=args.seed + start_step)
    recent_returns: list[float] = []
    start_time = window_time = time.time()
    for global_step in range(start_step, args.total_timesteps):
        if sigterm():  # the step before has ended whole
            save_atomic(resume_state(global_step), resume_path)
            env.close()
            return None
        if global_step < args.learning_starts:
            action = env.action_space.sample()
        else:
            action = learner.explore(torch.as_tensor(obs, dtype=torch.float32, device=device)).cpu().numpy()
        if args.async_env:
            env.step_async(action)  # the env steps in its process while the learner updates
        if global_step >= args.learning_starts:  # on the replay before this step's transition, with or without async
            losses = learner.update(rb.sample(args.batch_size), global_step)
            if global_step % 1000 == 0:
                for key, value in losses.items():
                    writer.add_scalar(key, value.item(), global_step)
        next_obs, reward, terminated, truncated, info = env.step_wait() if args.async_env else env.step(action)
        # terminated stops bootstrapping; truncated (time limit) does not: the stored next_obs is the real s'
        rb.add(obs, action, float(reward), next_obs, terminated)
        obs = next_obs
        if terminated or truncated:
            episode_return = float(info["episode"]["r"])
            recent_returns = (recent_returns + [episode_return])[-10:]
            writer.add_scalar("charts/episodic_return", episode_return, global_step)
            writer.add_scalar("charts/episodic_length", int(info["episode"]["l"]), global_step)
            if "task_success" in info:  # Assistive Gym's count of the goal reached
                writer.add_scalar("charts/task_success", float(info["task_success"]), global_step)
            obs, _ = env.reset()

        step = global_step + 1
        if step % args.log_freq == 0:
            sps = args.log_freq / (time.time() - window_time)  # over the last log_freq steps
            window_time = time.time()
            report_progress(step, args.total_timesteps, sps, recent_returns, best_return)
            writer.add_scalar("charts/SPS", sps, step)
        if step % args.eval_freq == 0 or step == args.total_timesteps:
            wall = time_before + time.time() - start_time
            best_return = evaluate_and_keep_best(learner.actor, args, env, step, best_return, best_path, wall, writer, device)
        if step % args.checkpoint_freq == 0 or step == args.total_timesteps:
            save_atomic(resume_state(step), resume_path)
    sps = (args.total_timesteps - start_step) / (time.time() - start_time)
    print(f"trained steps {start_step}-{args.total_timesteps} at SPS {sps:.0f}", flush=True)
    env.close()
    return best_path


def actor_critic_loss(agent: "ActorCritic", obs, actions, old_logp, advantages, returns, args: Args):
    """One minibatch's loss, and its policy, value and entropy terms. PPO: the clipped surrogate on normalized
    advantages; A2C: the plain policy gradient -A log pi(a|s). Both: + vf_coef * value MSE / 2 - ent_coef * entropy."""
    dist = agent.dist(obs)
    logp = dist.log_prob(actions) if agent.discrete else dist.log_prob(actions).sum(-1)
    entropy = (dist.entropy() if agent.discrete else dist.entropy().sum(-1)).mean()
    if args.algo == "a2c":
        pg_loss = -(advantages * logp).mean()
    else:
        adv = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        ratio = (logp - old_logp).exp()
        pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)).mean()
    v_loss = 0.5 * (agent.value(obs) - returns).pow(2).mean()
    return pg_loss + args.vf_coef * v_loss - args.ent_coef * entropy, pg_loss, v_loss, entropy


def train_actor_critic(
    args: Args, run_dir: str, writer: SummaryWriter, device: torch.device, sigterm: Callable[[], bool]
) -> str | None:
    """PPO (Schulman et al., 2017), or A2C with --algo a2c: one plain policy-gradient step per rollout, no ratio
    clipping, no epochs (synchronous A2C, Mnih et al., 2016). Returns the path of the best expert checkpoint, or None
    where sigterm() stopped it (resume.pt then holds the rollouts done)."""
    a2c = args.algo == "a2c"
    # SAME_STEP autoreset: the step that ends an episode returns the next episode's first observation, and the
    # real last observation in info["final_obs"], which a truncated step bootstraps from.
    same_step = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
    envs = gym.make_vec(args.env_id, num_envs=args.num_envs, vectorization_mode="sync", vector_kwargs=same_step)
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)  # inside the reward scaling: true episode returns
    single_env = gym.make(args.env_id)  # for the spaces the checkpoint records
    discrete = isinstance(envs.single_action_space, gym.spaces.Discrete)
    if args.normalize_obs is None:
        args.normalize_obs = not discrete
    if args.normalize_reward is None:
        args.normalize_reward = not discrete
    if args.normalize_reward:
        envs = gym.wrappers.vector.NormalizeReward(envs, gamma=args.gamma)
    envs.action_space.seed(args.seed)
    obs_dim = int(np.prod(envs.single_observation_space.shape))
    act_dim = int(envs.single_action_space.n) if discrete else int(np.prod(envs.single_action_space.shape))
    agent = ActorCritic(obs_dim, act_dim, args.hidden_sizes, discrete, args.normalize_obs).to(device)
    if a2c:
        optimizer = torch.optim.RMSprop(agent.parameters(), lr=args.learning_rate, alpha=0.99, eps=1e-5)
    else:
        optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)
    low = torch.as_tensor(single_env.action_space.low, device=device) if not discrete else None
    high = torch.as_tensor(single_env.action_space.high, device=device) if not discrete else None

    start_step, best_return, time_before = 0, -math.inf, 0.0
    resume_path, best_path = os.path.join(run_dir, "resume.pt"), os.path.join(run_dir, "expert.pt")
    if os.path.exists(resume_path):
        state = load_resume(resume_path, args, device)
        agent.load_state_dict(state["agent"])
        optimizer.load_state_dict(state["optimizer"])
        if args.normalize_reward:
            rms = envs.return_rms
            rms.mean, rms.var, rms.count = (state["return_rms"][k].double().numpy() for k in ("mean", "var", "count"))
        start_step, time_before = state["global_step"], state["wall_time_s"]
        best_return = best_so_far(best_path, state["best_return"])
        print(f"resumed {run_dir} at step {start_step} (best evaluation so far {best_return:.1f})", flush=True)

    def resume_state() -> dict:
        """All that --resume needs, except the envs' mid-episode states: a resumed run starts new episodes."""
        state = dict(agent=agent.state_dict(), optimizer=optimizer.state_dict(), global_step=global_step)
        state.update(best_return=best_return, wall_time_s=time_before + time.time() - start_time)
        state.update(versions=library_versions(), args=asdict(args))
        if args.normalize_reward:
            rms = envs.return_rms
            state["return_rms"] = {k: torch.as_tensor(getattr(rms, k)) for k in ("mean", "var", "count")}
        return state

    n, t_steps = args.num_envs, args.num_steps
    obs_buf = torch.zeros(t_steps, n, obs_dim, device=device)
    act_buf = torch.zeros((t_steps, n) if discrete else (t_steps, n, act_dim), device=device)
    logp_buf, rew_buf, done_buf, val_buf = (torch.zeros(t_steps, n, device=device) for _ in range(4))
    batch = n * t_steps
    next_obs = torch.as_tensor(envs.reset(seed=args.seed + start_step)[0], dtype=torch.float32, device=device)
    global_step, next_ckpt, next_log = start_step, start_step + args.checkpoint_freq, 0
    next_eval = (start_step // args.eval_freq + 1) * args.eval_freq  # on the same steps as a run that never stopped
    recent_returns: list[float] = []
    start_time = window_time = time.time()
    window_start = start_step
    while global_step < args.total_timesteps:
        if sigterm():  # the rollout and update before have ended whole
            save_atomic(resume_state(), resume_path)
            envs.close()
            return None
        for t in range(t_steps):
            if args.normalize_obs:
                agent.update_obs_stats(next_obs)
            with torch.no_grad():
                dist = agent.dist(next_obs)
                action = dist.sample()
                logp = dist.log_prob(action) if discrete else dist.log_prob(action).sum(-1)
                val_buf[t] = agent.value(next_obs)
            obs_buf[t], act_buf[t], logp_buf[t] = next_obs, action, logp
            env_act = action.cpu().numpy() if discrete else action.clamp(low, high).cpu().numpy()
            o, reward, terminated, truncated, info = envs.step(env_act)
            reward = torch.as_tensor(reward, dtype=torch.float32, device=device)
            idx = np.flatnonzero(truncated & ~terminated)  # a step both terminated and truncated is terminal
            if len(idx):  # bootstrap through the time limit from the real last observation
                final = torch.as_tensor(np.stack(info["final_obs"][idx]), dtype=torch.float32, device=device)
                with torch.no_grad():
                    reward[idx] += args.gamma * agent.value(final)
            rew_buf[t], done_buf[t] = reward, torch.as_tensor(terminated | truncated, dtype=torch.float32, device=device)
            next_obs = torch.as_tensor(o, dtype=torch.float32, device=device)
            global_step += n
            if "episode" in info:
                for i in np.flatnonzero(info["_episode"]):
                    recent_returns = (recent_returns + [float(info["episode"]["r"][i])])[-20:]
                    writer.add_scalar("charts/episodic_return", float(info["episode"]["r"][i]), global_step)
                    writer.add_scalar("charts/episodic_length", int(info["episode"]["l"][i]), global_step)

        # GAE(lambda); done_buf[t] = 1 means the episode ended at step t, so step t+1 starts a new one
        with torch.no_grad():
            adv = torch.zeros_like(rew_buf)
            last_gae, next_value = torch.zeros(n, device=device), agent.value(next_obs)
            for t in reversed(range(t_steps)):
                not_done = 1.0 - done_buf[t]
                delta = rew_buf[t] + args.gamma * next_value * not_done - val_buf[t]
                last_gae = delta + args.gamma * args.gae_lambda * not_done * last_gae
                adv[t], next_value = last_gae, val_buf[t]
            returns = adv + val_buf
        b_obs, b_act = obs_buf.reshape(batch, obs_dim), act_buf.reshape((batch,) if discrete else (batch, act_dim))
        b_logp, b_adv, b_ret = logp_buf.reshape(-1), adv.reshape(-1), returns.reshape(-1)

        epochs, mb_size = (1, batch) if a2c else (args.update_epochs, args.minibatch_size)
        for _ in range(epochs):
            perm = torch.randperm(batch, device=device)
            for start in range(0, batch, mb_size):
                mb = perm[start : start + mb_size]
                loss, pg_loss, v_loss, entropy = actor_critic_loss(
                    agent, b_obs[mb], b_act[mb], b_logp[mb], b_adv[mb], b_ret[mb], args
                )
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()
        writer.add_scalar("losses/policy_loss", pg_loss.item(), global_step)
        writer.add_scalar("losses/value_loss", v_loss.item(), global_step)
        writer.add_scalar("losses/entropy", entropy.item(), global_step)

        if global_step >= next_log:
            next_log = global_step + args.log_freq
            sps = (global_step - window_start) / (time.time() - window_time)
            window_start, window_time = global_step, time.time()
            report_progress(global_step, args.total_timesteps, sps, recent_returns, best_return)
            writer.add_scalar("charts/SPS", sps, global_step)
        if global_step >= next_eval or global_step >= args.total_timesteps:
            next_eval += args.eval_freq
            wall = time_before + time.time() - start_time
            best_return = evaluate_and_keep_best(
                agent, args, single_env, global_step, best_return, best_path, wall, writer, device
            )
        if global_step >= next_ckpt or global_step >= args.total_timesteps:
            next_ckpt += args.checkpoint_freq
            save_atomic(resume_state(), resume_path)
    print(f"trained steps {start_step}-{global_step} at SPS {(global_step - start_step) / (time.time() - start_time):.0f}")
    envs.close()
    return best_path


TRAINERS = {"td3": train_off_policy, "sac": train_off_policy, "ppo": train_actor_critic, "a2c": train_actor_critic}


def record_demonstrations(policy: nn.Module, env_id: str, seeds: list[int]) -> dict[str, np.ndarray]:
    """Roll out the deterministic expert once from each reset seed and return the demonstration arrays."""
    env = make_base_env(env_id)
    discrete = isinstance(env.action_space, gym.spaces.Discrete)
    keys = ("obs", "actions", "next_obs", "rewards", "terminations", "truncations")
    data: dict[str, list] = {k: [] for k in keys}
    returns, lengths, successes = [], [], []
    with torch.no_grad():
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            done, ret, length = False, 0.0, 0
            while not done:
                action = env_action(policy, obs, env, torch.device("cpu"))
                next_obs, reward, terminated, truncated, info = env.step(action)
                for key, value in zip(keys, (obs, action, next_obs, reward, terminated, truncated), strict=True):
                    data[key].append(value)
                obs, ret, length = next_obs, ret + float(reward), length + 1
                done = terminated or truncated
            returns.append(ret)
            lengths.append(length)
            successes.append(info.get("task_success"))
    env.close()
    dtypes = dict(obs=np.float32, actions=np.int64 if discrete else np.float32, next_obs=np.float32, rewards=np.float32)
    dtypes.update(terminations=bool, truncations=bool)
    demos = {key: np.asarray(data[key], dtype=dtype) for key, dtype in dtypes.items()}
    demos.update(episode_returns=np.asarray(returns, np.float64), episode_lengths=np.asarray(lengths, np.int64))
    demos["episode_seeds"] = np.asarray(seeds, np.int64)
    if None not in successes:  # Assistive Gym: whether the episode reached its task's goal
        demos["episode_success"] = np.asarray(successes, dtype=bool)
    return demos


def import_minari():
    """Minari, the Farama Foundation's dataset standard: an optional dependency (requirements-minari.txt)."""
    try:
        import minari
    except ImportError:
        fail("--from-minari and --minari-id need Minari: `pip install -r requirements-minari.txt`")
    return minari


def demos_from_minari(dataset_id: str) -> tuple[dict[str, np.ndarray], str | None]:
    """The episodes of a local Minari dataset (an id in its store, or the dataset's folder) as demonstration arrays,
    and the dataset's env id. Minari keeps each episode's T + 1 observations: s_t and s'_t are rows t and t + 1."""
    minari = import_minari()
    try:
        folder = os.path.join(dataset_id, "data")
        dataset = minari.MinariDataset(folder) if os.path.isdir(folder) else minari.load_dataset(dataset_id)
    except Exception as e:  # its own error names what is missing (an unknown id, a broken folder)
        fail(f"--from-minari {dataset_id}: {type(e).__name__}: {str(e).splitlines()[0]}")
    episodes = list(dataset.iterate_episodes())
    seeds = [m.get("seed") for m in dataset.storage.get_episode_metadata(dataset.episode_indices)]
    if None in seeds:
        fail(f"--from-minari {dataset_id}: its episodes have no reset seed, which the evaluation's starts need")

    def rows(key: str, **kw) -> np.ndarray:
        return np.concatenate([np.asarray(getattr(ep, key), **kw) for ep in episodes])

    discrete = isinstance(dataset.action_space, gym.spaces.Discrete)
    demos = dict(
        obs=np.concatenate([ep.observations[:-1] for ep in episodes]).astype(np.float32),
        actions=rows("actions", dtype=np.int64 if discrete else np.float32),
        next_obs=np.concatenate([ep.observations[1:] for ep in episodes]).astype(np.float32),
        rewards=rows("rewards", dtype=np.float32),
        terminations=rows("terminations", dtype=bool),
        truncations=rows("truncations", dtype=bool),
        episode_returns=np.array([np.sum(ep.rewards, dtype=np.float64) for ep in episodes]),
        episode_lengths=np.array([len(ep.actions) for ep in episodes], dtype=np.int64),
        episode_seeds=np.array(seeds, dtype=np.int64),
    )
    return demos, dataset.spec.env_spec.id if dataset.spec.env_spec else None


def demos_to_minari(demos: dict[str, np.ndarray], dataset_id: str, env_id: str, algo: str):
    """Our demonstrations as a local Minari dataset: one episode buffer per episode, its reset seed with it."""
    minari = import_minari()
    from minari.data_collector import EpisodeBuffer

    ends = np.cumsum(demos["episode_lengths"])
    buffers = []
    for i, (start, end) in enumerate(zip(ends - demos["episode_lengths"], ends, strict=True)):
        observations = np.concatenate([demos["obs"][start:end], demos["next_obs"][end - 1 : end]])
        steps = {k: list(demos[k][start:end]) for k in ("rewards", "terminations", "truncations")}
        actions = demos["actions"][start:end]
        seed = int(demos["episode_seeds"][i])
        buffers.append(EpisodeBuffer(id=i, seed=seed, observations=observations, actions=actions, **steps))
    minari.create_dataset_from_buffers(dataset_id, buffers, env=env_id, algorithm_name=algo, data_format="hdf5")


def library_versions() -> dict[str, str]:
    """The code and libraries that made a result: the git commit of this script (and whether the checkout had
    uncommitted changes) and the versions of Python and the libraries (Assistive Gym's where installed)."""
    import importlib.metadata

    def git(*cmd: str) -> str | None:
        here = os.path.dirname(os.path.abspath(__file__))
        try:
            proc = subprocess.run(["git", *cmd], cwd=here, capture_output=True, text=True)
        except OSError:
            return None
        return proc.stdout.strip() if proc.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    versions = dict(git_commit=commit, git_dirty=bool(git("status", "--porcelain", "-uno")) if commit else None)
    versions.update(python=platform.python_version(), numpy=np.__version__, torch=str(torch.__version__))
    versions.update(gymnasium=gym.__version__, mujoco=mujoco.__version__)
    for package in ("gym", "pybullet", "assistive_gym"):
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            versions[package] = importlib.metadata.version(package)
    return versions


def check_env(args: Args):
    """Stop with a one-line error, before a run folder is made, if --env-id cannot be trained with --algo."""
    if is_assistive(args.env_id) and args.algo in ("ppo", "a2c"):
        fail(f"--algo {args.algo} trains gymnasium envs only; {args.env_id} is an Assistive Gym env: use --algo sac")
    if args.async_env and args.algo in ("ppo", "a2c"):
        fail(f"--async-env is for --algo td3 and sac; {args.algo} already steps its {args.num_envs} envs in parallel")
    if args.algo in ("td3", "sac") and args.learning_starts < 1:
        fail("--learning-starts must be at least 1: each update samples the transitions before its step")
    if args.algo in ("td3", "sac") and args.total_timesteps <= args.learning_starts:
        fail(
            f"--total-timesteps {args.total_timesteps} is not above --learning-starts {args.learning_starts}: the "
            "expert would only act at random and never train; give more --total-timesteps or a smaller --learning-starts"
        )
    try:
        env = make_base_env(args.env_id)
    except gym.error.Error as e:
        fail(f"cannot make --env-id {args.env_id}: {e}")
    continuous = isinstance(env.action_space, gym.spaces.Box)
    if args.env_id.endswith("-v4") and "mujoco" in str(getattr(env.spec, "entry_point", "")):
        print(f"note: {args.env_id}, not the newer -v5: gymnasium's v4 MuJoCo envs are the closest to the paper's v3")
    env.close()
    if args.algo in ("td3", "sac") and not continuous:
        fail(f"--algo {args.algo} needs a continuous (Box) action space; {args.env_id} has discrete actions")


def refuse_to_overwrite(*paths: str):
    for path in paths:
        if os.path.exists(path):
            fail(f"{path} exists; pass --overwrite to replace it, or choose another --output")


if __name__ == "__main__":
    warnings.filterwarnings("ignore", message=".*is out of date.*")  # gymnasium's per-env-made v4 warning: see the note
    # MuJoCo's note on HalfCheetah's XML (settotalmass), once per env made; every other MuJoCo warning still shows
    mujoco.set_mju_user_warning(lambda text: "settotalmass" in text or print(f"WARNING: {text}", file=sys.stderr))
    args = resolve_defaults(tyro.cli(Args, description=__doc__.splitlines()[0]))
    if args.from_minari:  # a dataset's episodes, of the env that it names
        demos, minari_env = demos_from_minari(args.from_minari)
        args.env_id = minari_env or args.env_id
    output = args.output or f"experts/{args.env_id}.npz"
    ckpt_out = os.path.splitext(output)[0] + ".pt"
    if not args.overwrite:  # re-recording from a checkpoint leaves that checkpoint as it is
        refuse_to_overwrite(output, *([] if args.from_checkpoint or args.from_minari else [ckpt_out]))
    if args.minari_id and args.minari_id in import_minari().list_local_datasets():  # a dataset is never overwritten
        fail(f"the Minari dataset {args.minari_id} exists; choose another --minari-id")
    torch.set_num_threads(args.torch_threads)
    torch.set_flush_denormal(True)  # denormal floats in Adam's moments made each update about 2x slower on CPUs
    device = torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")
    if args.cuda and device.type == "cpu":
        print("note: --cuda, but this torch sees no CUDA device (requirements.txt installs the CPU build): on the CPU")

    if args.from_checkpoint or args.from_minari:
        checkpoint_path = args.from_checkpoint
    else:
        check_env(args)
        if args.resume and not os.path.exists(os.path.join(args.resume, "resume.pt")):
            fail(f"{args.resume} holds no resume.pt; give the folder of a run of this script")
        run_dir = args.resume or new_run_dir(args)
        random.seed(args.seed)
        np.random.seed(args.seed)
        torch.manual_seed(args.seed)
        writer = SummaryWriter(run_dir)
        writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in vars(args).items()))
        train_start = time.time()
        sigterm = []  # SIGTERM (`timeout`, Slurm, a session's end) stops training at its next step, resume.pt written
        signal.signal(signal.SIGTERM, lambda signum, frame: sigterm.append(signum))
        try:
            checkpoint_path = TRAINERS[args.algo](args, run_dir, writer, device, lambda: bool(sigterm))
        except KeyboardInterrupt:  # Ctrl-C
            checkpoint_path = None
        if checkpoint_path is None:  # stopped: one line that says how to go on, not a traceback
            resume_path = os.path.join(run_dir, "resume.pt")
            if os.path.exists(resume_path):
                saved_step = torch.load(resume_path, mmap=True, weights_only=True)["global_step"]
                command = shlex.join([sys.argv[0], *sys.argv[1:], *([] if args.resume else ["--resume", run_dir])])
                why = "stopped by SIGTERM" if sigterm else "stopped"
                print(f"\n{why}; `python {command}` goes on from step {saved_step}", file=sys.stderr)
            else:
                print(
                    f"\nstopped before the first resume.pt (every {args.checkpoint_freq} steps): nothing to resume",
                    file=sys.stderr,
                )
            sys.exit(143 if sigterm else 130)
        writer.close()
        print(f"training took {(time.time() - train_start) / 60:.1f} min; best checkpoint {checkpoint_path}", flush=True)

    if args.from_minari:
        meta = {"env_id": args.env_id, "algo": "minari", "minari_dataset": args.from_minari}
    else:
        policy, ckpt = load_expert(checkpoint_path)
        if ckpt["env_id"] != args.env_id:
            fail(f"{checkpoint_path} is an expert for {ckpt['env_id']}, not --env-id {args.env_id}")
        seeds = list(range(args.demo_seed, args.demo_seed + args.num_episodes))
        demos = record_demonstrations(policy, args.env_id, seeds)
        meta = {"env_id": args.env_id, "algo": ckpt["algo"], "training_steps": ckpt["training_steps"]}
        meta.update(training_wall_time_s=ckpt["wall_time_s"], deterministic=True, checkpoint=os.path.basename(ckpt_out))
    meta.update(num_episodes=len(demos["episode_lengths"]), layout="compact" if args.compact else "full")
    meta.update(versions=library_versions(), collect_args=asdict(args))
    if args.minari_id:
        demos_to_minari(demos, args.minari_id, args.env_id, meta["algo"])
    if args.compact:  # the last next_obs of each episode; the others are the next row's obs
        demos["final_obs"] = demos.pop("next_obs")[np.cumsum(demos["episode_lengths"]) - 1]
    os.makedirs(os.path.dirname(output) or ".", exist_ok=True)
    np.savez_compressed(output, **demos, meta=np.array(json.dumps(meta)))
    if checkpoint_path and os.path.abspath(checkpoint_path) != os.path.abspath(ckpt_out):
        shutil.copyfile(checkpoint_path, ckpt_out)
    r = demos["episode_returns"]
    success = f", task success {demos['episode_success'].mean():.2f}" if "episode_success" in demos else ""
    print(
        f"wrote {output}: {len(r)} episodes, {len(demos['obs'])} transitions, return {r.mean():.2f} +- {r.std():.2f}{success}"
    )
    print(f"expert checkpoint: {ckpt_out}" if checkpoint_path else f"from the Minari dataset {args.from_minari}")
    if args.minari_id:
        print(f"and the Minari dataset {args.minari_id} (minari.load_dataset({args.minari_id!r}))")
