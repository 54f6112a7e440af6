"""Tiny envs with known dynamics, for the rollout loops: `gym.make("toy_envs:Countdown-v0")` imports this module
(the scripts run with tests/ on PYTHONPATH) and registers them.

Countdown: the observation is [steps taken], the reward 1 a step; the episode terminates after `terminate_at`
steps (if given) and is truncated by the time limit. Registered so that each way of ending happens:
- Countdown-terminates-v0: terminates at step 5, time limit 50;
- Countdown-truncates-v0: never terminates, time limit 5;
- Countdown-both-v0: terminates at step 5 and the time limit is 5: terminated and truncated on the same step.
Discrete actions (2) for PPO and A2C; the -box- variants have a one-dimensional Box action for TD3 and SAC.
Countdown-uneven-v0 (below) has episodes of different lengths, for vector envs.
"""

import gymnasium as gym
import numpy as np


class Countdown(gym.Env):
    def __init__(self, terminate_at: int | None = None, box: bool = False, render_mode: str | None = None):
        self.terminate_at, self.t, self.render_mode = terminate_at, 0, render_mode
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32) if box else gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0], np.float32), {}

    def step(self, action):
        self.t += 1
        terminated = self.terminate_at is not None and self.t >= self.terminate_at
        return np.array([float(self.t)], np.float32), 1.0, terminated, False, {}


class UnevenCountdown(Countdown):
    """Countdown whose episodes last L ~ U{3..6} steps, drawn at each reset: in a vector env, some envs end while the
    others go on. The observation [t, L] tells where the episode is and where it ends."""

    def __init__(self, render_mode: str | None = None):
        super().__init__(render_mode=render_mode)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.terminate_at = int(self.np_random.integers(3, 7))
        return np.array([0.0, self.terminate_at], np.float32), {}

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return np.array([obs[0], self.terminate_at], np.float32), reward, terminated, truncated, info


class SeedEcho(gym.Env):
    """One-step episodes whose reward is a number drawn from the reset seed, whatever the action: the return of an
    evaluation tells which reset seeds it used. A Box action, or two discrete ones with `discrete`."""

    def __init__(self, discrete: bool = False, render_mode: str | None = None):
        self.render_mode, self.value = render_mode, 0.0
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
        self.action_space = gym.spaces.Discrete(2) if discrete else gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.value = float(self.np_random.uniform())
        return np.array([self.value], np.float32), {}

    def step(self, action):
        return np.array([self.value], np.float32), self.value, True, False, {}


def seed_echo_demos(path: str, returns=(1.0, 1.0, 1.0), discrete: bool = False) -> str:
    """A demonstration file of one-step SeedEcho episodes from reset seeds 10000, 10001, ..., with the given returns."""
    n = len(returns)
    actions = np.zeros(n, np.int64) if discrete else np.zeros((n, 1), np.float32)
    np.savez(
        path, obs=np.zeros((n, 1), np.float32), next_obs=np.zeros((n, 1), np.float32), actions=actions,
        rewards=np.array(returns, np.float32), terminations=np.ones(n, bool), truncations=np.zeros(n, bool),
        episode_returns=np.array(returns, np.float64), episode_lengths=np.ones(n, np.int64),
        episode_seeds=np.arange(n) + 10_000,
    )  # fmt: skip
    return path


class Mimic(gym.Env):
    """A task any working imitation learner solves in seconds: each step shows x = tanh(z), z ~ N(0, 1), drawn from
    the env's seeded RNG whatever the action, and pays -(a - x)^2; the expert plays a = x. Ten steps, then the time
    limit.
    With `discrete`, x is one of 4 classes, shown one-hot, the actions are the 4 classes, and a == x pays 1: a policy
    that has learned nothing maps all four right by chance once in 256 (with 2 classes, once in 4)."""

    CLASSES = 4

    def __init__(self, discrete: bool = False, render_mode: str | None = None):
        self.discrete, self.render_mode, self.x = discrete, render_mode, 0.0
        if discrete:
            self.observation_space = gym.spaces.Box(0.0, 1.0, (self.CLASSES,), np.float32)
            self.action_space = gym.spaces.Discrete(self.CLASSES)
        else:
            self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
            self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def draw(self) -> np.ndarray:
        # from a normal, not as the action space samples: seeded alike, the two would draw the same numbers
        z = self.np_random.normal()
        if self.discrete:  # the normal's quartiles: four classes of equal chance
            self.x = int(np.searchsorted([-0.6745, 0.0, 0.6745], z))
            return np.eye(self.CLASSES, dtype=np.float32)[self.x]
        self.x = float(np.tanh(z))
        return np.array([self.x], np.float32)

    def expert_action(self):
        return int(self.x) if self.discrete else np.array([self.x], np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.draw(), {}

    def step(self, action):
        reward = float(int(action) == int(self.x)) if self.discrete else -float((np.asarray(action)[0] - self.x) ** 2)
        return self.draw(), reward, False, False, {}


class Drift(gym.Env):
    """A task that only a learner with working values solves: x in [-1, 1] (x_0 = tanh(z), z ~ N(0, 1)), the action
    a in [-1, 1] moves it, x' = clip(x + a, -1, 1), and each step pays 1 - |x| for the state *before* the action. The
    action is paid only through the next state, so without values that look ahead (gamma 0, a target that does not
    bootstrap, a critic that is not trained) every action is worth the same. The expert plays a = -x (x' = 0). Ten
    steps, then the time limit. Drift-discrete-v0: three actions, moves of -0.25, 0 and 0.25."""

    MOVES = np.array([-0.25, 0.0, 0.25])  # with `discrete`, the three actions' moves

    def __init__(self, discrete: bool = False, render_mode: str | None = None):
        self.render_mode, self.x, self.discrete = render_mode, 0.0, discrete
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = gym.spaces.Discrete(3) if discrete else gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def expert_action(self):
        if self.discrete:  # the move that lands nearest 0
            return int(np.argmin(np.abs(self.x + self.MOVES)))
        return np.array([-self.x], np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(np.tanh(self.np_random.normal()))
        return np.array([self.x], np.float32), {}

    def step(self, action):
        reward = 1.0 - abs(self.x)
        move = self.MOVES[int(action)] if self.discrete else float(np.asarray(action)[0])
        self.x = float(np.clip(self.x + move, -1.0, 1.0))
        return np.array([self.x], np.float32), reward, False, False, {}


for env_id, discrete in (("Drift-v0", False), ("Drift-discrete-v0", True)):
    if env_id not in gym.registry:
        gym.register(env_id, Drift, max_episode_steps=10, kwargs=dict(discrete=discrete))
for env_id, discrete in (("Mimic-v0", False), ("Mimic-discrete-v0", True)):
    if env_id not in gym.registry:
        gym.register(env_id, Mimic, max_episode_steps=10, kwargs=dict(discrete=discrete))
for env_id, discrete in (("SeedEcho-v0", False), ("SeedEcho-discrete-v0", True)):
    if env_id not in gym.registry:
        gym.register(env_id, SeedEcho, max_episode_steps=10, kwargs=dict(discrete=discrete))
if "Countdown-uneven-v0" not in gym.registry:
    gym.register("Countdown-uneven-v0", UnevenCountdown, max_episode_steps=50)

for kind, terminate_at, limit in (("terminates", 5, 50), ("truncates", None, 5), ("both", 5, 5)):
    for box in (False, True):
        env_id = f"Countdown-{'box-' if box else ''}{kind}-v0"
        if env_id not in gym.registry:
            gym.register(env_id, Countdown, max_episode_steps=limit, kwargs=dict(terminate_at=terminate_at, box=box))
