"""The paper's comparison as one command: methods x environments x demonstrations x seeds.

Each cell is one run of a VLB-IRL script or of benchmark/baselines.py, in its own folder
`{out}/runs/{env}/{demos}/{method}/seed{n}/` (`{out}` is one folder per budget, benchmark/results/grid-{budget}),
with its log (log.txt) and the run folder that writes summary.json. A cell with a summary.json of the cell's env
steps is skipped, so an interrupted grid resumes where it stopped. A VLB-IRL, IQ-Learn, GAIL or AIRL cell whose run
was stopped (Ctrl-C, or SIGTERM to its run: the grid counts it as stopped, not failed) goes on from its resume.pt
(the script's --resume); a BC or transfer cell whose run failed or was stopped, and any cell that ran for other env
steps (`--steps`), is run again in a new run folder beside the old one (nothing is deleted). The transfer methods
train a fresh learner on the frozen reward of the same cell's vlbirl (best.pt) or airl (reward.pt) run.
At the end it runs `python benchmark/aggregate.py --grid {out} --out {tables}` for the tables and plots.

Demonstrations: optimal (experts/{env}.npz), noisy (experts/{env}-noisy.npz), and the few-demonstration regime
optimal-1, optimal-4 (the first 1 or 4 episodes of the optimal file, --num-expert-episodes). Methods: vlbirl (its
defaults), vlbirl_nowarmup (--irl-warmup 0: the defaults before issue 37), vlbirl_paper (--paper-exact), dac
(--policy-reward classifier: the learner on C_theta's logit, the ablation), oracle (--policy-reward env: the same
learner on the true reward, the ceiling), iq_learn (benchmark/iq_learn.py), gail, airl (imitation, PPO generator),
gail_td3, airl_sac (imitation with the paper's generators, benchmark/baselines.py --learner), bc, and the two reward
transfers. `--stage N` picks the cells of one stage of the medium grid (STAGES below, in
the order they are run); each cell is one process that writes its own summary.json, so a grid resumes after any stop,
on this machine or a cluster:

    python benchmark/grid.py --budget medium --stage 1 --jobs 2                  # this machine, 2 CPU cores
    python benchmark/grid.py --budget full --stage 1 --executor slurm --slurm-partition cpu --jobs 100
    python benchmark/grid.py --budget reduced                                    # the old two-hour grid
"""

import glob
import json
import os
import platform
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Annotated, Literal

import torch
import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from vlbirl_td3 import provenance  # noqa: E402  (the scripts' own record of the machine)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
METHODS = ("vlbirl", "vlbirl_nowarmup", "vlbirl_paper", "dac", "oracle", "iq_learn", "gail", "airl", "gail_td3")
METHODS += ("airl_sac", "bc", "vlbirl_transfer", "airl_transfer")
SAME_SCRIPT = {
    "vlbirl_nowarmup": ["--irl-warmup", "0"],
    "vlbirl_paper": ["--paper-exact"],
    "dac": ["--policy-reward", "classifier"],
    "oracle": ["--policy-reward", "env"],
}
BASELINE = {"gail_td3": ["--method", "gail", "--learner", "td3"], "airl_sac": ["--method", "airl", "--learner", "sac"]}
DEPENDS = {"vlbirl_transfer": "vlbirl", "airl_transfer": "airl"}
RESUMABLE = {"iq_learn": "benchmark/iq_learn.py", **dict.fromkeys(("gail", "airl", *BASELINE), "benchmark/baselines.py")}
VLBIRL = ("vlbirl", "vlbirl_transfer", *SAME_SCRIPT)  # the methods that run a VLB-IRL script, and so learn an R_phi
DEMOS = ("optimal", "noisy", "optimal-1", "optimal-4")
MUJOCO = ["Hopper-v4", "Walker2d-v4", "HalfCheetah-v4", "Ant-v4"]
ASSISTIVE = ["FeedingSawyer-v1", "BedBathingSawyer-v1", "ScratchItchSawyer-v1"]
BUDGETS = {  # env steps per run (benchmark/README.md, "Benchmark grid")
    "reduced": {"InvertedPendulum-v4": 15_000, "Hopper-v4": 25_000, "LunarLander-v3": 150_000},  # ~2 h on 2 cores
    "medium": {"InvertedPendulum-v4": 30_000, **dict.fromkeys(MUJOCO, 300_000), "LunarLander-v3": 1_000_000}
    | dict.fromkeys(ASSISTIVE, 300_000),  # decides the paper's question on 2 CPU cores, a few hours a run
    "full": dict.fromkeys(["InvertedPendulum-v4", *MUJOCO, "LunarLander-v3", *ASSISTIVE], 1_000_000),  # the paper's
}
EVAL_FREQ = {"reduced": 5_000, "medium": 10_000, "full": 10_000}
CORE = ["vlbirl", "gail", "airl", "bc"]
STAGES = {  # the medium grid's order: (envs, demos, methods, seeds); benchmark/README.md says which are done
    1: (MUJOCO + ["LunarLander-v3"], ["optimal"], CORE, [1]),
    2: (MUJOCO + ["LunarLander-v3"], ["optimal"], CORE, [2, 3]),
    3: (MUJOCO + ["LunarLander-v3"], ["noisy"], CORE, [1, 2, 3]),
    4: (MUJOCO + ["LunarLander-v3"], ["optimal", "noisy"], ["vlbirl_paper", "vlbirl_transfer", "airl_transfer"], [1, 2, 3]),
    5: (["Hopper-v4", "Walker2d-v4"], ["optimal-1", "optimal-4"], ["vlbirl", "gail"], [1, 2, 3]),
    6: (ASSISTIVE, ["optimal"], CORE, [1, 2, 3]),  # once their experts ship (issue 16)
}


def shown(text: str, metavar: str):
    """--help's "(default: ...)" for a flag whose default follows from others (tyro would print None)."""
    return tyro.conf.arg(metavar=metavar, help_behavior_hint=f"(default: {text})")


@dataclass
class Args:
    budget: Literal["reduced", "medium", "full"] = "reduced"
    """env steps per run: full (the paper's 1M), medium (decides it on 2 cores: 300k MuJoCo), reduced (two hours)"""
    stage: Annotated[int | None, shown("all of --envs, --demos, --methods, --seeds", "INT")] = None
    """one stage of STAGES in benchmark/grid.py (1: optimal demos, seed 1, five envs; 2: seeds 2-3; 3: noisy; ...)"""
    envs: list[str] = field(default_factory=lambda: ["InvertedPendulum-v4", "Hopper-v4", "LunarLander-v3"])
    """environment ids; others need --steps"""
    demos: list[Literal["optimal", "noisy", "optimal-1", "optimal-4"]] = field(default_factory=lambda: ["optimal", "noisy"])
    """demonstration kinds: experts/{env}.npz, experts/{env}-noisy.npz, or the first 1 or 4 optimal episodes"""
    methods: list[str] = field(default_factory=lambda: ["vlbirl", "gail", "airl", "bc", "vlbirl_transfer", "airl_transfer"])
    """methods: vlbirl vlbirl_nowarmup vlbirl_paper dac oracle iq_learn gail airl gail_td3 airl_sac bc, or a transfer"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3])
    """seeds of each cell"""
    steps: Annotated[int | None, shown("the budget's, per env", "INT")] = None
    """env steps of every run"""
    jobs: int = 1
    """runs at a time (one torch thread each); with --executor slurm, the jobs queued at once"""
    out: Annotated[str | None, shown("benchmark/results/grid-{budget}", "DIR")] = None
    """the grid's folder, one per budget (a 25k-step Hopper run must not stand for a 300k one)"""
    tables: Annotated[str | None, shown("benchmark/results/{budget}", "DIR")] = None
    """where benchmark/aggregate.py writes the tables and plots at the end"""
    dry_run: bool = False
    """print the commands of the cells left to run, and run nothing"""
    executor: Literal["local", "submitit-local", "slurm"] = "local"
    """how cells run: subprocesses here (local), jobs of submitit's local executor, or Slurm jobs through submitit"""
    slurm_partition: Annotated[str | None, shown("none", "STR")] = None
    """--executor slurm: the partition"""
    slurm_time_min: int = 24 * 60
    """--executor slurm (and submitit-local): a job's time limit, minutes; a job near it is stopped and requeued (`Cell`)"""
    cpus_per_task: int = 1
    """--executor slurm: CPUs per job (the runs use one torch thread)"""


def script_for(env_id: str) -> str:
    """The VLB-IRL script of an env: PPO for discrete actions, SAC for Assistive Gym, TD3 otherwise."""
    if env_id.startswith("LunarLander") or env_id.startswith("CartPole") or env_id.startswith("Acrobot"):
        return "vlbirl_ppo.py"
    if any(name in env_id for name in ("Feeding", "BedBathing", "ScratchItch", "Drinking", "Dressing", "ArmManipulation")):
        return "vlbirl_sac_assistive.py"
    return "vlbirl_td3.py"


def cell_dir(out: str, env_id: str, demos: str, method: str, seed: int) -> str:
    return os.path.join(out, "runs", env_id, demos, method, f"seed{seed}")


def finished(cell: str, steps: int) -> str | None:
    """The newest summary.json of a cell's runs asked for `steps` env steps (--total-timesteps), or None."""
    summaries = []
    for path in sorted(glob.glob(os.path.join(cell, "*", "summary.json")), key=os.path.getmtime):
        with open(path) as f:
            if json.load(f).get("args", {}).get("total_timesteps") == steps:
                summaries.append(path)
    return summaries[-1] if summaries else None


def stopped(cell: str, steps: int) -> str | None:
    """The newest run folder of a cell that stopped on its way to `steps` env steps: a resume.pt of them, and no
    summary.json of them (a run taken on from a shorter budget with --resume still holds the shorter one's)."""
    for path in sorted(glob.glob(os.path.join(cell, "*", "resume.pt")), key=os.path.getmtime, reverse=True):
        run_dir, summary = os.path.dirname(path), os.path.join(os.path.dirname(path), "summary.json")
        if torch.load(path, map_location="cpu", mmap=True, weights_only=True)["args"]["total_timesteps"] != steps:
            continue
        if os.path.exists(summary):
            with open(summary) as f:
                if json.load(f)["args"]["total_timesteps"] == steps:
                    continue
        return run_dir
    return None


def demo_file(env_id: str, demos: str) -> str:
    return f"experts/{env_id}{'-noisy' if demos == 'noisy' else ''}.npz"


def command(args: Args, env_id: str, demos: str, method: str, seed: int, steps: int) -> list[str] | None:
    """The cell's command line; None while the run it transfers a reward from has not finished."""
    cell = cell_dir(args.out, env_id, demos, method, seed)
    if method in (*VLBIRL, *RESUMABLE) and (run_dir := stopped(cell, steps)):  # the run's own settings, from resume.pt
        return [sys.executable, RESUMABLE.get(method) or script_for(env_id), "--resume", run_dir]
    common = ["--env-id", env_id, "--expert-data", demo_file(env_id, demos), "--total-timesteps", str(steps)]
    common += ["--seed", str(seed), "--runs-dir", cell, "--exp-name", method, "--eval-freq", str(EVAL_FREQ[args.budget])]
    if demos.startswith("optimal-"):
        common += ["--num-expert-episodes", demos.split("-")[1]]
    if method in DEPENDS:
        source = finished(cell_dir(args.out, env_id, demos, DEPENDS[method], seed), steps)
        if source is None:
            return None
        reward = os.path.join(os.path.dirname(source), "best.pt" if method == "vlbirl_transfer" else "reward.pt")
        common += ["--reward-checkpoint", reward]
    if method in VLBIRL:  # the VLB-IRL script, one flag apart
        return [sys.executable, script_for(env_id), *common, *SAME_SCRIPT.get(method, [])]
    if method == "iq_learn":
        return [sys.executable, "benchmark/iq_learn.py", *common]
    return [sys.executable, "benchmark/baselines.py", *BASELINE.get(method, ["--method", method]), *common]


def open_log(log_path: str, cmd: list[str]):
    """A cell's log.txt, opened to append, with the command line first."""
    log = open(log_path, "a")
    log.write(f"$ {' '.join('python' if part == sys.executable else part for part in cmd)}\n")  # no machine's venv path
    log.flush()
    return log


class Cell:
    """One cell as a submitit job: its command's process, its output appended to its log.txt; returns the exit status.
    Before Slurm's time limit, or on preemption, submitit calls `checkpoint`: the run gets SIGTERM (a VLB-IRL,
    IQ-Learn, GAIL or AIRL run writes resume.pt and exits), and the job is requeued as a new Cell, whose command is
    made when it starts, so that a stopped run goes on from its resume.pt (BC starts again)."""

    def __init__(self, args: Args, cell: tuple, steps: int, log_path: str, env: dict):
        self.args, self.cell, self.steps, self.log_path, self.env, self.proc = args, cell, steps, log_path, env, None

    def __call__(self) -> int:
        cmd = command(self.args, *self.cell, self.steps)
        with open_log(self.log_path, cmd) as log:
            self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=self.env, cwd=REPO)
            return self.proc.wait()

    def checkpoint(self):
        import submitit

        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait()
        return submitit.helpers.DelayedSubmission(Cell(self.args, self.cell, self.steps, self.log_path, self.env))


class Launcher:
    """Starts cells and says when one has ended: subprocesses here (local), or jobs through submitit, on its local
    executor (submitit-local) or on Slurm. The loop below is the same for all three."""

    def __init__(self, args: Args):
        self.args, self.executor = args, None
        if args.executor != "local":
            import submitit  # requirements-baselines.txt

            folder = os.path.join(args.out, "submitit")  # each job's stdout, stderr and pickles, by job id
            if args.executor == "slurm":
                self.executor = submitit.AutoExecutor(folder=folder, cluster="slurm")
                self.executor.update_parameters(
                    name="vlbirl-grid",
                    timeout_min=args.slurm_time_min,
                    cpus_per_task=args.cpus_per_task,
                    slurm_partition=args.slurm_partition,
                )
            else:
                self.executor = submitit.LocalExecutor(folder=folder)
                self.executor.update_parameters(timeout_min=args.slurm_time_min)

    def start(self, cell: tuple, steps: int, cmd: list[str], log_path: str, env: dict):
        if self.executor is not None:
            return self.executor.submit(Cell(self.args, cell, steps, log_path, env))
        log = open_log(log_path, cmd)
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log

    def exit_status(self, handle) -> int | None:
        """None while the cell runs; its exit status once it has ended (-1 for a job that submitit saw fail)."""
        if self.executor is None:
            proc, log = handle
            if proc.poll() is not None:
                log.close()
            return proc.poll()
        if not handle.done():
            return None
        try:
            return handle.result()
        except Exception:  # killed, timed out, or lost by the scheduler: the job's own log says why
            return -1


def machine() -> dict:
    return {
        "platform": platform.platform(),
        "processor": provenance()["cpu"],  # the CPU's model: a seed's run repeats exactly only on the same one
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "cuda": torch.cuda.is_available(),
    }


def new_record(out: str, started: float) -> str:
    """A new grid_{time}.json in `out`, made (empty), never an existing one: two grids started in the same second into
    one folder each keep a record (the second takes the next second's name)."""
    stamp = int(started)
    while True:
        try:
            with open(path := os.path.join(out, f"grid_{stamp}.json"), "x"):
                return path
        except FileExistsError:
            stamp += 1


if __name__ == "__main__":
    args = tyro.cli(Args, description=__doc__.splitlines()[0])
    if args.stage is not None:
        if args.stage not in STAGES:
            sys.exit(f"error: no --stage {args.stage}; the stages are {' '.join(map(str, STAGES))}")
        args.envs, args.demos, args.methods, args.seeds = (list(x) for x in STAGES[args.stage])
    args.out = args.out or f"benchmark/results/grid-{args.budget}"
    args.tables = args.tables or f"benchmark/results/{args.budget}"
    if args.executor == "slurm" and not args.slurm_partition:
        sys.exit("error: --executor slurm needs --slurm-partition (sinfo lists your cluster's)")
    unknown = sorted(set(args.methods) - set(METHODS))
    if unknown:
        sys.exit(f"error: unknown --methods {' '.join(unknown)}; choose from {' '.join(METHODS)}")
    missing = [e for e in args.envs if args.steps is None and e not in BUDGETS[args.budget]]
    if missing:
        sys.exit(f"error: no {args.budget} budget for {' '.join(missing)}; give --steps")
    for env_id in args.envs:
        for demos in args.demos:
            data = os.path.join(REPO, demo_file(env_id, demos))
            if not os.path.exists(data):
                sys.exit(f"error: no {demos} demonstrations {data}; make them with collect_experts.py (experts/README.md)")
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
        if not finished(cell_dir(args.out, env_id, demos, method, seed), args.steps or BUDGETS[args.budget][env_id])
    ]
    total = len(pending)
    print(f"{total} runs to go in {args.out}", flush=True)
    if args.dry_run:
        for cell in pending:
            cmd = command(args, *cell, args.steps or BUDGETS[args.budget][cell[0]])
            print(" ".join(cmd) if cmd else f"{cell}: after its {DEPENDS[cell[2]]} run")
        sys.exit(0)

    relative = {k: os.path.relpath(getattr(args, k), REPO) for k in ("out", "tables")}  # no machine's own folders
    command_line = " ".join(sys.argv).replace(REPO + os.sep, "")
    record = {
        "command": f"python {command_line}",
        "args": {**asdict(args), **relative},
        "machine": machine(),
        "started": time.time(),
    }
    record_path = new_record(args.out, record["started"])

    def save_record():
        with open(record_path, "w") as f:
            json.dump(record, f, indent=2)

    save_record()
    env = {**os.environ, "PYTHONWARNINGS": "ignore::DeprecationWarning"}  # gymnasium's "-v4 is out of date"
    launcher = Launcher(args)
    running, failed, paused, done, start = {}, [], [], 0, time.time()
    try:
        while pending or running:
            for cell, handle in list(running.items()):
                returncode = launcher.exit_status(handle)
                if returncode is not None:
                    del running[cell]
                    done += 1
                    if returncode == 0:
                        status = "done"
                        if cell[2] in VLBIRL:  # R_phi against the true reward, from the run's best.pt, into its folder
                            summary = finished(cell_dir(args.out, *cell), args.steps or BUDGETS[args.budget][cell[0]])
                            with open(os.path.join(cell_dir(args.out, *cell), "log.txt"), "a") as log:
                                agreement = [sys.executable, "benchmark/reward_agreement.py", os.path.dirname(summary)]
                                subprocess.run(agreement, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=REPO)
                    elif returncode in (143, -signal.SIGTERM):  # all but BC write resume.pt and exit on it
                        status = "stopped by SIGTERM (this grid's command goes on with it)"
                        paused.append(cell)
                    else:
                        status = f"FAILED (exit {returncode}, see its log.txt)"
                        failed.append(cell)
                    record["runs_done"] = done - len(failed) - len(paused)
                    save_record()
                    print(
                        f"[{done}/{total}, {(time.time() - start) / 60:.1f} min] {' '.join(map(str, cell))}: {status}",
                        flush=True,
                    )
            for cell in list(pending):
                if len(running) >= args.jobs:
                    break
                env_id, demos, method, seed = cell
                if method in DEPENDS and (env_id, demos, DEPENDS[method], seed) in failed + paused:
                    pending.remove(cell)
                    failed.append(cell)
                    print(f"skipped {' '.join(map(str, cell))}: its {DEPENDS[method]} run did not finish", flush=True)
                    continue
                steps = args.steps or BUDGETS[args.budget][env_id]
                cmd = command(args, *cell, steps)
                if cmd is None:
                    continue
                pending.remove(cell)
                folder = cell_dir(args.out, *cell)
                os.makedirs(folder, exist_ok=True)
                running[cell] = launcher.start(cell, steps, cmd, os.path.join(folder, "log.txt"), env)
            if pending and not running:  # what is left waits on runs that are not in this grid
                for cell in pending:
                    print(f"skipped {' '.join(map(str, cell))}: no finished {DEPENDS[cell[2]]} run to take its reward from")
                failed += pending
                break
            time.sleep(1.0)
    except KeyboardInterrupt:  # Ctrl-C reaches the local cells too: each writes its own resume line in its log.txt
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C would cut that short with a traceback
        for handle in running.values():
            if launcher.executor is None:
                handle[0].wait()
        record.update(wall_time_s=time.time() - start, stopped=True)
        save_record()
        left = len(pending) + len(running) + len(failed) + len(paused)
        cells = "the local runs stopped" if launcher.executor is None else "jobs submitted through submitit not waited for"
        print(
            f"\nstopped with {left} of {total} runs to go ({cells}); `python {' '.join(sys.argv)}` goes on: finished runs "
            "are skipped and stopped ones resume from their resume.pt",
            file=sys.stderr,
            flush=True,
        )
        sys.exit(130)
    record.update(wall_time_s=time.time() - start, runs_failed=len(failed), runs_stopped=len(paused))
    save_record()
    print(f"grid finished in {(time.time() - start) / 60:.1f} min; {len(failed)} failed, {len(paused)} stopped", flush=True)
    tables = subprocess.run([sys.executable, "benchmark/aggregate.py", "--grid", args.out, "--out", args.tables])
    sys.exit(1 if failed or paused or tables.returncode else 0)
