"""The paper's comparison as one command: methods x environments x demonstrations (optimal, noisy) x seeds.

Each cell is one run of a VLB-IRL script or of benchmark/baselines.py, in its own folder
`{out}/runs/{env}/{demos}/{method}/seed{n}/`, with its log (log.txt) and the run folder that writes summary.json.
A cell whose summary.json exists is skipped, so an interrupted grid resumes where it stopped; a cell whose run
failed or was stopped is run again in a new run folder beside the old one (nothing is deleted). The transfer
methods train a fresh learner on the frozen reward of the same cell's vlbirl (best.pt) or airl (reward.pt) run.
At the end it runs `python benchmark/aggregate.py --grid {out} --out {tables}` for the tables and plots.

    python benchmark/grid.py --budget reduced --jobs 2      # this machine, 2 CPU cores
    python benchmark/grid.py --budget full                  # the paper's 1M env steps
"""

import glob
import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Literal

import torch
import tyro

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
METHODS = ("vlbirl", "gail", "airl", "bc", "vlbirl_transfer", "airl_transfer")
DEPENDS = {"vlbirl_transfer": "vlbirl", "airl_transfer": "airl"}
BUDGETS = {  # env steps per run; the reduced one runs in about two hours on 2 CPU cores (README, "Benchmark grid")
    "reduced": {"InvertedPendulum-v4": 15_000, "Hopper-v4": 25_000, "LunarLander-v3": 150_000},
    "full": {"InvertedPendulum-v4": 1_000_000, "Hopper-v4": 1_000_000, "LunarLander-v3": 1_000_000},
}
EVAL_FREQ = {"reduced": 5_000, "full": 10_000}


@dataclass
class Args:
    budget: Literal["reduced", "full"] = "reduced"
    """env steps per run: the paper's (full) or what 2 CPU cores run in about two hours (reduced)"""
    envs: list[str] = field(default_factory=lambda: ["InvertedPendulum-v4", "Hopper-v4", "LunarLander-v3"])
    """environment ids; others need --steps"""
    demos: list[Literal["optimal", "noisy"]] = field(default_factory=lambda: ["optimal", "noisy"])
    """demonstration kinds: experts/{env}.npz and experts/{env}-noisy.npz"""
    methods: list[str] = field(default_factory=lambda: list(METHODS))
    """methods, of vlbirl gail airl bc vlbirl_transfer airl_transfer"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3])
    """seeds of each cell"""
    steps: int | None = None
    """env steps of every run (default: the budget's per env)"""
    jobs: int = 1
    """runs at a time (one torch thread each)"""
    out: str = "benchmark/results/grid"
    """the grid's folder"""
    tables: str = "benchmark/results"
    """where benchmark/aggregate.py writes the tables and plots at the end"""
    dry_run: bool = False
    """print the commands of the cells left to run, and run nothing"""


def script_for(env_id: str) -> str:
    """The VLB-IRL script of an env: PPO for discrete actions, SAC for Assistive Gym, TD3 otherwise."""
    if env_id.startswith("LunarLander") or env_id.startswith("CartPole") or env_id.startswith("Acrobot"):
        return "vlbirl_ppo.py"
    if any(name in env_id for name in ("Feeding", "BedBathing", "ScratchItch", "Drinking", "Dressing", "ArmManipulation")):
        return "vlbirl_sac_assistive.py"
    return "vlbirl_td3.py"


def cell_dir(out: str, env_id: str, demos: str, method: str, seed: int) -> str:
    return os.path.join(out, "runs", env_id, demos, method, f"seed{seed}")


def finished(cell: str) -> str | None:
    """The newest summary.json of a cell's runs, or None."""
    summaries = sorted(glob.glob(os.path.join(cell, "*", "summary.json")), key=os.path.getmtime)
    return summaries[-1] if summaries else None


def command(args: Args, env_id: str, demos: str, method: str, seed: int, steps: int) -> list[str] | None:
    """The cell's command line; None while the run it transfers a reward from has not finished."""
    data = f"experts/{env_id}{'' if demos == 'optimal' else '-noisy'}.npz"
    cell = cell_dir(args.out, env_id, demos, method, seed)
    common = ["--env-id", env_id, "--expert-data", data, "--total-timesteps", str(steps), "--seed", str(seed)]
    common += ["--runs-dir", cell, "--exp-name", method, "--eval-freq", str(EVAL_FREQ[args.budget])]
    if method in DEPENDS:
        source = finished(cell_dir(args.out, env_id, demos, DEPENDS[method], seed))
        if source is None:
            return None
        reward = os.path.join(os.path.dirname(source), "best.pt" if method == "vlbirl_transfer" else "reward.pt")
        common += ["--reward-checkpoint", reward]
    if method in ("vlbirl", "vlbirl_transfer"):
        return [sys.executable, script_for(env_id), *common]
    return [sys.executable, "benchmark/baselines.py", "--method", method, *common]


def machine() -> dict:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "cuda": torch.cuda.is_available(),
    }


if __name__ == "__main__":
    args = tyro.cli(Args)
    unknown = sorted(set(args.methods) - set(METHODS))
    if unknown:
        sys.exit(f"error: unknown --methods {' '.join(unknown)}; choose from {' '.join(METHODS)}")
    missing = [e for e in args.envs if args.steps is None and e not in BUDGETS[args.budget]]
    if missing:
        sys.exit(f"error: no {args.budget} budget for {' '.join(missing)}; give --steps")
    for env_id in args.envs:
        for demos in args.demos:
            data = os.path.join(REPO, f"experts/{env_id}{'' if demos == 'optimal' else '-noisy'}.npz")
            if not os.path.exists(data):
                sys.exit(f"error: no {demos} demonstrations {data}; make them with collect_experts.py (README)")
    os.chdir(REPO)
    os.makedirs(args.out, exist_ok=True)

    # env by env (a stopped grid leaves whole columns), a transfer after the run it takes its reward from
    order = sorted(args.methods, key=lambda m: (m in DEPENDS, METHODS.index(m)))
    pending = [
        (env_id, demos, method, seed)
        for env_id in args.envs
        for method in order
        for demos in args.demos
        for seed in args.seeds
        if not finished(cell_dir(args.out, env_id, demos, method, seed))
    ]
    total = len(pending)
    print(f"{total} runs to go in {args.out}", flush=True)
    if args.dry_run:
        for cell in pending:
            cmd = command(args, *cell, args.steps or BUDGETS[args.budget][cell[0]])
            print(" ".join(cmd) if cmd else f"{cell}: after its {DEPENDS[cell[2]]} run")
        sys.exit(0)

    record = {"command": "python " + " ".join(sys.argv), "args": asdict(args), "machine": machine(), "started": time.time()}
    record_path = os.path.join(args.out, f"grid_{int(time.time())}.json")

    def save_record():
        with open(record_path, "w") as f:
            json.dump(record, f, indent=2)

    save_record()
    env = {**os.environ, "PYTHONWARNINGS": "ignore::DeprecationWarning"}  # gymnasium's "-v4 is out of date"
    running, failed, done, start = {}, [], 0, time.time()
    while pending or running:
        for cell, (proc, log) in list(running.items()):
            if proc.poll() is not None:
                log.close()
                del running[cell]
                done += 1
                status = "done" if proc.returncode == 0 else f"FAILED (exit {proc.returncode}, see its log.txt)"
                if proc.returncode != 0:
                    failed.append(cell)
                record["runs_done"] = done - len(failed)
                save_record()
                print(
                    f"[{done}/{total}, {(time.time() - start) / 60:.1f} min] {' '.join(map(str, cell))}: {status}", flush=True
                )
        for cell in list(pending):
            if len(running) >= args.jobs:
                break
            env_id, demos, method, seed = cell
            if method in DEPENDS and (env_id, demos, DEPENDS[method], seed) in failed:
                pending.remove(cell)
                failed.append(cell)
                print(f"skipped {' '.join(map(str, cell))}: its {DEPENDS[method]} run failed", flush=True)
                continue
            cmd = command(args, *cell, args.steps or BUDGETS[args.budget][env_id])
            if cmd is None:
                continue
            pending.remove(cell)
            folder = cell_dir(args.out, *cell)
            os.makedirs(folder, exist_ok=True)
            log = open(os.path.join(folder, "log.txt"), "a")
            log.write(f"$ {' '.join(cmd)}\n")
            log.flush()
            running[cell] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log)
        if pending and not running:  # what is left waits on runs that are not in this grid
            for cell in pending:
                print(f"skipped {' '.join(map(str, cell))}: no finished {DEPENDS[cell[2]]} run to take its reward from")
            failed += pending
            break
        time.sleep(1.0)
    record.update(wall_time_s=time.time() - start, runs_failed=len(failed))
    save_record()
    print(f"grid finished in {(time.time() - start) / 60:.1f} min; {len(failed)} failed", flush=True)
    tables = subprocess.run([sys.executable, "benchmark/aggregate.py", "--grid", args.out, "--out", args.tables])
    sys.exit(1 if failed or tables.returncode else 0)
