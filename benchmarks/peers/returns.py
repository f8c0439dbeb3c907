"""Return at equal episodes: maddpg.py beside AgileRL's and BenchMARL's MADDPG on the same task,
several seeds, resumable (issue 29).

    python benchmarks/peers/returns.py run --seeds 1 2 3 4 5            # what is missing, one run at a time
    python benchmarks/peers/returns.py list                              # what is done, what is left
    python benchmarks/peers/returns.py collect                           # -> benchmarks/results/peers_return.csv, peers_curves.csv
    python benchmarks/peers/returns.py report                            # -> benchmarks/results/peers_return.md, peers_return.png

The task: mpe2 simple_spread, N=3, mpe2's reward, 25 steps, 10000 episodes, learning from 25600
stored transitions, every implementation with maddpg.py's settings as far as its API allows
(agilerl_maddpg.py, benchmarl_maddpg.py), one torch thread, and after training 100 noise-free
episodes on the project's evaluation (maddpg.py's task metrics). maddpg.py runs with the project's
Python, AgileRL and BenchMARL with their own venvs (--agilerl-python, --benchmarl-python; default
$AGILERL_PYTHON / $BENCHMARL_PYTHON, else .venv-agilerl / .venv-benchmarl in the checkout).

Each run writes one JSON (`<root>/<implementation>_s<seed>.json`, written whole, so a stopped run
leaves nothing half-done; `--root`, default $PEERS_ROOT, else benchmarks/peers/runs, which git
ignores) with the per-episode returns (mean over agents), the final return per agent (the last
1000 episodes), the evaluation, the seconds, the commit and the machine. `collect` merges them into
the committed results: a row of peers_return.csv (and its curve) whose run has no JSON here is kept,
so that runs made on other machines or in earlier sessions add up. `run` skips what is there and
what peers_return.csv already holds (a run is never left only on a machine's disk: collect and
commit each one as it finishes; delete its rows to run it again), and takes the implementations in a rotated order per seed (seed 1: maddpg, agilerl, benchmarl; seed
2: agilerl, benchmarl, maddpg; ...), one at a time, so that each seed's three runs are timed back to
back, alternating, on the same machine: the time ratios are taken within a seed. A run stopped
midway is run again whole: they take 10 to 20 minutes each on an idle core."""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
RESULTS = os.path.join(ROOT, "benchmarks", "results")
IMPLEMENTATIONS = ("maddpg", "agilerl", "benchmarl")
LABELS = {"maddpg": "maddpg.py", "agilerl": "AgileRL 2.58 MADDPG", "benchmarl": "BenchMARL 1.5.2 MADDPG"}
FINAL_EPISODES = 1000  # the final return: mean over the last 1000 episodes, as maddpg.py's summary
EVAL_EPISODES = 100
CURVE_EVERY = 100  # curves.csv: the mean of each 100 episodes


def peer_python(flag_value: str | None, variable: str, venv: str) -> str:
    return flag_value or os.environ.get(variable) or os.path.join(ROOT, venv, "bin", "python")


def command_for(implementation: str, seed: int, episodes: int, args: argparse.Namespace, work: str) -> list[str]:
    common = ["--seed", str(seed), "--eval-episodes", str(EVAL_EPISODES)]
    if implementation == "maddpg":
        return [
            sys.executable, os.path.join(ROOT, "maddpg.py"), "--env", "simple_spread", "--n-agents", "3",
            "--total-episodes", str(episodes), "--output-dir", work, "--print-every", "1000", "--save-model", *common,
        ]  # fmt: skip
    if implementation == "agilerl":
        python = peer_python(args.agilerl_python, "AGILERL_PYTHON", ".venv-agilerl")
        return [
            python,
            os.path.join(HERE, "agilerl_maddpg.py"),
            "--warmup-episodes",
            "0",
            "--episodes",
            str(episodes),
            *common,
        ]
    python = peer_python(args.benchmarl_python, "BENCHMARL_PYTHON", ".venv-benchmarl")
    return [python, os.path.join(HERE, "benchmarl_maddpg.py"), "--episodes", str(episodes), "--work-dir", work, *common]


def maddpg_result(work: str) -> dict:
    """maddpg.py's run folder as the peers' JSON: returns.csv's episodes, summary.json's evaluation."""
    (folder,) = [os.path.join(work, name) for name in os.listdir(work) if os.path.isdir(os.path.join(work, name))]
    with open(os.path.join(folder, "summary.json")) as f:
        summary = json.load(f)
    returns, seconds = [], []
    with open(os.path.join(folder, "returns.csv"), newline="") as f:
        for row in csv.DictReader(f):
            agents = [value for key, value in row.items() if key.startswith("agent_")]
            returns.append(sum(float(value) for value in agents) / len(agents))
            seconds.append(float(row["elapsed_seconds"]))
    evaluation = summary["evaluation"]
    return {
        "returns": returns,
        "return_seconds": seconds,
        "seconds": summary["wall_seconds"],
        "evaluation": {
            "episodes": evaluation["episodes"],
            "return_per_agent_mean": sum(evaluation["return_per_agent"].values()) / len(evaluation["return_per_agent"]),
            "task_metrics": evaluation["task_metrics"],
        },
        "versions": {"torch": summary["torch_version"]},
    }


def commit() -> str:
    done = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT)
    return done.stdout.strip() or "unknown"


def one_run(implementation: str, seed: int, args: argparse.Namespace) -> dict:
    with tempfile.TemporaryDirectory(prefix=f"peers-{implementation}-") as work:
        command = command_for(implementation, seed, args.episodes, args, work)
        log_path = os.path.join(args.root, f"{implementation}_s{seed}.log")
        started, load_before = time.perf_counter(), os.getloadavg()[0]
        children_before = resource.getrusage(resource.RUSAGE_CHILDREN)
        with open(log_path, "w") as log:
            done = subprocess.run(
                command, stdout=subprocess.PIPE, stderr=log, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"}
            )
        if done.returncode != 0:
            raise RuntimeError(f"{implementation} seed {seed} exited {done.returncode}; see {log_path}")
        if implementation == "maddpg":
            result = maddpg_result(work)
        else:
            result = json.loads(done.stdout.strip().splitlines()[-1])
            result["seconds"] = result.get("run_seconds", result.get("seconds"))
        result["process_seconds"] = time.perf_counter() - started
        children = resource.getrusage(resource.RUSAGE_CHILDREN)
        # the CPU seconds the run used (user + system, all its threads): its cost even where it waited for a
        # core, since the wall seconds of a run beside other work measure the load as much as the code
        result["cpu_seconds"] = (children.ru_utime - children_before.ru_utime) + (children.ru_stime - children_before.ru_stime)
        result["load"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
    returns = result["returns"]
    if len(returns) != args.episodes:
        raise RuntimeError(f"{implementation} seed {seed} recorded {len(returns)} episodes, not {args.episodes}")
    last = returns[-FINAL_EPISODES:]
    return {
        "implementation": implementation,
        "seed": seed,
        "episodes": len(returns),
        "final_return_agent": sum(last) / len(last),
        "seconds": result["seconds"],
        "seconds_per_1000_episodes": 1000 * result["seconds"] / len(returns),
        "cpu_seconds_per_1000_episodes": 1000 * result["cpu_seconds"] / len(returns),
        "process_seconds": result["process_seconds"],
        "load_average_1min": result["load"],
        "evaluation": result["evaluation"],
        "returns": returns,
        "return_seconds": result["return_seconds"],
        "versions": result.get("versions", {}),
        "command": command,
        "commit": commit(),
        "machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} cores",
        "finished_at": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
    }


def path_of(root: str, implementation: str, seed: int) -> str:
    return os.path.join(root, f"{implementation}_s{seed}.json")


def planned(args: argparse.Namespace) -> list[tuple[str, int]]:
    order = []
    for seed in args.seeds:
        # by the seed itself, not its place in --seeds: two lanes (--seeds 1 3 5, --seeds 2 4) keep the order
        shift = (seed - 1) % len(args.implementations)
        order += [(name, seed) for name in args.implementations[shift:] + args.implementations[:shift]]
    return order


def collected(results: str) -> set[tuple[str, int]]:
    """The (implementation, seed) pairs in results' peers_return.csv: collected here or elsewhere."""
    try:
        with open(os.path.join(results, "peers_return.csv"), newline="") as f:
            return {(row["implementation"], int(row["seed"])) for row in csv.DictReader(f)}
    except (OSError, KeyError, ValueError, csv.Error):
        return set()


def cmd_run(args: argparse.Namespace) -> None:
    os.makedirs(args.root, exist_ok=True)
    for implementation in args.implementations:
        if implementation != "maddpg":
            python = command_for(implementation, 1, 1, args, "")[0]
            if not os.path.exists(python):
                sys.exit(f"error: no {implementation} python at {python} (benchmarks/peers/README.md makes its venv)")
    in_results = collected(args.results)
    todo = [
        (name, seed)
        for name, seed in planned(args)
        if not os.path.exists(path_of(args.root, name, seed)) and (name, seed) not in in_results
    ]
    print(
        f"{len(todo)} runs to do of {len(planned(args))} ({sum(pair in in_results for pair in planned(args))} already in "
        f"{os.path.join(args.results, 'peers_return.csv')}), one at a time, into {args.root}",
        flush=True,
    )
    for k, (name, seed) in enumerate(todo, 1):
        began = time.perf_counter()
        result = one_run(name, seed, args)
        partial = path_of(args.root, name, seed) + ".partial"
        with open(partial, "w") as f:
            json.dump(result, f)
        os.replace(partial, path_of(args.root, name, seed))
        print(
            f"[{k}/{len(todo)}] {name} seed {seed}: final return per agent {result['final_return_agent']:.2f}, "
            f"{result['seconds_per_1000_episodes']:.1f} s/1000 episodes ({(time.perf_counter() - began) / 60:.1f} min)",
            flush=True,
        )


def finished(root: str) -> list[dict]:
    runs = []
    for name in sorted(os.listdir(root)) if os.path.isdir(root) else []:
        if name.endswith(".json"):
            with open(os.path.join(root, name)) as f:
                runs.append(json.load(f))
    return sorted(runs, key=lambda run: (IMPLEMENTATIONS.index(run["implementation"]), run["seed"]))


def cmd_list(args: argparse.Namespace) -> None:
    done, in_results = {(run["implementation"], run["seed"]) for run in finished(args.root)}, collected(args.results)
    for name, seed in planned(args):
        state = "done" if (name, seed) in done else "collected" if (name, seed) in in_results else "to run"
        print(f"{name:10s} seed {seed}: {state}")


METRICS = ("collisions_per_episode", "mean_min_dist_sum_per_step", "mean_occupied_landmarks_per_step")
COLUMNS = (
    "implementation", "seed", "episodes", "final_return_agent", "seconds_per_1000_episodes",
    "cpu_seconds_per_1000_episodes", "load_average_1min", "eval_return_agent", *METRICS, "commit", "machine", "finished_at",
)  # fmt: skip


def kept_rows(path: str, replaced: set[tuple[str, int]]) -> list[dict]:
    """The rows of a committed CSV whose (implementation, seed) is not collected again now."""
    if not os.path.exists(path):
        return []
    with open(path, newline="") as f:
        return [row for row in csv.DictReader(f) if (row["implementation"], int(row["seed"])) not in replaced]


def write_merged(path: str, columns: tuple[str, ...], rows: list[dict]) -> int:
    """Write rows sorted by (implementation, seed, episode) into path whole (a temporary renamed into place)."""
    rows = sorted(
        rows, key=lambda row: (IMPLEMENTATIONS.index(row["implementation"]), int(row["seed"]), int(row.get("episode", 0)))
    )
    temporary = f"{path}.tmp{os.getpid()}"
    with open(temporary, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(temporary, path)
    return len(rows)


CURVE_COLUMNS = ("implementation", "seed", "episode", "return_agent_mean_100", "seconds", "cpu_seconds")


def cmd_collect(args: argparse.Namespace) -> None:
    runs = finished(args.root)
    if not runs:
        sys.exit(f"error: no finished runs in {args.root}")
    replaced = {(run["implementation"], run["seed"]) for run in runs}
    rows, curves = [], []
    for run in runs:
        metrics = run["evaluation"]["task_metrics"]
        values = [
            run["implementation"], run["seed"], run["episodes"], round(run["final_return_agent"], 4),
            round(run["seconds_per_1000_episodes"], 3), round(run["cpu_seconds_per_1000_episodes"], 3),
            "/".join(str(x) for x in run["load_average_1min"]), round(run["evaluation"]["return_per_agent_mean"], 4),
            *[round(metrics[key], 4) for key in METRICS], run["commit"], run["machine"], run["finished_at"],
        ]  # fmt: skip
        rows.append(dict(zip(COLUMNS, values)))
        returns, seconds = run["returns"], run["return_seconds"]
        # the CPU seconds at an episode's end, taken as the wall seconds times the run's CPU share (its
        # CPU seconds over its process's wall seconds): exact on an idle core, where the share is about
        # 1, and the fair axis beside other work, where a run waited for a core
        share = run["cpu_seconds_per_1000_episodes"] * run["episodes"] / 1000 / run["process_seconds"]
        for end in range(CURVE_EVERY, len(returns) + 1, CURVE_EVERY):
            chunk = returns[end - CURVE_EVERY : end]
            values = [run["implementation"], run["seed"], end, round(sum(chunk) / len(chunk), 4), round(seconds[end - 1], 2),
                      round(seconds[end - 1] * share, 2)]  # fmt: skip
            curves.append(dict(zip(CURVE_COLUMNS, values)))
    # the committed rows of runs not in this root (another machine, an earlier session) are kept; a run
    # collected now replaces its own
    runs_path, curves_path = os.path.join(args.results, "peers_return.csv"), os.path.join(args.results, "peers_curves.csv")
    kept = kept_rows(runs_path, replaced)
    total = write_merged(runs_path, COLUMNS, kept + rows)
    write_merged(curves_path, CURVE_COLUMNS, kept_rows(curves_path, replaced) + curves)
    print(f"wrote {total} runs ({len(runs)} from {args.root}, {len(kept)} kept) to {runs_path} and peers_curves.csv")


def welch(a: list[float], b: list[float]) -> tuple[float, float, float, float]:
    """a minus b: the difference, Welch's 95% interval and p (scipy)."""
    from scipy import stats

    difference = sum(a) / len(a) - sum(b) / len(b)
    test = stats.ttest_ind(a, b, equal_var=False)
    low, high = test.confidence_interval(0.95)
    return difference, low, high, test.pvalue


def median_range(values: list[float]) -> str:
    values = sorted(values)
    middle = len(values) // 2
    median = values[middle] if len(values) % 2 else (values[middle - 1] + values[middle]) / 2
    return f"{median:.2f} ({values[0]:.2f}-{values[-1]:.2f})"


def cmd_report(args: argparse.Namespace) -> None:
    with open(os.path.join(args.results, "peers_return.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    by = {name: [row for row in rows if row["implementation"] == name] for name in IMPLEMENTATIONS}
    base = {int(row["seed"]): row for row in by["maddpg"]}
    lines = [
        "| implementation | seeds | final return per agent (mean +/- sd) | minus maddpg.py, Welch 95% | "
        "collisions / distance / occupied (noise-free) | training s / 1000 episodes | / maddpg.py's, same seed: median (range) | "
        "CPU s / 1000 episodes (whole process) | / maddpg.py's, same seed: median (range) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in IMPLEMENTATIONS:
        group = by[name]
        if not group:
            continue
        finals = [float(row["final_return_agent"]) for row in group]
        mean = sum(finals) / len(finals)
        sd = math.sqrt(sum((x - mean) ** 2 for x in finals) / (len(finals) - 1)) if len(finals) > 1 else float("nan")
        versus = ""
        if name != "maddpg" and len(group) > 1 and len(base) > 1:
            d, low, high, p = welch(finals, [float(row["final_return_agent"]) for row in by["maddpg"]])
            versus = f"{d:+.2f} [{low:+.2f}, {high:+.2f}], p = {p:.3f}"
        metrics = " / ".join(f"{sum(float(row[key]) for row in group) / len(group):.2f}" for key in METRICS)
        times = []
        for column in ("seconds_per_1000_episodes", "cpu_seconds_per_1000_episodes"):
            seconds = sum(float(row[column]) for row in group) / len(group)
            ratios = [float(row[column]) / float(base[int(row["seed"])][column]) for row in group if int(row["seed"]) in base]
            times += [f"{seconds:.1f}", median_range(ratios) if name != "maddpg" and ratios else ""]
        lines.append(
            f"| {LABELS[name]} | {len(group)} | {mean:.2f} +/- {sd:.2f} | {versus} | {metrics} | " + " | ".join(times) + " |"
        )
    with open(os.path.join(args.results, "peers_return.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    plot(rows, args.results)


def plot(rows: list[dict], results: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(os.path.join(results, "peers_curves.csv"), newline="") as f:
        curves = list(csv.DictReader(f))
    figure, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    for color, name in zip(("tab:blue", "tab:orange", "tab:green"), IMPLEMENTATIONS):
        mine = [row for row in curves if row["implementation"] == name]
        if not mine:
            continue
        seeds = sorted({row["seed"] for row in mine}, key=int)
        episodes = sorted({int(row["episode"]) for row in mine})
        mean = [sum(float(r["return_agent_mean_100"]) for r in mine if int(r["episode"]) == e) / len(seeds) for e in episodes]
        seconds = [sum(float(r["cpu_seconds"]) for r in mine if int(r["episode"]) == e) / len(seeds) for e in episodes]
        axes[0].plot(episodes, mean, color=color, label=f"{LABELS[name]} (mean of {len(seeds)} seeds)")
        axes[1].plot(seconds, mean, color=color, label=f"{LABELS[name]} (mean of {len(seeds)} seeds)")
        for seed in seeds:  # each seed thin beside the mean: one diverging seed moves a mean of few
            run = [r for r in mine if r["seed"] == seed]
            returns = [float(r["return_agent_mean_100"]) for r in run]
            axes[0].plot([int(r["episode"]) for r in run], returns, color=color, linewidth=0.6, alpha=0.35)
            axes[1].plot([float(r["cpu_seconds"]) for r in run], returns, color=color, linewidth=0.6, alpha=0.35)
    axes[0].set_xlabel("episode")
    axes[1].set_xlabel("training CPU seconds (one thread: wall seconds x the run's CPU share)")
    for axis in axes:
        axis.set_ylabel("return per agent, mean of 100 episodes")
        axis.legend(fontsize=8)
    figure.suptitle("simple_spread N=3, mpe2 reward, 10000 episodes: maddpg.py beside AgileRL and BenchMARL (thin: each seed)")
    figure.tight_layout()
    figure.savefig(os.path.join(results, "peers_return.png"), dpi=110)
    print(f"wrote {results}/peers_return.png")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("action", choices=("run", "list", "collect", "report"))
    parser.add_argument("--implementations", nargs="+", default=list(IMPLEMENTATIONS), choices=IMPLEMENTATIONS)
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5])
    parser.add_argument("--episodes", type=int, default=10000)
    parser.add_argument("--root", default=os.environ.get("PEERS_ROOT") or os.path.join(HERE, "runs"))
    parser.add_argument("--results", default=RESULTS, help="where collect and report write (default benchmarks/results)")
    parser.add_argument("--agilerl-python", default=None)
    parser.add_argument("--benchmarl-python", default=None)
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    {"run": cmd_run, "list": cmd_list, "collect": cmd_collect, "report": cmd_report}[args.action](args)


if __name__ == "__main__":
    main()
