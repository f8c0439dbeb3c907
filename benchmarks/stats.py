"""Tables of the sweep's results: final return per seed, noise-free evaluation, time ratios,
and whether MADDPG-PS differs from MADDPG (Welch's t, the 95% interval of the difference).

    python benchmarks/stats.py      # reads benchmarks/results/runs.csv, writes benchmarks/results/stats.md

For each experiment and class: mean +/- std over seeds of each seed's final return (the mean
episode return per agent of the class over its last 1000 training episodes, with exploration
noise), the same for the noise-free evaluation (100 episodes after training), the seconds per
1000 episodes, and MADDPG-PS minus MADDPG with Welch's t test.
"""

from __future__ import annotations

import csv
import math
import os
import statistics
import sys
from collections import defaultdict
from dataclasses import dataclass
from typing import NoReturn

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import mpe_utils  # noqa: E402  the scenarios' reward structure, for I9's cells of the second rule

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
PAPER_TIME_SAVING = {
    "fig4_spread": 13.5,
    "fig4_tag": 17.1,
    "fig4_worldcomm": 14.0,
    "fig67_spread_n2": 5.8,
    "fig67_spread_n4": 19.9,
    "card60k": 19.9,
    "fig67_spread_n5": 22.0,
}


REQUIRED_COLUMNS = {
    "runs.csv": ("experiment", "label", "run_id", "seed"),
    "curves.csv": ("experiment", "label", "run_id", "episode"),
}


def read_results_csv(path: str) -> list[dict]:
    """The rows of a results file that `sweep.py collect` wrote, or one `error:` line and exit status 2
    for one that is damaged (empty, header only, a row cut short or with extra fields, a column
    missing): so that nothing is computed, nor any committed table or figure rewritten, from it."""
    name = os.path.basename(path)

    def refuse(problem: str) -> NoReturn:
        print(
            f"error: {path}: {problem}; the committed outputs are left as they are "
            f"(`python benchmarks/sweep.py collect` writes it whole)",
            file=sys.stderr,
        )
        sys.exit(2)

    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        header = reader.fieldnames or []
    if not header:
        refuse("it is empty")
    missing = [column for column in REQUIRED_COLUMNS.get(name, ()) if column not in header]
    if missing:
        refuse(f"it has no column {', '.join(missing)}")
    if not rows:
        refuse("it holds a header and no rows")
    for number, row in enumerate(rows, start=2):
        if None in row or None in row.values():
            refuse(f"line {number} has {'more' if None in row else 'fewer'} fields than the header (a file cut short?)")
    return rows


def welch(a: list[float], b: list[float]) -> dict:
    """b - a: the difference of means, Welch's t, its degrees of freedom, two-sided p, 95% interval
    (scipy.stats.ttest_ind with equal_var=False)."""
    from scipy import stats as scipy_stats

    diff = statistics.mean(b) - statistics.mean(a)
    if statistics.variance(a) == 0 and statistics.variance(b) == 0:  # scipy says nan; nothing to test
        return {
            "diff": diff,
            "t": 0.0,
            "dof": float(len(a) + len(b) - 2),
            "p": 1.0 if diff == 0 else 0.0,
            "low": diff,
            "high": diff,
        }
    result = scipy_stats.ttest_ind(b, a, equal_var=False)
    interval = result.confidence_interval(0.95)
    return {
        "diff": diff,
        "t": float(result.statistic),
        "dof": float(result.df),
        "p": float(result.pvalue),
        "low": float(interval.low),
        "high": float(interval.high),
    }


def loglog_slope(xs: list[float], ys: list[float]) -> float:
    """The least-squares slope of log y on log x: the exponent k of y ~ x^k."""
    lx, ly = [math.log(x) for x in xs], [math.log(y) for y in ys]
    mx, my = statistics.mean(lx), statistics.mean(ly)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / sum((a - mx) ** 2 for a in lx)


def window_mean(blocks: dict[int, float], first: int, last: int) -> float:
    """Mean of the curve blocks (keyed by their last episode) that lie in episodes first+1..last."""
    inside = [value for end, value in blocks.items() if first < end <= last]
    if not inside:
        raise ValueError(f"no blocks in episodes {first + 1}..{last}")
    return statistics.mean(inside)


def maddpg_window_returns(curves: list[dict], episodes: int) -> list[float]:
    """Per seed, fig4_spread MADDPG's mean return per agent over episodes episodes-999..episodes
    (the ablation's MADDPG reference: a MADDPG run does not depend on its budget)."""
    blocks: dict[str, dict[int, float]] = defaultdict(dict)
    for c in curves:
        if c["experiment"] == "fig4_spread" and c["label"] == "MADDPG" and c["class"] == "agent":
            blocks[c["seed"]][int(c["episode"])] = float(c["return"])
    return [window_mean(b, episodes - 1000, episodes) for b in blocks.values() if max(b) >= episodes]


def time_ratios(rows: list[dict], experiment: str) -> list[float]:
    """Whole-run seconds per 1000 episodes, MADDPG-PS over MADDPG of the same seed."""
    maddpg = {
        r["seed"]: float(r["seconds_per_1000_episodes"])
        for r in rows
        if r["experiment"] == experiment and r["label"] == "MADDPG"
    }
    return [
        float(r["seconds_per_1000_episodes"]) / maddpg[r["seed"]]
        for r in rows
        if r["experiment"] == experiment and r["label"] == "MADDPG-PS" and r["seed"] in maddpg
    ]


def fmt_welch(a: list[float], b: list[float]) -> str:
    if len(a) < 2 or len(b) < 2:
        return "n/a (needs 2 seeds each)"
    w = welch(a, b)
    p = "p < 0.001" if w["p"] < 0.001 else f"p = {w['p']:.3f}"
    return f"{w['diff']:+.2f} [{w['low']:+.2f}, {w['high']:+.2f}], {p}"


def time_ratio_lines(rows: list[dict]) -> list[str]:
    """Whole-run seconds per 1000 episodes, MADDPG-PS over MADDPG of the same seed, per experiment."""
    lines = [
        "## Time, MADDPG-PS / MADDPG, against the paper",
        "",
        "Seconds per 1000 episodes of the whole run; the ratio is taken per seed (same seed, same scenario),",
        "then its median and range over seeds. The sweep ran two runs at a time on two cores.",
        "",
        "| experiment | seeds | MADDPG s/1000 ep (median) | MADDPG-PS s/1000 ep (median) | ratio, median [range] | paper |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for experiment, paper in PAPER_TIME_SAVING.items():
        maddpg = {
            r["seed"]: float(r["seconds_per_1000_episodes"])
            for r in rows
            if r["experiment"] == experiment and r["label"] == "MADDPG"
        }
        ps = {
            r["seed"]: float(r["seconds_per_1000_episodes"])
            for r in rows
            if r["experiment"] == experiment and r["label"] == "MADDPG-PS"
        }
        ratios = time_ratios(rows, experiment)
        if ratios:
            lines.append(
                f"| {experiment} | {len(ratios)} | {statistics.median(maddpg.values()):.1f} | "
                f"{statistics.median(ps.values()):.1f} | {statistics.median(ratios):.3f} "
                f"[{min(ratios):.3f}-{max(ratios):.3f}] | {1 - paper / 100:.3f} ({paper}% less) |"
            )
    return lines + [""]


def time_n_lines(rows: list[dict]) -> list[str]:
    """Policy-evolution and whole-run time against N (one seed per point), and the fitted exponents."""
    runs = [r for r in rows if r["experiment"] == "time_n"]
    if not runs:
        return []
    per = lambda r, key: float(r[key]) / float(r["episodes"]) * 1000  # noqa: E731
    by_n: dict[int, dict[str, dict]] = defaultdict(dict)
    for r in runs:
        by_n[int(r["n_agents"])][r["label"]] = r
    lines = [
        "## time_n: time against the number of agents (simple_spread, one seed, "
        f"{runs[0]['episodes']} episodes, learning from step 1024)",
        "",
        "| N | MADDPG policy evolution s/1000 ep | MADDPG-PS policy evolution | ratio (1/N) | MADDPG whole run | MADDPG-PS whole run | ratio |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    both = sorted(n for n, labels in by_n.items() if {"MADDPG", "MADDPG-PS"} <= set(labels))
    for n in both:
        m, p = by_n[n]["MADDPG"], by_n[n]["MADDPG-PS"]
        pe_m, pe_p = per(m, "policy_evolution_seconds"), per(p, "policy_evolution_seconds")
        wall_m, wall_p = float(m["seconds_per_1000_episodes"]), float(p["seconds_per_1000_episodes"])
        lines.append(
            f"| {n} | {pe_m:.1f} | {pe_p:.1f} | {pe_p / pe_m:.2f} ({1 / n:.2f}) | {wall_m:.1f} | {wall_p:.1f} | "
            f"{wall_p / wall_m:.2f} |"
        )
    if len(both) >= 2:
        lines += [""]
        for label in ("MADDPG", "MADDPG-PS"):
            pe = [per(by_n[n][label], "policy_evolution_seconds") for n in both]
            wall = [float(by_n[n][label]["seconds_per_1000_episodes"]) for n in both]
            lines.append(
                f"- {label}: policy evolution grows as N^{loglog_slope(both, pe):.2f}, the whole run as "
                f"N^{loglog_slope(both, wall):.2f} (least squares on log-log, N = {both[0]}..{both[-1]})"
            )
        ratio = [
            per(by_n[n]["MADDPG-PS"], "policy_evolution_seconds") / per(by_n[n]["MADDPG"], "policy_evolution_seconds")
            for n in both
        ]
        lines.append(
            f"- policy evolution, MADDPG-PS / MADDPG: as N^{loglog_slope(both, ratio):.2f} "
            "(the cost model, Eq. (2) / Eq. (1): N^-1)"
        )
    return lines + [""]


def ablation_lines(rows: list[dict], curves: list[dict]) -> list[str]:
    """Each ablation configuration against MADDPG-PS with the defaults at the same budget (Welch),
    and MADDPG over the same episodes of its fig4_spread runs (a MADDPG run does not depend on
    its budget, so its first episodes are those of a shorter run)."""
    runs = [r for r in rows if r["experiment"] == "ablation"]
    if not runs:
        return []
    episodes = int(runs[0]["episodes"])
    final = lambda label: [float(r["final_return_agent"]) for r in runs if r["label"] == label]  # noqa: E731
    maddpg = maddpg_window_returns(curves, episodes)
    defaults = final("MADDPG-PS defaults")
    lines = [
        f"## ablation: final return per agent (episodes {episodes - 999}-{episodes}), simple_spread N=3",
        "",
        "| configuration | seeds | final return (mean +/- std) | minus MADDPG-PS defaults [95%], Welch | minus MADDPG [95%], Welch |",
        "| --- | --- | --- | --- | --- |",
    ]
    sd = lambda v: statistics.stdev(v) if len(v) > 1 else 0.0  # noqa: E731
    if maddpg:
        lines.append(
            f"| MADDPG (fig4_spread runs, same episodes) | {len(maddpg)} | {statistics.mean(maddpg):.2f} +/- "
            f"{sd(maddpg):.2f} | | |"
        )
    for label in dict.fromkeys(r["label"] for r in runs):
        values = final(label)
        versus_defaults = "" if label == "MADDPG-PS defaults" else fmt_welch(defaults, values)
        lines.append(
            f"| {label} | {len(values)} | {statistics.mean(values):.2f} +/- {sd(values):.2f} | "
            f"{versus_defaults} | {fmt_welch(maddpg, values) if maddpg else 'n/a'} |"
        )
    return lines + [""]


def ablation_schedule_lines(rows: list[dict]) -> list[str]:
    """The schedule rows again with the remainder carried, beside the ablation's rows of the same
    flags, which ran with the remainder dropped."""
    runs = [r for r in rows if r["experiment"] == "ablation_schedule"]
    if not runs:
        return []
    episodes = int(runs[0]["episodes"])
    sd = lambda v: statistics.stdev(v) if len(v) > 1 else 0.0  # noqa: E731
    lines = [
        f"## ablation_schedule: the schedule with its remainder carried (simple_spread N=3, {episodes} episodes)",
        "",
        "Final return per agent (last 1000 episodes), mean +/- std over seeds; shares per policy evolution from",
        "summary.json; the ablation's rows of the same flags ran with the remainder dropped (one share per evolution for any",
        "interval from 51 to 100 steps).",
        "",
        "| configuration | seeds | final return | shares per policy evolution | remainder dropped (ablation) |",
        "| --- | --- | --- | --- | --- |",
    ]
    # the same flags with the remainder dropped: the linear default; and the constant 100 for comparison
    before = {"MADDPG-PS linear 100->50, remainder carried": "MADDPG-PS defaults"}
    old: dict[str, list[float]] = defaultdict(list)
    for r in rows:
        if r["experiment"] == "ablation":
            old[r["label"]].append(float(r["final_return_agent"]))
    for label in dict.fromkeys(r["label"] for r in runs):
        mine = [r for r in runs if r["label"] == label]
        final = [float(r["final_return_agent"]) for r in mine]
        per = [float(r["shares_agent"]) / float(r["policy_evolutions"]) for r in mine if r.get("shares_agent")]
        reference = old.get(before.get(label, ""), [])
        versus = (
            (f"{statistics.mean(reference):.2f} +/- {sd(reference):.2f}; carried minus before: {fmt_welch(reference, final)}")
            if reference
            else ""
        )
        lines.append(
            f"| {label} | {len(final)} | {statistics.mean(final):.2f} +/- {sd(final):.2f} | "
            f"{statistics.mean(per) if per else float('nan'):.3f} | {versus} |"
        )
    constant = old.get("MADDPG-PS --share-schedule constant", [])
    if constant:
        lines.append(
            f"| (ablation) constant 100, one share per evolution | {len(constant)} | "
            f"{statistics.mean(constant):.2f} +/- {sd(constant):.2f} | 1.000 | |"
        )
    return lines + [""]


# ---------------------------------------------------------------- does MADDPG-PS lose nothing?
# One row per condition: MADDPG-PS's runs against MADDPG's with the same options. Where an option is
# MADDPG-PS's own, MADDPG's runs are another experiment's: gap_spread_schedule's (same code, same
# session), or for chasing fig4_worldcomm's (other code, on the PettingZoo backend: its time is not
# comparable, so no time ratio). "team": the shared reward is every agent's, so its returns are
# divided by N to put them on a per-agent scale (still not mpe2's reward: compare task metrics).
@dataclass(frozen=True)
class Condition:
    name: str
    ps: str  # the experiment of the MADDPG-PS runs
    maddpg: str  # the experiment of the MADDPG runs
    class_name: str = "agent"
    n_agents: int = 3
    team: bool = False
    same_session: bool = True  # both methods' runs made by the same code in one sweep: times compare
    paired: bool = True  # each seed's two runs ran one right after the other (else: times under other load)
    short: str = ""  # the figure's label
    ps_label: str = "MADDPG-PS"  # the label of the MADDPG-PS runs in their experiment


GAP_CONDITIONS = [
    Condition(
        "published (fig4_spread): mpe2 reward, share remainder dropped", "fig4_spread", "fig4_spread", short="published N=3"
    ),
    Condition(
        "schedule with its remainder carried (1 -> 2 shares per evolution)",
        "gap_spread_schedule",
        "gap_spread_schedule",
        short="remainder carried",
    ),
    Condition(
        "the paper's reward: the original's shared reward",
        "gap_spread_team",
        "gap_spread_team",
        team=True,
        short="shared reward",
    ),
    Condition(
        "shared reward, the paper's 60000 episodes",
        "gap_spread60k_team",
        "gap_spread60k_team",
        team=True,
        short="shared reward, 60000 ep",
    ),
    Condition(
        "shared reward, 60000 episodes, --share-optimizer-state",
        "gap_spread60k_team_optstate",
        "gap_spread60k_team",
        team=True,
        paired=False,
        short="shared reward, 60000 ep, optimizer state",
    ),
    Condition(
        "shared reward, N=5", "gap_spread_n5_team", "gap_spread_n5_team", n_agents=5, team=True, short="shared reward, N=5"
    ),
    Condition(
        "published N=5 (fig67_spread_n5): mpe2 reward", "fig67_spread_n5", "fig67_spread_n5", n_agents=5, short="published N=5"
    ),
    Condition("--agent-id (mpe2 reward), both methods", "gap_spread_agentid", "gap_spread_agentid", short="--agent-id"),
    Condition(
        "--share-optimizer-state", "gap_spread_optstate", "gap_spread_schedule", paired=False, short="--share-optimizer-state"
    ),
    Condition(
        "--train-every 33: as many updates per step as MADDPG",
        "gap_spread_train33",
        "gap_spread_schedule",
        paired=False,
        short="--train-every 33",
    ),
    Condition(
        "published chasing (fig4_worldcomm), good agents",
        "fig4_worldcomm",
        "fig4_worldcomm",
        n_agents=6,
        short="published chasing",
    ),
    Condition(
        "chasing, --critic-slots aligned, good agents",
        "gap_worldcomm_aligned",
        "fig4_worldcomm",
        n_agents=6,
        same_session=False,
        short="chasing, aligned critics",
    ),
]
# The remedy on the paper's matrix: receivers take the sender's Adam moments (--share-optimizer-state),
# alone and with the aligned critic slots (--critic-slots aligned, "both"). The both-remedy runs
# are MADDPG-PS only: their MADDPG reference is the same condition's remedy_* runs (same code and
# seeds: bit-identical returns), so their time ratio is not a paired one.
REMEDY_CONDITIONS = [
    *[
        c
        for n in (2, 3, 4, 5)
        for c in (
            Condition(
                f"cooperative navigation N={n}, --share-optimizer-state",
                f"remedy_spread_n{n}",
                f"remedy_spread_n{n}",
                n_agents=n,
                short=f"N={n}",
            ),
            Condition(
                f"cooperative navigation N={n}, both",
                f"remedy_both_spread_n{n}",
                f"remedy_spread_n{n}",
                n_agents=n,
                paired=False,
                short=f"N={n}, both",
            ),
        )
    ],
    Condition(
        "predator-prey (the predators share), --share-optimizer-state",
        "remedy_tag",
        "remedy_tag",
        class_name="adversary",
        n_agents=4,
        short="predator-prey",
    ),
    Condition(
        "predator-prey, both",
        "remedy_both_tag",
        "remedy_tag",
        class_name="adversary",
        n_agents=4,
        paired=False,
        short="predator-prey, both",
    ),
    *[
        Condition(
            f"chasing (the good agents share), {what}",
            "remedy_worldcomm",
            "remedy_worldcomm",
            n_agents=6,
            ps_label=f"MADDPG-PS {label}",
            short=f"chasing, {what}",
        )
        for what, label in (
            ("--share-optimizer-state", "--share-optimizer-state"),
            ("--critic-slots aligned", "--critic-slots aligned"),
            ("both", "both"),
        )
    ],
    Condition(
        "shared reward, the paper's 60000 episodes, both (the default)",
        "remedy_spread60k_team",
        "remedy_spread60k_team",
        team=True,
        short="60000 ep, shared reward",
    ),
    Condition(
        "shared reward, the paper's 60000 episodes, --share-optimizer-state (a follow-up)",
        "remedy_spread60k_team_optstate",
        "remedy_spread60k_team",
        team=True,
        paired=False,
        short="60000 ep, shared reward, optimizer state",
    ),
    Condition(
        "the card's command: N=4, mpe2 reward, the paper's 60000 episodes, both (the default)",
        "card60k",
        "card60k",
        n_agents=4,
        short="card's command",
    ),
    Condition(
        "the card's command, --share-optimizer-state alone (critics as sent)",
        "card60k",
        "card60k",
        n_agents=4,
        paired=False,
        ps_label="MADDPG-PS --share-optimizer-state",
        short="card's command, optimizer state",
    ),
]
GAP_METRICS = {
    "simple_spread": [
        ("eval_mean_min_dist_sum_per_step", "distance"),
        ("eval_collisions_per_episode", "collisions"),
        ("eval_mean_occupied_landmarks_per_step", "occupied"),
    ],
    "simple_world_comm": [("eval_touches_per_episode", "touches")],
}


def mean_interval(values: list[float]) -> tuple[float, float, float]:
    """The mean and its 95% t interval (scipy.stats.t)."""
    from scipy import stats as scipy_stats

    mean = statistics.mean(values)
    if len(values) < 2:
        return mean, float("nan"), float("nan")
    half = scipy_stats.t.ppf(0.975, len(values) - 1) * statistics.stdev(values) / math.sqrt(len(values))
    return mean, mean - half, mean + half


def trailing_means(blocks: dict[int, float], width: int) -> dict[int, float]:
    """The mean of the `width` blocks that end at each block (keyed by their last episode), from the
    `width`-th block on: a curve block of 100 episodes with width 10 is the last-1000-episode mean."""
    ends = sorted(blocks)
    return {
        end: statistics.mean(blocks[e] for e in ends[k - width + 1 : k + 1]) for k, end in enumerate(ends) if k + 1 >= width
    }


def time_to_target(blocks: dict[int, float], elapsed: dict[int, float], target: float, width: int) -> tuple[int, float] | None:
    """The first block end where the trailing mean return reaches `target`, with the training
    seconds then (returns.csv's elapsed_seconds); None if it never does."""
    for end, value in trailing_means(blocks, width).items():
        if value >= target:
            return end, elapsed[end]
    return None


def run_curves(curves: list[dict], experiment: str, label: str, class_name: str) -> dict[str, tuple[dict, dict]]:
    """Per seed: {block end: return} and {block end: elapsed seconds} (empty without elapsed)."""
    out: dict[str, tuple[dict, dict]] = defaultdict(lambda: ({}, {}))
    for c in curves:
        if c["experiment"] == experiment and c["label"] == label and c["class"] == class_name:
            returns, elapsed = out[c["seed"]]
            returns[int(c["episode"])] = float(c["return"])
            if c.get("elapsed_seconds"):
                elapsed[int(c["episode"])] = float(c["elapsed_seconds"])
    return dict(out)


UNPAIRED_GAP = (
    "MADDPG-PS ran 20 to 60 minutes after its MADDPG reference, under other load (the sweep shared two cores with other work)"
)
UNPAIRED_REMEDY = (
    "MADDPG-PS (both remedies) ran in the same sweep as its reference, but not beside it (its MADDPG runs "
    "are the remedy rows')"
)


def gap_lines(
    rows: list[dict],
    curves: list[dict],
    conditions: list[Condition] = GAP_CONDITIONS,
    title: str = "Does MADDPG-PS lose nothing?",
    unpaired: str = UNPAIRED_GAP,
) -> list[str]:
    def runs(experiment: str, label: str) -> dict[str, dict]:
        return {r["seed"]: r for r in rows if r["experiment"] == experiment and r["label"] == label}

    def cell(maddpg: list[float], ps: list[float], digits: int = 2) -> str:
        if len(maddpg) < 2 or len(ps) < 2:
            return "n/a"
        w = welch(maddpg, ps)
        p = "< 0.001" if w["p"] < 0.001 else f"{w['p']:.3f}"
        return f"{w['diff']:+.{digits}f} [{w['low']:+.{digits}f}, {w['high']:+.{digits}f}], p {p}"

    lines = [
        f"## {title}",
        "",
        "MADDPG-PS minus MADDPG under each condition; Welch's t over seeds, 95% interval. Final return: per agent,",
        "mean over the last 1000 training episodes (with exploration noise); shared-reward rows divided by N.",
        "Task metrics: noise-free evaluation, 100 episodes per seed, MADDPG -> MADDPG-PS (means over seeds).",
        "Time: whole-run seconds per 1000 episodes, MADDPG-PS / MADDPG per seed, median. *",
        f"{unpaired}: not a",
        "controlled time comparison; the episodes are.",
        "",
        "| condition | seeds, PS vs MADDPG | episodes | MADDPG final return | MADDPG-PS - MADDPG | task metrics, MADDPG -> MADDPG-PS (Welch p) | time ratio |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    timing = []
    for c in conditions:
        ps, maddpg = runs(c.ps, c.ps_label), runs(c.maddpg, "MADDPG")
        if not ps or not maddpg:
            continue
        scale = c.n_agents if c.team else 1
        key = f"final_return_{c.class_name}"
        a = [float(r[key]) / scale for r in maddpg.values()]
        b = [float(r[key]) / scale for r in ps.values()]
        env = next(iter(ps.values()))["env"]
        metrics = []
        for metric, name in GAP_METRICS.get(env, []):
            ma = [float(r[metric]) for r in maddpg.values() if r.get(metric)]
            mb = [float(r[metric]) for r in ps.values() if r.get(metric)]
            if ma and mb:
                p = welch(ma, mb)["p"] if len(ma) > 1 and len(mb) > 1 else float("nan")
                metrics.append(
                    f"{name} {statistics.mean(ma):.2f} -> {statistics.mean(mb):.2f} "
                    f"({'p < 0.001' if p < 0.001 else f'p {p:.3f}'})"
                )
        ratios = [
            float(ps[s]["seconds_per_1000_episodes"]) / float(maddpg[s]["seconds_per_1000_episodes"])
            for s in ps
            if s in maddpg
        ]
        episodes = next(iter(ps.values()))["episodes"]
        ratio = f"{statistics.median(ratios):.3f}" if ratios and c.same_session else "n/a (MADDPG: other code)"
        ratio += "" if c.paired or not c.same_session else " *"
        lines.append(
            f"| {c.name} | {len(b)} vs {len(a)} | {episodes} | {statistics.mean(a):.2f} | {cell(a, b)} | "
            f"{'; '.join(metrics)} | {ratio} |"
        )
        # time to a target: MADDPG's mean return at 80% of its budget (the 1000 episodes ending there)
        m_curves = run_curves(curves, c.maddpg, "MADDPG", c.class_name)
        p_curves = run_curves(curves, c.ps, c.ps_label, c.class_name)
        budget = int(episodes)
        if all(e for _, e in m_curves.values()) and all(e for _, e in p_curves.values()) and m_curves and p_curves:
            target = statistics.mean(
                window_mean(blocks, int(0.8 * budget) - 1000, int(0.8 * budget)) for blocks, _ in m_curves.values()
            )
            timing.append(
                (
                    c,
                    target,
                    {
                        label: [time_to_target(blocks, elapsed, target, 10) for blocks, elapsed in cs.values()]
                        for label, cs in (("MADDPG", m_curves), ("MADDPG-PS", p_curves))
                    },
                )
            )
    lines += [
        "",
        "### Time to a target return",
        "",
        "Target: MADDPG's mean return per agent over the 1000 episodes that end at 80% of the budget (mean over",
        "its seeds). A run reaches it at the first 100-episode block where its last-1000-episode mean does; the",
        "time is its training seconds then (returns.csv, elapsed_seconds). Mean [95% t interval] over the seeds",
        "that reach it (so where not all do, the ratio compares different subsets of seeds).",
        "",
        "| condition | target (per agent) | method | reached | episodes | seconds | seconds, MADDPG-PS / MADDPG |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for c, target, reached in timing:
        scale = c.n_agents if c.team else 1
        means = {}
        for label, hits in reached.items():
            done = [h for h in hits if h is not None]
            if not done:
                lines.append(f"| {c.name} | {target / scale:.2f} | {label} | 0 of {len(hits)} | | | |")
                continue
            episodes_mean = mean_interval([float(e) for e, _ in done])
            seconds = mean_interval([s for _, s in done])
            means[label] = seconds[0]
            ratio = f"{means['MADDPG-PS'] / means['MADDPG']:.3f}" if label == "MADDPG-PS" and "MADDPG" in means else ""
            lines.append(
                f"| {c.name}{'' if c.paired else ' *'} | {target / scale:.2f} | {label} | {len(done)} of {len(hits)} | "
                f"{episodes_mean[0]:.0f} [{episodes_mean[1]:.0f}, {episodes_mean[2]:.0f}] | "
                f"{seconds[0]:.0f} [{seconds[1]:.0f}, {seconds[2]:.0f}] | {ratio} |"
            )
    return lines + [""]


# ---------------------------------------------------------------- the default, by the rule
# docs/results.md, "How the default is chosen" (written before N=2's and N=5's results): per paper
# condition and reading of I6/I8, MADDPG-PS minus MADDPG, final return per agent of the sharing
# class; a reading qualifies when no condition's 95% interval lies wholly below zero, and the
# qualifying one with the larger mean difference is the default. The paper's reading is the
# published runs (fig4_*, fig67_*: each with its own MADDPG runs); the two remedies are the remedy
# experiments' (their own MADDPG runs, both remedies against the same condition's remedy_* MADDPG).
READING_NAMES = ("the paper's", "--share-optimizer-state", "both")
READING_CONDITIONS = [  # (key, condition, class, {reading: (MADDPG-PS experiment, label, MADDPG experiment)});
    # plots.py draws the same pairing (reading_runs), by the key
    *[
        (
            f"spread_n{n}",
            f"cooperative navigation N={n}",
            "agent",
            {
                "the paper's": (
                    "fig4_spread" if n == 3 else f"fig67_spread_n{n}",
                    "MADDPG-PS",
                    "fig4_spread" if n == 3 else f"fig67_spread_n{n}",
                ),
                "--share-optimizer-state": (f"remedy_spread_n{n}", "MADDPG-PS", f"remedy_spread_n{n}"),
                "both": (f"remedy_both_spread_n{n}", "MADDPG-PS", f"remedy_spread_n{n}"),
            },
        )
        for n in (2, 3, 4, 5)
    ],
    (
        "tag",
        "predator-prey, the predators",
        "adversary",
        {
            "the paper's": ("fig4_tag", "MADDPG-PS", "fig4_tag"),
            "--share-optimizer-state": ("remedy_tag", "MADDPG-PS", "remedy_tag"),
            "both": ("remedy_both_tag", "MADDPG-PS", "remedy_tag"),
        },
    ),
    (
        "worldcomm",
        "chasing, the good agents",
        "agent",
        {
            "the paper's": ("fig4_worldcomm", "MADDPG-PS", "fig4_worldcomm"),
            "--share-optimizer-state": ("remedy_worldcomm", "MADDPG-PS --share-optimizer-state", "remedy_worldcomm"),
            "both": ("remedy_worldcomm", "MADDPG-PS both", "remedy_worldcomm"),
        },
    ),
]


def final_return_difference(
    rows: list[dict], runs: tuple[str, str, str], class_name: str, per_agent: float = 1.0
) -> dict | None:
    """welch(MADDPG, MADDPG-PS) of the final return of `class_name` (over `per_agent`), for `runs` =
    (MADDPG-PS experiment, its label, MADDPG experiment), with the seeds of each; None below two seeds a side."""
    ps_experiment, ps_label, maddpg_experiment = runs
    ps = [
        float(r[f"final_return_{class_name}"]) / per_agent
        for r in rows
        if (r["experiment"], r["label"]) == (ps_experiment, ps_label)
    ]
    maddpg = [
        float(r[f"final_return_{class_name}"]) / per_agent
        for r in rows
        if (r["experiment"], r["label"]) == (maddpg_experiment, "MADDPG")
    ]
    return {**welch(maddpg, ps), "seeds": (len(ps), len(maddpg))} if len(ps) >= 2 and len(maddpg) >= 2 else None


def difference_cell(cell: dict | None) -> str:
    """A rule table's cell: the difference, its 95% interval, p and the seeds; bold when wholly below zero."""
    if cell is None:
        return "not run"
    text = (
        f"{cell['diff']:+.2f} [{cell['low']:+.2f}, {cell['high']:+.2f}], "
        f"p {'< 0.001' if cell['p'] < 0.001 else format(cell['p'], '.3f')} ({cell['seeds'][0]}+{cell['seeds'][1]})"
    )
    return f"**{text}**" if cell["high"] < 0 else text


def reading_differences(rows: list[dict]) -> dict[tuple[str, str], dict]:
    """{(condition, reading): welch(MADDPG, MADDPG-PS) of the final return per agent}, where both
    sides have at least two seeds."""
    cells = {
        (condition, reading): final_return_difference(rows, runs, class_name)
        for _, condition, class_name, readings in READING_CONDITIONS
        for reading, runs in readings.items()
    }
    return {key: cell for key, cell in cells.items() if cell is not None}


def chosen_reading(differences: dict[tuple[str, str], dict]) -> tuple[str | None, dict[str, str]]:
    """The rule: each reading's verdict, and the default (None while a condition lacks a reading's
    runs, or when none qualifies)."""
    conditions = [condition for _, condition, _, _ in READING_CONDITIONS]
    verdicts, means = {}, {}
    for reading in READING_NAMES:
        cells = [differences.get((condition, reading)) for condition in conditions]
        below = [condition for condition, cell in zip(conditions, cells) if cell and cell["high"] < 0]
        missing = [condition for condition, cell in zip(conditions, cells) if not cell]
        if below:
            verdicts[reading] = "below MADDPG on " + ", ".join(below)
        elif missing:
            verdicts[reading] = "not run on " + ", ".join(missing)
        else:
            means[reading] = statistics.mean(cell["diff"] for cell in cells)
            verdicts[reading] = f"qualifies (mean difference {means[reading]:+.2f})"
    complete = all((condition, reading) in differences for condition in conditions for reading in READING_NAMES)
    return (max(means, key=means.get) if means and complete else None), verdicts


def reading_lines(rows: list[dict]) -> list[str]:
    differences = reading_differences(rows)
    if not differences:
        return []
    lines = [
        "## The default, by the rule",
        "",
        "MADDPG-PS minus MADDPG, final return per agent of the sharing class (last 1000 training episodes), Welch 95%,",
        'seeds MADDPG-PS + MADDPG; bold: the interval lies wholly below zero. The rule: docs/results.md, "How the default',
        'is chosen".',
        "",
        "| condition | " + " | ".join(READING_NAMES) + " |",
        "| --- |" + " --- |" * len(READING_NAMES),
    ]
    for _, condition, _, _ in READING_CONDITIONS:
        cells = []
        for reading in READING_NAMES:
            cells.append(difference_cell(differences.get((condition, reading))))
        lines.append(f"| {condition} | " + " | ".join(cells) + " |")
    default, verdicts = chosen_reading(differences)
    lines += [""] + [f"- {reading}: {verdict}" for reading, verdict in verdicts.items()]
    lines += ["", f"The rule's default: {default if default else 'none yet'}.", ""]
    return lines


# ---------------------------------------------------------------- the default at the paper's budget: the second rule
# docs/results.md, "The second rule" (issue 30; committed before the first run of card60k and of
# remedy_spread60k_team_optstate). Three readings of MADDPG-PS: today's default (both remedies),
# --critic-slots auto with the optimizer state (I9: critics as sent where the class's agents all get
# the same reward, re-slotted elsewhere), and the optimizer state alone (critics as sent). Eight
# conditions: the six of the first rule at their reduced budgets, and two at the paper's 60000
# episodes: its shared reward (N=3) and the card's command (N=4, mpe2's reward). I9 coincides with one
# of the other two readings in every condition, so its cells are those runs: which ones,
# mpe_utils.class_rewards_shared decides from the scenario's reward, as the script does.
# A reading qualifies when no condition's 95% interval lies wholly below zero; of those, the larger
# mean difference over the eight conditions wins. If none qualifies, the one below MADDPG in the
# fewest conditions wins, then the larger mean difference. A tie goes to today's default. The
# verdict is final once both 60000-episode conditions have SECOND_RULE_SEEDS seeds of every run.
SECOND_RULE_READINGS = ("both", "--critic-slots auto", "--share-optimizer-state")
SECOND_RULE_DEFAULT = "both"  # MADDPG-PS's default when the rule was written
SECOND_RULE_SEEDS = 6
SECOND_RULE_NEW = ("spread60k_team", "card60k")  # the conditions whose runs had not run when the rule was written
# Under --reward team each agent's return is the team's sum (D6): per agent it is that sum over N, as
# in docs/results.md, so that the eight conditions' differences are on one scale for the mean
SECOND_RULE_PER_AGENT = {"spread60k_team": 3}
SECOND_RULE_CONDITIONS = [  # (key, condition, class, (env, reward), {"both" and "--share-optimizer-state": runs})
    *[
        (
            key,
            condition,
            class_name,
            {
                "spread_n2": ("simple_spread", "env"),
                "spread_n3": ("simple_spread", "env"),
                "spread_n4": ("simple_spread", "env"),
                "spread_n5": ("simple_spread", "env"),
                "tag": ("simple_tag", "env"),
                "worldcomm": ("simple_world_comm", "env"),
            }[key],
            {name: readings[name] for name in ("both", "--share-optimizer-state")},
        )
        for key, condition, class_name, readings in READING_CONDITIONS
    ],
    (
        "spread60k_team",
        "the paper's budget, shared reward, N=3",
        "agent",
        ("simple_spread", "team"),
        {
            "both": ("remedy_spread60k_team", "MADDPG-PS", "remedy_spread60k_team"),
            "--share-optimizer-state": ("remedy_spread60k_team_optstate", "MADDPG-PS", "remedy_spread60k_team"),
        },
    ),
    (
        "card60k",
        "the card's command: the paper's budget, mpe2 reward, N=4",
        "agent",
        ("simple_spread", "env"),
        {
            "both": ("card60k", "MADDPG-PS", "card60k"),
            "--share-optimizer-state": ("card60k", "MADDPG-PS --share-optimizer-state", "card60k"),
        },
    ),
]


def second_rule_runs(class_name: str, env_reward: tuple[str, str], runs: dict[str, tuple[str, str, str]]) -> dict[str, tuple]:
    """Each reading's (MADDPG-PS experiment, label, MADDPG experiment) in one condition: I9's are the
    optimizer state alone's where the class's rewards are shared (critics as sent), else both's."""
    shared = mpe_utils.class_rewards_shared(env_reward[0], class_name, env_reward[1])
    return {**runs, "--critic-slots auto": runs["--share-optimizer-state" if shared else "both"]}


def second_rule_differences(rows: list[dict]) -> dict[tuple[str, str], dict]:
    """{(condition, reading): welch(MADDPG, MADDPG-PS) of the final return per agent}, where both sides
    have at least two seeds."""
    cells = {
        (condition, reading): final_return_difference(rows, cell_runs, class_name, SECOND_RULE_PER_AGENT.get(key, 1))
        for key, condition, class_name, env_reward, runs in SECOND_RULE_CONDITIONS
        for reading, cell_runs in second_rule_runs(class_name, env_reward, runs).items()
    }
    return {key: cell for key, cell in cells.items() if cell is not None}


def second_rule(differences: dict[tuple[str, str], dict]) -> tuple[str | None, dict[str, str], bool]:
    """The second rule: (the winner, or None while a cell is missing; each reading's verdict; whether the
    60000-episode conditions have all their seeds, so that the verdict is final)."""
    conditions = [condition for _, condition, _, _, _ in SECOND_RULE_CONDITIONS]
    verdicts, below, means = {}, {}, {}
    for reading in SECOND_RULE_READINGS:
        cells = [differences.get((condition, reading)) for condition in conditions]
        missing = [condition for condition, cell in zip(conditions, cells) if not cell]
        below[reading] = [condition for condition, cell in zip(conditions, cells) if cell and cell["high"] < 0]
        if missing:
            verdicts[reading] = "not run on " + ", ".join(missing)
            continue
        means[reading] = statistics.mean(cell["diff"] for cell in cells)
        verdicts[reading] = (
            f"below MADDPG on {', '.join(below[reading])}; " if below[reading] else "qualifies; "
        ) + f"mean difference {means[reading]:+.2f}"
    new = [condition for key, condition, _, _, _ in SECOND_RULE_CONDITIONS if key in SECOND_RULE_NEW]
    final = all(
        min(differences[(condition, reading)]["seeds"]) >= SECOND_RULE_SEEDS
        for condition in new
        for reading in SECOND_RULE_READINGS
        if (condition, reading) in differences
    )
    if len(means) < len(SECOND_RULE_READINGS):
        return None, verdicts, False
    fewest = min(len(below[reading]) for reading in SECOND_RULE_READINGS)
    tied = [reading for reading in SECOND_RULE_READINGS if len(below[reading]) == fewest]
    best = max(means[reading] for reading in tied)
    winners = [reading for reading in tied if means[reading] == best]
    return (SECOND_RULE_DEFAULT if SECOND_RULE_DEFAULT in winners else winners[0]), verdicts, final


def second_rule_lines(rows: list[dict]) -> list[str]:
    differences = second_rule_differences(rows)
    if not differences:
        return []
    lines = [
        "## The default at the paper's budget, by the second rule",
        "",
        "MADDPG-PS minus MADDPG, final return per agent of the sharing class (last 1000 training episodes), Welch 95%,",
        "seeds MADDPG-PS + MADDPG (the shared reward's team sum over its 3 agents); bold: the interval lies wholly below",
        'zero. `--critic-slots auto` (I9) shares its cells with one of the other readings in every condition. The rule: docs/results.md, "The second rule".',
        "",
        "| condition | I9 sends critics | " + " | ".join(SECOND_RULE_READINGS) + " |",
        "| --- | --- |" + " --- |" * len(SECOND_RULE_READINGS),
    ]
    for _, condition, class_name, (env_id, reward), _ in SECOND_RULE_CONDITIONS:
        cells = []
        for reading in SECOND_RULE_READINGS:
            cells.append(difference_cell(differences.get((condition, reading))))
        slots = "as sent" if mpe_utils.class_rewards_shared(env_id, class_name, reward) else "aligned"
        lines.append(f"| {condition} | {slots} | " + " | ".join(cells) + " |")
    winner, verdicts, final = second_rule(differences)
    lines += [""] + [f"- {reading}: {verdict}" for reading, verdict in verdicts.items()]
    state = "final" if final else f"provisional, until every 60000-episode run has {SECOND_RULE_SEEDS} seeds"
    lines += ["", f"The second rule's default: {winner if winner else 'none yet'} ({state}).", ""]
    return lines


# ---------------------------------------------------------------- why the optimizer state matters
# The optimizer diagnostics of the mechanism_* experiments (scalars.csv.gz, `sweep.py collect
# --scalars`), of the sharing class's updated agents at each logged policy evolution.
MECHANISM_TAGS = (
    ("optimizer/param_step/actor", "actor step (L2)"),
    ("optimizer/param_step/critic", "critic step (L2)"),
    ("optimizer/moment_cosine/actor", "actor: cos(first moment, gradient)"),
    ("optimizer/moment_cosine/critic", "critic: cos(first moment, gradient)"),
    ("sharing/staleness", "staleness (evolutions since the drawn agent's last step)"),
    ("losses/qf_loss", "critic loss (TD error squared, the class's updated agents)"),
)
MECHANISM_EXPERIMENTS = (
    ("mechanism_spread", "agent", "cooperative navigation N=3"),
    ("mechanism_worldcomm", "agent", "chasing, the good agents"),
)


def mechanism_lines(rows: list[dict], scalars_path: str = os.path.join(RESULTS, "scalars.csv.gz")) -> list[str]:
    """Per experiment and label: each diagnostic's mean over a run's logged evolutions, then the mean
    over seeds [lowest seed, highest seed], and the final return."""
    import gzip

    wanted = {experiment: class_name for experiment, class_name, _ in MECHANISM_EXPERIMENTS}
    runs = {r["run_id"]: r for r in rows if r["experiment"] in wanted}
    if not runs or not os.path.exists(scalars_path):
        return []
    tags = {f"{tag}/{class_name}": tag for tag, _ in MECHANISM_TAGS for class_name in set(wanted.values())}
    values: dict[tuple[str, str], list[float]] = defaultdict(list)
    with gzip.open(scalars_path, "rt") as f:
        for row in csv.DictReader(f):
            run = runs.get(row["run_id"])
            if run is None:
                continue
            if row["tag"] == f"{tags.get(row['tag'], '')}/{wanted[run['experiment']]}":
                values[(row["run_id"], tags[row["tag"]])].append(float(row["value"]))
            elif row["tag"].startswith(f"losses/qf_loss/{wanted[run['experiment']]}_"):  # the class's agents' critics
                values[(row["run_id"], "losses/qf_loss")].append(float(row["value"]))
    lines = [
        "## Why the optimizer state matters: the optimizer diagnostics",
        "",
        "Each updated agent of the sharing class at every logged policy evolution: mean over the run's logged",
        "evolutions, then over seeds [lowest seed, highest seed]. Staleness is MADDPG-PS's only (MADDPG: 1).",
        "",
    ]
    for experiment, class_name, title in MECHANISM_EXPERIMENTS:
        mine = [r for r in runs.values() if r["experiment"] == experiment]
        labels = list(dict.fromkeys(r["label"] for r in mine))
        if not labels:
            continue
        lines += [f"### {experiment}: {title}", "", "| | " + " | ".join(labels) + " |", "| --- |" + " --- |" * len(labels)]
        for tag, name in MECHANISM_TAGS:
            cells = []
            for label in labels:
                per_run = [
                    statistics.mean(values[(r["run_id"], tag)])
                    for r in mine
                    if r["label"] == label and values.get((r["run_id"], tag))
                ]
                cells.append(
                    f"{statistics.mean(per_run):.3f} [{min(per_run):.3f}, {max(per_run):.3f}] ({len(per_run)})"
                    if per_run
                    else ""
                )
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        finals = []
        for label in labels:
            final = [float(r[f"final_return_{class_name}"]) for r in mine if r["label"] == label]
            finals.append(f"{statistics.mean(final):.2f}")
        lines += [f"| final return per agent ({class_name}, last 1000 episodes) | " + " | ".join(finals) + " |", ""]
    return lines


LONG_RUNS = (
    ("gap_spread60k_team", "MADDPG", "MADDPG (the paper's reading's reference)"),
    ("gap_spread60k_team", "MADDPG-PS", "the paper's reading"),
    ("gap_spread60k_team_optstate", "MADDPG-PS", "--share-optimizer-state alone (reference: gap_spread60k_team)"),
    ("remedy_spread60k_team", "MADDPG", "MADDPG (the default's reference)"),
    ("remedy_spread60k_team", "MADDPG-PS", "both remedies (the default)"),
    ("remedy_spread60k_team_optstate", "MADDPG-PS", "--share-optimizer-state alone (reference: remedy_spread60k_team)"),
)


def long_run_critic_lines(
    rows: list[dict], scalars_path: str = os.path.join(RESULTS, "scalars.csv.gz"), tail: float = 0.2
) -> list[str]:
    """The 60000-episode runs' critics: per run, the mean logged losses/qf_loss over its agents and
    its last `tail` of training steps; then the mean over seeds [lowest seed, highest seed]. All of
    them are N=3 with the shared reward, so the return per agent is the team's sum / 3."""
    import gzip

    wanted = {(experiment, label) for experiment, label, _ in LONG_RUNS}
    runs = {r["run_id"]: r for r in rows if (r["experiment"], r["label"]) in wanted}
    if not runs or not os.path.exists(scalars_path):
        return []
    points: dict[str, list[tuple[int, float]]] = defaultdict(list)
    with gzip.open(scalars_path, "rt") as f:
        for row in csv.DictReader(f):
            if row["run_id"] in runs and row["tag"].startswith("losses/qf_loss/"):
                points[row["run_id"]].append((int(row["step"]), float(row["value"])))
    lines = [
        "## The 60000-episode runs' critics",
        "",
        f"losses/qf_loss over every agent's logged updates in the last {tail:.0%} of a run's steps, mean per run, "
        "then over seeds [lowest seed, highest seed]. A MADDPG-PS row without its own MADDPG runs names its reference.",
        "",
        "| experiment | reading | seeds | critic loss | final return per agent |",
        "| --- | --- | --- | --- | --- |",
    ]
    for experiment, label, name in LONG_RUNS:
        mine = [r for r in runs.values() if r["experiment"] == experiment and r["label"] == label and points.get(r["run_id"])]
        if not mine:
            continue
        per_run = []
        for r in mine:
            last_step = max(step for step, _ in points[r["run_id"]])
            per_run.append(statistics.mean(v for step, v in points[r["run_id"]] if step >= (1 - tail) * last_step))
        final = statistics.mean(float(r["final_return_agent"]) / 3 for r in mine)
        lines.append(
            f"| {experiment} | {name} | {len(per_run)} | {statistics.mean(per_run):.2f} [{min(per_run):.2f}, "
            f"{max(per_run):.2f}] | {final:.2f} |"
        )
    return lines + [""]


def main() -> None:
    path = os.path.join(RESULTS, "runs.csv")
    if not os.path.exists(path):
        print(f"error: no {path}: run `python benchmarks/sweep.py collect` first", file=sys.stderr)
        sys.exit(2)
    rows = read_results_csv(path)
    curves_path = os.path.join(RESULTS, "curves.csv")
    curves = read_results_csv(curves_path) if os.path.exists(curves_path) else []
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for row in rows:
        groups[(row["experiment"], row["label"])].append(row)
    lines = ["# Sweep results", "", "Generated by `python benchmarks/stats.py` from `benchmarks/results/runs.csv`.", ""]
    # time_n compares across N and the ablation against its own defaults: their own sections below
    for experiment in sorted({e for e, _ in groups} - {"time_n", "ablation", "ablation_schedule"}):
        labels = sorted(label for e, label in groups if e == experiment)
        lines += [f"## {experiment}", ""]
        classes = sorted(
            {
                k[len("final_return_") :]
                for r in rows
                if r["experiment"] == experiment
                for k, v in r.items()
                if k.startswith("final_return_") and v != ""
            }
        )
        lines += [
            "| label | seeds | class | final return (mean +/- std over seeds) | noise-free evaluation | s/1000 episodes |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for label in labels:
            runs = groups[(experiment, label)]
            seconds = [float(r["seconds_per_1000_episodes"]) for r in runs]
            for class_name in classes:
                final = [float(r[f"final_return_{class_name}"]) for r in runs]
                evaluation = [float(r[f"eval_return_{class_name}"]) for r in runs if r.get(f"eval_return_{class_name}")]
                sd = lambda v: statistics.stdev(v) if len(v) > 1 else 0.0  # noqa: E731
                lines.append(
                    f"| {label} | {len(runs)} | {class_name} | {statistics.mean(final):.2f} +/- {sd(final):.2f} | "
                    f"{statistics.mean(evaluation):.2f} +/- {sd(evaluation):.2f} | "
                    f"{statistics.mean(seconds):.1f} +/- {sd(seconds):.1f} |"
                )
        metrics = sorted(
            {
                k
                for r in rows
                if r["experiment"] == experiment
                for k, v in r.items()
                if k.startswith("eval_") and not k.startswith("eval_return_") and v != ""
            }
        )
        if metrics:
            lines += [
                "",
                "Task metrics of the noise-free evaluation (100 episodes per seed; mean +/- std over seeds):",
                "",
                "| label | " + " | ".join(m[len("eval_") :] for m in metrics) + " |",
                "| --- |" + " --- |" * len(metrics),
            ]
            for label in labels:
                cells = []
                for metric in metrics:
                    values = [float(r[metric]) for r in groups[(experiment, label)] if r.get(metric)]
                    cells.append(
                        f"{statistics.mean(values):.3f} +/- {statistics.stdev(values) if len(values) > 1 else 0.0:.3f}"
                        if values
                        else ""
                    )
                lines.append(f"| {label} | " + " | ".join(cells) + " |")
        if {"MADDPG", "MADDPG-PS"} <= set(labels):
            maddpg, ps = groups[(experiment, "MADDPG")], groups[(experiment, "MADDPG-PS")]
            lines += [
                "",
                "MADDPG-PS minus MADDPG (Welch's t test over seeds):",
                "",
                "| quantity | difference | 95% interval | t | dof | p |",
                "| --- | --- | --- | --- | --- | --- |",
            ]
            for class_name in classes:
                for key, name in (
                    (f"final_return_{class_name}", f"final return, {class_name}"),
                    (f"eval_return_{class_name}", f"evaluation return, {class_name}"),
                ):
                    a, b = [float(r[key]) for r in maddpg], [float(r[key]) for r in ps]
                    if len(a) > 1 and len(b) > 1:
                        w = welch(a, b)
                        lines.append(
                            f"| {name} | {w['diff']:+.2f} | [{w['low']:+.2f}, {w['high']:+.2f}] | "
                            f"{w['t']:.2f} | {w['dof']:.1f} | {w['p']:.3f} |"
                        )
            for metric in metrics:
                a = [float(r[metric]) for r in maddpg if r.get(metric)]
                b = [float(r[metric]) for r in ps if r.get(metric)]
                if len(a) > 1 and len(b) > 1:
                    w = welch(a, b)
                    lines.append(
                        f"| evaluation {metric[len('eval_') :]} | {w['diff']:+.3f} | [{w['low']:+.3f}, {w['high']:+.3f}] | "
                        f"{w['t']:.2f} | {w['dof']:.1f} | {w['p']:.3f} |"
                    )
            ratios = time_ratios(rows, experiment)
            if ratios:
                paper = PAPER_TIME_SAVING.get(experiment)
                lines += [
                    "",
                    f"Time per 1000 episodes, MADDPG-PS / MADDPG, per seed: median {statistics.median(ratios):.3f}, "
                    f"range {min(ratios):.3f}-{max(ratios):.3f} ({len(ratios)} seeds)"
                    + (f"; the paper: {1 - paper / 100:.3f} ({paper}% less)." if paper else "."),
                ]
        lines.append("")
    lines += time_ratio_lines(rows) + time_n_lines(rows) + ablation_lines(rows, curves)
    lines += ablation_schedule_lines(rows) + gap_lines(rows, curves)
    lines += gap_lines(
        rows,
        curves,
        REMEDY_CONDITIONS,
        "The remedy on the paper's matrix: does MADDPG-PS lose nothing anywhere?",
        UNPAIRED_REMEDY,
    )
    lines += reading_lines(rows) + second_rule_lines(rows) + mechanism_lines(rows) + long_run_critic_lines(rows)
    out = os.path.join(RESULTS, "stats.md")
    with open(f"{out}.tmp{os.getpid()}", "w") as f:  # whole, then renamed: never half-written
        f.write("\n".join(lines))
    os.replace(f"{out}.tmp{os.getpid()}", out)
    print("\n".join(lines))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
