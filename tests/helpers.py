"""Running the scripts as a user would, in a subprocess."""

import contextlib
import glob
import io
import json
import os
import runpy
import signal
import subprocess
import sys
from types import SimpleNamespace

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = ["maddpg.py", "maddpg_ps.py"]
# A budget that passes --learning-starts and reaches every policy-evolution, logging and saving path.
SHORT = [
    "--total-episodes",
    "24",
    "--learning-starts",
    "200",
    "--batch-size",
    "64",
    "--train-every",
    "50",
    "--print-every",
    "8",
    "--log-every",
    "100",
    "--eval-episodes",
    "2",
]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


def returned(value, *kinds: type):
    """What a graded function returned, checked to be exactly of `kinds` (one, or a tuple's items):
    an object of another type, or a subclass of torch.Tensor, could answer any comparison with True."""
    if len(kinds) > 1:
        assert type(value) is tuple and len(value) == len(kinds), f"returned {value!r}, not a tuple of {len(kinds)}"
        for item, kind in zip(value, kinds):
            returned(item, kind)
        return value
    assert type(value) is kinds[0], f"returned a {type(value).__name__}, not a {kinds[0].__name__}"
    return value


def run(script: str, *args: str, output_dir: str | None = None, timeout: float = 240) -> subprocess.CompletedProcess:
    command = [sys.executable, os.path.join(ROOT, script), *args]
    if output_dir is not None:
        command += ["--output-dir", str(output_dir)]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=ENV, cwd=ROOT)


def only_run_dir(output_dir: str) -> str:
    (run_dir,) = glob.glob(os.path.join(str(output_dir), "*"))
    return run_dir


def summary_of(run_dir: str) -> dict:
    with open(os.path.join(run_dir, "summary.json")) as f:
        return json.load(f)


def scalar_tags(run_dir: str) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags = set()
    for events in glob.glob(os.path.join(run_dir, "events.out.tfevents.*")):
        accumulator = EventAccumulator(events)
        accumulator.Reload()
        tags |= set(accumulator.Tags()["scalars"])
    return tags


def run_in_process(script: str, *args: str, output_dir: str | None = None) -> SimpleNamespace:
    """The script's __main__ in this process, for inputs that must stop before training: the same
    code path as `run`, without paying torch's import for each of dozens of bad inputs."""
    argv = [script, *args] + (["--output-dir", str(output_dir)] if output_dir is not None else [])
    stdout, stderr = io.StringIO(), io.StringIO()
    saved_argv, code = sys.argv, 0
    # the script installs its signal handlers, as a process would: this one gets its own back
    saved_handlers = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    sys.argv = argv
    try:
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            runpy.run_path(os.path.join(ROOT, script), run_name="__main__")
    except SystemExit as exit_:
        code = exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 1)
    finally:
        sys.argv = saved_argv
        for signum, handler in saved_handlers.items():
            signal.signal(signum, handler)
    return SimpleNamespace(returncode=code, stdout=stdout.getvalue(), stderr=stderr.getvalue())
