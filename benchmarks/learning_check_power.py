"""The learning check's false-fail rate on correct code (tests/test_learning.py, which the kit's
grade runs on every copy): train as the test does, evaluate as it does, and report the paired gain
over random actions and its t against the test's bars (gain > 2, t > 5), per seed.

    python benchmarks/learning_check_power.py --reading default --seeds 1 2 3 4 5 6 --jobs 1

--reading default: maddpg_ps.py as the card's command runs it (`--share-every 100 --alpha 0.95`,
its defaults: --share-optimizer-state, --critic-slots auto, which is aligned on simple_spread: the
same floats as --critic-slots aligned, which the measurement ran with); --reading paper: with
`--no-share-optimizer-state --critic-slots sender`, the reading the check used before (its earlier
measurement: results/learning_check_power.json). Two variants of the same correct code: the
reference scripts, and a kit copy's (`classroom/assign.py make --functions gumbel_softmax_sample`
with the reference body put back: the copy acts through the torch actors and torch's Gumbel noise,
another random stream for the same answer). Writes results/learning_check_power_<reading>.json."""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests"), os.path.join(ROOT, "classroom")]

import assign  # noqa: E402
import test_learning  # noqa: E402  (the test's budget, evaluation size and random baseline)

READINGS = {
    "default": ["--share-every", "100", "--alpha", "0.95"],
    "paper": ["--share-every", "100", "--alpha", "0.95", "--no-share-optimizer-state", "--critic-slots", "sender"],
}


def kit_copy(into: str) -> str:
    """The project as a kit copy holds it with gumbel_softmax_sample set and answered with the
    reference body (acting goes through the exercise): the folder with its maddpg_ps.py."""
    assign.copy_project(into)
    exercise = [assign.BY_NAME["gumbel_softmax_sample"]]
    for script in ("maddpg.py", "maddpg_ps.py"):
        with open(os.path.join(ROOT, script)) as f:
            reference = f.read()
        node = assign.functions_of_source(reference)["gumbel_softmax_sample"]
        lines = reference.splitlines(keepends=True)
        body_start = node.body[1].lineno if assign.ast.get_docstring(node) is not None else node.body[0].lineno
        body = "".join(lines[body_start - 1 : node.end_lineno])
        with open(os.path.join(into, script), "w") as f:
            f.write(assign.blank_function(assign.student_source(reference, exercise), "gumbel_softmax_sample", body))
    return into


def one(variant: str, folder: str, seed: int, reading: str) -> list:
    with tempfile.TemporaryDirectory(prefix="power-") as out:
        command = [
            sys.executable,
            os.path.join(folder, "maddpg_ps.py"),
            *test_learning.BUDGET,
            "--total-episodes",
            test_learning.EPISODES["maddpg_ps.py"],
            *READINGS[reading],
            "--seed",
            str(seed),
            "--output-dir",
            out,
        ]
        done = subprocess.run(command, capture_output=True, text=True, cwd=folder, env={**os.environ, "OMP_NUM_THREADS": "1"})
        if done.returncode != 0:
            raise RuntimeError(f"{variant} seed {seed}: {done.stderr[-2000:]}")
        (run_dir,) = [os.path.join(out, name) for name in os.listdir(out)]
        with open(os.path.join(run_dir, "summary.json")) as f:
            trained = np.array(json.load(f)["evaluation"]["return_per_episode"])
    gain = trained - test_learning.random_policy_returns(seed=seed + 10_000)
    t = gain.mean() / (gain.std(ddof=1) / np.sqrt(len(gain)))
    passed = bool(gain.mean() > 2.0 and t > 5.0)
    print(f"{variant:10s} seed {seed}: gain {gain.mean():.2f}, t {t:.2f}, {'passes' if passed else 'FAILS'}", flush=True)
    return [variant, "maddpg_ps.py", seed, round(float(gain.mean()), 3), round(float(t), 2), passed]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--reading", choices=sorted(READINGS), default="default")
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5, 6])
    parser.add_argument("--jobs", type=int, default=1)
    args = parser.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="power-copy-") as copy:
        folders = {"reference": ROOT, "kit_copy": kit_copy(copy)}
        jobs = [(variant, folder, seed) for seed in args.seeds for variant, folder in folders.items()]
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            rows = list(pool.map(lambda job: one(*job, args.reading), jobs))
    failed = [row for row in rows if not row[-1]]
    result = {
        "what": "the learning check (tests/test_learning.py) on correct code, maddpg_ps.py: paired gain over "
        f"uniform random actions and its t on {test_learning.EVAL_EPISODES} evaluation episodes, after the "
        f"test's training ({test_learning.EPISODES['maddpg_ps.py']} episodes), bars gain > 2 and t > 5",
        "reading": reading_flags(args.reading),
        "variants": {
            "reference": "the scripts at the commit",
            "kit_copy": "a kit copy with gumbel_softmax_sample answered by the reference body (acting through torch)",
        },
        "commit": commit,
        "machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} cores, native numerics",
        "columns": ["variant", "script", "seed", "gain", "t", "passes"],
        "rows": rows,
        "false_fails": len(failed),
        "runs": len(rows),
        "least_t": min(row[4] for row in rows),
        "least_gain": min(row[3] for row in rows),
    }
    path = os.path.join(ROOT, "benchmarks", "results", f"learning_check_power_{args.reading}.json")
    with open(path, "w") as f:
        json.dump(result, f, indent=1)
    print(
        f"{len(failed)} false fails in {len(rows)} runs; least t {result['least_t']}, least gain {result['least_gain']}; {path}"
    )


def reading_flags(reading: str) -> str:
    return "maddpg_ps.py " + " ".join(READINGS[reading]) + (" (its defaults otherwise)" if reading == "default" else "")


if __name__ == "__main__":
    main()
