"""The paper's tables and curves from a grid of benchmark/grid.py: markdown tables, a CSV of every run, PNG plots.

- Tables 1-2 style, one per demonstration kind: rows random, each method, expert; columns the environments; the
  true return of each run's best checkpoint over its final evaluation, mean +- std over seeds. The best method of
  each column is in bold; a method that Welch's t-test (p < 0.01) does not tell apart from the best has a dagger.
- The same for the normalized score (random 0, expert 1), for the learned reward's Pearson and Spearman
  correlation with the true reward, and for reward transfer (a fresh learner on the frozen learned reward).
- Learning curves (evaluation return against env steps) and the ILE curve, mean and spread over seeds, from
  each run's TensorBoard log.

    python benchmark/aggregate.py --grid benchmark/results/grid --out benchmark/results
"""

import csv
import glob
import json
import math
import os
import sys
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402
from scipy.stats import ttest_ind  # noqa: E402
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: E402

METHODS = ("vlbirl", "gail", "airl", "bc")
TRANSFER = ("vlbirl_transfer", "airl_transfer")
LABELS = {
    "vlbirl": "VLB-IRL",
    "gail": "GAIL",
    "airl": "AIRL",
    "bc": "BC",
    "vlbirl_transfer": "VLB-IRL reward, fresh learner",
    "airl_transfer": "AIRL reward_test, fresh learner",
}
ALPHA = 0.01


@dataclass
class Args:
    grid: str = "benchmark/results/grid"
    """the folder of benchmark/grid.py (--out there)"""
    out: str = "benchmark/results"
    """where tables.md, runs.csv and the PNG plots are written"""


def load_runs(grid: str) -> list[dict]:
    """The newest summary.json of each cell runs/{env}/{demos}/{method}/seed{n}/, with its cell's keys."""
    runs = []
    for cell in sorted(glob.glob(os.path.join(grid, "runs", "*", "*", "*", "seed*"))):
        summaries = sorted(glob.glob(os.path.join(cell, "*", "summary.json")), key=os.path.getmtime)
        if not summaries:
            continue
        with open(summaries[-1]) as f:
            summary = json.load(f)
        env_id, demos, method = cell.split(os.sep)[-4:-1]
        runs.append({**summary, "demos": demos, "method": method, "run_dir": os.path.dirname(summaries[-1])})
    return runs


def welch_p(a: list[float], b: list[float]) -> float:
    """Welch's two-sided t-test p-value; NaN (no test) below 2 runs a side; 1 or 0 where neither side has spread."""
    if len(a) < 2 or len(b) < 2:
        return math.nan
    if np.var(a) == 0 and np.var(b) == 0:
        return 1.0 if np.mean(a) == np.mean(b) else 0.0
    return float(ttest_ind(a, b, equal_var=False).pvalue)


def fmt(values: list[float], digits: int) -> str:
    values = [v for v in values if v is not None and not math.isnan(v)]
    if not values:
        return "-"
    return f"{np.mean(values):.{digits}f} +- {np.std(values):.{digits}f}"


def table(runs: list[dict], envs: list[str], methods, key: str, digits: int, test: bool, extra_rows=True) -> str:
    """One markdown table: a row per method (and random and expert), a column per env, mean +- std over seeds."""
    lines = ["| method | " + " | ".join(envs) + " |", "| --- |" + " --- |" * len(envs)]
    by = {(r["method"], r["env_id"]): [] for r in runs}
    for r in runs:
        by[(r["method"], r["env_id"])].append(r[key])
    marks = {}
    if test:  # the best method of each env, and those Welch's t-test does not tell apart from it
        for env in envs:
            scored = {m: by[(m, env)] for m in methods if by.get((m, env))}
            if not scored:
                continue
            best = max(scored, key=lambda m: np.mean(scored[m]))
            marks[(best, env)] = "bold"
            for m, vals in scored.items():
                if m != best and welch_p(vals, scored[best]) >= ALPHA:
                    marks[(m, env)] = "dagger"
    if extra_rows and key == "eval_return_mean":
        rand = [fmt([r["random_return_mean"] for r in runs if r["env_id"] == env][:1], 1) for env in envs]
        lines.append("| random | " + " | ".join(rand) + " |")
    for m in methods:
        cells = []
        for env in envs:
            text = fmt(by.get((m, env), []), digits)
            n = len(by.get((m, env), []))
            text = f"**{text}**" if marks.get((m, env)) == "bold" else text + (" †" if marks.get((m, env)) else "")
            cells.append(text + (f" ({n})" if n and n != 3 else ""))
        lines.append(f"| {LABELS.get(m, m)} | " + " | ".join(cells) + " |")
    if extra_rows and key == "eval_return_mean":
        expert = []
        for env in envs:
            rs = [r for r in runs if r["env_id"] == env]
            expert.append(f"{rs[0]['expert_return_mean']:.1f} +- {rs[0]['expert_return_std']:.1f}" if rs else "-")
        lines.append("| expert | " + " | ".join(expert) + " |")
    return "\n".join(lines)


def steps_range(steps: list[int]) -> str:
    """The env steps of a column's runs: the baselines' PPO rounds them to whole rollouts (num_envs x num_steps)."""
    if not steps:
        return "-"
    return f"{min(steps):,}" if min(steps) == max(steps) else f"{min(steps):,} to {max(steps):,}"


def scalars(run_dir: str, tag: str) -> tuple[np.ndarray, np.ndarray]:
    acc = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    acc.Reload()
    if tag not in acc.Tags()["scalars"]:
        return np.array([]), np.array([])
    events = acc.Scalars(tag)
    return np.array([e.step for e in events]), np.array([e.value for e in events])


def plot(runs: list[dict], envs: list[str], demos: str, tag: str, ylabel: str, path: str):
    """One panel per env, a line per method: mean over seeds, shaded +- one std."""
    fig, axes = plt.subplots(1, len(envs), figsize=(4.5 * len(envs), 3.6), squeeze=False)
    for ax, env in zip(axes[0], envs, strict=True):
        for m in (*METHODS, *TRANSFER):
            if m == "bc":  # its steps are epochs, not env steps: its final return is in the tables
                continue
            curves = [scalars(r["run_dir"], tag) for r in runs if r["env_id"] == env and r["method"] == m]
            curves = [c for c in curves if len(c[0])]
            if not curves:
                continue
            n = min(len(c[0]) for c in curves)
            steps, values = curves[0][0][:n], np.stack([c[1][:n] for c in curves])
            mean, std = values.mean(0), values.std(0)
            ax.plot(steps, mean, marker="o", markersize=2.5, label=f"{LABELS[m]} ({len(curves)})")
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
        expert = [r["expert_return_mean"] for r in runs if r["env_id"] == env]
        if expert and tag == "eval/return_mean":
            ax.axhline(expert[0], color="k", linestyle="--", linewidth=1, label="expert")
        ax.set_title(f"{env}, {demos} demonstrations")
        ax.set_xlabel("env steps")
        ax.set_ylabel(ylabel)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def grid_record(grid: str) -> str:
    """The command, machine and wall time of the grid's invocations."""
    lines = []
    for path in sorted(glob.glob(os.path.join(grid, "grid_*.json"))):
        with open(path) as f:
            rec = json.load(f)
        m = rec["machine"]
        wall = f"{rec['wall_time_s'] / 60:.1f} min" if "wall_time_s" in rec else "stopped before its end"
        lines.append(
            f"- `{rec['command']}`: {wall}, {rec.get('runs_done', '?')} runs; {m['cpu_count']} CPUs, {m['processor']}, "
            f"{m['platform']}, python {m['python']}, torch {m['torch']}, CUDA {m['cuda']}"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    args = tyro.cli(Args)
    runs = load_runs(args.grid)
    if not runs:
        sys.exit(f"error: no finished runs (summary.json) under {args.grid}/runs; run benchmark/grid.py first")
    os.makedirs(args.out, exist_ok=True)
    columns = ["env_id", "demos", "method", "seed", "total_timesteps", "eval_return_mean", "eval_return_std"]
    columns += ["best_eval_return", "best_step", "expert_return_mean", "random_return_mean", "normalized_score", "ile"]
    columns += ["reward_pearson", "reward_spearman", "sps", "wall_time_s", "run_dir"]
    with open(os.path.join(args.out, "runs.csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(sorted(runs, key=lambda r: (r["env_id"], r["demos"], r["method"], r["seed"])))

    order = ["InvertedPendulum-v4", "Hopper-v4", "Walker2d-v4", "HalfCheetah-v4", "Ant-v4", "LunarLander-v3"]
    envs = sorted({r["env_id"] for r in runs}, key=lambda e: (order.index(e) if e in order else len(order), e))
    doc = ["# Benchmark grid: VLB-IRL, GAIL, AIRL and BC", "", "Written by `benchmark/aggregate.py` from the runs'"]
    doc += ["summary.json files; nothing here is typed by hand. Grid invocations:", "", grid_record(args.grid), ""]
    total = sum(r["wall_time_s"] for r in runs)
    doc += [f"{len(runs)} runs, {total / 3600:.2f} h of run time in all. Each number: mean +- std over seeds of the"]
    doc += ["best checkpoint's true return over its final evaluation (a run count in parentheses where it is not 3)."]
    doc += [f"**Bold**: the best method; †: not different from it by Welch's t-test at p < {ALPHA}.", ""]
    for demos in ("optimal", "noisy"):
        rs = [r for r in runs if r["demos"] == demos]
        if not rs:
            continue
        methods = [m for m in METHODS if any(r["method"] == m for r in rs)]
        transfer = [m for m in TRANSFER if any(r["method"] == m for r in rs)]
        steps = ", ".join(
            steps_range([r["total_timesteps"] for r in rs if r["env_id"] == e and r["method"] != "bc"]) + f" ({e})"
            for e in envs
        )
        doc += [f"## {demos.capitalize()} demonstrations", "", f"Env steps per run: {steps}; BC takes none.", ""]
        doc += ["### True return", "", table(rs, envs, methods, "eval_return_mean", 1, True), ""]
        doc += ["### Normalized score (random 0, expert 1)", "", table(rs, envs, methods, "normalized_score", 3, True), ""]
        doc += ["### Learned reward against the true reward", ""]
        doc += ["Over the demonstrations, 50 random-action episodes and the run's 50 final-evaluation episodes. Pearson:", ""]
        irl = [m for m in methods if m != "bc"]
        doc += [table(rs, envs, irl, "reward_pearson", 3, False), "", "Spearman:", ""]
        doc += [table(rs, envs, irl, "reward_spearman", 3, False), ""]
        if any(r["reward_pearson"] is not None and math.isnan(r["reward_pearson"]) for r in rs):
            doc += ["-: undefined, the true reward is constant (as InvertedPendulum's, 1 per step).", ""]
        if transfer:
            doc += ["### Reward transfer: a fresh learner from scratch on the frozen learned reward", ""]
            doc += [table(rs, envs, transfer, "eval_return_mean", 1, False), ""]
        for tag, name, ylabel in (("eval/return_mean", "curves", "true return"), ("eval/ile", "ile", "ILE")):
            png = f"{name}_{demos}.png"
            plot(rs, envs, demos, tag, ylabel, os.path.join(args.out, png))
            doc += [f"![{ylabel}, {demos}]({png})", ""]
    with open(os.path.join(args.out, "tables.md"), "w") as f:
        f.write("\n".join(doc))
    print(f"wrote {args.out}/tables.md, runs.csv and the plots, from {len(runs)} runs")
