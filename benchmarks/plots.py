"""PNG figures from the committed raw results in benchmarks/results/.

    python benchmarks/plots.py

speed_ps_2_3_4_5.json (benchmarks/speed.py)   -> benchmarks/results/speed.png
curves.csv, runs.csv (benchmarks/sweep.py)    -> benchmarks/results/fig4_curves.png, fig5_time.png,
                                                 fig6_time.png, fig7_curves.png, time_n.png, ablation.png,
                                                 gap.png, mechanism.png, mechanism_worldcomm.png (with scalars.csv.gz),
                                                 fig4_readings.png, fig56_readings_time.png, fig7_readings.png
Figures whose data is not there yet are skipped, with a line saying so.
"""

from __future__ import annotations

import csv
import json
import os
from collections import defaultdict
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import stats  # noqa: E402  (the same ratios, windows and references as the tables in stats.md)

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
PAPER_WHOLE_RUN_RATIO = {2: 1 - 0.058, 3: 1 - 0.135, 4: 1 - 0.199, 5: 1 - 0.22}
PAPER_FIG5_RATIO = {"fig4_spread": 1 - 0.135, "fig4_tag": 1 - 0.171, "fig4_worldcomm": 1 - 0.14}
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

    def median(value: Any) -> float:  # timing.median_range's {"median", "low", "high"}, or a plain number
        return value["median"] if isinstance(value, dict) else value

    ns = [row["n_agents"] for row in rows]
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    x = np.arange(len(ns))
    bars = [
        ("floor_pettingzoo_s_per_1000", "env floor, mpe2 parallel_env", "tab:gray"),
        ("floor_fast_s_per_1000", "env floor, fast backend (the default)", "silver"),
        ("maddpg_s_per_1000", "MADDPG", COLORS["MADDPG"]),
        ("maddpg_ps_s_per_1000", "MADDPG-PS", COLORS["MADDPG-PS"]),
    ]
    bars = [bar for bar in bars if bar[0] in rows[0]]
    width = 0.8 / len(bars)
    for k, (key, label, color) in enumerate(bars):
        left.bar(x + (k - (len(bars) - 1) / 2) * width, [r[key] for r in rows], width, label=label, color=color)
    left.set_xticks(x, [f"N={n}" for n in ns])
    left.set_ylabel("seconds per 1000 episodes (median)")
    left.set_title("simple_spread: whole run")
    left.legend(fontsize=8)
    right.plot(ns, [median(r["ps_over_maddpg_wall"]) for r in rows], "o-", label="whole run, measured")
    right.plot(ns, [PAPER_WHOLE_RUN_RATIO[n] for n in ns], "s--", label="whole run, paper (Fig. 6)")
    right.plot(ns, [median(r["ps_over_maddpg_policy_evolution"]) for r in rows], "o-", label="policy evolution, measured")
    right.plot(ns, [1 / n for n in ns], "k:", label="cost model Eq.(2)/Eq.(1) = 1/N")
    right.plot(ns, [1.1 / n for n in ns], color="0.6", linestyle=":", label="1.1/N (target: within 10% of 1/N)")
    right.set_xticks(ns)
    right.set_xlabel("agents N")
    right.set_ylabel("MADDPG-PS / MADDPG time")
    right.set_ylim(0, 1.05)
    right.set_title("time ratio (median of alternating rounds)")
    right.legend(fontsize=8)
    fig.text(
        0.01,
        0.01,
        f"{data['command']}; {data['date']}; {data['machine']['cpu_count']} cores, one torch thread",
        fontsize=7,
        color="0.4",
    )
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    out = os.path.join(RESULTS, "speed.png")
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def read_csv(name: str) -> list[dict]:
    """A results file's rows ([] where it is not there); a damaged one stops the script in one line
    before any figure is drawn (stats.read_results_csv; __main__ reads both files first)."""
    path = os.path.join(RESULTS, name)
    if not os.path.exists(path):
        return []
    return stats.read_results_csv(path)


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
            half = np.array(
                [t_quantile_975(len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0.0 for v in values]
            )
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


def plot_time_bars(experiments: list[tuple[str, str, float]], out_name: str, title: str) -> None:
    """experiments: (experiment, x label, the paper's time ratio). Left: seconds per 1000 episodes,
    median over seeds with each seed as a dot; right: MADDPG-PS / MADDPG per seed, its median, the paper."""
    rows = read_csv("runs.csv")
    present = [
        (e, name, paper)
        for e, name, paper in experiments
        if {"MADDPG", "MADDPG-PS"} <= {r["label"] for r in rows if r["experiment"] == e}
    ]
    if not present:
        print(f"skip {out_name}: none of {[e for e, _, _ in experiments]} in runs.csv")
        return
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    x = np.arange(len(present))
    for offset, label in ((-0.2, "MADDPG"), (0.2, "MADDPG-PS")):
        for k, (experiment, _, _) in enumerate(present):
            seconds = [
                float(r["seconds_per_1000_episodes"]) for r in rows if r["experiment"] == experiment and r["label"] == label
            ]
            left.bar(k + offset, np.median(seconds), 0.38, color=COLORS[label], label=label if k == 0 else None)
            left.plot([k + offset] * len(seconds), seconds, "k.", markersize=4)
    left.set_xticks(x, [name for _, name, _ in present])
    left.set_ylabel("seconds per 1000 episodes (median; dots: seeds)")
    left.set_title("whole run")
    left.legend(fontsize=8)
    for k, (experiment, _, paper) in enumerate(present):
        ratios = stats.time_ratios(rows, experiment)
        right.plot(
            [k] * len(ratios), ratios, ".", color=COLORS["MADDPG-PS"], markersize=6, label="per seed" if k == 0 else None
        )
        right.plot(
            [k - 0.25, k + 0.25],
            [np.median(ratios)] * 2,
            "-",
            color=COLORS["MADDPG-PS"],
            linewidth=2,
            label="median" if k == 0 else None,
        )
        right.plot([k - 0.25, k + 0.25], [paper] * 2, "k--", label="paper" if k == 0 else None)
    right.axhline(1.0, color="gray", linewidth=0.5)
    right.set_xticks(x, [name for _, name, _ in present])
    right.set_ylabel("MADDPG-PS / MADDPG time (same seed)")
    right.set_title("time ratio")
    right.legend(fontsize=8)
    fig.suptitle(title + " (two runs at a time on 2 cores)", fontsize=11)
    fig.tight_layout()
    out = os.path.join(RESULTS, out_name)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def plot_time_n() -> None:
    rows = [r for r in read_csv("runs.csv") if r["experiment"] == "time_n"]
    if not rows:
        print("skip time_n.png: no time_n runs in runs.csv")
        return
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    panels = ((axes[0], "policy_evolution_seconds", "policy evolution"), (axes[1], None, "whole run"))
    for ax, key, name in panels:
        for label in ("MADDPG", "MADDPG-PS"):
            points = sorted(
                (
                    int(r["n_agents"]),
                    float(r[key]) / float(r["episodes"]) * 1000 if key else float(r["seconds_per_1000_episodes"]),
                )
                for r in rows
                if r["label"] == label
            )
            if len(points) < 2:
                continue
            ns, seconds = map(np.array, zip(*points))
            slope, intercept = np.polyfit(np.log(ns), np.log(seconds), 1)
            ax.loglog(ns, seconds, "o", color=COLORS[label])
            ax.loglog(ns, np.exp(intercept) * ns**slope, "-", color=COLORS[label], label=f"{label}: fit N^{slope:.2f}")
            if key:  # the cost model's exponents through the smallest N
                ax.loglog(
                    ns,
                    seconds[0] * (ns / ns[0]) ** (2 if label == "MADDPG" else 1),
                    ":",
                    color=COLORS[label],
                    label=f"N^{2 if label == 'MADDPG' else 1} from N={ns[0]}",
                )
        ns = sorted({int(r["n_agents"]) for r in rows})
        ax.set_xticks(ns, [str(n) for n in ns])
        ax.minorticks_off()
        ax.set_xlabel("agents N (log)")
        ax.set_ylabel("seconds per 1000 episodes (log)")
        ax.set_title(f"simple_spread: {name}")
        ax.legend(fontsize=8)
    fig.suptitle(f"Time against N (one seed, {rows[0]['episodes']} episodes, two runs at a time on 2 cores)", fontsize=11)
    fig.tight_layout()
    out = os.path.join(RESULTS, "time_n.png")
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def plot_ablation() -> None:
    runs = [r for r in read_csv("runs.csv") if r["experiment"] == "ablation"]
    if not runs:
        print("skip ablation.png: no ablation runs in runs.csv")
        return
    episodes = int(runs[0]["episodes"])
    labels = list(dict.fromkeys(r["label"] for r in runs))
    fig, ax = plt.subplots(figsize=(10, 0.45 * len(labels) + 1.8))
    for k, label in enumerate(labels):
        values = [float(r["final_return_agent"]) for r in runs if r["label"] == label]
        ax.plot(values, [k] * len(values), ".", color=COLORS["MADDPG-PS"], markersize=7)
        ax.plot([np.mean(values)] * 2, [k - 0.3, k + 0.3], "-", color=COLORS["MADDPG-PS"], linewidth=2)
    maddpg = stats.maddpg_window_returns(read_csv("curves.csv"), episodes)
    if maddpg:
        ax.axvline(
            np.mean(maddpg),
            color=COLORS["MADDPG"],
            linestyle="--",
            label=f"MADDPG, same episodes ({len(maddpg)} seeds of fig4_spread)",
        )
    ax.set_yticks(range(len(labels)), [label.replace("MADDPG-PS ", "") for label in labels], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel(f"return per agent, episodes {episodes - 999}-{episodes} (dots: seeds, bar: mean)")
    ax.set_title("MADDPG-PS ablation, simple_spread N=3", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = os.path.join(RESULTS, "ablation.png")
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def mean_band(ax, xs: np.ndarray, per_seed: list[np.ndarray], label: str, color: str | None, style: str = "-") -> None:
    """Mean over seeds with its 95% t interval."""
    values = np.array(per_seed)
    mean = values.mean(axis=0)
    half = t_quantile_975(len(values) - 1) * values.std(axis=0, ddof=1) / np.sqrt(len(values)) if len(values) > 1 else 0 * mean
    ax.plot(xs, mean, style, label=f"{label} ({len(values)} seeds)", color=color)
    ax.fill_between(xs, mean - half, mean + half, alpha=0.2, color=color)


def gap_series(
    rows: list[dict], experiment: str, label: str, scale: float
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per seed: block ends, returns per agent (divided by `scale`), training seconds."""
    points: dict[str, list[tuple[int, float, float]]] = defaultdict(list)
    for r in rows:
        if r["experiment"] == experiment and r["label"] == label and r["class"] == "agent" and r.get("elapsed_seconds"):
            points[r["seed"]].append((int(r["episode"]), float(r["return"]) / scale, float(r["elapsed_seconds"])))
    return {seed: tuple(np.array(column) for column in zip(*sorted(p))) for seed, p in points.items()}


def long_run_panels(
    axes,
    rows: list[dict],
    experiment: str,
    title: str,
    labels: tuple[tuple[str, ...], ...] = (
        ("MADDPG", "MADDPG", COLORS["MADDPG"]),
        ("MADDPG-PS", "MADDPG-PS", COLORS["MADDPG-PS"]),
    ),
    scale: float = 3.0,
    ylabel: str = "shared reward / 3, last-1000-episode mean",
) -> None:
    """A 60000-episode experiment on two axes: each (run label, legend, colour[, experiment]) of `labels`,
    the return per agent (the curves' return over `scale`: the shared reward's team sum over its 3 agents)
    as a 1000-episode running mean (mean over seeds, 95% t band), against episodes and against training
    seconds. A fourth element takes that series from another experiment (one that runs against this
    experiment's MADDPG runs, as remedy_spread60k_team_optstate does)."""
    for run_label, label, color, *other in labels:
        series = gap_series(rows, other[0] if other else experiment, run_label, scale)
        if not series:
            continue
        episodes = next(iter(series.values()))[0]
        smooth = lambda v: np.convolve(v, np.ones(10) / 10, mode="valid")  # noqa: E731  (1000 episodes)
        mean_band(axes[0], episodes[9:], [smooth(r) for _, r, _ in series.values()], label, color)
        # from the first time every seed has a 1000-episode mean to the last time every seed has one
        grid = np.linspace(max(s[9] for _, _, s in series.values()), min(s[-1] for _, _, s in series.values()), 300)
        mean_band(axes[1], grid, [np.interp(grid, s[9:], smooth(r)) for _, r, s in series.values()], label, color)
    axes[0].set_xlabel("episode")
    axes[1].set_xlabel("training seconds (this machine, two runs at a time)")
    for ax in axes:
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8)


def plot_default_60k(out_name: str = "spread60k_default.png") -> None:
    """The paper's budget and reward: MADDPG-PS's default (I9, which sends the critics as they are
    there: remedy_spread60k_team_optstate's runs) and the first rule's default (both remedies:
    remedy_spread60k_team's), beside the MADDPG runs both were compared with."""
    rows = read_csv("curves.csv")
    if not all(gap_series(rows, "remedy_spread60k_team", label, 3.0) for label in ("MADDPG", "MADDPG-PS")):
        print(f"skip {out_name}: no remedy_spread60k_team curves in curves.csv")
        return
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.3))
    labels = (
        ("MADDPG", "MADDPG", COLORS["MADDPG"]),
        ("MADDPG-PS", "MADDPG-PS, the default (I9: critics as sent here)", "tab:red", "remedy_spread60k_team_optstate"),
        ("MADDPG-PS", "MADDPG-PS, the first rule's default (critics re-slotted)", COLORS["MADDPG-PS"]),
    )
    long_run_panels(axes, rows, "remedy_spread60k_team", "navigation N=3, the original's shared reward", labels)
    # the I9 runs came a day after the other two, under other load: their seconds are not comparable
    axes[1].set_title("by seconds: the red runs ran a day later, under other load (no time ratio)", fontsize=10)
    fig.suptitle("MADDPG-PS at the paper's 60000 episodes and shared reward, beside its own MADDPG runs", fontsize=11)
    fig.tight_layout()
    out = os.path.join(RESULTS, out_name)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def plot_card60k(out_name: str = "card60k.png") -> None:
    """The card's command (simple_spread N=4, mpe2 reward, 60000 episodes) beside MADDPG, with the
    optimizer state alone: the second rule's runs (docs/results.md)."""
    rows = read_csv("curves.csv")
    if not all(gap_series(rows, "card60k", label, 1.0) for label in ("MADDPG", "MADDPG-PS")):
        print(f"skip {out_name}: no card60k curves in curves.csv")
        return
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.3))
    labels = (
        ("MADDPG", "MADDPG", COLORS["MADDPG"]),
        ("MADDPG-PS", "MADDPG-PS, the default", COLORS["MADDPG-PS"]),
        ("MADDPG-PS --share-optimizer-state", "MADDPG-PS, the optimizer state alone", "tab:red"),
    )
    long_run_panels(
        axes, rows, "card60k", "navigation N=4, mpe2's reward", labels, 1.0, "return per agent, last-1000-episode mean"
    )
    fig.suptitle("The card's command at the paper's 60000 episodes, beside MADDPG", fontsize=11)
    fig.tight_layout()
    out = os.path.join(RESULTS, out_name)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def plot_gap() -> None:
    """Issue 13: the paper's budget and reward against episodes and against training seconds; the
    same number of updates per step; every condition's difference with its interval."""
    rows = read_csv("curves.csv")
    runs = read_csv("runs.csv")
    if not all(gap_series(rows, "gap_spread60k_team", label, 3.0) for label in ("MADDPG", "MADDPG-PS")):
        print("skip gap.png: no gap_spread60k_team curves in curves.csv")
        return
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    long_run_panels(axes[0], rows, "gap_spread60k_team", "navigation N=3, the original's shared reward")
    ax = axes[1, 0]
    for experiment, label, name, color, style in (
        ("gap_spread_schedule", "MADDPG", "MADDPG", COLORS["MADDPG"], "-"),
        ("gap_spread_schedule", "MADDPG-PS", "MADDPG-PS", COLORS["MADDPG-PS"], "-"),
        ("gap_spread_train33", "MADDPG-PS", "MADDPG-PS --train-every 33", "tab:green", "-"),
        ("gap_spread_optstate", "MADDPG-PS", "MADDPG-PS --share-optimizer-state", "tab:red", "-"),
    ):
        series = gap_series(rows, experiment, label, 1.0)
        if not series:
            continue
        smooth = lambda v: np.convolve(v, np.ones(10) / 10, mode="valid")  # noqa: E731
        grid = np.linspace(max(s[9] for _, _, s in series.values()), min(s[-1] for _, _, s in series.values()), 300)
        mean_band(ax, grid, [np.interp(grid, s[9:], smooth(r)) for _, r, s in series.values()], name, color, style)
    ax.set_xlabel("training seconds (this machine, two runs at a time)")
    ax.set_ylabel("mpe2 return per agent, last-1000-episode mean")
    ax.set_title("navigation N=3, 10000 episodes: the two remedies (green, red ran later, under other load)", fontsize=9)
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    names, diffs, lows, highs = [], [], [], []
    for condition in stats.GAP_CONDITIONS:
        a = [
            float(r[f"final_return_{condition.class_name}"])
            for r in runs
            if r["experiment"] == condition.maddpg and r["label"] == "MADDPG"
        ]
        b = [
            float(r[f"final_return_{condition.class_name}"])
            for r in runs
            if r["experiment"] == condition.ps and r["label"] == "MADDPG-PS"
        ]
        if len(a) > 1 and len(b) > 1:
            scale = condition.n_agents if condition.team else 1
            w = stats.welch([x / scale for x in a], [x / scale for x in b])
            names.append(condition.short or condition.name)
            diffs.append(w["diff"])
            lows.append(w["low"])
            highs.append(w["high"])
    y = np.arange(len(names))[::-1]
    ax.errorbar(diffs, y, xerr=[np.array(diffs) - lows, np.array(highs) - diffs], fmt="o", color="black", capsize=3)
    ax.axvline(0, color="gray", linestyle=":")
    ax.set_yticks(y, names, fontsize=7)
    ax.set_xlabel("MADDPG-PS - MADDPG, final return per agent [95%]")
    ax.set_title("every condition (stats.md)", fontsize=10)
    fig.suptitle("Does MADDPG-PS lose nothing?", fontsize=11)
    fig.tight_layout()
    out = os.path.join(RESULTS, "gap.png")
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


# The paper's figures again for MADDPG-PS's three readings of I6 and I8 (docs/results.md, "The remedy
# on the paper's whole matrix"). Each remedy experiment has its own MADDPG runs; the paper's reading
# is the published runs' (fig4_*, fig67_*: other sessions' code and floats, so only beside them).
READINGS = (
    ("paper's reading (receivers keep their Adam moments, critics as sent)", "tab:orange", "--"),
    ("--share-optimizer-state", "tab:green", "-"),
    ("both: --share-optimizer-state --critic-slots aligned", "tab:red", "-"),
)


def reading_runs(condition: str) -> list[tuple[str, str, str, str, str]]:
    """(experiment, label, shown label, color, line style) of each curve of a condition: MADDPG,
    then the three readings, for a key of stats.READING_CONDITIONS ("spread_n{N}", "tag",
    "worldcomm"), whose pairing of runs the tables use too. The MADDPG curve is the remedy
    experiments' own MADDPG runs."""
    readings = next(readings for key, _, _, readings in stats.READING_CONDITIONS if key == condition)
    (paper, paper_color, paper_style), (optstate, opt_color, _), (both, both_color, _) = READINGS
    shown = {
        "the paper's": (f"{paper} [published runs]", paper_color, paper_style),
        "--share-optimizer-state": (optstate, opt_color, "-"),
        "both": (both, both_color, "-"),
    }
    maddpg_experiment = readings["--share-optimizer-state"][2]
    return [
        (maddpg_experiment, "MADDPG", "MADDPG", COLORS["MADDPG"], "-"),
        *[(readings[name][0], readings[name][1], *shown[name]) for name in stats.READING_NAMES],
    ]


def plot_reading_curves(panels: list[tuple[str, str, str]], out_name: str, title: str) -> None:
    """panels: (condition, class, title). Mean over seeds with a 95% t interval, per reading."""
    rows = read_csv("curves.csv")
    present = [
        (condition, class_name, panel_title)
        for condition, class_name, panel_title in panels
        if any(r["experiment"] == f"remedy_{condition}" for r in rows)
    ]
    if not present:
        print(f"skip {out_name}: no remedy curves in curves.csv")
        return
    fig, axes = plt.subplots(1, len(present), figsize=(4.6 * len(present), 3.9), squeeze=False)
    for ax, (condition, class_name, panel_title) in zip(axes[0], present):
        for experiment, label, shown, color, style in reading_runs(condition):
            points: dict[int, dict[str, float]] = defaultdict(dict)
            for r in rows:
                if r["experiment"] == experiment and r["label"] == label and r["class"] == class_name:
                    points[int(r["episode"])][r["seed"]] = float(r["return"])
            if not points:
                continue
            episodes = sorted(points)
            per_seed = [
                np.array([points[e][s] for e in episodes])
                for s in sorted(points[episodes[0]])
                if all(s in points[e] for e in episodes)
            ]
            mean_band(ax, np.array(episodes), per_seed, shown, color, style)
        ax.set_title(panel_title, fontsize=10)
        ax.set_xlabel("episode")
        ax.set_ylabel(f"mean episode return per agent ({class_name})")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=8)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    out = os.path.join(RESULTS, out_name)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def plot_reading_times(out_name: str = "fig56_readings_time.png") -> None:
    """Figs. 5 and 6 for the readings: whole-run time, MADDPG-PS over its condition's MADDPG run of the
    same seed, per seed and median, beside the paper's ratio."""
    rows = read_csv("runs.csv")
    conditions = [
        ("spread_n2", "N=2", PAPER_WHOLE_RUN_RATIO[2]),
        ("spread_n3", "N=3", PAPER_WHOLE_RUN_RATIO[3]),
        ("spread_n4", "N=4", PAPER_WHOLE_RUN_RATIO[4]),
        ("spread_n5", "N=5", PAPER_WHOLE_RUN_RATIO[5]),
        ("tag", "predator-prey", PAPER_FIG5_RATIO["fig4_tag"]),
        ("worldcomm", "chasing", PAPER_FIG5_RATIO["fig4_worldcomm"]),
    ]
    present = [c for c in conditions if any(r["experiment"] == f"remedy_{c[0]}" for r in rows)]
    if not present:
        print(f"skip {out_name}: no remedy runs in runs.csv")
        return
    fig, ax = plt.subplots(figsize=(10, 4))
    for k, (condition, _, paper) in enumerate(present):
        runs = reading_runs(condition)
        maddpg = {
            r["seed"]: float(r["seconds_per_1000_episodes"])
            for r in rows
            if r["experiment"] == runs[0][0] and r["label"] == "MADDPG"
        }
        for offset, (experiment, label, shown, color, _) in zip((-0.25, 0.0, 0.25), runs[1:]):
            ratios = [
                float(r["seconds_per_1000_episodes"]) / maddpg[r["seed"]]
                for r in rows
                if r["experiment"] == experiment and r["label"] == label and r["seed"] in maddpg
            ]
            if experiment.startswith("fig"):  # the published runs' ratio is against their own MADDPG runs
                ratios = stats.time_ratios(rows, experiment)
            if ratios:
                ax.plot([k + offset] * len(ratios), ratios, ".", color=color, markersize=5)
                ax.plot(
                    [k + offset - 0.1, k + offset + 0.1],
                    [np.median(ratios)] * 2,
                    "-",
                    color=color,
                    linewidth=2,
                    label=shown if k == 0 else None,
                )
        ax.plot([k - 0.4, k + 0.4], [paper] * 2, "k--", linewidth=1, label="paper" if k == 0 else None)
    ax.axhline(1.0, color="gray", linewidth=0.5)
    ax.set_xticks(range(len(present)), [name for _, name, _ in present])
    ax.set_ylabel("MADDPG-PS / MADDPG whole-run time (same seed)")
    ax.legend(fontsize=7)
    ax.set_title("Figs. 5 and 6 for each reading (dots: seeds; bars: medians; two runs at a time on 2 cores)", fontsize=10)
    fig.tight_layout()
    out = os.path.join(RESULTS, out_name)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


MECHANISM_COLORS = {
    "MADDPG": "tab:blue",
    "MADDPG-PS": "tab:orange",
    "MADDPG-PS --share-optimizer-state": "tab:green",
    "MADDPG-PS both": "tab:red",
}
MECHANISM_TAGS = (
    ("optimizer/param_step/actor/agent", "actor step size (L2)"),
    ("optimizer/moment_cosine/actor/agent", "actor: cos(Adam m before the step, gradient)"),
    ("optimizer/param_step/critic/agent", "critic step size (L2)"),
    ("optimizer/moment_cosine/critic/agent", "critic: cos(Adam m before the step, gradient)"),
    ("sharing/staleness/agent", "drawn agent: evolutions since its last step"),
)


def mechanism_series(
    experiment: str = "mechanism_spread", window: int = 10
) -> dict[tuple[str, str], tuple[np.ndarray, list[np.ndarray]]]:
    """A mechanism experiment's optimizer diagnostics from scalars.csv.gz: per (label, tag), the
    logged steps and, per seed, the values as a running mean over `window` points."""
    import gzip

    runs = {r["run_id"]: r for r in read_csv("runs.csv") if r["experiment"] == experiment}
    path = os.path.join(RESULTS, "scalars.csv.gz")
    if not runs or not os.path.exists(path):
        return {}
    wanted = {tag for tag, _ in MECHANISM_TAGS}
    points: dict[tuple[str, str, str], list[tuple[int, float]]] = defaultdict(list)
    with gzip.open(path, "rt") as f:
        for row in csv.DictReader(f):
            if row["run_id"] in runs and row["tag"] in wanted:
                run = runs[row["run_id"]]
                points[(run["label"], row["tag"], run["seed"])].append((int(row["step"]), float(row["value"])))
    series: dict[tuple[str, str], tuple[np.ndarray, list[np.ndarray]]] = {}
    for (label, tag, _seed), values in sorted(points.items()):
        steps, ys = (np.array(column) for column in zip(*sorted(values)))
        smooth = np.convolve(ys, np.ones(window) / window, mode="valid")
        xs, per_seed = series.setdefault((label, tag), (steps[window - 1 :], []))
        length = min(len(xs), len(smooth), *(len(y) for y in per_seed)) if per_seed else min(len(xs), len(smooth))
        series[(label, tag)] = (xs[:length], [y[:length] for y in per_seed] + [smooth[:length]])
    return series


def plot_mechanism(
    experiment: str = "mechanism_spread", out_name: str = "mechanism.png", scenario: str = "simple_spread N=3"
) -> None:
    series = mechanism_series(experiment)
    if not series:
        print(f"skipped {out_name}: no {experiment} scalars in benchmarks/results")
        return
    labels = list(dict.fromkeys(label for label, _ in series))
    fig, axes = plt.subplots(1, len(MECHANISM_TAGS), figsize=(4.2 * len(MECHANISM_TAGS), 3.6))
    for ax, (tag, title) in zip(axes, MECHANISM_TAGS):
        for label in sorted(labels, key=list(MECHANISM_COLORS).index):
            if (label, tag) in series:
                xs, per_seed = series[(label, tag)]
                mean_band(ax, xs, per_seed, label, MECHANISM_COLORS[label])
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("environment step")
    axes[0].legend(fontsize=7)
    fig.suptitle(
        f"Why the optimizer state matters: {scenario}, the sharing class's updated agents at each logged "
        "policy evolution (running mean of 10 points)",
        fontsize=10,
    )
    fig.tight_layout()
    out = os.path.join(RESULTS, out_name)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    read_csv("runs.csv"), read_csv("curves.csv")  # a damaged file: one line, and no figure redrawn
    plot_speed()
    plot_curves(
        [
            ("fig4_spread", "agent", "cooperative navigation, N=3"),
            ("fig4_tag", "adversary", "predator-prey: adversaries (PS) vs 1 prey"),
            ("fig4_worldcomm", "agent", "chasing: 2 good agents (PS) vs 4 adversaries"),
        ],
        "fig4_curves.png",
        "Fig. 4: MADDPG vs MADDPG-PS",
    )
    plot_time_bars(
        [
            ("fig4_spread", "navigation N=3", PAPER_FIG5_RATIO["fig4_spread"]),
            ("fig4_tag", "predator-prey", PAPER_FIG5_RATIO["fig4_tag"]),
            ("fig4_worldcomm", "chasing", PAPER_FIG5_RATIO["fig4_worldcomm"]),
        ],
        "fig5_time.png",
        "Fig. 5: training time on the three scenarios",
    )
    plot_time_bars(
        [
            (experiment, f"N={n}", PAPER_WHOLE_RUN_RATIO[n])
            for n, experiment in ((2, "fig67_spread_n2"), (3, "fig4_spread"), (4, "fig67_spread_n4"), (5, "fig67_spread_n5"))
        ],
        "fig6_time.png",
        "Fig. 6: cooperative navigation, training time against N",
    )
    plot_curves(
        [
            (experiment, "agent", f"cooperative navigation, N={n}")
            for n, experiment in ((2, "fig67_spread_n2"), (3, "fig4_spread"), (4, "fig67_spread_n4"), (5, "fig67_spread_n5"))
        ],
        "fig7_curves.png",
        "Fig. 7: cooperative navigation with N agents",
    )
    plot_time_n()
    plot_ablation()
    plot_gap()
    plot_default_60k()
    plot_card60k()
    plot_mechanism()
    plot_mechanism("mechanism_worldcomm", "mechanism_worldcomm.png", "chasing, the good agents")
    plot_reading_curves(
        [
            ("spread_n3", "agent", "cooperative navigation, N=3"),
            ("tag", "adversary", "predator-prey: adversaries (PS) vs 1 prey"),
            ("worldcomm", "agent", "chasing: 2 good agents (PS) vs 4 adversaries"),
        ],
        "fig4_readings.png",
        "Fig. 4 for each reading of MADDPG-PS",
    )
    plot_reading_curves(
        [(f"spread_n{n}", "agent", f"cooperative navigation, N={n}") for n in (2, 3, 4, 5)],
        "fig7_readings.png",
        "Fig. 7 for each reading of MADDPG-PS",
    )
    plot_reading_times()
