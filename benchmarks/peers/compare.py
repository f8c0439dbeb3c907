"""maddpg.py against AgileRL's and BenchMARL's MADDPG and the env floor, in alternating rounds.

Three Pythons: this driver, the env floor and maddpg.py run with the project's Python
(`--project-python`, default: the one running this script); AgileRL runs with its own virtual
environment's Python (`--agilerl-python`, default $AGILERL_PYTHON, else .venv-agilerl/bin/python in
this checkout; see benchmarks/peers/README.md for installing it), because agilerl 2.58 needs
pettingzoo<1.27; BenchMARL with its own (`--benchmarl-python`, default $BENCHMARL_PYTHON, else
.venv-benchmarl/bin/python), because it brings TorchRL, tensordict and hydra.

    python benchmarks/peers/compare.py --rounds 3 --episodes 1000

Each round runs, one after another and each in a fresh process with one torch/BLAS thread, in an
order that alternates between rounds:
  floor    benchmarks/speed.py's floor: `--episodes` episodes of the same env (mpe_utils.make_env,
           the same backend) with random float32 actions;
  maddpg   maddpg.py with its defaults (learning from 25600 transitions), for `--warmup-episodes`
           + `--episodes` episodes; the window is the last `--episodes`, timed from the training
           clock at each episode's end (returns.csv);
  agilerl  benchmarks/peers/agilerl_maddpg.py, the same settings and the same window;
  agilerl_grouped (optional, --kinds) the same with AgileRL's default grouping of agent_0..agent_N-1
           into one shared actor and critic;
  benchmarl (optional, --kinds) benchmarks/peers/benchmarl_maddpg.py for the same episodes, timed in
           the same window from its per-episode clock (an episode's time is its batch's: 100 frames,
           4 episodes). Its env is mpe2's parallel_env through TorchRL's PettingZooEnv whatever
           --env-backend says, and it learns in the warm-up too (benchmarks/peers/README.md), so its
           window also holds 250 learning steps per 1000 episodes.
The warm-up is the 1024 episodes (25600 transitions) before learning starts, so in both windows
learning runs all the way: 250 policy evolutions / learn calls per 1000 episodes (maddpg.py's first
evolution, at the warm-up's last step, is outside its window; AgileRL's first is at the window's
first step, as its loop checks `idx_step % learn_step == 0` before counting the step).
benchmarks/speed.py instead times episodes 1-1000 with --learning-starts 1024 (learning in 96% of
them); the numbers here are per 1000 learning episodes in both programs.

Ratios are taken within a round; the report gives their median and range over the rounds
(benchmarks/timing.py's protocol and summary, {"median", "low", "high"}).
Writes benchmarks/peers/results/<peers>_<tag>.json (agilerl_, benchmarl_ or peers_ for both) and
prints a table.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
from timing import alternating_rounds, machine_stamp, median_range, one_thread_env, package_version, ratios  # noqa: E402

KINDS = ("floor", "maddpg", "agilerl", "agilerl_grouped", "benchmarl")
# the peers' venvs' pythons: $AGILERL_PYTHON / $BENCHMARL_PYTHON, else the venvs benchmarks/peers/README.md
# makes in the checkout
AGILERL_PYTHON = os.environ.get("AGILERL_PYTHON") or os.path.join(ROOT, ".venv-agilerl", "bin", "python")
BENCHMARL_PYTHON = os.environ.get("BENCHMARL_PYTHON") or os.path.join(ROOT, ".venv-benchmarl", "bin", "python")
BENCHMARL_FRAMES_PER_BATCH = 100  # benchmarl_maddpg.py's --learn-step default: frames per collected batch


def run_floor(args: argparse.Namespace) -> dict:
    """speed.py's floor on the chosen backend, run with the project's Python."""
    code = (
        f"import sys; sys.path.insert(0, {os.path.join(ROOT, 'benchmarks')!r}); import speed; "
        f"print(speed.floor_seconds({args.env!r}, {args.n_agents}, {args.episodes}, {args.max_cycles}, 0, "
        f"{args.env_backend!r}))"
    )
    out = subprocess.run([args.project_python, "-c", code], check=True, capture_output=True, text=True, env=one_thread_env())
    seconds = float(out.stdout.strip().splitlines()[-1])
    return {"wall_seconds": seconds, "seconds_per_1000_episodes": seconds / args.episodes * 1000}


def evolutions_between(first_step: int, last_step: int, learning_starts: int, every: int) -> int:
    """maddpg.py's policy evolutions at env steps in [first_step, last_step]: at every step s with
    s % every == 0 once s transitions (>= learning_starts) are stored."""
    low = max(first_step, learning_starts)
    if last_step < low:
        return 0
    return last_step // every - (low - 1) // every


def run_maddpg(args: argparse.Namespace) -> dict:
    total = args.warmup_episodes + args.episodes
    with tempfile.TemporaryDirectory() as out_dir:
        command = [
            args.project_python,
            os.path.join(ROOT, "maddpg.py"),
            "--env",
            args.env,
            "--n-agents",
            str(args.n_agents),
            "--total-episodes",
            str(total),
            "--learning-starts",
            str(args.learning_starts),
            "--max-cycles",
            str(args.max_cycles),
            "--env-backend",
            args.env_backend,
            "--torch-threads",
            "1",
            "--output-dir",
            out_dir,
            "--print-every",
            str(total),
            "--seed",
            str(args.seed),
        ]
        subprocess.run(command, check=True, capture_output=True, text=True, env=one_thread_env())
        (run,) = os.listdir(out_dir)
        with open(os.path.join(out_dir, run, "summary.json")) as f:
            summary = json.load(f)
        with open(os.path.join(out_dir, run, "returns.csv")) as f:
            rows = list(csv.DictReader(f))
    elapsed = {int(row["episode"]): float(row["elapsed_seconds"]) for row in rows}
    end_steps = {int(row["episode"]): int(row["env_step"]) for row in rows}
    start = elapsed[args.warmup_episodes] if args.warmup_episodes else 0.0
    window = elapsed[total] - start
    first_step = end_steps[args.warmup_episodes] + 1 if args.warmup_episodes else 1
    in_window = evolutions_between(first_step, end_steps[total], args.learning_starts, 100)
    # summary.json has the evolutions' total time only: the window's share is the mean per evolution
    evolution = summary["policy_evolution_seconds"] * in_window / max(summary["policy_evolutions"], 1)
    return {
        "wall_seconds": window,
        "seconds_per_1000_episodes": window / args.episodes * 1000,
        "learn_seconds": evolution,
        "learn_s_per_1000_episodes": evolution / args.episodes * 1000,
        "learn_calls": in_window,
        "whole_run_wall_seconds": summary["wall_seconds"],
        "policy_evolutions": summary["policy_evolutions"],
        "torch_version": summary["torch_version"],
    }


def run_agilerl(args: argparse.Namespace, grouped: bool) -> dict:
    command = [
        args.agilerl_python,
        os.path.join(HERE, "agilerl_maddpg.py"),
        "--env",
        args.env,
        "--n-agents",
        str(args.n_agents),
        "--max-cycles",
        str(args.max_cycles),
        "--env-backend",
        args.env_backend,
        "--episodes",
        str(args.episodes),
        "--warmup-episodes",
        str(args.warmup_episodes),
        "--learning-starts",
        str(args.learning_starts),
        "--seed",
        str(args.seed),
        "--torch-threads",
        "1",
        *(["--grouped"] if grouped else []),
    ]
    out = subprocess.run(command, check=True, capture_output=True, text=True, env=one_thread_env())
    result = json.loads(out.stdout.strip().splitlines()[-1])
    result["wall_seconds"] = result["window_seconds"]
    return result


def benchmarl_window(result: dict, warmup_episodes: int, total_episodes: int) -> dict:
    """The window's seconds and learning from benchmarl_maddpg.py's JSON: from the end of episode
    `warmup_episodes` to the end of episode `total_episodes` on its clock, and the learning (with the
    buffer write) of the batches handed over in that span, each from its hand-over to its training's end."""
    seconds = result["return_seconds"]
    if len(seconds) != total_episodes:
        raise ValueError(f"BenchMARL recorded {len(seconds)} episodes, expected {total_episodes}")
    start = seconds[warmup_episodes - 1] if warmup_episodes else 0.0
    end = seconds[total_episodes - 1]
    spans = [
        (handed, ended) for handed, ended in zip(result["batch_seconds"], result["train_end_seconds"]) if start <= handed < end
    ]
    return {
        "wall_seconds": end - start,
        "learn_seconds": sum(ended - handed for handed, ended in spans),
        "learn_calls": len(spans),
    }


def run_benchmarl(args: argparse.Namespace) -> dict:
    total = args.warmup_episodes + args.episodes
    with tempfile.TemporaryDirectory() as work_dir:
        command = [
            args.benchmarl_python,
            os.path.join(HERE, "benchmarl_maddpg.py"),
            *("--episodes", str(total), "--seed", str(args.seed), "--n-agents", str(args.n_agents)),
            *("--max-cycles", str(args.max_cycles), "--learning-starts", str(args.learning_starts)),
            *("--eval-episodes", "1", "--torch-threads", "1", "--work-dir", work_dir),
        ]
        out = subprocess.run(command, check=True, capture_output=True, text=True, env=one_thread_env())
    result = json.loads(out.stdout.strip().splitlines()[-1])
    window = benchmarl_window(result, args.warmup_episodes, total)
    return {
        **window,
        "seconds_per_1000_episodes": window["wall_seconds"] / args.episodes * 1000,
        "learn_s_per_1000_episodes": window["learn_seconds"] / args.episodes * 1000,
        "whole_run_wall_seconds": result["seconds"],
        "learn_steps_whole_run": result["learn_steps"],
        "first_learn_at_frame": result["first_learn_at_frame"],
        "env": "mpe2 parallel_env through TorchRL's PettingZooEnv",
        "versions": result["versions"],
        "settings": result["settings"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="simple_spread")
    parser.add_argument("--n-agents", type=int, default=3)
    parser.add_argument("--max-cycles", type=int, default=25)
    parser.add_argument(
        "--env-backend",
        default="fast",
        choices=["fast", "pettingzoo"],
        help="the env of all three (maddpg.py's default: fast)",
    )
    parser.add_argument("--episodes", type=int, default=1000, help="timed episodes per run (the window)")
    parser.add_argument("--learning-starts", type=int, default=25600, help="maddpg.py's default, passed to both")
    parser.add_argument(
        "--warmup-episodes",
        type=int,
        default=None,
        help="untimed episodes before the window (default: --learning-starts / --max-cycles)",
    )
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--kinds", nargs="+", default=["floor", "maddpg", "agilerl"], choices=KINDS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--project-python", default=sys.executable, help="runs the floor and maddpg.py")
    parser.add_argument(
        "--agilerl-python",
        default=AGILERL_PYTHON,
        help="the AgileRL venv's python (benchmarks/peers/requirements.txt; default: $AGILERL_PYTHON, "
        "else .venv-agilerl/bin/python in this checkout)",
    )
    parser.add_argument(
        "--benchmarl-python",
        default=BENCHMARL_PYTHON,
        help="the BenchMARL venv's python (benchmarks/peers/requirements-benchmarl.txt; default: "
        "$BENCHMARL_PYTHON, else .venv-benchmarl/bin/python in this checkout)",
    )
    parser.add_argument(
        "--tag", default=None, help="results file: benchmarks/peers/results/<agilerl|benchmarl|peers>_<tag>.json"
    )
    args = parser.parse_args()
    if args.env != "simple_spread":
        parser.error("only simple_spread is wired here (its --n-agents)")
    if args.warmup_episodes is None:
        args.warmup_episodes = -(-args.learning_starts // args.max_cycles)
    for peer, name, python in (("agilerl", "AgileRL", args.agilerl_python), ("benchmarl", "BenchMARL", args.benchmarl_python)):
        if any(kind.startswith(peer) for kind in args.kinds) and not os.path.exists(python):
            print(
                f"error: no {name} python at {python} (--{peer}-python or {peer.upper()}_PYTHON; "
                "benchmarks/peers/README.md makes the venv)",
                file=sys.stderr,
            )
            sys.exit(2)
    if "benchmarl" in args.kinds and any(
        episodes * args.max_cycles % BENCHMARL_FRAMES_PER_BATCH
        for episodes in (args.warmup_episodes, args.warmup_episodes + args.episodes)
    ):
        parser.error(
            f"benchmarl times whole batches of {BENCHMARL_FRAMES_PER_BATCH} frames: --warmup-episodes and "
            f"--warmup-episodes + --episodes, times --max-cycles, must be multiples of {BENCHMARL_FRAMES_PER_BATCH}"
        )

    rows = []
    started = time.strftime("%Y-%m-%d %H:%M:%S")
    for round_index, order in alternating_rounds(args.kinds, args.rounds):
        for kind in order:
            load_before = os.getloadavg()[0]
            if kind == "floor":
                result = run_floor(args)
            elif kind == "maddpg":
                result = run_maddpg(args)
            elif kind == "benchmarl":
                result = run_benchmarl(args)
            else:
                result = run_agilerl(args, grouped=kind == "agilerl_grouped")
            rows.append({"round": round_index, "kind": kind, "loadavg_1min_before": load_before, **result})
            learn = f"  learn {result['learn_s_per_1000_episodes']:6.2f}" if "learn_s_per_1000_episodes" in result else ""
            print(
                f"round {round_index} {kind:15s} {result['seconds_per_1000_episodes']:7.2f} s/1000 ep{learn}"
                f"  (load {load_before:.2f})",
                flush=True,
            )

    def per_round(kind: str, key: str = "wall_seconds") -> list[float]:
        return [row[key] for row in rows if row["kind"] == kind]

    summary: dict = {
        "s_per_1000_episodes": {kind: median_range(per_round(kind, "seconds_per_1000_episodes")) for kind in args.kinds}
    }
    learn_kinds = [kind for kind in args.kinds if kind != "floor"]
    summary["learn_s_per_1000_episodes"] = {
        kind: median_range(per_round(kind, "learn_s_per_1000_episodes")) for kind in learn_kinds
    }
    within = {}
    for kind in learn_kinds:
        if kind != "maddpg" and "maddpg" in args.kinds:
            within[f"{kind}_over_maddpg"] = median_range(ratios(per_round(kind), per_round("maddpg")))
            within[f"{kind}_learn_over_maddpg_learn"] = median_range(
                ratios(per_round(kind, "learn_seconds"), per_round("maddpg", "learn_seconds"))
            )
        if "floor" in args.kinds:
            # the floor runs --episodes episodes, the others' windows as many: seconds compare directly
            within[f"{kind}_over_floor"] = median_range(ratios(per_round(kind), per_round("floor")))
    summary["ratios_within_round"] = within

    agilerl_rows = [row for row in rows if row["kind"].startswith("agilerl")]
    benchmarl_rows = [row for row in rows if row["kind"] == "benchmarl"]
    report = {
        "command": " ".join(["python", "benchmarks/peers/compare.py", *sys.argv[1:]]),
        "machine": machine_stamp(),
        "date": started,
        "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
        "versions": {
            "project": {package: package_version(package) for package in ("torch", "mpe2", "pettingzoo", "numpy")},
            "agilerl_venv": agilerl_rows[0]["versions"] if agilerl_rows else None,
            "benchmarl_venv": benchmarl_rows[0]["versions"] if benchmarl_rows else None,
        },
        "settings": {
            "env": args.env,
            "n_agents": args.n_agents,
            "max_cycles": args.max_cycles,
            "env_backend": args.env_backend,
            "episodes": args.episodes,
            "warmup_episodes": args.warmup_episodes,
            "learning_starts": args.learning_starts,
            "seed": args.seed,
            "rounds": args.rounds,
            "kinds": args.kinds,
            "agilerl": agilerl_rows[0]["settings"] if agilerl_rows else None,
            "benchmarl": benchmarl_rows[0]["settings"] if benchmarl_rows else None,
        },
        "summary": summary,
        "runs": rows,
    }
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    tag = args.tag or f"{args.env}_n{args.n_agents}_{args.env_backend}"
    peers = {"agilerl" if kind.startswith("agilerl") else kind for kind in args.kinds} & {"agilerl", "benchmarl"}
    prefix = peers.pop() if len(peers) == 1 else "peers"
    path = os.path.join(HERE, "results", f"{prefix}_{tag}.json")
    with open(path, "w") as f:
        json.dump(report, f, indent=2)

    print(
        f"\n{args.env} N={args.n_agents}, env backend {args.env_backend}, {args.rounds} rounds, "
        f"{args.episodes} episodes after {args.warmup_episodes} warm-up episodes (learning on throughout)"
    )
    print("| run | s / 1000 episodes | of which learning | / floor | / maddpg.py |")
    print("| --- | --- | --- | --- | --- |")

    def cell(entry: dict | None, digits: int = 2) -> str:
        if entry is None:
            return ""
        return f"{entry['median']:.{digits}f} ({entry['low']:.{digits}f}-{entry['high']:.{digits}f})"

    for kind in args.kinds:
        print(
            f"| {kind} | {cell(summary['s_per_1000_episodes'][kind])} "
            f"| {cell(summary['learn_s_per_1000_episodes'].get(kind))} "
            f"| {cell(within.get(f'{kind}_over_floor'))} | {cell(within.get(f'{kind}_over_maddpg'))} |"
        )
    print(f"written {os.path.relpath(path, ROOT)}")


if __name__ == "__main__":
    main()
