"""Speed of maddpg.py (and maddpg_ps.py) against the environment's own floors, and their memory.

For each N, and each of `--repeats` rounds, this runs one after another, each in a fresh
process with one torch/BLAS thread:
  floor_pettingzoo  stepping mpe2's own `parallel_env` with random float32 actions for the same
                    number of episodes, nothing else (what any trainer on PettingZoo pays);
  floor_fast        the same through mpe_utils.FastParallelEnv (the scripts' default backend,
                    the same numbers as parallel_env);
  maddpg.py         the real script with its defaults, except --total-episodes and --learning-starts;
  maddpg_ps.py      (with --ps) the same command plus the sharing flags.
The order inside a round alternates, ratios are taken within a round, and the median over
rounds is reported (with the range): benchmarks/timing.py's protocol. `--learning-starts` defaults to one batch (1024) so that
every measured episode but the first 41 includes learning, as in 98% of a default 60000-episode
run. "Acting, storing and logging" is what a run spends besides its environment and its policy
evolutions, per environment step, timed in the run's own process (maddpg.py is run with its env's
step() and reset() timed: TIMED_CHILD): (wall - policy evolution - env) / steps; the same against
the fast floor's separate process is kept as ..._vs_floor.

    python benchmarks/speed.py                                  # MADDPG, simple_spread N=3
    python benchmarks/speed.py --ps --n-agents 2 3 4 5 --tag ps_2_3_4_5   # the table in docs/speed.md
    python benchmarks/speed.py --memory --n-agents 3 5 10       # peak resident memory of a default run

`--memory`: the peak resident set (the kernel's ru_maxrss of the child) of a short run of
maddpg.py with the default 1e6-transition buffer, whose pages are only touched as it fills, plus
the buffer's bytes when full (capacity x row width x 4, computed), which is the peak of a default
60000-episode run (1.5e6 steps fill it); and the same check on a run that does fill a smaller
buffer (--validate-buffer transitions), measured against its own prediction.

Writes benchmarks/results/speed_<tag>.json (every run) and prints a table.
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

from timing import alternating_rounds, machine_stamp, median_range, one_thread_env, ratios

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FLOORS = {"floor_pettingzoo": "pettingzoo", "floor_fast": "fast"}
# Fig. 6 of the paper: MADDPG-PS's training time over MADDPG's, simple_spread
PAPER_WHOLE_RUN_RATIO = {2: 0.942, 3: 0.865, 4: 0.801, 5: 0.78}


def floor_seconds(env_id: str, n_agents: int, episodes: int, max_cycles: int, seed: int, backend: str = "fast") -> float:
    """Seconds to run `episodes` episodes of the env with uniform random actions."""
    sys.path.insert(0, ROOT)
    import numpy as np

    import mpe_utils

    env = mpe_utils.make_env(env_id, {"n_agents": n_agents}, max_cycles, backend=backend)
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


def run_child(command: list[str]) -> tuple[str, int]:
    """Run a command with one thread; its stdout and its own peak resident set in bytes."""
    with tempfile.TemporaryFile("w+") as out:
        process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, text=True, cwd=ROOT, env=one_thread_env())
        _, status, usage = os.wait4(process.pid, 0)
        process.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        text = out.read()
    if process.returncode != 0:
        raise SystemExit(f"error: {' '.join(command)} failed (exit {process.returncode}):\n{text[-2000:]}")
    return text, usage.ru_maxrss * 1024  # Linux reports kilobytes


def run_floor(args: argparse.Namespace, n_agents: int, backend: str) -> dict:
    code = (
        f"import sys; sys.path.insert(0, {os.path.join(ROOT, 'benchmarks')!r}); import speed; "
        f"print(speed.floor_seconds({args.env!r}, {n_agents}, {args.episodes}, {args.max_cycles}, 0, {backend!r}))"
    )
    text, _ = run_child([sys.executable, "-c", code])
    seconds = float(text.strip().splitlines()[-1])
    return {"wall_seconds": seconds, "seconds_per_1000_episodes": seconds / args.episodes * 1000}


# The script run in a child with its environment's step() and reset() timed in the same process:
# a run's own environment seconds, so that what it spends besides the environment and its policy
# evolutions is measured within one process (a floor run in another process varies by 10-20%).
TIMED_CHILD = """
import json, runpy, sys, time
sys.path.insert(0, {root!r})
import mpe_utils
made, real_make_env = [], mpe_utils.make_env


class TimedEnv:
    \"\"\"The env as it is, with the seconds spent in its step() and reset().\"\"\"

    def __init__(self, env):
        self.env, self.seconds = env, 0.0

    def step(self, actions):
        start = time.perf_counter()
        out = self.env.step(actions)
        self.seconds += time.perf_counter() - start
        return out

    def reset(self, *args, **kwargs):
        start = time.perf_counter()
        out = self.env.reset(*args, **kwargs)
        self.seconds += time.perf_counter() - start
        return out

    def __getattr__(self, name):
        return getattr(self.env, name)


def make_env(*args, **kwargs):
    made.append(TimedEnv(real_make_env(*args, **kwargs)))
    return made[-1]


mpe_utils.make_env = make_env
sys.argv = {argv!r}
try:
    runpy.run_path(sys.argv[0], run_name="__main__")
finally:
    print("ENV_SECONDS", json.dumps([env.seconds for env in made]))
"""


def run_script(
    args: argparse.Namespace,
    script: str,
    n_agents: int,
    extra: list[str],
    episodes: int | None = None,
    learning_starts: int | None = None,
    time_env: bool = False,
) -> dict:
    episodes = episodes or args.episodes
    with tempfile.TemporaryDirectory() as out_dir:
        argv = [
            os.path.join(ROOT, script),
            "--env",
            args.env,
            "--n-agents",
            str(n_agents),
            "--total-episodes",
            str(episodes),
            "--learning-starts",
            str(learning_starts or args.learning_starts),
            "--max-cycles",
            str(args.max_cycles),
            "--torch-threads",
            "1",
            "--output-dir",
            out_dir,
            "--print-every",
            str(episodes),
            *extra,
        ]
        command = [sys.executable, "-c", TIMED_CHILD.format(root=ROOT, argv=argv)] if time_env else [sys.executable, *argv]
        text, peak_rss = run_child(command)
        (run,) = os.listdir(out_dir)
        with open(os.path.join(out_dir, run, "summary.json")) as f:
            summary = json.load(f)
    keys = ("wall_seconds", "seconds_per_1000_episodes", "policy_evolution_seconds", "policy_evolutions", "sharing_seconds")
    result = {**{key: summary[key] for key in keys if key in summary}, "peak_rss_bytes": peak_rss}
    if time_env:  # the training env is the first made (speed.py asks for no evaluation)
        line = next(line for line in text.splitlines() if line.startswith("ENV_SECONDS"))
        result["env_seconds"] = json.loads(line.split(" ", 1)[1])[0]
    return result


def buffer_row_bytes(env_id: str, n_agents: int, max_cycles: int) -> int:
    """Bytes of one replay-buffer row: obs, actions, rewards, next obs, terminated, float32."""
    sys.path.insert(0, ROOT)
    import mpe_utils

    specs = mpe_utils.agent_specs(mpe_utils.make_env(env_id, {"n_agents": n_agents}, max_cycles))
    return 4 * (2 * sum(s.obs_dim for s in specs) + sum(s.action_dim for s in specs) + len(specs) + 1)


def memory_report(args: argparse.Namespace) -> list[dict]:
    rows = []
    for n_agents in args.n_agents:
        row_bytes = buffer_row_bytes(args.env, n_agents, args.max_cycles)
        # a short default run: the buffer's 1e6 rows are allocated, few of them written
        # (80 episodes: learning runs in the last 39, so its activations and Adam's moments count)
        short = run_script(args, "maddpg.py", n_agents, [], episodes=80, learning_starts=1024)
        written = 80 * args.max_cycles
        base = short["peak_rss_bytes"] - written * row_bytes
        full = 1_000_000 * row_bytes
        # the check: a run that fills a smaller buffer, against the same prediction
        capacity = args.validate_buffer
        episodes = capacity // args.max_cycles + 40
        filled = run_script(
            args, "maddpg.py", n_agents, ["--buffer-size", str(capacity)], episodes=episodes, learning_starts=1024
        )
        row = {
            "n_agents": n_agents,
            "buffer_row_bytes": row_bytes,
            "buffer_full_bytes": full,
            "short_run_peak_rss_bytes": short["peak_rss_bytes"],
            "without_buffer_bytes": base,
            "default_run_peak_rss_bytes": base + full,
            "default_run_peak_rss_with_checkpoint_buffer_bytes": base + 2 * full,
            "check_buffer_size": capacity,
            "check_predicted_peak_rss_bytes": base + capacity * row_bytes,
            "check_measured_peak_rss_bytes": filled["peak_rss_bytes"],
        }
        rows.append(row)
        gib = 2**30
        print(
            f"N={n_agents}: buffer row {row_bytes} B, full buffer {full / gib:.2f} GiB; a default run peaks at about "
            f"{(base + full) / gib:.2f} GiB ({(base + 2 * full) / gib:.2f} GiB while --checkpoint-buffer copies it); "
            f"check with --buffer-size {capacity}: predicted {row['check_predicted_peak_rss_bytes'] / gib:.3f} GiB, "
            f"measured {filled['peak_rss_bytes'] / gib:.3f} GiB",
            flush=True,
        )
    return rows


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
    parser.add_argument("--no-floor", action="store_true", help="skip the env floors")
    parser.add_argument("--memory", action="store_true", help="peak resident memory instead of time")
    parser.add_argument("--validate-buffer", type=int, default=100_000, help="--memory: the filled buffer of the check")
    parser.add_argument("--tag", default=None, help="results file name: benchmarks/results/speed_<tag>.json")
    args = parser.parse_args()
    for name in ("episodes", "repeats", "max_cycles", "validate_buffer"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")

    machine = machine_stamp()
    results_dir = os.path.join(ROOT, "benchmarks", "results")
    os.makedirs(results_dir, exist_ok=True)
    command = " ".join(["python", "benchmarks/speed.py", *sys.argv[1:]])
    if args.memory:
        rows = memory_report(args)
        path = os.path.join(results_dir, f"speed_{args.tag or 'memory'}.json")
        with open(path, "w") as f:
            json.dump({"command": command, "machine": machine, "date": time.strftime("%Y-%m-%d"), "memory": rows}, f, indent=2)
        print(f"written {path}")
        return

    kinds = ([] if args.no_floor else list(FLOORS)) + ["maddpg"] + (["maddpg_ps"] if args.ps else [])
    rows = []
    for n_agents in args.n_agents:
        for repeat, order in alternating_rounds(kinds, args.repeats):
            for kind in order:
                if kind in FLOORS:
                    result = run_floor(args, n_agents, FLOORS[kind])
                elif kind == "maddpg":
                    result = run_script(args, "maddpg.py", n_agents, [], time_env=True)
                else:
                    result = run_script(args, "maddpg_ps.py", n_agents, args.ps_args.split())
                rows.append({"n_agents": n_agents, "repeat": repeat, "kind": kind, **result})
                print(
                    f"N={n_agents} repeat {repeat} {kind:16s} {result['seconds_per_1000_episodes']:7.2f} s/1000 ep"
                    + (
                        f"  policy evolution {result['policy_evolution_seconds'] / args.episodes * 1000:6.2f}"
                        if "policy_evolution_seconds" in result
                        else ""
                    ),
                    flush=True,
                )

    def per_repeat(n: int, kind: str, key: str) -> list[float]:
        return [r[key] for r in rows if r["n_agents"] == n and r["kind"] == kind]

    steps = args.episodes * args.max_cycles
    report = []
    for n in args.n_agents:
        entry: dict = {"n_agents": n}
        for kind in kinds:
            entry[f"{kind}_s_per_1000"] = statistics.median(per_repeat(n, kind, "seconds_per_1000_episodes"))
        walls = per_repeat(n, "maddpg", "wall_seconds")
        evolution = per_repeat(n, "maddpg", "policy_evolution_seconds")
        counts = per_repeat(n, "maddpg", "policy_evolutions")
        # per policy evolution, then as 250 of them (1000 episodes of 25 steps, one every 100 steps)
        entry["maddpg_policy_evolution_s_per_1000_episodes"] = median_range(
            [e / c * steps / 100 / args.episodes * 1000 for e, c in zip(evolution, counts)]
        )
        entry["maddpg_ms_per_agent_update"] = median_range([e / c / n * 1000 for e, c in zip(evolution, counts)])
        if "floor_fast" in kinds:
            for floor in FLOORS:
                entry[f"maddpg_over_{floor}"] = median_range(ratios(walls, per_repeat(n, floor, "wall_seconds")))
            # across processes: the run against the fast floor's separate run (noisy)
            entry["acting_storing_logging_us_per_step_vs_floor"] = median_range(
                [(w - e - f) / steps * 1e6 for w, e, f in zip(walls, evolution, per_repeat(n, "floor_fast", "wall_seconds"))]
            )
            entry["maddpg_breakdown_s_per_1000"] = {
                "env_floor_fast": statistics.median(per_repeat(n, "floor_fast", "wall_seconds")) / args.episodes * 1000,
                "policy_evolution": statistics.median(evolution) / args.episodes * 1000,
                "acting_buffer_logging": statistics.median(
                    w - e - f for w, e, f in zip(walls, evolution, per_repeat(n, "floor_fast", "wall_seconds"))
                )
                / args.episodes
                * 1000,
            }
        # within the run's own process: its wall time less its policy evolutions and its env's step()
        # and reset() (TIMED_CHILD)
        entry["acting_storing_logging_us_per_step"] = median_range(
            [(w - e - v) / steps * 1e6 for w, e, v in zip(walls, evolution, per_repeat(n, "maddpg", "env_seconds"))]
        )
        entry["maddpg_env_s_per_1000"] = statistics.median(per_repeat(n, "maddpg", "env_seconds")) / args.episodes * 1000
        if args.ps:
            ps_walls = per_repeat(n, "maddpg_ps", "wall_seconds")
            ps_evolution = per_repeat(n, "maddpg_ps", "policy_evolution_seconds")
            entry["ps_over_maddpg_wall"] = median_range(ratios(ps_walls, walls))
            entry["ps_over_maddpg_policy_evolution"] = median_range(ratios(ps_evolution, evolution))
            entry["cost_model_eq2_over_eq1"] = 1 / n  # one class of n agents: t_1 / (n t_1)
            entry["paper_whole_run_ratio"] = PAPER_WHOLE_RUN_RATIO.get(n)
        report.append(entry)
        print(json.dumps(entry), flush=True)

    tag = args.tag or ("ps" if args.ps else "maddpg") + "_" + "_".join(map(str, args.n_agents))
    path = os.path.join(results_dir, f"speed_{tag}.json")
    with open(path, "w") as f:
        json.dump(
            {
                "command": command,
                "machine": machine,
                "date": time.strftime("%Y-%m-%d"),
                "episodes": args.episodes,
                "learning_starts": args.learning_starts,
                "summary": report,
                "runs": rows,
            },
            f,
            indent=2,
        )
    print(f"written {path}")


if __name__ == "__main__":
    main()
