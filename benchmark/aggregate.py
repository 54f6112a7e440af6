"""The paper's tables and curves from a grid of benchmark/grid.py: markdown tables, a CSV of every run, PNG plots.

- Tables 1-2 style, one per demonstration kind: rows random, each method, expert; columns the environments; the
  true return of each run's best checkpoint over its final evaluation, mean +- sample std over seeds. The best method of
  each column is in bold; a method that Welch's t-test (p < 0.01) does not tell apart from the best has a dagger.
- The same for the normalized score (random 0, expert 1), for the learned reward's Pearson and Spearman
  correlation with the true reward, and for reward transfer (a fresh learner on the frozen learned reward).
- The paper's own figures beside ours (its Tables 1-3: VLB-IRL, its expert and random, and VLB-IRL's normalized
  score by those), since our experts differ from the paper's.
- Over the environments (rliable; Agarwal et al., NeurIPS 2021): per method the interquartile mean (IQM) of the
  normalized score over its runs x envs, and the probability that a VLB-IRL run beats one of the method's on an env,
  each with a stratified-bootstrap 95% confidence interval over seeds.
- Sample efficiency: env steps until a run's periodic evaluation first reaches 0.9 of the way from random to the
  expert, per method.
- Learning curves (evaluation return against env steps) and the ILE curve, mean and spread over seeds, from
  each run's TensorBoard log.

    python benchmark/aggregate.py --grid benchmark/results/grid-medium --out benchmark/results/medium
"""

import csv
import glob
import json
import math
import os
import sys
from dataclasses import dataclass, field

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import tyro  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402
from rliable import library as rly  # noqa: E402
from rliable import metrics  # noqa: E402
from scipy.stats import ttest_ind  # noqa: E402
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: E402

METHODS = ("vlbirl", "vlbirl_nowarmup", "vlbirl_paper", "dac", "oracle", "iq_learn", "gail", "airl", "gail_td3", "airl_sac")
METHODS += ("bc", "bc_imitation")
NO_ENV_STEPS = ("bc", "bc_imitation")  # behaviour cloning: its steps are gradient steps (or epochs), not env steps
TRANSFER = ("vlbirl_transfer", "airl_transfer")
COLORS = {m: f"C{i}" for i, m in enumerate((*METHODS, *TRANSFER))}  # a method keeps its colour in every panel
LABELS = {
    "vlbirl": "VLB-IRL",
    "vlbirl_nowarmup": "VLB-IRL --irl-warmup 0",
    "vlbirl_paper": "VLB-IRL --paper-exact",
    "gail": "GAIL",
    "airl": "AIRL",
    "gail_td3": "GAIL, imitation with TD3",
    "airl_sac": "AIRL, imitation with SAC",
    "dac": "DAC (TD3/SAC/PPO on C_theta's logit)",
    "oracle": "TD3/SAC/PPO on the true reward",
    "iq_learn": "IQ-Learn",
    "bc": "BC",
    "bc_imitation": "BC, imitation's defaults",
    "vlbirl_transfer": "VLB-IRL reward, fresh learner",
    "airl_transfer": "AIRL reward_test, fresh learner",
}
ALPHA = 0.01
REFERENCES = ("vlbirl", "vlbirl_nowarmup")  # the VLB-IRL rows whose probability of improvement over each method is shown
BOOTSTRAP_REPS = 2000  # resamples of each stratified bootstrap, drawn from a fixed seed: the tables repeat exactly
DEMOS = ("optimal", "noisy", "optimal-1", "optimal-4")
PAPER = {  # the paper's Tables 1 (optimal), 2 (noisy) and 3 (Assistive Gym): (VLB-IRL, its expert, random), mean, std
    "optimal": {
        "LunarLander-v3": ((267.99, 10.85), (266.67, 12.73), -195.92),
        "Hopper-v4": ((3588.41, 6.22), (3606.22, 4.06), 21.94),
        "Walker2d-v4": ((4779.76, 32.25), (4835.76, 52.30), 1.16),
        "HalfCheetah-v4": ((9677.64, 76.64), (9714.77, 154.35), -282.06),
        "Ant-v4": ((5422.10, 83.02), (5547.41, 1376.67), -59.50),
        "FeedingSawyer-v1": ((88.11, 52.95), (117.74, 30.42), -106.39),
        "BedBathingSawyer-v1": ((10.86, 13.94), (67.60, 37.22), -21.42),
        "ScratchItchSawyer-v1": ((11.94, 24.44), (61.64, 29.16), -31.74),
    },
    "noisy": {
        "LunarLander-v3": ((237.61, 7.66), (240.60, 45.68), -195.92),
        "Hopper-v4": ((2786.22, 13.57), (2409.77, 9.80), 21.94),
        "Walker2d-v4": ((3694.82, 117.15), (3873.86, 165.73), 1.16),
        "HalfCheetah-v4": ((3375.81, 109.29), (2948.79, 383.29), -282.06),
        "Ant-v4": ((5125.00, 121.72), (4588.19, 1258.34), -59.50),
    },
}


@dataclass
class Args:
    grid: str = "benchmark/results/grid-reduced"
    """the folder of benchmark/grid.py (--out there)"""
    out: str = "benchmark/results/reduced"
    """where tables.md, runs.csv and the PNG plots are written"""
    iqm_envs: list[str] = field(default_factory=lambda: ["Hopper-v4", "Walker2d-v4", "HalfCheetah-v4", "Ant-v4"])
    """the environments of the IQM and probability-of-improvement table; a method is in it with runs on each"""


def load_runs(grid: str) -> list[dict]:
    """The newest summary.json of each cell runs/{env}/{demos}/{method}/seed{n}/, with its cell's keys and, for a
    VLB-IRL run, its reward_agreement.json."""
    runs = []
    for cell in sorted(glob.glob(os.path.join(grid, "runs", "*", "*", "*", "seed*"))):
        summaries = sorted(glob.glob(os.path.join(cell, "*", "summary.json")), key=os.path.getmtime)
        if not summaries:
            continue
        with open(summaries[-1]) as f:
            summary = json.load(f)
        agreement = os.path.join(os.path.dirname(summaries[-1]), "reward_agreement.json")  # benchmark/reward_agreement.py
        if os.path.exists(agreement):
            with open(agreement) as f:
                summary |= json.load(f)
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
    if len(values) == 1:  # one run has no spread over seeds to show
        return f"{values[0]:.{digits}f}"
    return f"{np.mean(values):.{digits}f} +- {np.std(values, ddof=1):.{digits}f}"  # the sample std over seeds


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
            text += " ‡" if test and n == 1 else ""  # one run: no test can tell it apart from another
            cells.append(text + (f" ({n})" if n and n != 3 else ""))
        lines.append(f"| {LABELS.get(m, m)} | " + " | ".join(cells) + " |")
    if extra_rows and key == "eval_return_mean":
        expert = []
        for env in envs:
            rs = [r for r in runs if r["env_id"] == env]
            expert.append(f"{rs[0]['expert_return_mean']:.1f} +- {rs[0]['expert_return_std']:.1f}" if rs else "-")
        lines.append("| expert | " + " | ".join(expert) + " |")
    return "\n".join(lines)


def score_matrix(runs: list[dict], envs: list[str], method: str) -> np.ndarray | None:
    """A method's normalized scores as rliable takes them, runs x envs: on each env its n lowest seeds, n its fewest
    runs on any of them (a stratified bootstrap resamples each env's column on its own); None without a run on one."""
    by_env = [
        sorted((r["seed"], r["normalized_score"]) for r in runs if r["method"] == method and r["env_id"] == e) for e in envs
    ]
    if not all(by_env):
        return None
    n = min(len(column) for column in by_env)
    return np.array([[score for _, score in column[:n]] for column in by_env]).T


def interval(scores, func) -> tuple[float, float, float]:
    """func's point estimate on the scores (a runs x envs matrix, or a pair of them) and its 95% stratified-bootstrap
    confidence interval over runs."""
    np.random.seed(0)  # rliable 1.2 draws its resamples from numpy's global stream, whatever its random_state says
    point, ci = rly.get_interval_estimates({"": scores}, func, reps=BOOTSTRAP_REPS)
    low, high = np.ravel(ci[""])
    return float(np.ravel(point[""])[0]), float(low), float(high)


def rliable_table(runs: list[dict], envs: list[str], methods) -> str:
    """Per method over `envs`: the IQM of the normalized score and the probability of improvement over it of each
    VLB-IRL variant with runs on every env, each with its confidence interval; ‡ where a side has one run an env, whose
    interval says nothing."""
    scores = {m: score_matrix(runs, envs, m) for m in methods}
    refs = [m for m in REFERENCES if scores.get(m) is not None]
    lines = [
        "| method | runs per env | IQM [95% CI] | " + " | ".join(f"P({LABELS[m]} > method) [95% CI]" for m in refs) + " |"
    ]
    lines.append("| --- |" + " --- |" * (2 + len(refs)))
    for m, x in scores.items():
        if x is None:
            missing = [e for e in envs if not any(r["method"] == m and r["env_id"] == e for r in runs)]
            lines.append(f"| {LABELS[m]} | none on {' '.join(missing)} |" + " - |" * (1 + len(refs)))
            continue
        iqm = interval(x, lambda s: np.array([metrics.aggregate_iqm(s)]))
        cells = [f"{iqm[0]:.3f} ‡" if len(x) == 1 else f"{iqm[0]:.3f} [{iqm[1]:.3f}, {iqm[2]:.3f}]"]
        for ref in refs:
            if ref == m:
                cells.append("-")
                continue
            p = interval((scores[ref], x), metrics.probability_of_improvement)
            untested = min(len(x), len(scores[ref])) == 1
            cells.append(f"{p[0]:.2f} ‡" if untested else f"{p[0]:.2f} [{p[1]:.2f}, {p[2]:.2f}]")
        lines.append(f"| {LABELS[m]} | {len(x)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paper_rows(envs: list[str], demos: str, normalized: bool) -> list[str]:
    """The paper's VLB-IRL and its expert (or VLB-IRL's normalized score by the paper's own random and expert), one
    row each; none where the paper has no figure for any of the envs."""
    figures = PAPER.get(demos, {})
    if not any(env in figures for env in envs):
        return []
    rows = {"VLB-IRL normalized": []} if normalized else {"VLB-IRL": [], "expert": []}
    for env in envs:
        if env not in figures:
            for row in rows.values():
                row.append("-")
            continue
        (vlb, vlb_std), (expert, expert_std), random = figures[env]
        if normalized:
            rows["VLB-IRL normalized"].append(f"{(vlb - random) / (expert - random):.3f}")
        else:
            rows["VLB-IRL"].append(f"{vlb:.1f} +- {vlb_std:.1f}")
            rows["expert"].append(f"{expert:.1f} +- {expert_std:.1f}")
    return [f"| paper: {name} | " + " | ".join(row) + " |" for name, row in rows.items()]


def steps_to_reach(run: dict, fraction: float = 0.9) -> float:
    """Env steps until the run's periodic evaluation first reached `fraction` of the way from random to its expert;
    inf if it never did."""
    steps, returns = scalars(run["run_dir"], "eval/return_mean")
    goal = run["random_return_mean"] + fraction * (run["expert_return_mean"] - run["random_return_mean"])
    reached = np.flatnonzero(returns >= goal)
    return float(steps[reached[0]]) if len(reached) else math.inf


def efficiency_table(runs: list[dict], envs: list[str], methods) -> str:
    """Per method and env: the median over seeds of steps_to_reach, and how many seeds reached 0.9."""
    lines = ["| method | " + " | ".join(envs) + " |", "| --- |" + " --- |" * len(envs)]
    for m in methods:
        cells = []
        for env in envs:
            steps = [steps_to_reach(r) for r in runs if r["method"] == m and r["env_id"] == env]
            reached = [x for x in steps if math.isfinite(x)]
            if not steps:
                cells.append("-")
            elif not reached:
                cells.append(f"not reached (0/{len(steps)})")
            else:
                cells.append(f"{np.median(reached):,.0f} ({len(reached)}/{len(steps)})")
        lines.append(f"| {LABELS.get(m, m)} | " + " | ".join(cells) + " |")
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
            if m in NO_ENV_STEPS:  # its steps are not env steps: its final return is in the tables
                continue
            curves = [scalars(r["run_dir"], tag) for r in runs if r["env_id"] == env and r["method"] == m]
            curves = [c for c in curves if len(c[0])]
            if not curves:
                continue
            n = min(len(c[0]) for c in curves)
            steps, values = curves[0][0][:n], np.stack([c[1][:n] for c in curves])
            mean, std = values.mean(0), values.std(0)
            ax.plot(steps, mean, marker="o", markersize=2.5, color=COLORS[m], label=f"{LABELS[m]} ({len(curves)})")
            ax.fill_between(steps, mean - std, mean + std, color=COLORS[m], alpha=0.2)
        expert = [r["expert_return_mean"] for r in runs if r["env_id"] == env]
        if expert and tag == "eval/return_mean":
            ax.axhline(expert[0], color="k", linestyle="--", linewidth=1, label="expert")
        ax.set_title(f"{env}, {demos} demonstrations")
        ax.set_xlabel("env steps")
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:g}k"))
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=7)  # in each panel: the methods and run counts differ between envs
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
        wall = f"stopped (Ctrl-C) after {wall}" if rec.get("stopped") else wall
        stopped = f" ({rec['runs_stopped']} more stopped by SIGTERM, resumable)" if rec.get("runs_stopped") else ""
        lines.append(
            f"- `{rec['command']}`: {wall}, {rec.get('runs_done', 0)} runs{stopped}; {m['cpu_count']} CPUs, {m['processor']}, "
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
    doc += [f"{len(runs)} runs, {total / 3600:.2f} h of run time in all. Each number: mean +- sample std over seeds of the"]
    doc += ["best checkpoint's true return over its final evaluation (a run count in parentheses where it is not 3;"]
    doc += ["one run shows its value alone)."]
    doc += [f"**Bold**: the best method; †: not different from it by Welch's t-test at p < {ALPHA}; ‡: one run, untested.", ""]
    for demos in DEMOS:
        rs = [r for r in runs if r["demos"] == demos]
        if not rs:
            continue
        methods = [m for m in METHODS if any(r["method"] == m for r in rs)]
        transfer = [m for m in TRANSFER if any(r["method"] == m for r in rs)]
        steps = ", ".join(
            steps_range([r["total_timesteps"] for r in rs if r["env_id"] == e and r["method"] not in NO_ENV_STEPS]) + f" ({e})"
            for e in envs
        )
        doc += [
            f"## {demos.capitalize().replace('-', ', first ')} demonstrations",
            "",
            f"Env steps per run: {steps}; BC takes none.",
            "",
        ]
        true_return = [table(rs, envs, methods, "eval_return_mean", 1, True), *paper_rows(envs, demos, False)]
        normalized = [table(rs, envs, methods, "normalized_score", 3, True), *paper_rows(envs, demos, True)]
        doc += ["### True return", "", *true_return, ""]
        doc += ["### Normalized score (random 0, expert 1)", "", *normalized, ""]
        doc += ["Rows `paper:` are the paper's own figures (its Tables 1-3), after 1M env steps, with its own experts;"]
        doc += ["the normalized score compares across the two (ours by our expert, the paper's by its expert).", ""]
        iqm_envs = [e for e in args.iqm_envs if any(r["env_id"] == e for r in rs)]
        if iqm_envs and any(score_matrix(rs, iqm_envs, m) is not None for m in REFERENCES):
            doc += [f"### Over {', '.join(iqm_envs)}: interquartile mean and probability of improvement", ""]
            doc += ["rliable (Agarwal et al., NeurIPS 2021) on the normalized scores: the IQM over a method's runs x"]
            doc += ["envs (the mean of their middle half), and the probability that a run of a VLB-IRL variant with runs"]
            doc += ["on every env scores above one of the method's on an env, averaged over the envs (Mann-Whitney U;"]
            doc += ["0.5: neither is ahead); in brackets their 95% stratified-bootstrap confidence intervals over seeds"]
            doc += [f"({BOOTSTRAP_REPS} resamples). A method with more runs on some envs than on others counts its lowest"]
            doc += ["seeds, as many on each env as on its fewest; ‡: one run an env, no interval.", ""]
            doc += [rliable_table(rs, iqm_envs, methods), ""]
        doc += ["### Sample efficiency: env steps to 0.9 of the expert", ""]
        doc += ["The first periodic evaluation at or above random + 0.9 (expert - random); median over the seeds that"]
        doc += ["reached it (how many did, of how many runs).", ""]
        doc += [efficiency_table(rs, envs, [m for m in methods if m not in NO_ENV_STEPS]), ""]
        doc += ["### Learned reward against the true reward", ""]
        doc += ["Over the demonstrations, 50 random-action episodes and the run's 50 final-evaluation episodes. Pearson:", ""]
        irl = [m for m in methods if m not in NO_ENV_STEPS]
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
