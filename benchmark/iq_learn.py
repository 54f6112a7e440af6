"""IQ-Learn (Garg et al., NeurIPS 2021, "IQ-Learn: Inverse soft-Q Learning for Imitation"), online, with a SAC actor.

One soft Q-function Q stands for both the reward and the policy: the reward is implicit, r(s, a) = Q(s, a) - gamma
E[V(s')], with V(s) = E_{a ~ pi}[Q(s, a) - alpha log pi(a|s)], and pi is SAC's actor on Q. Q maximises the paper's
inverse soft-Q objective with the chi^2 divergence, as a loss (from the paper; benchmark/README.md, "IQ-Learn"):

    L(Q) = -E_expert[r(s, a)] + value term + 1/(4 chi2_alpha) E_mix[r(s, a)^2]

where the value term is (1 - gamma) E[V(s0)] (`v0`) or its telescoped form E_mix[V(s) - gamma V(s')] (`value`),
and mix is the expert's and the learner's transitions together (the regulariser on both, the paper's online
setting). A terminated s' has V(s') = 0; a truncated one is bootstrapped. Settings: those of the IQ-Learn authors'
MuJoCo runs (their scripts/run_mujoco.sh and conf/, which made the paper's Table 3): SAC [256, 256], critic lr 3e-4,
actor lr 3e-5, a fixed temperature of 0.01 (Ant 0.001), one Q with a target copy (tau 0.005) for V(s'), `v0` on
Hopper and Walker2d; where the paper's text leaves it open, as theirs: v0's s0 are the expert minibatch's states, the
actor learns on the learner's and the expert's states, and their SAC's details (orthogonal initialisation, the log std
squashed into [-5, 2], the exact tanh log-determinant) (benchmark/README.md, "IQ-Learn").

The same demonstrations, env-step budget, evaluation and summary.json as the VLB-IRL scripts and
benchmark/baselines.py, so benchmark/grid.py runs it as the method `iq_learn`:

    python benchmark/iq_learn.py --env-id Hopper-v4 --total-timesteps 300000
    python benchmark/iq_learn.py --resume runs/Hopper-v4__iq_learn__1__1797400000   # go on after a stop
"""

import copy
import json
import math
import os
import random
import signal
import sys
import time
from dataclasses import asdict, dataclass
from typing import Annotated, Literal

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro
from torch.utils.tensorboard import SummaryWriter

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmark.baselines import episode_returns, fail, load_demos, resumed_settings, shown, task_success_mean  # noqa: E402  (the baselines')
from benchmark.reward_agreement import correlation  # noqa: E402  (Pearson's and Spearman's)
from vlbirl_sac_assistive import EnvError, make_base_env  # noqa: E402  (gymnasium's envs, and Assistive Gym's adapted)
from vlbirl_td3 import evaluation_seeds, new_run_dir, provenance  # noqa: E402  (the VLB-IRL scripts' protocol)


@dataclass
class Args:
    env_id: str = "Hopper-v4"
    """the gymnasium environment id"""
    expert_data: Annotated[str | None, shown("experts/{env-id}.npz", "PATH")] = None
    """the demonstration file, written by collect_experts.py"""
    num_expert_episodes: Annotated[int | None, shown("all", "INT")] = None
    """use only the first this many demonstration episodes"""
    total_timesteps: int = 1_000_000
    """environment steps of the learner"""
    seed: int = 1
    """seed of torch, numpy, the env and its action space"""
    exp_name: str = "iq_learn"
    """the experiment name, part of the run folder"""
    runs_dir: str = "runs"
    """where run folders runs/{env}__{exp}__{seed}__{time} are made"""
    torch_threads: int = 1
    """torch CPU threads"""
    resume: Annotated[str | None, shown("off", "RUN_DIR")] = None
    """continue a stopped run from its folder's resume.pt, with the run's own settings"""
    checkpoint_freq: int = 20_000
    """write resume.pt (everything --resume needs) every this many env steps, and on SIGTERM"""

    # IQ-Learn (the settings of its authors' MuJoCo runs)
    value_loss: Annotated[Literal["v0", "value"] | None, shown("v0 on Hopper and Walker2d, else value", "{v0,value}")] = None
    """the objective's value term: (1 - gamma) E[V(s0)] (s0: the expert minibatch's states), or E_mix[V(s) - gamma V(s')]"""
    chi2_alpha: float = 0.5
    """the chi^2 regulariser's alpha: 1/(4 alpha) E_mix[r^2] is added to the loss"""
    double_q: bool = False
    """two Q-functions, each trained on the loss, V and the actor on the smaller (off: one, as the authors' MuJoCo runs)"""
    alpha: Annotated[float | None, shown("0.01, Ant 0.001", "FLOAT")] = None
    """SAC's entropy temperature, fixed"""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """hidden layer sizes of the actor and of Q"""
    critic_lr: float = 3e-4
    """Adam learning rate of Q"""
    actor_lr: float = 3e-5
    """Adam learning rate of the actor"""
    gamma: float = 0.99
    """discount factor"""
    tau: float = 0.005
    """Polyak rate of the target Q, which gives V(s')"""
    batch_size: int = 256
    """transitions per update from the demonstrations, and as many from the learner's buffer"""
    buffer_size: int = 1_000_000
    """learner transitions kept"""
    learning_starts: int = 1_280
    """env steps of the untrained policy before the first update (IQ-Learn's initial memory)"""

    # evaluation (the VLB-IRL scripts' protocol)
    eval_freq: int = 10_000
    """evaluate the deterministic policy on the true reward every this many env steps"""
    eval_episodes: int = 10
    """episodes per periodic evaluation, which picks the best checkpoint on starts that the final one never uses"""
    final_eval_episodes: int = 50
    """episodes of the final evaluation of the best checkpoint (from the demonstrations' starts first)"""


ENV_DEFAULTS = {  # the IQ-Learn authors' per-env choices (scripts/run_mujoco.sh); any other env takes the last entry's
    "Hopper-v4": dict(value_loss="v0", alpha=0.01),
    "Walker2d-v4": dict(value_loss="v0", alpha=0.01),
    "Ant-v4": dict(value_loss="value", alpha=0.001),
    "HalfCheetah-v4": dict(value_loss="value", alpha=0.01),
}


def mlp(sizes: list[int]) -> nn.Sequential:
    """ReLU layers with orthogonal weights and zero biases (the initialisation of the SAC that IQ-Learn's authors built on)."""
    layers = []
    for i in range(len(sizes) - 1):
        layers += [nn.Linear(sizes[i], sizes[i + 1]), nn.ReLU()]
        nn.init.orthogonal_(layers[-2].weight)
        nn.init.zeros_(layers[-2].bias)
    return nn.Sequential(*layers[:-1])


class SoftQ(nn.Module):
    """Q(s, a), one network or two: `each` gives every one's (n, B), for the loss; called, the smaller (V, the actor)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], double: bool):
        super().__init__()
        self.nets = nn.ModuleList(mlp([obs_dim + act_dim, *hidden, 1]) for _ in range(2 if double else 1))

    def each(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, actions], -1)
        return torch.stack([net(x).squeeze(-1) for net in self.nets])

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.each(obs, actions).min(0).values


class Actor(nn.Module):
    """SAC's squashed Gaussian policy a = scale * tanh(u) + bias, u ~ N(m(s), s(s)^2), the log std squashed smoothly
    into [-5, 2]; called, the deterministic action scale * tanh(m(s)) + bias."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], low: np.ndarray, high: np.ndarray):
        super().__init__()
        self.body = mlp([obs_dim, *hidden, 2 * act_dim])
        self.register_buffer("scale", torch.as_tensor((high - low) / 2, dtype=torch.float32))
        self.register_buffer("bias", torch.as_tensor((high + low) / 2, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.scale * torch.tanh(self.body(obs).chunk(2, -1)[0]) + self.bias

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """An action from pi(.|s), reparameterised, and its log-probability (the tanh and the scale accounted for)."""
        mean, log_std = self.body(obs).chunk(2, -1)
        log_std = -5.0 + 3.5 * (torch.tanh(log_std) + 1.0)  # in (-5, 2) with a gradient everywhere, not clamped
        eps = torch.randn_like(mean)
        u, log_prob = mean + log_std.exp() * eps, -0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi)  # N(u; m, s^2)
        # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), exact and finite for large |u| (as vlbirl_sac_assistive.py)
        log_prob = log_prob - 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u)) - torch.log(self.scale)
        return self.scale * torch.tanh(u) + self.bias, log_prob.sum(-1)


def soft_value(qf: SoftQ, actor: Actor, obs: torch.Tensor, alpha: float) -> torch.Tensor:
    """V(s) = Q(s, a) - alpha log pi(a|s), a ~ pi(.|s): one sample, the actor held fixed (only Q learns from it)."""
    with torch.no_grad():
        actions, log_prob = actor.sample(obs)
    return qf(obs, actions) - alpha * log_prob


def implicit_reward(q: torch.Tensor, v_next: torch.Tensor, terminations: torch.Tensor, gamma: float) -> torch.Tensor:
    """The reward that Q implies: r(s, a) = Q(s, a) - gamma (1 - terminated) V(s')."""
    return q - gamma * (1 - terminations) * v_next


def iq_loss(r_expert: torch.Tensor, r_learner: torch.Tensor, value_term: torch.Tensor, chi2_alpha: float) -> torch.Tensor:
    """The inverse soft-Q objective with the chi^2 divergence, negated: -E_expert[r] + value term + E_mix[r^2]/(4 alpha).
    Rewards (n, B) of n Q-functions give the mean of their n losses (the value term is one for all)."""
    return -r_expert.mean() + value_term + torch.cat([r_expert, r_learner], -1).pow(2).mean() / (4 * chi2_alpha)


def value_term(qf, actor, obs, v_next, terminations, num_expert: int, args: Args) -> torch.Tensor:
    """v0: (1 - gamma) E[V(s0)], s0 the expert's states (the first `num_expert` rows: the authors' estimate of it);
    value: E_mix[V(s) - gamma (1 - terminated) V(s')], V(s') the target Q's (the one of the rewards)."""
    if args.value_loss == "v0":
        return (1 - args.gamma) * soft_value(qf, actor, obs[:num_expert], args.alpha).mean()
    return (soft_value(qf, actor, obs, args.alpha) - args.gamma * (1 - terminations) * v_next).mean()


def critic_loss(qf, qf_target, actor, expert_batch, learner_batch, args: Args) -> tuple[torch.Tensor, dict]:
    """L(Q) on one minibatch of the demonstrations and one of the learner's buffer, each (s, a, s', terminated),
    through the networks as one batch of both."""
    obs, actions, next_obs, terminations = (torch.cat(pair) for pair in zip(expert_batch, learner_batch, strict=True))
    with torch.no_grad():
        v_next = soft_value(qf_target, actor, next_obs, args.alpha)
    rewards = implicit_reward(qf.each(obs, actions), v_next, terminations, args.gamma)  # (n, 2B): each Q's
    n = len(expert_batch[0])
    v_term = value_term(qf, actor, obs, v_next, terminations, n, args)
    loss = iq_loss(rewards[:, :n], rewards[:, n:], v_term, args.chi2_alpha)
    info = {"irl/reward_mean_expert": rewards[:, :n].mean(), "irl/reward_mean_learner": rewards[:, n:].mean()}
    return loss, {**info, "losses/value": v_term}


def actor_loss(actor: Actor, qf: SoftQ, obs: torch.Tensor, alpha: float) -> torch.Tensor:
    """SAC's policy loss on Q: E[alpha log pi(a|s) - Q(s, a)], a ~ pi(.|s) reparameterised; Q's weights get no gradient."""
    actions, log_prob = actor.sample(obs)
    q = qf.requires_grad_(False)(obs, actions)  # its gradient reaches the actor through the actions alone
    qf.requires_grad_(True)
    return (alpha * log_prob - q).mean()


def update(qf, qf_target, actor, qf_optimizer, actor_optimizer, expert_batch, learner_batch, args: Args) -> dict:
    """One IQ-Learn step: Q on L(Q), then the actor on SAC's loss over the learner's and the expert's states, then the
    target Q by Polyak averaging; returns the step's figures."""
    q_loss, info = critic_loss(qf, qf_target, actor, expert_batch, learner_batch, args)
    qf_optimizer.zero_grad(set_to_none=True)
    q_loss.backward()
    qf_optimizer.step()
    pi_loss = actor_loss(actor, qf, torch.cat([learner_batch[0], expert_batch[0]]), args.alpha)
    actor_optimizer.zero_grad(set_to_none=True)
    pi_loss.backward()
    actor_optimizer.step()
    with torch.no_grad():
        for target, online in zip(qf_target.parameters(), qf.parameters(), strict=True):
            target.lerp_(online, args.tau)
    return {**info, "losses/iq_loss": q_loss, "losses/actor_loss": pi_loss}


if __name__ == "__main__":
    args, resume = tyro.cli(Args, description=__doc__.split("\n\n")[0]), None
    if args.resume:  # the stopped run's own settings, and all that it had learned (see `resume_state` below)
        if not os.path.exists(path := os.path.join(args.resume, "resume.pt")):
            fail(f"--resume {args.resume} holds no resume.pt; give the folder of a stopped run of benchmark/iq_learn.py")
        if os.path.exists(os.path.join(args.resume, "summary.json")):
            fail(f"{args.resume} has finished (its summary.json is there): nothing to resume")
        resume = torch.load(path, weights_only=True)
        if resume["args"].keys() != Args.__dataclass_fields__.keys() or set(resume["best_state"]) != {"actor", "qf"}:
            fail(
                f"{args.resume} was made by another version of iq_learn.py: resume it at {resume['provenance']['git_commit']}"
            )
        args = resumed_settings(Args, resume["args"], args.resume, __doc__.split("\n\n")[0])
    for key, value in ENV_DEFAULTS.get(args.env_id, ENV_DEFAULTS["HalfCheetah-v4"]).items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    args.expert_data = args.expert_data or f"experts/{args.env_id}.npz"
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.torch_threads)
    try:
        env = make_base_env(args.env_id)
    except EnvError as e:
        fail(str(e))
    except gym.error.Error as e:
        fail(f"cannot make --env-id {args.env_id}: {e}")
    if not isinstance(env.action_space, gym.spaces.Box):
        fail(f"{args.env_id} has {env.action_space} actions; IQ-Learn with a SAC actor needs a Box")
    data = load_demos(args.expert_data, env, args.num_expert_episodes)
    if data["actions"].shape[1:] != env.action_space.shape:
        shapes = f"actions of shape {data['actions'].shape[1:]}, but {args.env_id} has {env.action_space.shape}"
        fail(f"{args.expert_data} holds {shapes}; use the demonstrations of this env (--expert-data) or its --env-id")
    if args.batch_size > len(data["obs"]):
        fail(f"{args.expert_data} holds {len(data['obs'])} transitions, fewer than a batch ({args.batch_size}): use more")
    if not 0 < args.learning_starts < args.total_timesteps:
        fail(f"--learning-starts {args.learning_starts} must be above 0 and below --total-timesteps {args.total_timesteps}")
    if args.checkpoint_freq < 1:
        fail(f"--checkpoint-freq {args.checkpoint_freq} must be at least 1")

    run_dir = args.resume or new_run_dir(args)[1]  # made, never an existing one, as the VLB-IRL scripts' are
    sigterm = []  # SIGTERM (`timeout`, Slurm, the grid's submitit checkpoint) from here on: resume.pt at the next step
    signal.signal(signal.SIGTERM, lambda signum, frame: sigterm.append(signum))
    # on resume, TensorBoard drops what the stopped run logged after its resume.pt, and goes on from there
    writer = SummaryWriter(run_dir, purge_step=resume["global_step"] + 1 if resume else None)
    writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in vars(args).items()))

    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    actor = Actor(obs_dim, act_dim, args.hidden_sizes, env.action_space.low, env.action_space.high)
    qf = SoftQ(obs_dim, act_dim, args.hidden_sizes, args.double_q)
    qf_target = SoftQ(obs_dim, act_dim, args.hidden_sizes, args.double_q)
    qf_target.load_state_dict(qf.state_dict())
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=args.actor_lr)
    qf_optimizer = torch.optim.Adam(qf.parameters(), lr=args.critic_lr)

    # the demonstrations as tensors (s, a, s', terminated)
    expert = [torch.as_tensor(data[k], dtype=torch.float32) for k in ("obs", "actions", "next_obs", "terminations")]
    size = min(args.buffer_size, args.total_timesteps)
    buffer = [torch.zeros(size, obs_dim), torch.zeros(size, act_dim), torch.zeros(size, obs_dim), torch.zeros(size)]

    final_seeds, selection_seeds, ile_seeds = evaluation_seeds(data["episode_seeds"], args)
    expert_returns = data["episode_returns"].astype(np.float64)

    def ile(returns: np.ndarray) -> float:
        """Inverse Learning Error ||V^piE - V^piL||_2 over the starts shared with the demonstrations."""
        n = min(len(returns), len(expert_returns))
        return float(np.linalg.norm(expert_returns[:n] - returns[:n]))

    def act(obs, env):
        return actor(torch.as_tensor(obs, dtype=torch.float32)).detach().numpy()

    def snapshot() -> dict:
        """The policy and its Q, copied together: Q's implicit reward is judged at the step that chose the policy."""
        return {"actor": copy.deepcopy(actor.state_dict()), "qf": copy.deepcopy(qf.state_dict())}

    best_return, best_state, best_step = -math.inf, snapshot(), 0
    nets = dict(actor=actor, qf=qf, qf_target=qf_target, actor_optimizer=actor_optimizer, qf_optimizer=qf_optimizer)
    first_step, wall_time_before, resumed_at, resumed_provenance = 1, 0.0, [], []
    if resume:  # everything resume.pt holds back in place; the run goes on with a new episode
        for name, obj in nets.items():
            obj.load_state_dict(resume[name])
        for column, saved in zip(buffer, resume["buffer"], strict=True):
            column.copy_(saved)
        best_return, best_state, best_step = resume["best_return"], resume["best_state"], resume["best_step"]
        torch.set_rng_state(resume["torch_rng"])
        first_step, wall_time_before = resume["global_step"] + 1, resume["wall_time_s"]
        resumed_at = [*resume["resumed_at"], resume["global_step"]]
        resumed_provenance = [*resume["resumed_provenance"], provenance()]
        print(f"resumed {run_dir} at step {resume['global_step']} of {args.total_timesteps}", flush=True)
    run_provenance = resume["provenance"] if resume else provenance()  # the commit that started the run

    def resume_state(step: int) -> dict:
        """All that --resume needs, except the env's mid-episode state: a resumed run starts a new episode."""
        state = {name: obj.state_dict() for name, obj in nets.items()}
        state.update(buffer=buffer, best_return=best_return, best_state=best_state, best_step=best_step, global_step=step)
        state.update(torch_rng=torch.get_rng_state(), wall_time_s=time.time() - start_time, resumed_at=resumed_at)
        return {**state, "args": asdict(args), "provenance": run_provenance, "resumed_provenance": resumed_provenance}

    def save_resume(step: int):
        """resume.pt of the first `step` steps, through a temporary file: a kill mid-write leaves the previous one whole."""
        torch.save(resume_state(step), os.path.join(run_dir, "resume.pt.tmp"))
        os.replace(os.path.join(run_dir, "resume.pt.tmp"), os.path.join(run_dir, "resume.pt"))

    obs, _ = env.reset(seed=args.seed + first_step - 1)
    env.action_space.seed(args.seed + first_step - 1)
    episode_return, start_time = 0.0, time.time() - wall_time_before
    for global_step in range(first_step, args.total_timesteps + 1):
        if sigterm:  # the step before has ended whole: resume.pt goes on from here, as from a periodic one
            save_resume(global_step - 1)
            print(f"SIGTERM at step {global_step - 1}: `python {sys.argv[0]} --resume {run_dir}` goes on", file=sys.stderr)
            sys.exit(143)
        with torch.no_grad():
            action = actor.sample(torch.as_tensor(obs, dtype=torch.float32))[0].numpy()
        next_obs, reward, terminated, truncated, _ = env.step(action)
        row = (global_step - 1) % size
        for column, value in zip(buffer, (obs, action, next_obs, float(terminated)), strict=True):
            column[row] = torch.as_tensor(value, dtype=torch.float32)
        episode_return += float(reward)
        obs = next_obs
        if terminated or truncated:  # a truncated s' is kept as it is, and bootstrapped
            writer.add_scalar("charts/episodic_return", episode_return, global_step)
            obs, episode_return = env.reset()[0], 0.0

        if global_step >= args.learning_starts:
            expert_idx = torch.randint(0, len(expert[0]), (args.batch_size,))
            learner_idx = torch.randint(0, min(global_step, size), (args.batch_size,))
            expert_batch = [column[expert_idx] for column in expert]
            learner_batch = [column[learner_idx] for column in buffer]
            info = update(qf, qf_target, actor, qf_optimizer, actor_optimizer, expert_batch, learner_batch, args)
            if global_step % 1000 == 0:
                for key, value in info.items():
                    writer.add_scalar(key, value.item(), global_step)
                writer.add_scalar("charts/SPS", global_step / (time.time() - start_time), global_step)

        if global_step % args.eval_freq == 0 or global_step == args.total_timesteps:
            returns, _ = episode_returns(args.env_id, selection_seeds, act)
            writer.add_scalar("eval/return_mean", returns.mean(), global_step)
            writer.add_scalar("eval/ile", ile(episode_returns(args.env_id, ile_seeds, act)[0]), global_step)
            print(f"step {global_step:>8d}  eval return {returns.mean():9.2f} +- {returns.std():7.2f}", flush=True)
            if returns.mean() > best_return:  # the best checkpoint, as the other methods keep it
                best_return, best_step = float(returns.mean()), global_step
                best_state = snapshot()
        if global_step % args.checkpoint_freq == 0 and global_step < args.total_timesteps:
            save_resume(global_step)
    wall = time.time() - start_time

    # Final evaluation of the best checkpoint over 50 episodes, and Q's implicit reward against the true one
    actor.load_state_dict(best_state["actor"])
    qf.load_state_dict(best_state["qf"])
    returns, learner_steps = episode_returns(args.env_id, final_seeds, act)
    random_returns, random_steps = episode_returns(args.env_id, final_seeds, lambda obs, env: env.action_space.sample())
    expert_steps = {k: data[k] for k in ("obs", "actions", "next_obs", "rewards", "terminations")}
    steps = {k: np.concatenate([s[k] for s in (expert_steps, random_steps, learner_steps)]) for k in expert_steps}
    with torch.no_grad():
        obs_t, act_t, next_t, term_t = (torch.as_tensor(steps[k], dtype=torch.float32) for k in expert_steps if k != "rewards")
        learned = implicit_reward(qf(obs_t, act_t), soft_value(qf, actor, next_t, args.alpha), term_t, args.gamma).numpy()
    torch.save({**best_state, "global_step": best_step, "args": asdict(args)}, f"{run_dir}/best.pt")
    expert_mean, random_mean = float(expert_returns.mean()), float(random_returns.mean())
    summary = {
        "env_id": args.env_id,
        "seed": args.seed,
        "total_timesteps": args.total_timesteps,
        "eval_return_mean": float(returns.mean()),
        "eval_return_std": float(returns.std()),
        "best_eval_return": best_return,
        "best_step": best_step,
        "expert_return_mean": expert_mean,
        "expert_return_std": float(expert_returns.std()),
        "random_return_mean": random_mean,
        "normalized_score": (float(returns.mean()) - random_mean) / (expert_mean - random_mean),
        "ile": ile(returns),
        "ile_episodes": min(len(returns), len(expert_returns)),
        "final_eval_episodes": len(returns),
        "task_success_mean": task_success_mean(learner_steps),
        "reward_pearson": correlation(learned, steps["rewards"]),
        "reward_spearman": correlation(learned, steps["rewards"], rank=True),
        "reward_transitions": len(learned),
        "sps": args.total_timesteps / wall,
        "wall_time_s": wall,
        "resumed_at": resumed_at,
        "resumed_provenance": resumed_provenance,
        "provenance": run_provenance,
        "args": asdict(args),
    }
    with open(os.path.join(run_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    writer.close()
    print(f"run folder: {run_dir}")
    for key, val in summary.items():  # summary.json keeps every digit; the terminal, four significant ones
        if key != "args":
            print(f"{key}: {val:.4g}" if isinstance(val, float) else f"{key}: {val}")
