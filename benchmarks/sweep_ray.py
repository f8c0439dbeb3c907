"""The Ray backend of benchmarks/sweep.py (`sweep.py run --backend ray`; docs/cluster.md says how
to start a cluster). Each run is one Ray task of one CPU, scheduled across the cluster; the task runs
sweep.execute() on its worker's node, as the local backend runs it here, with the same folder,
skipping and resuming.

The task, its exception and the board are this module's, not __main__'s: a worker imports them
from benchmarks/, which Ray puts on every worker's path (the driver script's folder; the repository
must be at the same path on every node), instead of unpickling copies. Ray itself is imported only
when a sweep runs on it.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import logging
import os
import signal
import socket
import sys
import tempfile
import time
import uuid
from dataclasses import fields
from typing import Any

import sweep  # the runner: Run, its folder (sweep.SWEEP_DIR), execute(), status()

RAY_MISSING = "error: --backend ray needs Ray: pip install -r requirements-cluster.txt"
RAY_RETRIES = 3  # further attempts of a run whose worker or node is lost, or whose process is killed
PROGRESS_SECONDS = 300  # a progress line at least this often; also whenever a count changes


class RunLost(Exception):
    """A run stopped by a signal that its task did not send (the OOM killer, a kill, a preempted
    node's SIGTERM). Ray retries the task (retry_exceptions), and the retry resumes the run from
    its checkpoint, as it does for a lost worker or node."""


class Board:
    """A Ray actor: the runs that a worker has started, for the driver's count of running runs
    (plain Ray has no task-state API without its dashboard)."""

    def __init__(self) -> None:
        self.started: dict[str, str] = {}

    def start(self, run_id: str, node: str) -> None:
        self.started[run_id] = node

    def snapshot(self) -> dict[str, str]:
        return dict(self.started)


def node_sweep_dir(node_dir: str | None, sweep_dir: str) -> str:
    """Where a node that does not see the driver's sweep folder keeps its runs: one folder per
    driver folder, so that two sweeps' runs never mix, under --node-dir or the node's temp folder."""
    digest = hashlib.sha256(sweep_dir.encode()).hexdigest()[:12]
    return os.path.join(node_dir or os.path.join(tempfile.gettempdir(), "maddpg-sweep"), digest, "runs")


def ray_task(job: dict) -> dict:
    """One run, on a Ray worker. Where the worker sees the driver's sweep folder (its token file),
    the run lives there, as with the local backend, and a retry on any node resumes it. Elsewhere
    it lives in a node-local folder, and the result carries its small files (all but checkpoint.pt)
    for the driver to write into its own folder; its checkpoints then stay on that node."""
    shared = os.path.exists(os.path.join(job["sweep_dir"], job["token"]))
    # this worker's folder, which the runner's functions read: each task sets it, and a worker runs
    # one task at a time
    sweep.SWEEP_DIR = job["sweep_dir"] if shared else node_sweep_dir(job["node_dir"], job["sweep_dir"])
    run = sweep.Run(**job["run"])
    node = socket.gethostname()
    if job["board"] is not None:
        job["board"].start.remote(run.run_id, node)  # not awaited: a lost board costs only the count
    sweep.adopt(run, owner=True)  # an earlier attempt's folder, still under the scripts' name
    code, seconds = 0, 0.0
    if sweep.status(run) != "finished":  # finished (its result lost with an earlier driver): only its files
        _, code, seconds = sweep.execute(run, job["checkpoint_every"], isolated=True, numerics=job["numerics"])
    if code is None:  # another process holds the run's lock (a second sweep): a retry may find it free
        raise RunLost(f"{run.run_id} is run by another process on {node}")
    if code < 0 or code > 128:  # the scripts exit 0, 1, 2 or 128 + a signal; < 0: killed
        raise RunLost(f"{run.run_id} stopped by a signal (exit {code}) on {node}")
    result = {"code": code, "seconds": seconds, "node": node, "shared": shared}
    if not shared:
        result["files"] = run_files(run)
    return result


def run_files(run: sweep.Run) -> dict[str, bytes]:
    """A run's small files, by name: all but checkpoint.pt (with its buffer, up to about 0.5 GB) and
    temporaries; its log under the key "../<run id>.log", where the local backend keeps it."""
    files = {}
    if os.path.isdir(run.run_dir):
        for name in sorted(os.listdir(run.run_dir)):
            path = os.path.join(run.run_dir, name)
            if os.path.isfile(path) and name != "checkpoint.pt" and ".tmp" not in name:
                with open(path, "rb") as f:
                    files[name] = f.read()
    log = os.path.join(sweep.SWEEP_DIR, f"{run.run_id}.log")
    if os.path.exists(log):
        with open(log, "rb") as f:
            files[f"../{run.run_id}.log"] = f.read()
    return files


def write_back(run: sweep.Run, files: dict[str, bytes]) -> None:
    """A node-local run's files into sweep.SWEEP_DIR/<run id>/, as the local backend leaves them, each
    whole (temporary name, then rename) and summary.json last: sweep.status() never reads a finished
    summary beside a missing returns.csv."""
    os.makedirs(run.run_dir, exist_ok=True)
    allowed = {f"../{run.run_id}.log"}
    for name in sorted(files, key=lambda name: name == "summary.json"):
        if name not in allowed and os.path.basename(name) != name:
            continue  # only the run's own files, never a path elsewhere
        path = os.path.normpath(os.path.join(run.run_dir, name))
        with open(f"{path}.tmp{os.getpid()}", "wb") as f:
            f.write(files[name])
        os.replace(f"{path}.tmp{os.getpid()}", path)


def say(text: str) -> None:
    """A progress line; dropped where the terminal is gone (SIGHUP), which must not stop the sweep."""
    with contextlib.suppress(OSError):
        print(text, flush=True)


def ray_error_line(error: BaseException) -> str:
    """The one line that says why a task failed: a RayTaskError's last line is the exception."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return lines[-1] if lines else type(error).__name__


def cmd_run_ray(args: argparse.Namespace, selected: list[sweep.Run]) -> None:
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    todo, counts = sweep.plan(selected, sweep.collected_ids() if args.skip_collected else set())
    if not todo:  # no cluster to start or join for nothing
        say(counts)
        return
    try:
        if args.address is None:  # "local": a new Ray on this machine, even if one is running here
            ray.init(
                address="local",
                num_cpus=args.jobs or os.cpu_count() or 1,
                include_dashboard=False,
                log_to_driver=False,
                logging_level=logging.WARNING,
            )
        else:
            ray.init(address=args.address, log_to_driver=False, logging_level=logging.WARNING)
    except (ConnectionError, RuntimeError, ValueError) as error:
        sweep.fail(
            f"--address {args.address}: no Ray cluster there ({ray_error_line(error)}); start one with "
            "`ray start --head` (docs/cluster.md)"
        )
    except KeyboardInterrupt:  # Ray retries an unreachable address for minutes
        say("stopped before any run started")
        sys.exit(130)
    # a terminal's Ctrl-C reaches the driver only (Ray's processes ignore it; workers have their own
    # process group); SIGTERM and SIGHUP stop the sweep as Ctrl-C does (Ray's SIGTERM handler would exit)
    for signum in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.default_int_handler)
    nodes = [node for node in ray.nodes() if node.get("Alive")]
    cpus = int(ray.cluster_resources().get("CPU", 0))
    # with an address, --jobs caps the runs in flight (a shared cluster); else Ray fills every CPU
    window = args.jobs if args.address is not None and args.jobs else len(todo)
    say(
        f"{counts}, on Ray: {cpus} CPUs "
        f"on {len(nodes)} node{'s' if len(nodes) != 1 else ''}" + (f", {window} at a time" if window < len(todo) else "")
    )
    say(sweep.todo_estimate(todo))
    os.makedirs(sweep.SWEEP_DIR, exist_ok=True)
    token = f".ray-{uuid.uuid4().hex}"  # a worker that sees this file sees the driver's sweep folder
    with open(os.path.join(sweep.SWEEP_DIR, token), "w") as f:
        f.write(f"written by the sweep driver on {socket.gethostname()}, pid {os.getpid()}\n")
    task = ray.remote(num_cpus=1, max_retries=RAY_RETRIES, retry_exceptions=[RunLost])(ray_task)
    # the board on the driver's node (soft): it lives and dies with the sweep, not with a worker node
    board = (
        ray.remote(num_cpus=0)(Board)
        .options(scheduling_strategy=NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=True))
        .remote()
    )
    queue, refs = list(todo), {}
    done: list[sweep.Run] = []
    failed: list[sweep.Run] = []
    start, last_line, last_counts = time.time(), 0.0, None

    def submit() -> None:
        while queue and len(refs) < window:
            run = queue.pop(0)
            job = {
                "run": {f.name: getattr(run, f.name) for f in fields(run)},  # plain data: no class to unpickle
                "checkpoint_every": args.checkpoint_every,
                "numerics": args.numerics,
                "sweep_dir": sweep.SWEEP_DIR,
                "token": token,
                "node_dir": args.node_dir,
                "board": board,
            }
            refs[task.remote(job)] = run

    def counts() -> tuple[int, int, int, int]:
        try:
            started = ray.get(board.snapshot.remote(), timeout=10)
        except Exception:  # a lost board: count nothing as running rather than stop the sweep
            started = {}
        in_flight = {run.run_id for run in refs.values()}
        running = len(in_flight & set(started))
        return len(done), running, len(failed), len(todo) - len(done) - len(failed) - running

    def progress(now: tuple[int, int, int, int] | None = None) -> str:
        ended = len(done) + len(failed)
        left = (time.time() - start) / ended * (len(todo) - ended) if ended else None
        return "done {}, running {}, failed {}, pending {}".format(*(now or counts())) + (
            f", about {left / 60:.0f} min left" if left is not None else ""
        )

    def finish(ref: Any) -> None:
        run = refs.pop(ref)
        try:
            result = ray.get(ref)
        except ray.exceptions.TaskCancelledError:
            return  # stopped on the driver's Ctrl-C: its checkpoint continues it
        except ray.exceptions.RayError as error:  # retries spent, a lost node without retries left, ...
            failed.append(run)
            say(f"[{len(done) + len(failed)}/{len(todo)}] {run.run_id}: failed: {ray_error_line(error)}; {progress()}")
            return
        if not result["shared"]:
            write_back(run, result["files"])
        state = sweep.status_or_failed(run)
        (done if state == "finished" else failed).append(run)
        say(
            f"[{len(done) + len(failed)}/{len(todo)}] {run.run_id}: {state} (exit {result['code']}) in "
            f"{result['seconds'] / 60:.1f} min on {result['node']}; {progress()}"
        )

    try:
        try:
            submit()
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=1, timeout=10)
                for ref in ready:
                    finish(ref)
                submit()
                now = counts()
                # a finished run's line has the counts; else a line when they change, or now and then
                if not ready and (now != last_counts or time.time() - last_line > PROGRESS_SECONDS):
                    say(progress(now))
                if ready or now != last_counts or time.time() - last_line > PROGRESS_SECONDS:
                    last_counts, last_line = now, time.time()
        except KeyboardInterrupt:
            say(
                "stopping: each running run checkpoints and stops, and no other starts; the same command continues "
                "them (Ctrl-C again: stop at once, losing what each did since its last checkpoint)"
            )
            queue.clear()
            for ref in refs:
                ray.cancel(ref)  # not force: the task gets KeyboardInterrupt and passes it to its run
            try:
                while refs:
                    ready, _ = ray.wait(list(refs), num_returns=1, timeout=10)
                    for ref in ready:
                        finish(ref)
            except KeyboardInterrupt:
                pass
            left = len(todo) - len(done) - len(failed)
            say(f"stopped: {len(done)} finished, {len(failed)} failed; {left} to continue with the same command")
            sys.exit(130)
        say(
            f"{len(done)} finished, {len(failed)} failed"
            + (
                f" (`list` says why; the same command runs the failed ones again; their logs: {sweep.SWEEP_DIR}/<run id>.log)"
                if failed
                else ""
            )
        )
        if failed:
            sys.exit(1)
    finally:
        with contextlib.suppress(OSError):
            os.remove(os.path.join(sweep.SWEEP_DIR, token))
        ray.shutdown()
