"""Run the paper's experiments as a resumable matrix of (script, scenario, configuration, seed).

    python benchmarks/sweep.py run --experiments fig4_spread fig4_tag --seeds 1 2 3 4 5
    python benchmarks/sweep.py run --all              # the whole matrix (hours: see docs/results.md)
    python benchmarks/sweep.py list --all             # what would run, and what is done
    python benchmarks/sweep.py collect                # tidy CSVs from every finished run
    python benchmarks/sweep.py list --all --paper-budget   # the paper's 60000 episodes: core-hours per experiment
    python benchmarks/sweep.py run --all --backend ray --address HEAD:6379   # on a Ray cluster (docs/cluster.md)

Each run is a subprocess of maddpg.py or maddpg_ps.py with one torch thread, `--jobs` at a time
(default: one per core). A run whose summary.json says "finished" is skipped (with --skip-collected, so
is one whose id is in results/runs.csv: a matrix continued on a new machine); one that was
stopped (Ctrl-C on the sweep, a closed laptop) left a checkpoint, with its replay buffer, every
`--checkpoint-every` episodes and continues from it with --resume, exactly as if never stopped.
Runs live in benchmarks/sweeps/runs/<run id>/ (not committed; `collect` gathers what is).
With `--backend ray` each run is one Ray task of one CPU, on a cluster (`--address`) or a local Ray,
with the same folder, skipping and resuming (docs/cluster.md); `collect` works on either's runs.

`collect` writes benchmarks/results/:
  runs.csv     one row per run: its configuration, timings and final return per class
  curves.csv   mean episode return per class over blocks of `--block` episodes, per run
  scalars.csv.gz  the TensorBoard scalars of every run (run, tag, step, value), gzipped
"""
# (The docstring is `--help`'s text.) The runner is this file: the matrix's runs, list, run on the
# local backend, collect. The matrix itself is data in benchmarks/experiments.py; the Ray backend is
# benchmarks/sweep_ray.py.

from __future__ import annotations

import argparse
import ast
import contextlib
import csv
import ctypes
import glob
import gzip
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any, Callable, NoReturn, Optional

if os.path.dirname(os.path.abspath(__file__)) not in sys.path:  # run by path (runpy): its modules lie beside it
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from experiments import EXPERIMENTS, PAPER_EPISODES, chosen_seeds  # noqa: E402
from timing import one_thread_env  # noqa: E402

try:
    import fcntl  # the runs' locks; not on Windows, where a sweep folder has no guard against a second sweep
except ImportError:
    fcntl = None  # type: ignore[assignment]

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# SWEEP_ROOT moves both folders (the tests use it)
SWEEP_DIR = os.path.join(os.environ.get("SWEEP_ROOT", os.path.join(ROOT, "benchmarks")), "sweeps", "runs")
RESULTS_DIR = os.path.join(os.environ.get("SWEEP_ROOT", os.path.join(ROOT, "benchmarks")), "results")


@dataclass(frozen=True)
class Run:
    experiment: str
    script: str  # maddpg.py or maddpg_ps.py
    env_args: tuple[str, ...]
    extra: tuple[str, ...]
    seed: int
    episodes: int
    label: str  # the curve this run belongs to, e.g. "MADDPG-PS alpha=0.5"
    tags: dict = field(default_factory=dict, hash=False, compare=False)
    # flags passed after `extra` but left out of the id: the reading an older experiment left to the
    # defaults of its day (experiments.PAPER_READING), so that its committed results keep their ids
    pinned: tuple[str, ...] = ()

    @property
    def run_id(self) -> str:
        algo = "ps" if self.script == "maddpg_ps.py" else "maddpg"
        parts = [
            self.experiment,
            algo,
            *[a.lstrip("-").replace("-", "") for a in self.env_args + self.extra],
            f"ep{self.episodes}",
            f"s{self.seed}",
        ]
        return "_".join(parts).replace("/", "-")

    @property
    def run_dir(self) -> str:
        return os.path.join(SWEEP_DIR, self.run_id)


def experiments(seeds: list[int], scale: float, paper_budget: bool = False) -> dict[str, list[Run]]:
    """The matrix of benchmarks/experiments.py as runs, per experiment. `scale` multiplies every
    episode budget (1.0: the budgets in the README). `paper_budget` gives the paper's experiments
    and the ablations the paper's 60000 episodes; time_n (a timing, per 1000 episodes) and the
    gap_* study (whose budgets are its conditions: 10000 episodes beside 60000) keep their own."""

    def n(episodes: int, own_budget: bool = False) -> int:
        return max(int((PAPER_EPISODES if paper_budget and not own_budget else episodes) * scale), 1)

    matrix: dict[str, list[Run]] = {}
    for spec in EXPERIMENTS:
        runs = matrix[spec["name"]] = []
        for seed in chosen_seeds(spec.get("seeds", "all"), seeds):
            for variant in spec["runs"]:
                runs.append(
                    Run(
                        spec["name"],
                        variant["script"],
                        tuple(variant.get("env", spec.get("env"))),
                        tuple(variant["flags"]),
                        seed,
                        n(spec["episodes"], spec.get("own_budget", False)),
                        variant["label"],
                        {"n_agents": variant.get("n_agents", spec.get("n_agents"))},
                        tuple(variant.get("pinned", ())),
                    )
                )
    return matrix


# The committed timings, not RESULTS_DIR's: SWEEP_ROOT moves the results (the tests' tiny runs)
# but the estimate should stay the one measured on the project's machine.
TIMINGS = os.path.join(ROOT, "benchmarks", "results", "runs.csv")


def measured_seconds(path: str = TIMINGS) -> dict[tuple[str, str, int], float]:
    """Mean seconds per 1000 episodes (the whole run's) of each (experiment, label, N) in a
    collected runs.csv; {} where there is none."""
    if not os.path.exists(path):
        return {}
    samples: dict[tuple[str, str, int], list[float]] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            key = (row["experiment"], row["label"], int(row["n_agents"]))
            samples.setdefault(key, []).append(float(row["seconds_per_1000_episodes"]))
    return {key: sum(values) / len(values) for key, values in samples.items()}


def similar_seconds(path: str = TIMINGS) -> dict[tuple[str, str, int], float]:
    """Mean seconds per 1000 episodes of each (script, env, N) in a collected runs.csv: the estimate
    of an experiment not run yet, from other experiments' runs of the same script on the same env."""
    if not os.path.exists(path):
        return {}
    samples: dict[tuple[str, str, int], list[float]] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            key = (script_of(row["label"]), row["env"], int(row["n_agents"]))
            samples.setdefault(key, []).append(float(row["seconds_per_1000_episodes"]))
    return {key: sum(values) / len(values) for key, values in samples.items()}


def script_of(label: str) -> str:
    return "maddpg_ps.py" if label.startswith("MADDPG-PS") else "maddpg.py"


def core_hours(
    runs: list[Run], seconds: dict[tuple[str, str, int], float], similar: Optional[dict[tuple[str, str, int], float]] = None
) -> tuple[float, int]:
    """Estimated core-hours of `runs` (each uses one core) from measured seconds per 1000 episodes,
    scaled to each run's budget: the run's experiment's own measurement, else (given `similar`) that
    of the same script on the same env and N; and how many runs have neither (left out of the sum)."""
    hours, unmeasured = 0.0, 0
    for run in runs:
        n_agents = run.tags.get("n_agents", 0)
        env = run.env_args[run.env_args.index("--env") + 1] if "--env" in run.env_args else "simple_spread"
        per_1000 = seconds.get((run.experiment, run.label, n_agents), (similar or {}).get((run.script, env, n_agents)))
        if per_1000 is None:
            unmeasured += 1
        else:
            hours += per_1000 * run.episodes / 1000 / 3600
    return hours, unmeasured


def estimate_lines(selected: list[Run], todo: list[Run]) -> list[str]:
    """Per experiment: runs, episodes per run, core-hours; then the total, and what is left to run."""
    seconds, similar = measured_seconds(), similar_seconds()
    lines = [
        "estimate: seconds per 1000 episodes measured in benchmarks/results/runs.csv (2 cores, two runs "
        "at a time, one core each; for an experiment not measured yet, the same script's runs on the same env "
        "and N) times each run's episodes"
    ]
    for name in dict.fromkeys(run.experiment for run in selected):
        runs = [run for run in selected if run.experiment == name]
        hours, unmeasured = core_hours(runs, seconds, similar)
        episodes = sorted({run.episodes for run in runs})
        lines.append(
            f"  {name:28s} {len(runs):4d} runs x {'/'.join(map(str, episodes)):>6s} episodes: about "
            f"{hours:7.1f} core-hours" + (f" ({unmeasured} runs without a measurement)" if unmeasured else "")
        )
    total, unmeasured = core_hours(selected, seconds, similar)
    left, left_unmeasured = core_hours(todo, seconds, similar)
    lines.append(
        f"  in all: about {total:.1f} core-hours; still to run: {len(todo)} runs, about {left:.1f} core-hours"
        + (f" (+{left_unmeasured} runs without a measurement)" if left_unmeasured else "")
    )
    return lines


def todo_estimate(todo: list[Run], path: Optional[str] = None) -> str:
    """`run`'s line on what it starts, so that nobody starts a cluster's week unawares."""
    hours, unmeasured = core_hours(todo, measured_seconds(path or TIMINGS), similar_seconds(path or TIMINGS))
    if todo and unmeasured == len(todo):
        return f"no estimate of the time: none of the {len(todo)} runs has a timing in benchmarks/results/runs.csv"
    return (
        ("under 0.1" if hours < 0.1 else f"about {hours:.1f}") + " core-hours to run, from the timings in "
        "benchmarks/results/runs.csv (`list` shows them per experiment)"
        + (f"; {unmeasured} runs without any timing are not counted" if unmeasured else "")
    )


class SweepError(Exception):
    """A run that cannot be handled (its folder cannot be renamed, read or written): one line."""


def adopt(run: Run, owner: bool = False) -> None:
    """Give a run's folder its stable name. The scripts name it {env}__{exp_name}__{seed}__{time};
    a sweep stopped before renaming it leaves it so, and the next sweep finds it here. `owner`: the
    caller holds the run's lock (execute), so nobody else writes the folder now."""
    if not os.path.isdir(run.run_dir) and (owner or not running(run)):
        found = sorted(glob.glob(os.path.join(SWEEP_DIR, f"*__{run.run_id}__*")))
        if found:
            try:
                os.rename(found[-1], run.run_dir)
            except OSError as error:
                raise SweepError(f"cannot rename {found[-1]} to {run.run_id}: {error.strerror}") from None


def lock_path(run: Run) -> str:
    return os.path.join(SWEEP_DIR, f"{run.run_id}.lock")


def take_lock(run: Run) -> int | None:
    """The run's lock, as an open file descriptor, or None when another process holds it: a sweep
    running it, or the run it started, which holds the same lock (execute passes the descriptor on),
    even after its sweep is gone. The kernel drops it with its last holder, so there is no pid to go
    stale (a zombie, a reused pid). Without flock (Windows, some network file systems) it always succeeds."""
    os.makedirs(SWEEP_DIR, exist_ok=True)
    descriptor = os.open(lock_path(run), os.O_RDWR | os.O_CREAT, 0o644)
    if fcntl is not None:
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(descriptor)
            return None
        except OSError:  # a file system without flock: no guard
            pass
    return descriptor


def running(run: Run) -> bool:
    """Whether a process holds the run's lock now (its folder must not be renamed or removed)."""
    if not os.path.exists(lock_path(run)):
        return False
    descriptor = take_lock(run)
    if descriptor is None:
        return True
    os.close(descriptor)
    return False


def failure_path(run: Run) -> str:
    return os.path.join(SWEEP_DIR, f"{run.run_id}.failed")


def last_log_line(run: Run) -> str:
    try:
        with open(os.path.join(SWEEP_DIR, f"{run.run_id}.log"), errors="replace") as f:
            lines = [line.strip() for line in f if line.strip()]
    except OSError:
        return "(no log)"
    return lines[-1] if lines else "(an empty log)"


def summary_state(run: Run) -> str | None:
    """finished or failed, as the run's summary.json says; None without one (or a damaged one,
    which collect reports; a rerun resumes or restarts the run)."""
    try:
        with open(os.path.join(run.run_dir, "summary.json")) as f:
            summary = json.load(f)
    except (OSError, ValueError):
        return None
    if summary.get("status") == "finished" and summary.get("episodes", 0) >= run.episodes:
        return "finished"
    return "failed" if summary.get("status") == "failed" else None


def collected_ids() -> set[str]:
    """The ids of the runs in RESULTS_DIR's runs.csv: collected, on this machine or another."""
    try:
        with open(os.path.join(RESULTS_DIR, "runs.csv"), newline="") as f:
            return {row["run_id"] for row in csv.DictReader(f)}
    except (OSError, KeyError, csv.Error):
        return set()


def status(run: Run, collected: frozenset[str] | set[str] = frozenset()) -> str:
    """finished, running (another process holds it), failed (its last attempt exited with an error,
    or its summary says failed), resumable (a checkpoint), or, with no folder's word on it,
    collected (its id is in `collected`: its results are committed, its folder is elsewhere) or new."""
    if running(run):
        return "running"
    adopt(run)
    state = summary_state(run)
    if state is not None:
        return state
    if os.path.exists(failure_path(run)):
        return "failed"
    if os.path.exists(os.path.join(run.run_dir, "checkpoint.pt")):
        return "resumable"
    return "collected" if run.run_id in collected else "new"


def status_line(run: Run, collected: frozenset[str] | set[str] = frozenset()) -> str:
    """`list`'s word for a run; a failed one with why."""
    try:
        state = status(run, collected)
    except SweepError as error:
        return f"failed     {run.run_id}  ({error})"
    if state == "failed":
        try:
            with open(failure_path(run)) as f:
                why = f.read().strip()
        except OSError:
            why = last_log_line(run)
        return f"failed     {run.run_id}  ({why})"
    return f"{state:10s} {run.run_id}"


def command_of(run: Run, checkpoint_every: int, numerics: str = "portable") -> list[str]:
    checkpoint = os.path.join(run.run_dir, "checkpoint.pt")
    if os.path.exists(checkpoint) and summary_state(run) != "finished":
        return [
            sys.executable,
            os.path.join(ROOT, run.script),
            "--resume",
            checkpoint,
            "--total-episodes",
            str(run.episodes),
            "--numerics",
            numerics,
        ]
    return [
        sys.executable,
        os.path.join(ROOT, run.script),
        *run.env_args,
        *run.extra,
        *run.pinned,
        "--seed",
        str(run.seed),
        "--total-episodes",
        str(run.episodes),
        "--numerics",
        numerics,
        "--torch-threads",
        "1",
        "--checkpoint-every",
        str(checkpoint_every),
        "--save-model",
        "--checkpoint-buffer",
        "--eval-episodes",
        "100",
        "--print-every",
        "1000",
        "--output-dir",
        SWEEP_DIR,
        "--exp-name",
        run.run_id,
    ]


def portable_numerics() -> dict[str, str]:
    """maddpg.py's PORTABLE_NUMERICS (the caps and their values), read from its source (importing it
    would load torch into the driver)."""
    with open(os.path.join(ROOT, "maddpg.py")) as f:
        tree = ast.parse(f.read())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", None) == "PORTABLE_NUMERICS":
            return dict(ast.literal_eval(node.value))
    raise RuntimeError("maddpg.py defines no PORTABLE_NUMERICS")


def numerics_caps() -> list[str]:
    """The environment variables of the portable numerics."""
    return list(portable_numerics())


def cpu_has_avx2() -> bool:
    """As the scripts decide whether the caps can apply: an x86-64 CPU whose flags list AVX2 and FMA."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line.split() for line in f if line.startswith("flags")), [])
    except OSError:
        return False
    return {"avx2", "fma"} <= set(flags)


def run_environment(numerics: str = "native") -> dict[str, str]:
    """A run's environment: one thread, no numerics cap inherited from the driver's or a worker's
    shell, and, for `numerics` portable, the caps themselves (where the CPU has AVX2, as the script
    decides), so that the run's --numerics alone decides its floats, every node of a cluster computes
    the same ones, and the script need not start itself again to set them (docs/running.md,
    "Reproducibility"; under qemu-user such a second start would leave the emulator). The threads are
    benchmarks/timing.py's, as every timed run's."""
    env = one_thread_env()
    caps = portable_numerics()
    for name in caps:
        env.pop(name, None)
    if numerics == "portable" and cpu_has_avx2():
        env.update(caps)
    return env


STOP_STATUSES = {128 + 1, 128 + 2, 128 + 15}  # a run stopped by SIGHUP, SIGINT or SIGTERM checkpoints: not a failure
LIVE: dict[str, subprocess.Popen] = {}  # the local backend's running runs, which its stop signals
LIVE_LOCK = threading.Lock()  # no run starts while the stop signals the others
STOPPING = threading.Event()


def execute(
    run: Run, checkpoint_every: int, isolated: bool = False, numerics: str = "portable"
) -> tuple[Run, int | None, float]:
    """One run in a subprocess, under the run's lock; its run directory is renamed to the run id
    (stable across resumes). Returns the run, its exit status (None: not started, because another
    process holds the run's lock or the sweep is stopping) and its seconds. The run is a session of
    its own: a terminal's Ctrl-C reaches the driver only, which passes it on once (a second signal
    would kill the run before its checkpoint). If the driver, or the Ray worker (`isolated`), dies,
    the run dies too (die_with_parent), so that no orphan goes on writing its folder beside the run
    that the same command starts again from its last checkpoint; ray.cancel reaches a Ray task's run
    once, as SIGINT (wait_passing_stop). A run that exits with an error leaves `<run id>.failed` with
    its status and its log's last line."""
    start = time.time()
    descriptor = take_lock(run)
    if descriptor is None:
        return run, None, 0.0
    stop: BaseException | None = None
    try:
        adopt(run, owner=True)
        if os.path.isdir(run.run_dir) and not os.path.exists(os.path.join(run.run_dir, "checkpoint.pt")):
            shutil.rmtree(run.run_dir)  # a run killed before its first checkpoint starts again
        with contextlib.suppress(FileNotFoundError):
            os.remove(failure_path(run))
        log_path = os.path.join(SWEEP_DIR, f"{run.run_id}.log")
        pid_path = os.path.join(SWEEP_DIR, f"{run.run_id}.pid")  # for a person (and the tests) to signal it
        with open(log_path, "a") as log:
            with LIVE_LOCK:
                if STOPPING.is_set():
                    return run, None, 0.0
                process = subprocess.Popen(
                    command_of(run, checkpoint_every, numerics),
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    env=run_environment(numerics),
                    cwd=ROOT,
                    start_new_session=True,
                    pass_fds=(descriptor,),
                    preexec_fn=die_with_parent(os.getpid()),
                )
                LIVE[run.run_id] = process
            with open(pid_path, "w") as f:
                f.write(str(process.pid))
            try:
                code, stop = wait_passing_stop(process) if isolated else (process.wait(), None)
            finally:
                LIVE.pop(run.run_id, None)
        with contextlib.suppress(FileNotFoundError):
            os.remove(pid_path)
        adopt(run, owner=True)
        if code != 0 and code not in STOP_STATUSES:
            cause = f"exit {code}" if code > 0 else f"killed by {signal.Signals(-code).name}"
            with open(failure_path(run), "w") as f:
                f.write(f"{cause}: {last_log_line(run)}\n")
    finally:
        os.close(descriptor)
    if stop is not None:
        raise stop
    return run, code, time.time() - start


def die_with_parent(parent: int) -> Callable[[], None]:
    """The preexec_fn of a run. Ray's worker blocks SIGINT, and a child inherits the mask: unblocked,
    or the run's Ctrl-C handling (its checkpoint on stop) would never run. On Linux the run also
    gets SIGKILL when its parent dies (a killed sweep driver or Ray worker, a lost node's raylet),
    so that no orphan writes the run's folder beside the run that resumes it; its checkpoints are
    written whole, so the last one stays good. (Not SIGINT, which would let it checkpoint: the
    kernel sends the signal again each time the orphan passes to another of the dying driver's
    threads, and the run's second signal kills it at once.)"""
    libc = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None  # loaded before the fork

    def preexec() -> None:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM, signal.SIGHUP})
        if libc is not None:
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
            if os.getppid() != parent:  # the worker died before prctl: nothing would kill this run
                os._exit(1)

    return preexec


PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def wait_passing_stop(process: subprocess.Popen) -> tuple[int, BaseException | None]:
    """Wait for the run, polling: ray.cancel raises KeyboardInterrupt in the task without a signal
    (the worker blocks SIGINT), which a blocking wait() would never see. A cancel is passed to the
    run as SIGINT, once: a second signal would kill it before its checkpoint. The SystemExit of the
    worker's SIGTERM (ray stop, a preempted node) is not passed on, since whoever sent it may have
    signalled the run too (a batch system signals every process of a job): the run stops on its
    own signal, if it got one, or dies with the worker. Returns the exit status and the stop."""
    stop: BaseException | None = None
    while True:
        try:
            return process.wait(timeout=0.5), stop
        except subprocess.TimeoutExpired:
            pass
        except KeyboardInterrupt as error:
            if not isinstance(stop, KeyboardInterrupt):
                process.send_signal(signal.SIGINT)
            stop = error
        except SystemExit as error:
            stop = stop or error


def say(line: str) -> None:
    """The local driver's progress line. Where its reader has gone (`| tee` stopped by the same Ctrl-C,
    `| head`, a closed terminal) the line is dropped and so are the later ones (stdout goes to
    /dev/null): a lost reader must neither stop the sweep nor end its loop, which would leave the
    runs going on with nobody to stop them or count them."""
    try:
        print(line, flush=True)
    except OSError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def cmd_run(args: argparse.Namespace, selected: list[Run]) -> None:
    """The local backend: `--jobs` runs at a time. Ctrl-C, SIGTERM or SIGHUP to the driver (from a
    terminal, `kill`, `timeout`, a process manager) stop the sweep: each running run gets one SIGINT,
    checkpoints and stops, no other starts, and the driver exits with 128 + the signal's number once
    they have; the same command continues them. A second signal kills the runs at once. Exit status
    1 when a run failed or another process holds one (a second sweep on the same folder)."""
    todo, counts = plan(selected, collected_ids() if args.skip_collected else set())
    say(f"{counts}, {args.jobs} at a time")
    say(todo_estimate(todo))
    signals: list[int] = []

    def on_signal(signum: int, frame: Any) -> None:
        signals.append(signum)
        raise KeyboardInterrupt

    for signum in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", signal.SIGTERM)):
        signal.signal(signum, on_signal)
    ended, failed, elsewhere, start = 0, [], [], time.time()
    pool = ThreadPoolExecutor(max_workers=args.jobs)  # threads, each waiting for one subprocess
    futures = [pool.submit(execute, r, args.checkpoint_every, False, args.numerics) for r in todo]
    try:
        for future in as_completed(futures):
            ended += 1
            left = (time.time() - start) / ended * (len(todo) - ended)
            try:
                run, code, seconds = future.result()
            except SweepError as error:
                failed.append(str(error))
                say(f"[{ended}/{len(todo)}] failed: {error}")
                continue
            if code is None:
                elsewhere.append(run.run_id)
                say(
                    f"[{ended}/{len(todo)}] {run.run_id}: another process runs it (a second sweep on this folder?); "
                    "not started again"
                )
                continue
            state = status_or_failed(run)
            if state != "finished":
                failed.append(run.run_id)
            why = f": {last_log_line(run)}" if state != "finished" else ""
            say(
                f"[{ended}/{len(todo)}] {run.run_id}: {state} (exit {code}) in {seconds / 60:.1f} min{why}; "
                f"about {left / 60:.0f} min left"
            )
    except KeyboardInterrupt:
        signum = signals[0] if signals else signal.SIGINT
        say(
            f"{signal.Signals(signum).name}: stopping: each running run checkpoints and stops, and no other starts; "
            "the same command continues them (again: stop them at once)"
        )
        with LIVE_LOCK:
            STOPPING.set()
            for process in list(LIVE.values()):
                with contextlib.suppress(ProcessLookupError):
                    process.send_signal(signal.SIGINT)
        try:
            pool.shutdown(wait=True, cancel_futures=True)
        except KeyboardInterrupt:
            for process in list(LIVE.values()):
                with contextlib.suppress(ProcessLookupError):
                    process.kill()
            pool.shutdown(wait=True)
        sys.exit(128 + signum)
    pool.shutdown()
    say(
        f"{ended - len(failed) - len(elsewhere)} finished, {len(failed)} failed"
        + (f", {len(elsewhere)} run by another process" if elsewhere else "")
        + (
            f" (`list` says why; the same command runs the failed ones again; their logs: {SWEEP_DIR}/<run id>.log)"
            if failed
            else ""
        )
    )
    if failed or elsewhere:
        sys.exit(1)


def plan(selected: list[Run], collected: frozenset[str] | set[str]) -> tuple[list[Run], str]:
    """The runs still to run (neither finished here nor, with --skip-collected, collected), and the
    line that counts them: "N runs, F already finished, [C already in runs.csv, ]T to run"."""
    states = {run.run_id: status_or_failed(run, collected) for run in selected}
    todo = [r for r in selected if states[r.run_id] not in ("finished", "collected")]
    skipped = sum(state == "collected" for state in states.values())
    return todo, (
        f"{len(selected)} runs, {len(selected) - len(todo) - skipped} already finished, "
        + (f"{skipped} already in {os.path.join(RESULTS_DIR, 'runs.csv')}, " if skipped else "")
        + f"{len(todo)} to run"
    )


def status_or_failed(run: Run, collected: frozenset[str] | set[str] = frozenset()) -> str:
    """status(), with a run that cannot be handled (SweepError) counted as failed."""
    try:
        return status(run, collected)
    except SweepError:
        return "failed"


def fail(message: str) -> NoReturn:
    """Bad input: one line naming the problem, exit status 2, no traceback."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


RETURNS_INDEX_COLUMNS = ("episode", "env_step", "elapsed_seconds")


def read_returns(run_dir: str, episodes: int) -> tuple[list[str], list[list[float]], list[float] | None]:
    """The agents' names, every episode's returns, and the training seconds at each episode's end
    (None for a returns.csv written before the scripts recorded them). SweepError when the file is
    missing, empty, cut (a short row, or fewer rows than the summary's `episodes`) or not numbers."""
    try:
        with open(os.path.join(run_dir, "returns.csv"), newline="") as f:
            text = f.read()
    except OSError as error:
        raise SweepError(f"returns.csv cannot be read: {error.strerror}") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise SweepError("returns.csv is empty")
    first = sum(1 for name in rows[0] if name in RETURNS_INDEX_COLUMNS)
    if not text.endswith("\n") or any(len(row) != len(rows[0]) for row in rows[1:]):
        raise SweepError("returns.csv has a row cut short (the file was truncated)")
    if len(rows) - 1 != episodes:
        raise SweepError(f"returns.csv holds {len(rows) - 1} episodes where summary.json says {episodes}")
    try:
        elapsed = [float(row[2]) for row in rows[1:]] if "elapsed_seconds" in rows[0] else None
        returns = [[float(x) for x in row[first:]] for row in rows[1:]]
    except ValueError:
        raise SweepError("returns.csv holds something that is not a number") from None
    return rows[0][first:], returns, elapsed


def read_summary(run: Run) -> dict:
    try:
        with open(os.path.join(run.run_dir, "summary.json")) as f:
            return json.load(f)
    except OSError as error:
        raise SweepError(f"summary.json cannot be read: {error.strerror}") from None
    except ValueError:
        raise SweepError("summary.json is not valid JSON (truncated or empty?)") from None


def read_scalars(run: Run) -> list[dict]:
    """Every TensorBoard scalar of the run, once: a resumed run writes a new event file that repeats
    the points after its checkpoint's step, so for each (tag, step) the newest file's value is kept."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    points: dict[tuple[str, int], float] = {}
    files = sorted(glob.glob(os.path.join(run.run_dir, "events.out.tfevents.*")))  # by their start time
    if not files:  # a finished run always has one: collecting none would drop its committed scalars
        raise SweepError("no TensorBoard event file (events.out.tfevents.*): its scalars cannot be read")
    for events in files:
        accumulator = EventAccumulator(events, size_guidance={"scalars": 0})
        accumulator.Reload()
        for tag in accumulator.Tags()["scalars"]:
            for event in accumulator.Scalars(tag):
                points[(tag, event.step)] = event.value
    return [{"run_id": run.run_id, "tag": tag, "step": step, "value": value} for (tag, step), value in sorted(points.items())]


def collect_run(run: Run, block: int, scalars: bool) -> tuple[dict, list[dict], list[dict]]:
    """One finished run's row of runs.csv, its points of curves.csv and (with `scalars`) its scalars."""
    summary = read_summary(run)
    try:
        classes = summary["agent_classes"]
        base = {
            "experiment": run.experiment,
            "label": run.label,
            "script": run.script,
            "run_id": run.run_id,
            "env": summary["args"]["env"],
            "n_agents": sum(len(v) for v in classes.values()),
            "seed": run.seed,
        }
        row = {
            **base,
            "episodes": summary["episodes"],
            "wall_seconds": summary["wall_seconds"],
            "seconds_per_1000_episodes": summary["seconds_per_1000_episodes"],
            "policy_evolution_seconds": summary["policy_evolution_seconds"],
            "sharing_seconds": summary.get("sharing_seconds", 0.0),
        }
        numerics = summary.get("numerics")  # summaries since portable numerics record them
        if numerics is not None:
            row.update(
                {
                    "numerics": numerics["mode"],
                    "cpu": f"{numerics['vendor']} {numerics['model']}",
                    "cpu_capability": numerics["torch_cpu_capability"],
                }
            )
        if "policy_evolutions" in summary:  # summaries since the gap study count them
            row["policy_evolutions"] = summary["policy_evolutions"]
            for class_name, count in summary.get("shares", {}).items():
                row[f"shares_{class_name}"] = count
        for class_name, value in summary["final_return_per_class"].items():
            row[f"final_return_{class_name}"] = value
    except (KeyError, TypeError) as error:
        raise SweepError(f"summary.json lacks {error}") from None
    for class_name, value in summary.get("evaluation", {}).get("return_per_class", {}).items():
        row[f"eval_return_{class_name}"] = value
    for key, value in summary.get("evaluation", {}).get("task_metrics", {}).items():
        row[f"eval_{key}"] = value
    _, returns, elapsed = read_returns(run.run_dir, summary["episodes"])
    curve_rows = []
    for start in range(0, len(returns), block):
        points = returns[start : start + block]
        for class_name, indices in classes.items():
            value = sum(sum(r[i] for i in indices) / len(indices) for r in points) / len(points)
            point = {**base, "class": class_name, "episode": start + len(points), "return": value}
            if elapsed is not None:  # training seconds at the block's last episode
                point["elapsed_seconds"] = elapsed[start + len(points) - 1]
            curve_rows.append(point)
    return row, curve_rows, read_scalars(run) if scalars else []


def budgets_line(selected: list[Run]) -> str:
    """The run folders of the selected experiments whose budget or seed the selection does not
    name (another --scale or --seeds), by budget: what a collect that found nothing can point to."""
    wanted = {run.run_id for run in selected}
    other: dict[str, int] = {}
    for name in dict.fromkeys(run.experiment for run in selected):
        for folder in glob.glob(os.path.join(SWEEP_DIR, f"{name}_*")):
            run_id = os.path.basename(folder)
            if os.path.isdir(folder) and run_id not in wanted and "_ep" in run_id:
                budget = run_id.rsplit("_ep", 1)[1].split("_")[0]
                other[budget] = other.get(budget, 0) + 1
    if not other:
        return ""
    return (
        "; other run folders of these experiments: "
        + ", ".join(
            f"{count} of {budget} episodes"
            for budget, count in sorted(other.items(), key=lambda item: int(item[0]) if item[0].isdigit() else 0)
        )
        + " (give the --scale and --seeds they were run with)"
    )


def cmd_collect(args: argparse.Namespace, selected: list[Run]) -> None:
    """Tidy CSVs of every finished run of the selection. It says what it found; a damaged run (a
    truncated summary.json or returns.csv, say) is one line, the others are collected, and the exit
    status is 1, as it is when nothing was collected."""
    os.makedirs(RESULTS_DIR, exist_ok=True)
    run_rows, curve_rows, scalar_rows, damaged, unfinished, folders = [], [], [], [], 0, 0
    for run in selected:
        try:
            state = status(run)
        except SweepError as error:
            damaged.append(f"{run.run_id}: {error}")
            continue
        folders += os.path.isdir(run.run_dir)
        if state != "finished":
            unfinished += os.path.isdir(run.run_dir)
            if os.path.exists(os.path.join(run.run_dir, "summary.json")):  # a summary that status could not read
                try:
                    read_summary(run)
                except SweepError as error:
                    damaged.append(f"{run.run_id}: {error}")
            continue
        try:
            row, curves, scalars = collect_run(run, args.block, args.scalars)
        except SweepError as error:
            damaged.append(f"{run.run_id}: {error}")
            continue
        run_rows.append(row)
        curve_rows.extend(curves)
        scalar_rows.extend(scalars)
    for line in damaged:
        print(f"damaged: {line}", file=sys.stderr)
    print(
        f"found {folders} of the {len(selected)} selected runs' folders in {SWEEP_DIR}: {len(run_rows)} finished and "
        f"collected, {unfinished} not finished, {len(damaged)} damaged" + budgets_line(selected),
        flush=True,
    )
    # the earlier rows that the runs collected now replace: theirs, and any other run of the same
    # (experiment, label, seed), e.g. a --scale smoke run of the same experiment
    collected_keys = {(r["experiment"], r["label"], str(r["seed"])) for r in run_rows}
    replaced = {r["run_id"] for r in run_rows}
    if os.path.exists(os.path.join(RESULTS_DIR, "runs.csv")):
        with open(os.path.join(RESULTS_DIR, "runs.csv"), newline="") as f:
            replaced |= {r["run_id"] for r in csv.DictReader(f) if (r["experiment"], r["label"], r["seed"]) in collected_keys}
    # scalars.csv is gzipped: 30 MB as text for the whole matrix (pandas.read_csv reads it as is). Each
    # file is written whole into a temporary beside it, and the three are renamed into place only once
    # all are written: an interrupted collect leaves the results as they were.
    written: list[tuple[str, str, int]] = []
    for name, rows in (("runs.csv", run_rows), ("curves.csv", curve_rows), ("scalars.csv.gz", scalar_rows)):
        if not rows:
            continue
        opener = gzip.open if name.endswith(".gz") else open
        path = os.path.join(RESULTS_DIR, name)
        # rows of runs that are not here (another machine, a cleaned sweep folder) are kept, unless a
        # run collected now is the same (experiment, label, seed): one run per seed, the newest
        if os.path.exists(path):
            with opener(path, "rt", newline="") as f:
                kept = [row for row in csv.DictReader(f) if row["run_id"] not in replaced]
            rows = kept + rows
        fields = list(dict.fromkeys(k for row in rows for k in row))
        temporary = f"{path}.tmp{os.getpid()}"
        written.append((temporary, path, len(rows)))
        with opener(temporary, "wt", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)
    for temporary, path, count in written:
        os.replace(temporary, path)
        print(f"wrote {path}: {count} rows")
    if damaged or not run_rows:
        sys.exit(1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("action", choices=["run", "list", "collect"])
    parser.add_argument("--experiments", nargs="*", default=[], help="experiment names (see list --all)")
    parser.add_argument("--all", action="store_true", help="every experiment")
    parser.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        help="default 1 2 3 4 5; with --paper-budget, the paper's six: 1 2 3 4 5 6",
    )
    parser.add_argument("--scale", type=float, default=1.0, help="multiplies every episode budget")
    parser.add_argument(
        "--paper-budget",
        action="store_true",
        help=f"the paper's {PAPER_EPISODES} episodes per run (time_n and gap_* keep theirs); "
        "`list` shows the core-hours it takes",
    )
    parser.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="parallel runs (default: one per core; with --backend ray, the local Ray's CPUs, or "
        "with --address a cap on the runs in flight, default none)",
    )
    parser.add_argument("--checkpoint-every", type=int, default=1000, help="episodes between a run's checkpoints")
    parser.add_argument(
        "--skip-collected",
        action="store_true",
        help="run: count a run whose id is in results/runs.csv as done, so that a matrix continues on "
        "a new machine where the earlier runs' folders are not (list marks them `collected`)",
    )
    parser.add_argument(
        "--backend",
        choices=["local", "ray"],
        default="local",
        help="run: local (subprocesses on this machine) or ray (one Ray task per run: docs/cluster.md)",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="--backend ray: a running cluster's address (HOST:PORT, or auto for one started on this "
        "machine); without it a local Ray starts here",
    )
    parser.add_argument(
        "--node-dir",
        default=None,
        help="--backend ray: where a node that does not see the sweep folder keeps its runs (default: its temp folder)",
    )
    parser.add_argument(
        "--numerics",
        choices=["portable", "native"],
        default="portable",
        help="run: every run's --numerics, local or on Ray (portable, the default: the same floats "
        "on every x86-64 CPU with AVX2, for about 1.1-1.2x the time; docs/running.md, "
        "Reproducibility)",
    )
    parser.add_argument("--block", type=int, default=100, help="episodes per point of curves.csv")
    parser.add_argument("--scalars", action="store_true", help="collect: also dump TensorBoard scalars")
    args = parser.parse_args()
    if args.backend != "ray":
        for flag, value in (("--address", args.address), ("--node-dir", args.node_dir)):
            if value is not None:
                fail(f"{flag} needs --backend ray (the local backend runs here, in {SWEEP_DIR})")
    if args.jobs is not None and args.jobs < 1:
        fail(f"--jobs must be >= 1, got {args.jobs}")
    if args.backend == "ray" and args.action == "run":
        import sweep_ray  # the Ray backend (which imports Ray only to run on it)

        try:
            import ray  # noqa: F401
        except ImportError:
            print(sweep_ray.RAY_MISSING, file=sys.stderr)
            sys.exit(2)
    bad_seeds = [seed for seed in args.seeds or [] if not 0 <= seed <= 2**32 - 1 - 10_000]
    if bad_seeds:  # the scripts take seeds in [0, 2**32 - 1], and evaluate with the seed + 10000
        fail(f"--seeds must be in [0, {2**32 - 1 - 10_000}], got {' '.join(map(str, bad_seeds))}")
    if not (math.isfinite(args.scale) and args.scale > 0):
        fail(f"--scale must be a finite number > 0 (it multiplies every episode budget), got {args.scale}")
    if args.block < 1:
        fail(f"--block must be >= 1 (episodes per point of curves.csv), got {args.block}")
    if args.checkpoint_every < 0:
        fail(f"--checkpoint-every must be >= 0, got {args.checkpoint_every}")
    seeds = args.seeds or ([1, 2, 3, 4, 5, 6] if args.paper_budget else [1, 2, 3, 4, 5])
    matrix = experiments(seeds, args.scale, args.paper_budget)
    names = list(matrix) if args.all or (args.action == "collect" and not args.experiments) else args.experiments
    unknown = [name for name in names if name not in matrix]
    if unknown or not names:
        parser.error(
            f"choose --all or --experiments among: {', '.join(matrix)}" + (f" (unknown: {unknown})" if unknown else "")
        )
    selected = [run for name in names for run in matrix[name]]
    if args.action == "list":
        collected = collected_ids()
        lines = [status_line(run, collected) for run in selected]
        statuses = [line.split()[0] for line in lines]
        print("\n".join(lines))
        print(
            "\n".join(
                estimate_lines(
                    selected,
                    [
                        r
                        for r, state in zip(selected, statuses)
                        if state != "finished" and not (state == "collected" and args.skip_collected)
                    ],
                )
            )
        )
    elif args.action == "run" and args.backend == "ray":
        sweep_ray.cmd_run_ray(args, selected)
    elif args.action == "run":
        args.jobs = args.jobs or os.cpu_count() or 1
        cmd_run(args, selected)
    else:
        try:
            cmd_collect(args, selected)
        except KeyboardInterrupt:  # before the renames nothing of the results has changed
            for leftover in glob.glob(os.path.join(RESULTS_DIR, f"*.tmp{os.getpid()}")):
                os.remove(leftover)
            print(f"collect interrupted: the results in {RESULTS_DIR} are as they were", file=sys.stderr)
            sys.exit(130)


# The Ray backend's names, as they were when it lived here (sweep.ray_task, sweep.write_back, ...):
# looked up in sweep_ray.py on first use, since sweep_ray imports this module.
RAY_NAMES = (
    "RAY_MISSING",
    "RAY_RETRIES",
    "PROGRESS_SECONDS",
    "RunLost",
    "Board",
    "node_sweep_dir",
    "ray_task",
    "run_files",
    "write_back",
    "say",
    "ray_error_line",
    "cmd_run_ray",
)


def __getattr__(name: str) -> Any:
    if name in RAY_NAMES:
        import sweep_ray

        return getattr(sweep_ray, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if __name__ == "__main__":
    # one module for the runner, whether run as a script or imported (by sweep_ray.py): the Ray
    # backend then reads and sets this process's SWEEP_DIR, not a second copy's
    sys.modules.setdefault("sweep", sys.modules[__name__])
    try:
        main()
    except BrokenPipeError:  # `sweep.py list | head`: the reader has gone, which is no error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(0)
