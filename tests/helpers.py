"""Running the scripts as a user would, in a subprocess."""

import glob
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = ["maddpg.py", "maddpg_ps.py"]
# A budget that passes --learning-starts and reaches every policy-evolution, logging and saving path.
SHORT = ["--total-episodes", "24", "--learning-starts", "200", "--batch-size", "64", "--train-every", "50",
         "--print-every", "8", "--log-every", "100", "--eval-episodes", "2"]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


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
