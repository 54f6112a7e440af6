"""Train an expert on the true reward and record its demonstrations, the data that the VLB-IRL scripts learn from.

Paper: "A Novel Variational Lower Bound for Inverse Reinforcement Learning" (Gui and Doshi), Sec. 5 and Appendix
("Expert Policy"): optimal demonstrations come from TD3 experts (continuous actions); the noisy ones from weaker
experts. This file holds its own learners, one function per algorithm (`--algo`), so that it depends on no other
script of the project.

    python collect_experts.py --env-id Hopper-v4 --algo td3 --total-timesteps 1000000 --output experts/Hopper-v4.npz
    python collect_experts.py --env-id Hopper-v4 --from-checkpoint experts/Hopper-v4.pt --num-episodes 25 --overwrite
    python collect_experts.py --env-id Hopper-v4 --resume runs/Hopper-v4__expert_td3__1__1765700000

A training run keeps the best deterministic checkpoint seen at its evaluations and records the demonstrations from
it. The demonstration file format is documented in the README ("Demonstration files").
"""

import json
import math
import os
import platform
import random
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro
from torch.utils.tensorboard import SummaryWriter


@dataclass
class Args:
    env_id: str = "Hopper-v4"
    """the gymnasium environment id"""
    algo: Literal["td3"] = "td3"
    """the expert's learning algorithm"""
    total_timesteps: int = 1_000_000
    """environment steps of expert training"""
    learning_starts: int = 10_000
    """steps of uniformly random actions before the first update"""
    num_episodes: int = 25
    """demonstration episodes to record"""
    output: str | None = None
    """the demonstration file (default: experts/{env_id}.npz); the expert checkpoint goes beside it as .pt"""
    from_checkpoint: str | None = None
    """record demonstrations from this expert checkpoint (.pt) instead of training"""
    resume: str | None = None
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
    eval_freq: int = 10_000
    """evaluate the deterministic policy every this many steps; the best one is kept"""
    eval_episodes: int = 10
    """episodes per evaluation"""
    checkpoint_freq: int = 50_000
    """write a resumable training checkpoint every this many steps"""
    log_freq: int = 5_000
    """print progress every this many steps"""

    # TD3, with the settings of Fujimoto et al.'s reference code (about twice as fast on a CPU as [400, 300])
    hidden_sizes: tuple[int, ...] = (256, 256)
    """hidden layer sizes of actor and critics"""
    learning_rate: float = 3e-4
    """Adam learning rate of actor and critics"""
    gamma: float = 0.99
    """discount factor"""
    tau: float = 0.005
    """target network Polyak rate"""
    batch_size: int = 256
    """minibatch size of each update"""
    buffer_size: int = 1_000_000
    """replay buffer capacity"""
    exploration_noise: float = 0.1
    """std of the Gaussian exploration noise, as a fraction of the action range"""
    policy_noise: float = 0.2
    """std of the target policy smoothing noise"""
    noise_clip: float = 0.5
    """clip of the target policy smoothing noise"""
    policy_frequency: int = 2
    """delayed policy updates: one actor update per this many critic updates"""


def make_env(env_id: str, seed: int) -> gym.Env:
    """One environment that records episode statistics; its action space is seeded too."""
    env = gym.make(env_id)
    env = gym.wrappers.RecordEpisodeStatistics(env)
    env.action_space.seed(seed)
    return env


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
            x = F.relu(layer(x))
        return self.layers[-1](x).squeeze(-1)


class ReplayBuffer:
    """Uniform replay of (s, a, r, s', terminated), preallocated on the training device."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, device: torch.device):
        self.capacity, self.ptr, self.size = capacity, 0, 0
        self.obs = torch.zeros(capacity, obs_dim, device=device)
        self.next_obs = torch.zeros(capacity, obs_dim, device=device)
        self.actions = torch.zeros(capacity, act_dim, device=device)
        self.rewards = torch.zeros(capacity, device=device)
        self.terminations = torch.zeros(capacity, device=device)

    def add(self, obs, action, reward: float, next_obs, terminated: bool):
        i = self.ptr
        self.obs[i] = torch.as_tensor(obs)
        self.actions[i] = torch.as_tensor(action)
        self.rewards[i] = reward
        self.next_obs[i] = torch.as_tensor(next_obs)
        self.terminations[i] = float(terminated)
        self.ptr = (self.ptr + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int):
        idx = torch.randint(0, self.size, (batch_size,), device=self.obs.device)
        return self.obs[idx], self.actions[idx], self.rewards[idx], self.next_obs[idx], self.terminations[idx]

    def state_dict(self) -> dict:
        n = self.size
        return dict(
            ptr=self.ptr,
            size=n,
            obs=self.obs[:n].cpu(),
            actions=self.actions[:n].cpu(),
            rewards=self.rewards[:n].cpu(),
            next_obs=self.next_obs[:n].cpu(),
            terminations=self.terminations[:n].cpu(),
        )

    def load_state_dict(self, state: dict):
        n = state["size"]
        for key in ("obs", "actions", "rewards", "next_obs", "terminations"):
            getattr(self, key)[:n] = state[key]
        self.ptr, self.size = state["ptr"], n


def expert_checkpoint(actor: Actor, args: Args, env: gym.Env, global_step: int) -> dict:
    """Everything needed to run the expert, in types that `torch.load(..., weights_only=True)` accepts."""
    return {
        "algo": args.algo,
        "env_id": args.env_id,
        "obs_dim": int(np.prod(env.observation_space.shape)),
        "act_dim": int(np.prod(env.action_space.shape)),
        "hidden_sizes": list(args.hidden_sizes),
        "action_low": env.action_space.low.tolist(),
        "action_high": env.action_space.high.tolist(),
        "actor": {k: v.cpu() for k, v in actor.state_dict().items()},
        "training_steps": global_step,
    }


def load_expert(path: str) -> tuple[Actor, dict]:
    """The deterministic expert policy of a checkpoint written by this script."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        low, high = np.array(ckpt["action_low"]), np.array(ckpt["action_high"])
        actor = Actor(ckpt["obs_dim"], ckpt["act_dim"], tuple(ckpt["hidden_sizes"]), low, high)
        actor.load_state_dict(ckpt["actor"])
    except FileNotFoundError:
        sys.exit(f"error: no expert checkpoint at {path}; train one with `python collect_experts.py --env-id ENV`")
    except Exception as e:  # a corrupt file or another program's checkpoint
        sys.exit(f"error: {path} is not an expert checkpoint of collect_experts.py ({type(e).__name__}: {e})")
    return actor.eval(), ckpt


@torch.no_grad()
def evaluate(actor: Actor, env_id: str, seeds: list[int], device: torch.device) -> np.ndarray:
    """True undiscounted return of the deterministic policy, one episode from each reset seed."""
    env = gym.make(env_id)
    returns = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        done, ret = False, 0.0
        while not done:
            action = actor(torch.as_tensor(obs, dtype=torch.float32, device=device)).cpu().numpy()
            obs, reward, terminated, truncated, _ = env.step(action)
            ret += float(reward)
            done = terminated or truncated
        returns.append(ret)
    env.close()
    return np.array(returns)


def train_td3(args: Args, run_dir: str, writer: SummaryWriter, device: torch.device) -> str:
    """TD3 (Fujimoto et al., 2018) on the true reward; returns the path of the best expert checkpoint."""
    env = make_env(args.env_id, args.seed)
    assert isinstance(env.action_space, gym.spaces.Box), "--algo td3 needs a continuous (Box) action space"
    obs_dim, act_dim = int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape))
    low, high = env.action_space.low, env.action_space.high

    actor = Actor(obs_dim, act_dim, args.hidden_sizes, low, high).to(device)
    qf = TwinQ(obs_dim, act_dim, args.hidden_sizes).to(device)
    actor_target = Actor(obs_dim, act_dim, args.hidden_sizes, low, high).to(device)
    qf_target = TwinQ(obs_dim, act_dim, args.hidden_sizes).to(device)
    actor_target.load_state_dict(actor.state_dict())
    qf_target.load_state_dict(qf.state_dict())
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=args.learning_rate)
    qf_optimizer = torch.optim.Adam(qf.parameters(), lr=args.learning_rate)
    rb = ReplayBuffer(min(args.buffer_size, args.total_timesteps), obs_dim, act_dim, device)
    online = list(actor.parameters()) + list(qf.parameters())
    targets = list(actor_target.parameters()) + list(qf_target.parameters())

    start_step, best_return = 0, -math.inf  # best mean return of the deterministic policy at an evaluation
    resume_path = os.path.join(run_dir, "resume.pt")
    best_path = os.path.join(run_dir, "expert.pt")
    if os.path.exists(resume_path):
        state = torch.load(resume_path, map_location=device, weights_only=True)
        for module, key in ((actor, "actor"), (qf, "qf"), (actor_target, "actor_target"), (qf_target, "qf_target")):
            module.load_state_dict(state[key])
        actor_optimizer.load_state_dict(state["actor_optimizer"])
        qf_optimizer.load_state_dict(state["qf_optimizer"])
        rb.load_state_dict(state["buffer"])
        start_step, best_return = state["global_step"], state["best_return"]
        print(f"resumed {run_dir} at step {start_step} (best evaluation so far {best_return:.1f})", flush=True)

    action_low, action_high = (torch.as_tensor(b, dtype=torch.float32, device=device) for b in (low, high))
    action_noise = args.exploration_noise * actor.action_scale
    obs, _ = env.reset(seed=args.seed + start_step)
    recent_returns: list[float] = []
    start_time = window_time = time.time()
    for global_step in range(start_step, args.total_timesteps):
        if global_step < args.learning_starts:
            action = env.action_space.sample()
        else:
            with torch.no_grad():
                a = actor(torch.as_tensor(obs, dtype=torch.float32, device=device))
                action = (a + torch.randn_like(a) * action_noise).clamp(action_low, action_high).cpu().numpy()
        next_obs, reward, terminated, truncated, info = env.step(action)
        # terminated stops bootstrapping; truncated (time limit) does not: the stored next_obs is the real s'
        rb.add(obs, action, float(reward), next_obs, terminated)
        obs = next_obs
        if terminated or truncated:
            episode_return = float(info["episode"]["r"])
            recent_returns = (recent_returns + [episode_return])[-10:]
            writer.add_scalar("charts/episodic_return", episode_return, global_step)
            writer.add_scalar("charts/episodic_length", int(info["episode"]["l"]), global_step)
            obs, _ = env.reset()

        if global_step >= args.learning_starts:
            b_obs, b_actions, b_rewards, b_next_obs, b_terminations = rb.sample(args.batch_size)
            with torch.no_grad():
                noise = (torch.randn_like(b_actions) * args.policy_noise).clamp(-args.noise_clip, args.noise_clip)
                next_actions = (actor_target(b_next_obs) + noise * actor.action_scale).clamp(action_low, action_high)
                next_q = qf_target(b_next_obs, next_actions).min(0).values
                target_q = b_rewards + args.gamma * (1.0 - b_terminations) * next_q
            qf_loss = F.mse_loss(qf(b_obs, b_actions), target_q.expand(2, -1), reduction="none").mean(1).sum()
            qf_optimizer.zero_grad(set_to_none=True)
            qf_loss.backward()
            qf_optimizer.step()

            if global_step % args.policy_frequency == 0:
                actor_loss = -qf(b_obs, actor(b_obs))[0].mean()
                actor_optimizer.zero_grad(set_to_none=True)
                actor_loss.backward()
                actor_optimizer.step()
                with torch.no_grad():
                    torch._foreach_lerp_(targets, online, args.tau)
                if global_step % 1000 < args.policy_frequency:
                    writer.add_scalar("losses/actor_loss", actor_loss.item(), global_step)
            if global_step % 1000 == 0:
                writer.add_scalar("losses/qf_loss", qf_loss.item(), global_step)

        step = global_step + 1
        if step % args.log_freq == 0:
            sps = args.log_freq / (time.time() - window_time)  # over the last log_freq steps
            window_time = time.time()
            eta = (args.total_timesteps - step) / sps
            recent = f"{np.mean(recent_returns):9.1f}" if recent_returns else "      n/a"
            print(
                f"step {step:>9d}/{args.total_timesteps}  SPS {sps:5.0f}  recent return {recent}  "
                f"best eval {best_return:9.1f}  time left {eta / 60:6.1f} min",
                flush=True,
            )
            writer.add_scalar("charts/SPS", sps, step)
        if step % args.eval_freq == 0 or step == args.total_timesteps:
            seeds = list(range(args.seed * 100_000 + step, args.seed * 100_000 + step + args.eval_episodes))
            returns = evaluate(actor, args.env_id, seeds, device)
            writer.add_scalar("eval/return_mean", returns.mean(), step)
            writer.add_scalar("eval/return_std", returns.std(), step)
            if returns.mean() > best_return:
                best_return = float(returns.mean())
                torch.save(expert_checkpoint(actor, args, env, step), best_path)
        if step % args.checkpoint_freq == 0 or step == args.total_timesteps:
            state = {
                "actor": actor.state_dict(),
                "qf": qf.state_dict(),
                "actor_target": actor_target.state_dict(),
                "qf_target": qf_target.state_dict(),
                "actor_optimizer": actor_optimizer.state_dict(),
                "qf_optimizer": qf_optimizer.state_dict(),
                "buffer": rb.state_dict(),
                "global_step": step,
                "best_return": best_return,
            }
            torch.save(state, resume_path + ".tmp")
            os.replace(resume_path + ".tmp", resume_path)  # atomic: a kill mid-write keeps the last checkpoint
    sps = (args.total_timesteps - start_step) / (time.time() - start_time)
    print(f"trained steps {start_step}-{args.total_timesteps} at SPS {sps:.0f}", flush=True)
    env.close()
    return best_path


TRAINERS = {"td3": train_td3}


def record_demonstrations(actor: Actor, env_id: str, seeds: list[int]) -> dict[str, np.ndarray]:
    """Roll out the deterministic expert once from each reset seed and return the demonstration arrays."""
    env = gym.make(env_id)
    keys = ("obs", "actions", "next_obs", "rewards", "terminations", "truncations")
    data: dict[str, list] = {k: [] for k in keys}
    returns, lengths = [], []
    with torch.no_grad():
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            done, ret, length = False, 0.0, 0
            while not done:
                action = actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()
                next_obs, reward, terminated, truncated, _ = env.step(action)
                for key, value in zip(keys, (obs, action, next_obs, reward, terminated, truncated), strict=True):
                    data[key].append(value)
                obs, ret, length = next_obs, ret + float(reward), length + 1
                done = terminated or truncated
            returns.append(ret)
            lengths.append(length)
    env.close()
    return dict(
        obs=np.asarray(data["obs"], dtype=np.float32),
        actions=np.asarray(data["actions"], dtype=np.float32),
        next_obs=np.asarray(data["next_obs"], dtype=np.float32),
        rewards=np.asarray(data["rewards"], dtype=np.float32),
        terminations=np.asarray(data["terminations"], dtype=bool),
        truncations=np.asarray(data["truncations"], dtype=bool),
        episode_returns=np.asarray(returns, dtype=np.float64),
        episode_lengths=np.asarray(lengths, dtype=np.int64),
        episode_seeds=np.asarray(seeds, dtype=np.int64),
    )


def library_versions() -> dict[str, str]:
    import mujoco  # imported here: only its version is needed, and only for the record

    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "torch": torch.__version__,
        "gymnasium": gym.__version__,
        "mujoco": mujoco.__version__,
    }


def refuse_to_overwrite(*paths: str):
    for path in paths:
        if os.path.exists(path):
            sys.exit(f"error: {path} exists; pass --overwrite to replace it, or choose another --output")


if __name__ == "__main__":
    args = tyro.cli(Args)
    output = args.output or f"experts/{args.env_id}.npz"
    ckpt_out = os.path.splitext(output)[0] + ".pt"
    if not args.overwrite:  # re-recording from a checkpoint leaves that checkpoint as it is
        refuse_to_overwrite(output, *([] if args.from_checkpoint else [ckpt_out]))
    torch.set_num_threads(args.torch_threads)
    device = torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")

    if args.from_checkpoint:
        checkpoint_path = args.from_checkpoint
    else:
        run_name = f"{args.env_id}__{args.exp_name}_{args.algo}__{args.seed}__{int(time.time())}"
        run_dir = args.resume or os.path.join(args.runs_dir, run_name)
        if args.resume and not os.path.exists(os.path.join(run_dir, "resume.pt")):
            sys.exit(f"error: {run_dir} holds no resume.pt; give the folder of a run of this script")
        os.makedirs(run_dir, exist_ok=bool(args.resume))  # a new run never writes into an existing folder
        random.seed(args.seed)
        np.random.seed(args.seed)
        torch.manual_seed(args.seed)
        writer = SummaryWriter(run_dir)
        writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in vars(args).items()))
        train_start = time.time()
        checkpoint_path = TRAINERS[args.algo](args, run_dir, writer, device)
        writer.close()
        print(f"training took {(time.time() - train_start) / 60:.1f} min; best checkpoint {checkpoint_path}", flush=True)

    actor, ckpt = load_expert(checkpoint_path)
    if ckpt["env_id"] != args.env_id:
        sys.exit(f"error: {checkpoint_path} is an expert for {ckpt['env_id']}, not --env-id {args.env_id}")
    seeds = list(range(args.demo_seed, args.demo_seed + args.num_episodes))
    demos = record_demonstrations(actor, args.env_id, seeds)
    meta = {
        "env_id": args.env_id,
        "algo": ckpt["algo"],
        "training_steps": ckpt["training_steps"],
        "num_episodes": args.num_episodes,
        "deterministic": True,
        "checkpoint": os.path.basename(ckpt_out),
        "versions": library_versions(),
        "collect_args": asdict(args),
    }
    os.makedirs(os.path.dirname(output) or ".", exist_ok=True)
    np.savez_compressed(output, **demos, meta=np.array(json.dumps(meta)))
    if os.path.abspath(checkpoint_path) != os.path.abspath(ckpt_out):
        shutil.copyfile(checkpoint_path, ckpt_out)
    r = demos["episode_returns"]
    print(f"wrote {output}: {len(r)} episodes, {len(demos['obs'])} transitions, return {r.mean():.2f} +- {r.std():.2f}")
    print(f"expert checkpoint: {ckpt_out}")
