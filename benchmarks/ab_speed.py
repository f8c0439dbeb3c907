"""A/B speed of one script in two checkouts (e.g. a commit before a change and the working tree):
alternating runs in fresh processes with one thread, ratios B / A taken within each round, medians
over rounds (benchmarks/timing.py). For "did this change slow anything down", on a machine whose
speed drifts.

    git worktree add /tmp/before <commit before the change>
    python benchmarks/ab_speed.py --a /tmp/before --b . --script maddpg_ps.py --rounds 5 \\
        --b-extra=--env-backend=pettingzoo --tag refactor_ps

Writes benchmarks/results/ab_<tag>.json and prints the medians.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import timing

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
KEYS = ("seconds_per_1000_episodes", "policy_evolution_seconds")


def one_run(checkout: str, script: str, episodes: int, extra: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as out:
        command = [
            sys.executable,
            os.path.join(checkout, script),
            "--env",
            "simple_spread",
            "--total-episodes",
            str(episodes),
            "--learning-starts",
            "1024",
            "--print-every",
            str(episodes),
            "--output-dir",
            out,
            *extra,
        ]
        subprocess.run(command, check=True, capture_output=True, text=True, env=timing.one_thread_env(), cwd=checkout)
        (run_dir,) = os.listdir(out)
        with open(os.path.join(out, run_dir, "summary.json")) as f:
            summary = json.load(f)
    return {
        "seconds_per_1000_episodes": summary["seconds_per_1000_episodes"],
        "policy_evolution_seconds": summary["policy_evolution_seconds"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--a", required=True, help="checkout A (the reference)")
    parser.add_argument("--b", required=True, help="checkout B")
    parser.add_argument("--script", default="maddpg.py")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=600)
    parser.add_argument("--a-extra", default="", help="flags for A's runs, comma-separated (--a-extra=--x=1,--y=2)")
    parser.add_argument("--b-extra", default="", help="flags for B's runs, comma-separated")
    parser.add_argument("--tag", default="ab")
    args = parser.parse_args()
    extras = {"a": [x for x in args.a_extra.split(",") if x], "b": [x for x in args.b_extra.split(",") if x]}
    rounds = []
    for number, order in timing.alternating_rounds(("a", "b"), args.rounds):
        result = {side: one_run(getattr(args, side), args.script, args.episodes, extras[side]) for side in order}
        rounds.append(result)
        print(
            f"round {number + 1}: "
            + ", ".join(f"{side} {result[side]['seconds_per_1000_episodes']:.1f} s/1000 ep" for side in ("a", "b")),
            flush=True,
        )
    ratio = {key: timing.ratios([r["b"][key] for r in rounds], [r["a"][key] for r in rounds]) for key in KEYS}
    summary = {key: timing.median_range(values) for key, values in ratio.items()}
    medians = {key: statistics.median(values) for key, values in ratio.items()}
    print(
        f"B / A, median over {args.rounds} rounds: whole run {medians['seconds_per_1000_episodes']:.3f} "
        f"[{summary['seconds_per_1000_episodes']['low']:.3f}-{summary['seconds_per_1000_episodes']['high']:.3f}], "
        f"policy evolution {medians['policy_evolution_seconds']:.3f} "
        f"[{summary['policy_evolution_seconds']['low']:.3f}-{summary['policy_evolution_seconds']['high']:.3f}]"
    )
    out = os.path.join(ROOT, "benchmarks", "results", f"ab_{args.tag}.json")
    with open(out, "w") as f:
        json.dump(
            {
                "command": " ".join(["python", "benchmarks/ab_speed.py", *sys.argv[1:]]),
                "machine": timing.machine_stamp(),
                "date": time.strftime("%Y-%m-%d"),
                "checkouts": {side: timing.git_state(getattr(args, side)) for side in ("a", "b")},
                "args": vars(args),
                "rounds": rounds,
                "ratio_b_over_a": ratio,
                "median": medians,
                "summary": summary,
            },
            f,
            indent=2,
        )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
