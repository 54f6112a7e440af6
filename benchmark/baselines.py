"""GAIL and AIRL from the `imitation` library, and behaviour cloning, on VLB-IRL's demonstrations and protocol.

The same `.npz` demonstrations (converted to imitation's `Transitions`), the same env ids and env-step budget, and
the same evaluation as the three VLB-IRL scripts: the deterministic policy on the true reward every `--eval-freq`
steps over the demonstrations' first reset seeds, the best of those kept, then a final evaluation of it over 50
episodes; `summary.json` has the VLB-IRL scripts' keys. Needs `requirements-baselines.txt` (benchmark/README.md, "Baselines").

- gail, airl: imitation's BasicRewardNet / BasicShapedRewardNet discriminator and a Stable-Baselines3 generator:
  PPO (`--learner ppo`, imitation's setup), or the paper's own (its Appendix, "Training Details"), GAIL with TD3
  and AIRL with SAC (`--learner td3|sac`), at vlbirl_td3.py's settings for the env. imitation computes their reward
  when a step is taken, so an off-policy learner goes on learning from rewards of discriminators long gone
  (benchmark/stale_rewards.py measures it). AIRL's reward is saved (reward.pt) as its unshaped `reward_test`, the one
  meant to transfer.
- bc: behaviour cloning at its strength (ours, not imitation's defaults): the learner's network sizes on
  observations normalised by the demonstrations' mean and std, MSE on the actions (a tanh output scaled to the
  action box; cross-entropy on discrete actions), Adam, `--bc-steps` gradient steps, the deterministic output. It
  takes no env steps; its checkpoints are picked every `--bc-eval-freq` gradient steps as the others' are.
- airl_transfer: a fresh PPO learner from scratch on the frozen reward of `--reward-checkpoint` (an airl run's
  reward.pt); the counterpart of the VLB-IRL scripts' `--reward-checkpoint`.

    python benchmark/baselines.py --method gail --env-id Hopper-v4 --total-timesteps 100000
"""

import copy
import json
import math
import os

os.environ.setdefault("TQDM_DISABLE", "1")  # imitation's per-round progress bars; our own lines say the same
import random
import signal
import sys
import time
from dataclasses import asdict, dataclass
from importlib.metadata import version
from typing import Annotated, Literal

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro
from torch.utils.tensorboard import SummaryWriter

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmark.reward_agreement import correlation  # noqa: E402  (Pearson's and Spearman's, as for VLB-IRL's reward)
from vlbirl_sac_assistive import EnvError, make_base_env  # noqa: E402  (gymnasium's envs, and Assistive Gym's adapted)
from vlbirl_td3 import Args as TD3Args  # noqa: E402  (the off-policy generators' settings are the TD3 script's)
from vlbirl_td3 import evaluation_seeds, new_run_dir, provenance, resolve_defaults  # noqa: E402  (the VLB-IRL scripts' protocol)

try:
    from imitation.algorithms.adversarial.airl import AIRL
    from imitation.algorithms.adversarial.gail import GAIL
    from imitation.data.types import Transitions
    from imitation.rewards.reward_nets import BasicRewardNet, BasicShapedRewardNet, RewardNet
    from imitation.rewards.reward_wrapper import RewardVecEnvWrapper
    from imitation.util import logger as imitation_logger
    from imitation.util.networks import RunningNorm, training
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv

    MISSING, LIBRARIES = None, {"imitation": version("imitation"), "stable_baselines3": version("stable-baselines3")}
except ImportError as e:  # importing this file still works (its tests skip); running it says what to install
    MISSING = e  # (annotations that name their types are strings, for the same reason)


def shown(text: str, metavar: str):
    """--help's "(default: ...)" for a flag whose default follows from others (tyro would print None)."""
    return tyro.conf.arg(metavar=metavar, help_behavior_hint=f"(default: {text})")


@dataclass
class Args:
    method: Literal["gail", "airl", "bc", "airl_transfer"] = "gail"
    """the baseline"""
    env_id: str = "Hopper-v4"
    """the gymnasium environment id"""
    expert_data: Annotated[str | None, shown("experts/{env-id}.npz", "PATH")] = None
    """the demonstration file, written by collect_experts.py"""
    num_expert_episodes: Annotated[int | None, shown("all", "INT")] = None
    """use only the first this many demonstration episodes"""
    total_timesteps: int = 1_000_000
    """environment steps of the learner (gail, airl, airl_transfer)"""
    seed: int = 1
    """seed of torch, numpy, the envs and the learner"""
    exp_name: Annotated[str | None, shown("the method", "STR")] = None
    """the experiment name, part of the run folder"""
    runs_dir: str = "runs"
    """where run folders runs/{env}__{exp}__{seed}__{time} are made"""
    resume: Annotated[str | None, shown("off", "RUN_DIR")] = None
    """gail, airl: continue a stopped run from its folder's resume.pt, with the run's own settings"""
    checkpoint_freq: int = 20_000
    """gail, airl: write resume.pt (all that --resume needs) every this many env steps, and on SIGTERM"""
    reward_checkpoint: Annotated[str | None, shown("off", "PATH")] = None
    """airl_transfer: the reward.pt of an airl run"""
    torch_threads: int = 1
    """torch CPU threads"""
    learner: Literal["ppo", "td3", "sac"] = "ppo"
    """gail, airl: the generator, PPO (the flags below), or the paper's TD3 (GAIL) or SAC (AIRL) at vlbirl_td3.py's settings"""
    hidden_sizes: Annotated[
        tuple[int, ...] | None, shown("vlbirl_td3.py's [400,300], or [64,64] for bc on discrete actions", "INT [INT ...]")
    ] = None
    """hidden sizes of bc's policy and of the td3 or sac generator's actor and critics (the ppo generator keeps SB3's)"""

    # PPO generator (gail, airl, airl_transfer)
    num_envs: int = 8
    """parallel envs of the PPO learner"""
    num_steps: int = 256
    """PPO steps per env per rollout; one adversarial round is num_envs * num_steps env steps"""
    learning_rate: float = 3e-4
    """PPO Adam learning rate"""
    gamma: float = 0.99
    """discount factor of PPO and of AIRL's shaping with it (TD3 and SAC: vlbirl_td3.py's)"""
    batch_size: int = 64
    """PPO minibatch size"""
    n_epochs: int = 10
    """PPO epochs per rollout"""
    ent_coef: float = 0.0
    """PPO entropy coefficient"""

    # discriminator (gail, airl)
    demo_batch_size: int = 1024
    """expert transitions per discriminator update (and as many of the learner's)"""
    n_disc_updates_per_round: int = 4
    """discriminator updates after each generator round"""

    # behaviour cloning
    bc_steps: int = 30_000
    """bc: Adam steps on the demonstrations (Hopper: the held-out episodes' loss stops falling by 30k)"""
    bc_batch_size: int = 256
    """bc: minibatch size"""
    bc_lr: float = 1e-3
    """bc: Adam learning rate"""
    bc_normalize: bool = True
    """bc: normalise observations by the demonstrations' mean and std"""
    bc_eval_freq: int = 2_000
    """bc: gradient steps between evaluations (and validation losses)"""
    bc_val_episodes: int = 0
    """bc: hold out the last this many demonstration episodes, train on the rest, log the loss on them"""

    # evaluation (the VLB-IRL scripts' protocol)
    eval_freq: int = 10_000
    """evaluate the deterministic policy on the true reward every this many env steps (bc: every epoch)"""
    eval_episodes: int = 10
    """episodes per periodic evaluation, which picks the best checkpoint on starts that the final one never uses"""
    final_eval_episodes: int = 50
    """episodes of the final evaluation of the best checkpoint (from the demonstrations' starts first)"""


def resumed_settings(args_type: type, saved: dict, run_dir: str, description: str):
    """A stopped run's own settings with the command line over them; one line and exit 2 if it changes any but
    --torch-threads (--resume goes on with the settings it started with). Also iq_learn.py's."""
    saved = args_type(**{**saved, "resume": run_dir})
    args = tyro.cli(args_type, default=saved, description=description)
    if changed := [k for k in asdict(saved) if k != "torch_threads" and getattr(args, k) != getattr(saved, k)]:
        flags = ", ".join("--" + k.replace("_", "-") for k in changed)
        fail(f"--resume goes on with the run's own settings; {flags} cannot change (only --torch-threads can)")
    return args


def fail(message: str):
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def load_demos(path: str, env: gym.Env, num_episodes: int | None = None) -> dict[str, np.ndarray]:
    """collect_experts.py's demonstrations (full or compact layout) as arrays with next_obs; the first
    `num_episodes` episodes only, if given."""
    if not os.path.exists(path):
        fail(f"no demonstrations at {path}; make them with `python collect_experts.py --env-id {env.spec.id} --output {path}`")
    with np.load(path, allow_pickle=False) as f:
        data = {k: f[k] for k in f.files}
    if data["obs"].shape[1:] != env.observation_space.shape:
        fail(
            f"{path} holds observations of shape {data['obs'].shape[1:]}, but {env.spec.id} has {env.observation_space.shape}"
        )
    if "next_obs" not in data:  # the compact layout: obs shifted within each episode, then each episode's final_obs
        data["next_obs"] = np.empty_like(data["obs"])
        data["next_obs"][:-1] = data["obs"][1:]
        data["next_obs"][np.cumsum(data["episode_lengths"]) - 1] = data["final_obs"]
    if num_episodes is not None:
        if not 1 <= num_episodes <= len(data["episode_lengths"]):
            fail(f"--num-expert-episodes {num_episodes}: {path} holds {len(data['episode_lengths'])} episodes")
        rows = int(data["episode_lengths"][:num_episodes].sum())  # the run's demonstrations: the first episodes alone
        for k in ("obs", "actions", "next_obs", "rewards", "terminations", "truncations"):
            data[k] = data[k][:rows]
        for k in ("episode_returns", "episode_lengths", "episode_seeds", "episode_success"):
            if k in data:  # the expert's return, the ILE's and the final evaluation's starts: of those episodes
                data[k] = data[k][:num_episodes]
    return data


def load_transitions(path: str, env: gym.Env, num_episodes: int | None = None) -> "tuple[Transitions, dict[str, np.ndarray]]":
    """The demonstrations as imitation's Transitions, and the raw arrays. `dones` are the terminations only: an
    episode cut by the time limit is not done (its value bootstraps)."""
    data = load_demos(path, env, num_episodes)
    acts = data["actions"].astype(np.int64) if isinstance(env.action_space, gym.spaces.Discrete) else data["actions"]
    transitions = Transitions(
        obs=data["obs"],
        acts=acts,
        infos=np.array([{}] * len(acts)),
        next_obs=data["next_obs"],
        dones=data["terminations"].astype(bool),
    )
    return transitions, data


def make_venv(env_id: str, num_envs: int, seed: int) -> "DummyVecEnv":
    venv = DummyVecEnv([lambda: Monitor(gym.make(env_id)) for _ in range(num_envs)])
    venv.seed(seed)
    return venv


@torch.no_grad()
def episode_returns(env_id: str, seeds: list[int], act) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """True return of one episode from each reset seed (action space seeded too), and the episodes' transitions with,
    per episode, its task success (Assistive Gym's info["task_success"] at its end; NaN where the env reports none)."""
    env = make_base_env(env_id)
    returns, successes, steps = [], [], {"obs": [], "actions": [], "next_obs": [], "rewards": [], "terminations": []}
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        done, ret = False, 0.0
        while not done:
            action = act(obs, env)
            next_obs, reward, terminated, truncated, info = env.step(action)
            for key, val in zip(steps, (obs, action, next_obs, float(reward), terminated), strict=True):
                steps[key].append(val)
            ret, obs, done = ret + float(reward), next_obs, terminated or truncated
        returns.append(ret)
        successes.append(float(info.get("task_success", math.nan)))
    env.close()
    return np.array(returns), {**{k: np.array(v) for k, v in steps.items()}, "task_success": np.array(successes)}


def task_success_mean(steps: dict[str, np.ndarray]) -> float | None:
    """The share of episodes that reached Assistive Gym's goal; None where the env reports no task success."""
    return None if np.isnan(steps["task_success"]).all() else float(steps["task_success"].mean())


def reward_agreement(reward_net: "RewardNet", transitions: list[dict[str, np.ndarray]]) -> dict:
    """The learned reward against the true reward over the given transitions together: Pearson and Spearman."""
    obs, actions, next_obs, true, dones = (
        np.concatenate([t[k] for t in transitions]) for k in ("obs", "actions", "next_obs", "rewards", "terminations")
    )
    learned = reward_net.predict(obs, actions, next_obs, dones.astype(bool))
    return {
        "reward_pearson": correlation(learned, true),
        "reward_spearman": correlation(learned, true, rank=True),
        "reward_transitions": len(true),
    }


AIRL_REWARD_HIDDEN = (32,)  # BasicShapedRewardNet's default reward_hid_sizes, given to it explicitly below


def save_reward(path: str, reward_net: "BasicShapedRewardNet", args: Args):
    """AIRL's unshaped reward_test (the base net of its shaped reward), loadable with weights_only=True."""
    torch.save({"reward_net": reward_net.base.state_dict(), "args": asdict(args)}, path)


def load_reward(path: str, venv, env_id: str) -> "RewardNet":
    if not path or not os.path.exists(path):
        fail(f"--reward-checkpoint {path} does not exist; give the reward.pt of an airl run of this script")
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    if ckpt["args"]["env_id"] != env_id:
        fail(f"--reward-checkpoint {path} holds a reward learned on {ckpt['args']['env_id']}, not on {env_id}")
    base = BasicRewardNet(
        venv.observation_space, venv.action_space, hid_sizes=AIRL_REWARD_HIDDEN, normalize_input_layer=RunningNorm
    )
    base.load_state_dict(ckpt["reward_net"])
    return base.eval().requires_grad_(False)


REPLAY_KEYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")  # SB3's ReplayBuffer


def adversarial_state(learner: "PPO | TD3 | SAC", trainer: "GAIL | AIRL") -> dict:
    """What an adversarial run has learned, loadable with weights_only=True: the generator's networks and optimizers
    (SAC's temperature too), its env steps and replay buffer, the discriminator and its optimizer, and the random
    streams (python's, numpy's global one, which SB3 samples its batches and TD3's noise from, and torch's)."""
    state = {"learner": learner.get_parameters(), "num_timesteps": learner.num_timesteps}
    if isinstance(learner, SAC):
        state["log_ent_coef"] = learner.log_ent_coef.detach().clone()
    if (rb := getattr(learner, "replay_buffer", None)) is not None:
        rows = rb.buffer_size if rb.full else rb.pos
        state.update(buffer={k: torch.as_tensor(getattr(rb, k)[:rows]) for k in REPLAY_KEYS}, buffer_pos=rb.pos)
    numpy_rng = np.random.get_state(legacy=False)
    numpy_rng["state"]["key"] = numpy_rng["state"]["key"].tolist()
    rng = {"python": json.dumps(random.getstate()), "numpy": json.dumps(numpy_rng), "torch": torch.get_rng_state()}
    return {**state, "disc": trainer._reward_net.state_dict(), "disc_optimizer": trainer._disc_opt.state_dict(), "rng": rng}


def load_adversarial_state(learner: "PPO | TD3 | SAC", trainer: "GAIL | AIRL", state: dict):
    learner.set_parameters(state["learner"], exact_match=True)
    learner.num_timesteps = state["num_timesteps"]  # past learning_starts: no second random phase
    if isinstance(learner, SAC):
        with torch.no_grad():
            learner.log_ent_coef.copy_(state["log_ent_coef"])
    if "buffer" in state:
        rb = learner.replay_buffer
        for k in REPLAY_KEYS:
            getattr(rb, k)[: len(state["buffer"][k])] = state["buffer"][k].numpy()
        rb.pos, rb.full = state["buffer_pos"], len(state["buffer"]["actions"]) == rb.buffer_size
    trainer._reward_net.load_state_dict(state["disc"])
    trainer._disc_opt.load_state_dict(state["disc_optimizer"])
    python_rng, numpy_rng = json.loads(state["rng"]["python"]), json.loads(state["rng"]["numpy"])
    random.setstate((python_rng[0], tuple(python_rng[1]), python_rng[2]))
    numpy_rng["state"]["key"] = np.array(numpy_rng["state"]["key"], dtype=np.uint32)
    np.random.set_state(numpy_rng)
    torch.set_rng_state(state["rng"]["torch"])


class BCPolicy(nn.Module):
    """Behaviour cloning's policy: an MLP on observations normalised by the demonstrations' statistics; a tanh output
    scaled to the action box (continuous), or one logit per action (discrete)."""

    def __init__(self, obs: np.ndarray, space: gym.Space, hidden: tuple[int, ...], normalize: bool):
        super().__init__()
        self.discrete = isinstance(space, gym.spaces.Discrete)
        out = int(space.n) if self.discrete else space.shape[0]
        sizes = [obs.shape[1], *hidden, out]
        layers = [m for i in range(len(sizes) - 1) for m in (nn.Linear(sizes[i], sizes[i + 1]), nn.ReLU())]
        self.net = nn.Sequential(*layers[:-1])
        mean, std = (obs.mean(0), obs.std(0) + 1e-6) if normalize else (np.zeros(obs.shape[1]), np.ones(obs.shape[1]))
        self.register_buffer("obs_mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("obs_std", torch.as_tensor(std, dtype=torch.float32))
        if not self.discrete:
            self.register_buffer("action_scale", torch.as_tensor((space.high - space.low) / 2.0, dtype=torch.float32))
            self.register_buffer("action_bias", torch.as_tensor((space.high + space.low) / 2.0, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Continuous: the action; discrete: the logits."""
        out = self.net((obs - self.obs_mean) / self.obs_std)
        return out if self.discrete else torch.tanh(out) * self.action_scale + self.action_bias

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action: the output itself, or the most likely action."""
        out = self(torch.as_tensor(obs, dtype=torch.float32))
        return out.argmax(-1).numpy() if self.discrete else out.numpy()


def bc_loss(policy: BCPolicy, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Mean squared error on the actions (continuous), or cross-entropy on the expert's actions (discrete)."""
    if policy.discrete:
        return F.cross_entropy(policy(obs), actions.long())
    return F.mse_loss(policy(obs), actions)


def make_learner(args: Args, venv, off_policy: bool, frozen: "RewardNet | None") -> "PPO | TD3 | SAC":
    """PPO with the flags' settings (on the frozen reward for airl_transfer), or the paper's off-policy generator with
    vlbirl_td3.py's settings for the env: its network, learning rate, discount, minibatch, buffer, random steps,
    exploration and target noise, and its 1000 gradient steps after each 1000 env steps."""
    if not off_policy:
        venv = RewardVecEnvWrapper(venv, frozen.predict_processed) if frozen is not None else venv
        return PPO(
            "MlpPolicy", venv, n_steps=args.num_steps, batch_size=args.batch_size, n_epochs=args.n_epochs,
            learning_rate=args.learning_rate, gamma=args.gamma, ent_coef=args.ent_coef, seed=args.seed, device="cpu",
        )  # fmt: skip
    td3 = resolve_defaults(TD3Args(env_id=args.env_id, total_timesteps=args.total_timesteps))
    common = dict(
        learning_rate=td3.learning_rate, buffer_size=td3.buffer_size, learning_starts=td3.learning_starts,
        batch_size=td3.batch_size, tau=td3.tau, gamma=td3.gamma, train_freq=(td3.rollout_steps, "step"),
        gradient_steps=td3.gradient_steps, policy_kwargs={"net_arch": list(args.hidden_sizes or td3.hidden_sizes)},
        seed=args.seed, device="cpu",
    )  # fmt: skip
    if args.learner == "sac":
        return SAC("MlpPolicy", venv, **common)
    dims = venv.action_space.shape[0]  # SB3 adds the noise to actions scaled to [-1, 1], as vlbirl_td3.py's units
    noise = NormalActionNoise(np.zeros(dims), np.full(dims, td3.exploration_noise))
    return TD3(
        "MlpPolicy", venv, action_noise=noise, policy_delay=td3.policy_frequency, target_policy_noise=td3.policy_noise,
        target_noise_clip=td3.noise_clip, **common,
    )  # fmt: skip


if __name__ == "__main__":
    args, resume = tyro.cli(Args, description=__doc__.splitlines()[0]), None
    if args.resume:  # the stopped run's own settings; what it had learned is loaded once its networks are made
        if not os.path.exists(path := os.path.join(args.resume, "resume.pt")):
            fail(f"--resume {args.resume} holds no resume.pt; give the folder of a stopped gail or airl run of this script")
        if os.path.exists(os.path.join(args.resume, "summary.json")):
            fail(f"{args.resume} has finished (its summary.json is there): nothing to resume")
        resume = torch.load(path, weights_only=True)
        if resume["args"].keys() != Args.__dataclass_fields__.keys():
            fail(
                f"{args.resume} was made by another version of baselines.py: resume it at {resume['provenance']['git_commit']}"
            )
        args = resumed_settings(Args, resume["args"], args.resume, __doc__.splitlines()[0])
    if MISSING and args.method != "bc":
        fail(
            f"the baselines need imitation and stable-baselines3 ({MISSING}): "
            'install them as benchmark/README.md ("Baselines") says'
        )
    args.expert_data = args.expert_data or f"experts/{args.env_id}.npz"
    args.exp_name = args.exp_name or args.method
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.torch_threads)
    try:
        probe = make_base_env(args.env_id)
    except EnvError as e:
        fail(str(e))
    except gym.error.Error as e:
        fail(f"cannot make --env-id {args.env_id}: {e}")
    off_policy = args.method in ("gail", "airl") and args.learner != "ppo"
    if args.method == "airl" and args.learner == "td3":
        fail("AIRL's discriminator needs the generator's log-probabilities; TD3's policy is deterministic: --learner sac")
    if off_policy and not isinstance(probe.action_space, gym.spaces.Box):
        fail(f"--learner {args.learner} needs continuous actions; {args.env_id} has {probe.action_space}: --learner ppo")
    if args.hidden_sizes is not None and ((args.method != "bc" and not off_policy) or min(args.hidden_sizes, default=0) < 1):
        fail("--hidden-sizes takes sizes of at least 1, for bc's policy or a td3 or sac generator (ppo keeps SB3's [64,64])")
    if args.method == "bc":  # behaviour cloning needs neither imitation nor an env to train in
        data = load_demos(args.expert_data, probe, args.num_expert_episodes)
    else:
        demos, data = load_transitions(args.expert_data, probe, args.num_expert_episodes)
        venv = make_venv(args.env_id, 1 if off_policy else args.num_envs, args.seed)
        frozen = load_reward(args.reward_checkpoint, venv, args.env_id) if args.method == "airl_transfer" else None
    batch = args.bc_batch_size if args.method == "bc" else args.demo_batch_size
    if args.method != "airl_transfer" and batch > len(data["obs"]):
        fail(f"{args.expert_data} holds {len(data['obs'])} transitions, fewer than a batch ({batch}): use more demonstrations")

    run_dir = args.resume or new_run_dir(args)[1]  # made, never an existing one, as the VLB-IRL scripts' are
    # on resume, TensorBoard drops what the stopped run logged after its resume.pt, and goes on from there
    writer = SummaryWriter(run_dir, purge_step=resume["global_step"] + 1 if resume else None)
    writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in vars(args).items()))

    # the VLB-IRL scripts' evaluation starts: selection apart from the final evaluation, ILE on the demos' starts
    final_seeds, selection_seeds, ile_seeds = evaluation_seeds(data["episode_seeds"], args)
    expert_returns = data["episode_returns"].astype(np.float64)

    def ile(returns: np.ndarray) -> float:
        n = min(len(returns), len(expert_returns))
        return float(np.linalg.norm(expert_returns[:n] - returns[:n]))

    if args.method == "bc":  # the first episodes train, the last --bc-val-episodes only measure
        if not 0 <= args.bc_val_episodes < len(data["episode_lengths"]):
            fail(f"--bc-val-episodes {args.bc_val_episodes}: {args.expert_data} holds {len(data['episode_lengths'])} episodes")
        split = int(data["episode_lengths"][: len(data["episode_lengths"]) - args.bc_val_episodes].sum())
        bc_obs, bc_actions = (torch.as_tensor(data[k], dtype=torch.float32) for k in ("obs", "actions"))
        discrete = isinstance(probe.action_space, gym.spaces.Discrete)
        hidden = args.hidden_sizes or ((64, 64) if discrete else TD3Args.hidden_sizes)
        policy = BCPolicy(data["obs"][:split], probe.action_space, hidden, args.bc_normalize)
        bc_optimizer = torch.optim.Adam(policy.parameters(), lr=args.bc_lr)
        reward_net = None
    else:
        learner = make_learner(args, venv, off_policy, frozen)
        policy = learner.policy
        if args.method in ("gail", "airl"):
            spaces = (venv.observation_space, venv.action_space)
            if args.method == "gail":
                disc = BasicRewardNet(*spaces, normalize_input_layer=RunningNorm)
            else:
                disc = BasicShapedRewardNet(
                    *spaces,
                    reward_hid_sizes=AIRL_REWARD_HIDDEN,
                    discount_factor=learner.gamma,
                    normalize_input_layer=RunningNorm,
                )
            trainer = (GAIL if args.method == "gail" else AIRL)(
                demonstrations=demos,
                demo_batch_size=args.demo_batch_size,
                venv=venv,
                gen_algo=learner,
                reward_net=disc,
                n_disc_updates_per_round=args.n_disc_updates_per_round,
                gen_train_timesteps=learner.train_freq.frequency if off_policy else None,  # PPO's: one rollout
                custom_logger=imitation_logger.configure(os.path.join(run_dir, "imitation"), format_strs=[]),
                allow_variable_horizon=True,  # Hopper and LunarLander end early; imitation refuses that otherwise
            )
            reward_net = trainer.reward_test  # GAIL: its discriminator's reward; AIRL: the unshaped base reward
        else:
            reward_net = frozen

    def act(obs, env):
        return policy.act(obs) if args.method == "bc" else policy.predict(obs, deterministic=True)[0]

    best_return, best_state, best_step = -math.inf, copy.deepcopy(policy.state_dict()), 0
    run_provenance, resumed_at, wall_time_before = {**provenance(), **({} if args.method == "bc" else LIBRARIES)}, [], 0.0
    if resume:  # everything resume.pt holds back in place; the generator goes on from a new episode
        load_adversarial_state(learner, trainer, resume)
        best_return, best_state, best_step = resume["best_return"], resume["best_state"], resume["best_step"]
        run_provenance, wall_time_before = resume["provenance"], resume["wall_time_s"]
        resumed_at = [*resume["resumed_at"], resume["global_step"]]
        venv.seed(args.seed + resume["global_step"])
        print(f"resumed {run_dir} at step {resume['global_step']} of {args.total_timesteps}", flush=True)
    start_time = time.time() - wall_time_before

    def evaluate_now(step: int):
        global best_return, best_state, best_step
        returns, _ = episode_returns(args.env_id, selection_seeds, act)
        writer.add_scalar("eval/return_mean", returns.mean(), step)
        writer.add_scalar("eval/return_std", returns.std(), step)
        writer.add_scalar("eval/ile", ile(episode_returns(args.env_id, ile_seeds, act)[0]), step)
        print(f"step {step:>8d}  eval return {returns.mean():9.2f} +- {returns.std():7.2f}", flush=True)
        if returns.mean() > best_return:
            best_return, best_state, best_step = float(returns.mean()), copy.deepcopy(policy.state_dict()), step

    if args.method == "bc":  # its steps are gradient steps; it takes no env steps
        for step in range(1, args.bc_steps + 1):
            idx = torch.randint(0, split, (args.bc_batch_size,))
            loss = bc_loss(policy, bc_obs[idx], bc_actions[idx])
            bc_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            bc_optimizer.step()
            if step % args.bc_eval_freq == 0 or step == args.bc_steps:
                writer.add_scalar("losses/bc_loss", loss.item(), step)
                if args.bc_val_episodes:
                    with torch.no_grad():
                        val_loss = bc_loss(policy, bc_obs[split:], bc_actions[split:]).item()
                    writer.add_scalar("losses/bc_val_loss", val_loss, step)
                    print(f"step {step:>8d}  bc loss {loss.item():.5f}  validation loss {val_loss:.5f}", flush=True)
                evaluate_now(step)
        global_step = 0
    elif args.method in ("gail", "airl"):
        round_steps = trainer.gen_train_timesteps
        if args.total_timesteps < round_steps:
            fail(f"--total-timesteps {args.total_timesteps} is below one adversarial round of {round_steps} env steps")
        rounds, first_round = args.total_timesteps // round_steps, resume["global_step"] // round_steps if resume else 0
        next_eval, next_checkpoint = (
            (resume["next_eval"], resume["next_checkpoint"]) if resume else (args.eval_freq, args.checkpoint_freq)
        )

        def save_resume(global_step: int):
            """resume.pt: all that --resume needs to go on from the end of the round at global_step."""
            state = {**adversarial_state(learner, trainer), "global_step": global_step, "next_eval": next_eval}
            state.update(next_checkpoint=next_checkpoint, best_return=best_return, best_state=best_state, best_step=best_step)
            state.update(wall_time_s=time.time() - start_time, resumed_at=resumed_at, args=asdict(args))
            torch.save({**state, "provenance": run_provenance}, os.path.join(run_dir, "resume.pt.tmp"))
            os.replace(os.path.join(run_dir, "resume.pt.tmp"), os.path.join(run_dir, "resume.pt"))

        sigterm = []  # SIGTERM (`timeout`, Slurm, the grid's submitit checkpoint) from here on: resume.pt at the next round
        signal.signal(signal.SIGTERM, lambda signum, frame: sigterm.append(signum))
        for r in range(first_round, rounds):  # imitation's `train`, a round at a time
            if sigterm:  # the round before has ended whole: resume.pt goes on from here, as from a periodic one
                save_resume(r * round_steps)
                print(f"SIGTERM at step {r * round_steps}: `python {sys.argv[0]} --resume {run_dir}` goes on", file=sys.stderr)
                sys.exit(143)
            trainer.train_gen(round_steps)
            for _ in range(args.n_disc_updates_per_round):
                with training(trainer.reward_train):
                    trainer.train_disc()
            trainer.logger.dump(trainer._global_step)
            global_step = (r + 1) * round_steps
            if global_step >= next_eval or r + 1 == rounds:
                next_eval += args.eval_freq
                evaluate_now(global_step)
            if global_step >= next_checkpoint and r + 1 < rounds:
                next_checkpoint += args.checkpoint_freq
                save_resume(global_step)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # from here, --resume of the last resume.pt redoes the end
    else:  # airl_transfer: PPO alone on the frozen reward, evaluated as the others
        global_step = 0
        while global_step < args.total_timesteps:
            chunk = min(args.eval_freq, args.total_timesteps - global_step)
            learner.learn(chunk, reset_num_timesteps=False)
            global_step = learner.num_timesteps
            evaluate_now(global_step)
    wall = time.time() - start_time

    # Final evaluation of the best checkpoint over 50 episodes, and the learned reward against the true one
    policy.load_state_dict(best_state)
    returns, learner_steps = episode_returns(args.env_id, final_seeds, act)
    random_returns, random_steps = episode_returns(args.env_id, final_seeds, lambda obs, env: env.action_space.sample())
    expert_steps = {k: data[k] for k in ("obs", "actions", "next_obs", "rewards", "terminations")}
    agreement = (
        reward_agreement(reward_net, [expert_steps, random_steps, learner_steps])
        if reward_net is not None
        else {"reward_pearson": None, "reward_spearman": None, "reward_transitions": 0}
    )
    torch.save({"policy": best_state, "global_step": best_step, "args": asdict(args)}, os.path.join(run_dir, "best.pt"))
    if args.method == "airl":
        save_reward(os.path.join(run_dir, "reward.pt"), trainer._reward_net, args)
    expert_mean, random_mean = float(expert_returns.mean()), float(random_returns.mean())
    summary = {
        "env_id": args.env_id,
        "seed": args.seed,
        "total_timesteps": global_step,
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
        **agreement,
        "sps": global_step / wall if wall > 0 else 0.0,
        "wall_time_s": wall,
        "resumed_at": resumed_at,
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
