"""The table of README.md here, from the summary.json files beside it: noisy LunarLander-v3, 300k steps, seeds 1-10,
today's defaults against the code that issue 14's bar (235.9 +- 7.7) was measured on.

    python benchmark/results/ll-noisy/table.py
"""

import glob
import json
import os

import numpy as np
from scipy.stats import ttest_ind

HERE = os.path.dirname(os.path.abspath(__file__))
LABELS = {"ll_noisy_head": "today's defaults", "ll_noisy_old": "before issue 14"}
runs: dict[str, dict[int, dict]] = {}
for path in sorted(glob.glob(os.path.join(HERE, "summaries", "*.summary.json"))):
    with open(path) as f:
        s = json.load(f)
    runs.setdefault(s["args"]["exp_name"], {})[s["seed"]] = s

print("| code | seeds | return per seed (final evaluation, 50 episodes) | mean +- std over seeds | normalized |")
print("| --- | --- | --- | --- | --- |")
for name, by_seed in runs.items():
    seeds = sorted(by_seed)
    r = np.array([by_seed[k]["eval_return_mean"] for k in seeds])
    n = np.array([by_seed[k]["normalized_score"] for k in seeds])
    commits = sorted({by_seed[k]["provenance"]["git_commit"][:7] for k in seeds})
    print(
        f"| {LABELS.get(name, name)} ({', '.join(commits)}) | {seeds[0]}-{seeds[-1]} | {' '.join(f'{x:.1f}' for x in r)} "
        f"| {r.mean():.1f} +- {r.std(ddof=1):.1f} | {n.mean():.3f} +- {n.std(ddof=1):.3f} |"
    )
if len(runs) == 2:
    (name_a, a), (name_b, b) = runs.items()
    ra, rb = (np.array([x["eval_return_mean"] for x in d.values()]) for d in (a, b))
    t, p = ttest_ind(ra, rb, equal_var=False)
    label_a, label_b = LABELS.get(name_a, name_a), LABELS.get(name_b, name_b)
    print(f"\nWelch's t-test, {label_a} - {label_b}: {ra.mean() - rb.mean():+.1f}, t = {t:.2f}, p = {p:.3f}")
