"""What every timing script shares (ab_speed.py, speed.py, peers/compare.py), so that their numbers
are taken the same way:

  ONE_THREAD, one_thread_env()   the environment of a timed child process: one OpenMP, MKL and
                                 OpenBLAS thread (the scripts' own --torch-threads defaults to 1);
                                 sweep.py's runs start from it too.
  alternating_rounds()           the protocol: round after round, every kind once, in an order that
                                 alternates (A, B, then B, A, ...), so that a machine whose speed
                                 drifts weighs on each kind alike;
  ratios()                       ratios taken within each round (never of medians across rounds);
  median_range()                 the one summary of a list of rounds: {"median", "low", "high"};
  machine_stamp()                what ran the timing: CPU model, cores, Python, torch and numpy
                                 versions, and the checkout's git commit and whether it was dirty.

Only the standard library is imported here (a timing driver needs no torch of its own).
"""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
from importlib import metadata
from typing import Iterator, Sequence, TypeVar

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ONE_THREAD = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
Kind = TypeVar("Kind")


def one_thread_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """`base` (default: this process's environment) with one thread for every math library."""
    return {**(os.environ if base is None else base), **ONE_THREAD}


def alternating_rounds(kinds: Sequence[Kind], rounds: int) -> Iterator[tuple[int, list[Kind]]]:
    """(round number, the kinds in that round's order): as given in even rounds, reversed in odd ones."""
    for number in range(rounds):
        yield number, list(kinds) if number % 2 == 0 else list(kinds)[::-1]


def ratios(numerators: Sequence[float], denominators: Sequence[float]) -> list[float]:
    """numerator / denominator of each round (the two lists hold one value per round, in order)."""
    if len(numerators) != len(denominators):
        raise ValueError(f"{len(numerators)} numerators against {len(denominators)} denominators: not one per round")
    return [a / b for a, b in zip(numerators, denominators)]


def median_range(values: Sequence[float]) -> dict[str, float]:
    """The median of the rounds' values and their range."""
    return {"median": statistics.median(values), "low": min(values), "high": max(values)}


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), else what the platform module says."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def package_version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "not installed"


def git_state(checkout: str = ROOT) -> dict[str, str | bool | None]:
    """The checkout's commit and whether tracked files differ from it (None where git cannot tell)."""
    try:
        commit = subprocess.run(
            ["git", "-C", checkout, "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = (
            subprocess.run(
                ["git", "-C", checkout, "status", "--porcelain", "--untracked-files=no"],
                capture_output=True,
                text=True,
                check=True,
            ).stdout.strip()
            != ""
        )
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit, "dirty": dirty}


def machine_stamp(checkout: str = ROOT) -> dict:
    """The machine, the versions and the commit a timing was taken with (for a results file)."""
    return {
        "platform": platform.platform(),
        "processor": platform.processor(),
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "torch": package_version("torch"),
        "numpy": package_version("numpy"),
        **git_state(checkout),
    }
