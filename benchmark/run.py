"""Benchmark (not a test): VLB-IRL learning runs from the shipped demonstrations, printed as one markdown table.

    python benchmark/run.py --script vlbirl_td3.py --envs InvertedPendulum-v4 Hopper-v4 --steps 30000 100000
    python benchmark/run.py --script vlbirl_ppo.py --envs LunarLander-v3 --steps 300000 --demos optimal noisy
    python benchmark/run.py --script vlbirl_ppo.py --envs LunarLander-v3 --steps 300000 --extra="--mean-coef 0"

Each run writes its runs/ folder and summary.json (under --runs-dir). A run whose summary already exists there with
the same effective arguments (the script's defaults with the given flags, as its summary.json records them) is read
instead of run again, and a run of them that was stopped goes on from its resume.pt (--resume): a stopped benchmark
resumes, and a change of a default is never mistaken for the old one. A flag that is newer than a run counts there
as at the setting that did what the run did (BEFORE_FLAG), or else at its default (a new flag's default is then the
old behaviour). A flag that was removed since a run matches only at the setting that today's code always does
(AFTER_REMOVAL); a run made with any other setting of it is never read as a run of today's code.
"""

import glob
import importlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np
import torch
import tyro

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass
class Args:
    script: str = "vlbirl_td3.py"
    """the VLB-IRL script"""
    envs: list[str] = field(default_factory=lambda: ["InvertedPendulum-v4", "Hopper-v4"])
    """environments, learned from experts/{env}.npz (optimal) or experts/{env}-noisy.npz (noisy)"""
    steps: list[int] = field(default_factory=lambda: [30_000, 100_000])
    """env steps of each environment's runs (one number per env)"""
    demos: list[Literal["optimal", "noisy"]] = field(default_factory=lambda: ["optimal"])
    """which demonstrations"""
    seeds: list[int] = field(default_factory=lambda: [1])
    """seeds"""
    runs_dir: str = "runs/benchmark"
    """where the runs' folders go"""
    extra: str = ""
    """extra flags for the script, given with an equals sign: --extra="--mean-coef 0" """


IGNORED = ("exp_name", "runs_dir", "resume", "checkpoint_freq", "progress_freq")  # where and how a run is kept and shown
BEFORE_FLAG = {"absorbing_reward": "learned", "irl_warmup": 0}  # what a flag's setting was, in effect, before it existed
# a removed flag: the one setting that today's code does (cudnn's deterministic kernels play no part on the CPU)
AFTER_REMOVAL = {"mean_penalty": "each", "torch_deterministic": True}


def effective_args(script: str, flags: list[str]) -> tuple[dict, dict]:
    """The arguments the script will run with (its Args defaults, and per-env defaults, with these flags), and its
    Args defaults as they stand."""
    sys.path.insert(0, ROOT)
    module = importlib.import_module(os.path.splitext(script)[0])
    args = tyro.cli(module.Args, args=flags)
    if hasattr(module, "resolve_defaults"):
        args = module.resolve_defaults(args)
    return as_json(args), as_json(module.Args())


def as_json(args) -> dict:
    """Args as summary.json records them, less where the run is written."""
    return {k: v for k, v in json.loads(json.dumps(asdict(args))).items() if k not in IGNORED}


def same_run(ran: dict, wanted: dict, defaults: dict) -> bool:
    """Whether a run's recorded Args are the wanted ones."""
    ran = {k: v for k, v in ran.items() if k not in IGNORED}
    ran |= {k: BEFORE_FLAG.get(k, defaults[k]) for k in wanted.keys() - ran.keys()}  # flags newer than the run
    for k in ran.keys() - wanted.keys():  # flags removed since the run
        if k not in AFTER_REMOVAL or ran.pop(k) != AFTER_REMOVAL[k]:
            return False
    return ran == wanted


def find_summary(runs_dir: str, wanted: dict, defaults: dict) -> dict | None:
    for path in sorted(glob.glob(os.path.join(ROOT, runs_dir, "*", "summary.json"))):
        with open(path) as f:
            s = json.load(f)
        if same_run(s["args"], wanted, defaults):
            return {**s, "run_dir": os.path.dirname(path)}
    return None


def find_stopped(runs_dir: str, wanted: dict, defaults: dict) -> str | None:
    """The newest run folder of these Args that stopped before its end: a resume.pt of them, and no summary.json of
    them (a run taken on from a shorter budget with --resume still holds the shorter one's)."""
    for path in sorted(glob.glob(os.path.join(ROOT, runs_dir, "*", "resume.pt")), key=os.path.getmtime, reverse=True):
        summary = os.path.join(os.path.dirname(path), "summary.json")
        if not same_run(torch.load(path, map_location="cpu", mmap=True, weights_only=True)["args"], wanted, defaults):
            continue
        if os.path.exists(summary):
            with open(summary) as f:
                if same_run(json.load(f)["args"], wanted, defaults):
                    continue
        return os.path.dirname(path)
    return None


def last_eval(run_dir: str) -> float:
    """The run's last periodic evaluation (a run that collapses ends far below its best)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    acc.Reload()
    return acc.Scalars("eval/return_mean")[-1].value


def stop(signum, frame):
    """Ctrl-C: one line, not a traceback; the run under way has written its resume.pt every --checkpoint-freq steps."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C while the run under way stops: ignored
    print(f"\nstopped; `python {' '.join(sys.argv)}` goes on: finished runs are read, a stopped one resumes", file=sys.stderr)
    raise SystemExit(130)


if __name__ == "__main__":
    args = tyro.cli(Args)
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # left ignored in a shell's background job
        signal.signal(signal.SIGINT, stop)
    if len(args.steps) != len(args.envs):
        sys.exit("error: --steps needs one number per --envs")
    rows = []
    for env_id, steps in zip(args.envs, args.steps, strict=True):
        for kind in args.demos:
            demos = f"experts/{env_id}{'-noisy' if kind == 'noisy' else ''}.npz"
            for seed in args.seeds:
                flags = ["--env-id", env_id, "--expert-data", demos, "--seed", str(seed), "--total-timesteps", str(steps)]
                flags += args.extra.split()
                wanted = effective_args(args.script, flags)
                summary = find_summary(args.runs_dir, *wanted)
                if summary is None:
                    cmd = [sys.executable, args.script, *flags, "--exp-name", f"bench_{kind}", "--runs-dir", args.runs_dir]
                    if stopped := find_stopped(args.runs_dir, *wanted):
                        cmd = [sys.executable, args.script, "--resume", stopped]  # goes on with the run's own settings
                    print("$", " ".join(cmd), flush=True)
                    start = time.time()
                    env = {**os.environ, "PYTHONWARNINGS": "ignore::DeprecationWarning"}
                    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
                    if proc.returncode != 0:
                        sys.exit(f"failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
                    run_dir = next(line for line in proc.stdout.splitlines() if line.startswith("run folder: "))[12:]
                    path = os.path.join(ROOT, run_dir, "summary.json")
                    with open(path) as f:
                        summary = json.load(f)
                    summary["benchmark_wall_min"] = (time.time() - start) / 60
                    with open(path, "w") as f:
                        json.dump(summary, f, indent=2)
                    summary["run_dir"] = os.path.dirname(path)
                rows.append((kind, summary))

    print(f"\n`{args.script}` {args.extra}\n")
    columns = ["env", "demos", "seed", "steps", "return (final eval)", "best eval", "last eval", "expert", "random"]
    print("| " + " | ".join([*columns, "normalized", "ILE", "SPS", "wall"]) + " |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for kind, s in rows:
        print(
            f"| {s['env_id']} | {kind} | {s['seed']} | {s['total_timesteps']:,} | {s['eval_return_mean']:.1f} +- "
            f"{s['eval_return_std']:.1f} ({s['final_eval_episodes']} ep.) | {s['best_eval_return']:.1f} | "
            f"{last_eval(s['run_dir']):.1f} | {s['expert_return_mean']:.1f} | {s['random_return_mean']:.1f} | "
            f"{s['normalized_score']:.3f} | {s['ile']:.1f} | {s['sps']:.0f} | {s['wall_time_s'] / 60:.1f} min |"
        )

    groups: dict[tuple[str, str], list[dict]] = {}
    for kind, s in rows:
        groups.setdefault((s["env_id"], kind), []).append(s)
    print("\n| env | demos | seeds | return, mean +- std over seeds | normalized score, mean +- std |")
    print("| --- | --- | --- | --- | --- |")
    for (env_id, kind), runs in groups.items():
        ret, norm = np.array([r["eval_return_mean"] for r in runs]), np.array([r["normalized_score"] for r in runs])
        stats = f"{ret.mean():.1f} +- {ret.std():.1f} | {norm.mean():.3f} +- {norm.std():.3f}"
        print(f"| {env_id} | {kind} | {len(runs)} | {stats} |")
