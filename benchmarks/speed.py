"""Speed of maddpg.py (and maddpg_ps.py) against the environment's own floor.

For each N, and each of `--repeats` rounds, this runs one after another, each in a fresh
process with one torch/BLAS thread:
  floor       stepping the same mpe2 env (mpe_utils.make_env) with random float32 actions for
              the same number of episodes, nothing else;
  maddpg.py   the real script with its defaults, except --total-episodes and --learning-starts;
  maddpg_ps.py (with --ps) the same command plus the sharing flags.
The order inside a round alternates, and ratios are taken within a round, then the median over
rounds is reported. `--learning-starts` defaults to one batch (1024) so that every measured
episode but the first 41 includes learning, as in 98% of a default 60000-episode run.

    python benchmarks/speed.py                       # MADDPG, simple_spread N=3 (issue 2)
    python benchmarks/speed.py --ps --n-agents 2 3 4 5   # MADDPG vs MADDPG-PS (issue 3)

Writes benchmarks/results/speed_<tag>.json (every run) and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ONE_THREAD = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def floor_seconds(env_id: str, n_agents: int, episodes: int, max_cycles: int, seed: int) -> float:
    """Seconds to run `episodes` episodes of the env with uniform random actions."""
    sys.path.insert(0, ROOT)
    import numpy as np

    import mpe_utils

    env = mpe_utils.make_env(env_id, {"n_agents": n_agents}, max_cycles)
    names = list(env.possible_agents)
    dims = [env.action_space(name).shape[0] for name in names]
    splits = np.cumsum(dims)[:-1]
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(episodes):
        env.reset()
        actions = rng.random((max_cycles, sum(dims)), dtype=np.float32)
        for step in range(max_cycles):
            env.step(dict(zip(names, np.split(actions[step], splits))))
    return time.perf_counter() - start


def run_floor(args: argparse.Namespace, n_agents: int) -> dict:
    code = (f"import sys; sys.path.insert(0, {os.path.join(ROOT, 'benchmarks')!r}); import speed; "
            f"print(speed.floor_seconds({args.env!r}, {n_agents}, {args.episodes}, {args.max_cycles}, 0))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                         env={**os.environ, **ONE_THREAD})
    seconds = float(out.stdout.strip().splitlines()[-1])
    return {"wall_seconds": seconds, "seconds_per_1000_episodes": seconds / args.episodes * 1000}


def run_script(args: argparse.Namespace, script: str, n_agents: int, extra: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as out_dir:
        command = [sys.executable, os.path.join(ROOT, script), "--env", args.env, "--n-agents", str(n_agents),
                   "--total-episodes", str(args.episodes), "--learning-starts", str(args.learning_starts),
                   "--max-cycles", str(args.max_cycles), "--torch-threads", "1", "--output-dir", out_dir,
                   "--print-every", str(args.episodes), *extra]
        subprocess.run(command, check=True, capture_output=True, text=True, env={**os.environ, **ONE_THREAD})
        (run,) = os.listdir(out_dir)
        with open(os.path.join(out_dir, run, "summary.json")) as f:
            summary = json.load(f)
    keys = ("wall_seconds", "seconds_per_1000_episodes", "policy_evolution_seconds", "sharing_seconds")
    return {key: summary[key] for key in keys if key in summary}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="simple_spread")
    parser.add_argument("--n-agents", type=int, nargs="+", default=[3])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--learning-starts", type=int, default=1024)
    parser.add_argument("--max-cycles", type=int, default=25)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--ps", action="store_true", help="also time maddpg_ps.py")
    parser.add_argument("--ps-args", default="--share-every 100 --alpha 0.95", help="sharing flags of maddpg_ps.py")
    parser.add_argument("--no-floor", action="store_true", help="skip the env floor")
    parser.add_argument("--tag", default=None, help="results file name: benchmarks/results/speed_<tag>.json")
    args = parser.parse_args()

    kinds = ([] if args.no_floor else ["floor"]) + ["maddpg"] + (["maddpg_ps"] if args.ps else [])
    rows = []
    for n_agents in args.n_agents:
        for repeat in range(args.repeats):
            order = kinds if repeat % 2 == 0 else kinds[::-1]
            for kind in order:
                if kind == "floor":
                    result = run_floor(args, n_agents)
                elif kind == "maddpg":
                    result = run_script(args, "maddpg.py", n_agents, [])
                else:
                    result = run_script(args, "maddpg_ps.py", n_agents, args.ps_args.split())
                rows.append({"n_agents": n_agents, "repeat": repeat, "kind": kind, **result})
                print(f"N={n_agents} repeat {repeat} {kind:9s} {result['seconds_per_1000_episodes']:7.2f} s/1000 ep"
                      + (f"  policy evolution {result['policy_evolution_seconds'] / args.episodes * 1000:6.2f}"
                         if "policy_evolution_seconds" in result else ""), flush=True)

    def per_repeat(n: int, kind: str, key: str) -> list[float]:
        return [r[key] for r in rows if r["n_agents"] == n and r["kind"] == kind]

    report = []
    for n in args.n_agents:
        entry: dict = {"n_agents": n}
        for kind in kinds:
            entry[f"{kind}_s_per_1000"] = statistics.median(per_repeat(n, kind, "seconds_per_1000_episodes"))
        if "floor" in kinds:
            entry["maddpg_over_floor"] = statistics.median(
                m / f for m, f in zip(per_repeat(n, "maddpg", "wall_seconds"), per_repeat(n, "floor", "wall_seconds")))
            walls = per_repeat(n, "maddpg", "wall_seconds")
            evo = per_repeat(n, "maddpg", "policy_evolution_seconds")
            floors = per_repeat(n, "floor", "wall_seconds")
            entry["maddpg_breakdown_s_per_1000"] = {
                "env_floor": statistics.median(floors) / args.episodes * 1000,
                "policy_evolution": statistics.median(evo) / args.episodes * 1000,
                "acting_buffer_logging": statistics.median(w - e - f for w, e, f in zip(walls, evo, floors)) / args.episodes * 1000,
            }
        if args.ps:
            entry["ps_over_maddpg_wall"] = statistics.median(
                p / m for p, m in zip(per_repeat(n, "maddpg_ps", "wall_seconds"), per_repeat(n, "maddpg", "wall_seconds")))
            entry["ps_over_maddpg_policy_evolution"] = statistics.median(
                p / m for p, m in zip(per_repeat(n, "maddpg_ps", "policy_evolution_seconds"),
                                      per_repeat(n, "maddpg", "policy_evolution_seconds")))
            entry["cost_model_eq2_over_eq1"] = 1 / n  # one class of n agents: t_1 / (n t_1)
        report.append(entry)
        print(json.dumps(entry), flush=True)

    os.makedirs(os.path.join(ROOT, "benchmarks", "results"), exist_ok=True)
    tag = args.tag or ("ps" if args.ps else "maddpg") + "_" + "_".join(map(str, args.n_agents))
    path = os.path.join(ROOT, "benchmarks", "results", f"speed_{tag}.json")
    with open(path, "w") as f:
        json.dump({"command": " ".join(["python", "benchmarks/speed.py", *sys.argv[1:]]),
                   "machine": {"platform": platform.platform(), "processor": platform.processor(),
                               "cpu_count": os.cpu_count(), "python": platform.python_version()},
                   "date": time.strftime("%Y-%m-%d"), "episodes": args.episodes,
                   "learning_starts": args.learning_starts, "summary": report, "runs": rows}, f, indent=2)
    print(f"written {path}")


if __name__ == "__main__":
    main()
