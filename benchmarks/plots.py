"""PNG figures from the committed raw results in benchmarks/results/.

    python benchmarks/plots.py

speed_ps_2_3_4_5.json (benchmarks/speed.py)   -> benchmarks/results/speed.png
curves.csv, runs.csv (benchmarks/sweep.py)    -> benchmarks/results/fig4_curves.png, fig6_time.png, ...
Figures whose data is not there yet are skipped, with a line saying so.
"""

from __future__ import annotations

import csv
import json
import os
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
PAPER_WHOLE_RUN_RATIO = {2: 1 - 0.058, 3: 1 - 0.135, 4: 1 - 0.199, 5: 1 - 0.22}
COLORS = {"MADDPG": "tab:blue", "MADDPG-PS": "tab:orange"}


def t_quantile_975(dof: int) -> float:
    """Student's t 97.5% quantile (for 95% intervals), tabulated for small samples."""
    table = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228}
    return table.get(dof, 1.96)


def plot_speed() -> None:
    path = os.path.join(RESULTS, "speed_ps_2_3_4_5.json")
    if not os.path.exists(path):
        print(f"skip speed.png: no {path}")
        return
    with open(path) as f:
        data = json.load(f)
    rows = data["summary"]
    ns = [row["n_agents"] for row in rows]
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    width = 0.27
    x = np.arange(len(ns))
    left.bar(x - width, [r["floor_s_per_1000"] for r in rows], width, label="env floor (random actions)", color="tab:gray")
    left.bar(x, [r["maddpg_s_per_1000"] for r in rows], width, label="MADDPG", color=COLORS["MADDPG"])
    left.bar(x + width, [r["maddpg_ps_s_per_1000"] for r in rows], width, label="MADDPG-PS", color=COLORS["MADDPG-PS"])
    left.set_xticks(x, [f"N={n}" for n in ns])
    left.set_ylabel("seconds per 1000 episodes (median)")
    left.set_title("simple_spread: whole run")
    left.legend()
    right.plot(ns, [r["ps_over_maddpg_wall"] for r in rows], "o-", label="whole run, measured")
    right.plot(ns, [PAPER_WHOLE_RUN_RATIO[n] for n in ns], "s--", label="whole run, paper (Fig. 6)")
    right.plot(ns, [r["ps_over_maddpg_policy_evolution"] for r in rows], "o-", label="policy evolution, measured")
    right.plot(ns, [1 / n for n in ns], "k:", label="cost model Eq.(2)/Eq.(1) = 1/N")
    right.set_xticks(ns)
    right.set_xlabel("agents N")
    right.set_ylabel("MADDPG-PS / MADDPG time")
    right.set_ylim(0, 1.05)
    right.set_title("time ratio (median of alternating pairs)")
    right.legend(fontsize=8)
    fig.tight_layout()
    out = os.path.join(RESULTS, "speed.png")
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def read_csv(name: str) -> list[dict]:
    path = os.path.join(RESULTS, name)
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return list(csv.DictReader(f))


def plot_curves(experiments: list[tuple[str, str, str]], out_name: str, title: str) -> None:
    """experiments: (experiment, class, panel title). Mean over seeds with a 95% t interval."""
    rows = read_csv("curves.csv")
    panels = [(e, c, t) for e, c, t in experiments if any(r["experiment"] == e for r in rows)]
    if not panels:
        print(f"skip {out_name}: no curves for {[e for e, _, _ in experiments]} in curves.csv")
        return
    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 3.6), squeeze=False)
    for ax, (experiment, class_name, panel_title) in zip(axes[0], panels):
        by_label: dict[str, dict[int, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
        for r in rows:
            if r["experiment"] == experiment and r["class"] == class_name:
                by_label[r["label"]][int(r["episode"])][int(r["seed"])] = float(r["return"])
        for label, points in sorted(by_label.items()):
            episodes = sorted(points)
            values = [np.array(list(points[e].values())) for e in episodes]
            mean = np.array([v.mean() for v in values])
            half = np.array([t_quantile_975(len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0.0
                             for v in values])
            seeds = min(len(v) for v in values)
            ax.plot(episodes, mean, label=f"{label} ({seeds} seeds)", color=COLORS.get(label))
            ax.fill_between(episodes, mean - half, mean + half, alpha=0.25, color=COLORS.get(label))
        ax.set_title(panel_title, fontsize=10)
        ax.set_xlabel("episode")
        ax.set_ylabel(f"mean episode return per agent ({class_name})")
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    out = os.path.join(RESULTS, out_name)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def plot_time_n() -> None:
    rows = [r for r in read_csv("runs.csv") if r["experiment"] == "time_n"]
    if not rows:
        print("skip time_n.png: no time_n runs in runs.csv")
        return
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for label in ("MADDPG", "MADDPG-PS"):
        points = sorted((int(r["n_agents"]), float(r["policy_evolution_seconds"]) / float(r["episodes"]) * 1000)
                        for r in rows if r["label"] == label)
        if points:
            ax.loglog(*zip(*points), "o-", label=f"{label}: policy evolution", color=COLORS[label])
    ns = np.array(sorted({int(r["n_agents"]) for r in rows}))
    ax.set_xticks(ns, [str(n) for n in ns])
    ax.set_xlabel("agents N (log)")
    ax.set_ylabel("seconds per 1000 episodes (log)")
    ax.set_title("simple_spread: policy evolution time")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = os.path.join(RESULTS, "time_n.png")
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    plot_speed()
    plot_curves([("fig4_spread", "agent", "cooperative navigation, N=3"),
                 ("fig4_tag", "adversary", "predator-prey: adversaries (PS) vs 1 prey"),
                 ("fig4_worldcomm", "agent", "chasing: 2 good agents (PS) vs 4 adversaries")],
                "fig4_curves.png", "Fig. 4: MADDPG vs MADDPG-PS")
    plot_curves([(f"fig67_spread_n{n}", "agent", f"cooperative navigation, N={n}") for n in (2, 4, 5)],
                "fig7_curves.png", "Fig. 7: cooperative navigation with N agents")
    plot_time_n()
