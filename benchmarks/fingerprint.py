"""The numbers' fingerprint: short learning runs of both scripts, hashed, so that any machine can
tell whether it computes the committed results' floats.

    python benchmarks/fingerprint.py make     # runs them, writes benchmarks/results/fingerprint.json
    python benchmarks/fingerprint.py check    # runs them again: exit 0 when every run matches, 1 if not
    python benchmarks/fingerprint.py check --launcher "qemu-x86_64 -cpu Haswell"   # on an emulated CPU

Each run learns for 30 episodes with updates every 25 steps after 256 transitions (20 policy
evolutions, and with them the shares), with `--numerics portable` (docs/running.md,
"Reproducibility"). Together they reach every kernel a default run uses: both
scripts, MADDPG-PS with --share-optimizer-state, and a scenario with a multi-part action
(simple_world_comm's leader moves and speaks). Per run the fingerprint holds the sha256 of
returns.csv without its timing column and of the final parameters (the four networks of every agent,
from checkpoint.pt), and the CPU and numerics the run recorded in its summary.json.

`check --numerics native` runs them with each library's own kernel choice, to show what the
portable mode buys on a CPU. `--launcher` goes before every run's python, so that each run is a process of its own on the
emulated CPU (a child started by an emulated process would run natively; the runs get their caps in
the environment, so that no script starts itself again). Under qemu-user a run's own record of its CPU
is the host's (/proc/cpuinfo), so `check` asks the emulated CPU with the `cpuid` tool under the same
launcher and prints both.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor

from sweep import run_environment

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FINGERPRINT = os.path.join(ROOT, "benchmarks", "results", "fingerprint.json")
SHORT = [
    "--total-episodes",
    "30",
    "--learning-starts",
    "256",
    "--batch-size",
    "64",
    "--train-every",
    "25",
    "--save-model",
    "--eval-episodes",
    "2",
    "--print-every",
    "1000",
    "--torch-threads",
    "1",
]
# the flags of every run but its numerics, which `check --numerics` chooses (portable: the fingerprint's)
SPREAD3 = ["--env", "simple_spread", "--n-agents", "3"]
RUNS: dict[str, tuple[str, list[str]]] = {
    "maddpg_spread3": ("maddpg.py", SPREAD3),
    # MADDPG-PS's runs state their reading of I6 and I8 in full: they were made under other defaults
    "ps_spread3": ("maddpg_ps.py", [*SPREAD3, "--no-share-optimizer-state", "--critic-slots", "sender"]),
    "ps_spread3_optstate": ("maddpg_ps.py", [*SPREAD3, "--share-optimizer-state", "--critic-slots", "sender"]),
    "ps_worldcomm_aligned": (
        "maddpg_ps.py",
        [
            "--env",
            "simple_world_comm",
            "--n-good",
            "2",
            "--n-adversaries",
            "4",
            "--ps-classes",
            "agent",
            "--critic-slots",
            "aligned",
            "--no-share-optimizer-state",
        ],
    ),
}
NETWORKS = ("actor", "critic", "target_actor", "target_critic")


def returns_digest(path: str) -> str:
    """sha256 of returns.csv without its elapsed_seconds column (time differs on every run)."""
    digest = hashlib.sha256()
    with open(path, newline="") as f:
        for row in csv.reader(f):
            digest.update((",".join(value for i, value in enumerate(row) if i != 2) + "\n").encode())
    return digest.hexdigest()


def parameters_digest(path: str) -> str:
    """sha256 of every agent's four networks in checkpoint.pt: names, shapes, dtypes and bytes."""
    import torch  # only here: the driver itself needs no torch

    checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    digest = hashlib.sha256()
    for network in NETWORKS:
        for agent, state in enumerate(checkpoint[network]):
            for name, tensor in state.items():
                digest.update(f"{network}/{agent}/{name}/{tuple(tensor.shape)}/{tensor.dtype}".encode())
                digest.update(tensor.detach().contiguous().numpy().tobytes())
    return digest.hexdigest()


def one_run(name: str, launcher: list[str], workdir: str, numerics: str) -> dict:
    script, flags = RUNS[name]
    command = [
        *launcher,
        sys.executable,
        os.path.join(ROOT, script),
        *flags,
        *SHORT,
        "--numerics",
        numerics,
        "--output-dir",
        workdir,
        "--exp-name",
        name,
    ]
    env = run_environment(numerics)  # as the sweep runs them: one thread, the mode's caps and no others
    done = subprocess.run(command, capture_output=True, text=True, env=env, cwd=ROOT)
    if done.returncode != 0:
        tail = (done.stdout + done.stderr).strip().splitlines()[-1:] or ["(no output)"]
        raise SystemExit(f"error: run {name} failed with exit status {done.returncode}: {tail[0]}")
    if "numerics: starting again" in done.stdout:  # under a launcher, the second start would run natively
        raise SystemExit(f"error: run {name} started itself again to set its numerics; they should be in its environment")
    (run_dir,) = [os.path.join(workdir, d) for d in os.listdir(workdir) if f"__{name}__" in d]
    with open(os.path.join(run_dir, "summary.json")) as f:
        numerics = json.load(f)["numerics"]
    return {
        "command": shlex.join([os.path.relpath(command[len(launcher) + 1], ROOT), *command[len(launcher) + 2 :]]).replace(
            workdir, "OUT"
        ),
        "returns_sha256": returns_digest(os.path.join(run_dir, "returns.csv")),
        "parameters_sha256": parameters_digest(os.path.join(run_dir, "checkpoint.pt")),
        "cpu": {key: numerics[key] for key in ("vendor", "model", "torch_cpu_capability")},
        "numerics": numerics,
    }


def launcher_cpu(launcher: list[str]) -> dict[str, str]:
    """The CPU that `launcher` emulates, as its CPUID instruction reports it there. A run records the CPU
    its operating system reports (cpu_identity in the scripts), and under qemu-user /proc/cpuinfo is the
    host's; so the emulated CPU is asked by the `cpuid` tool (Debian's package cpuid), run under the same
    launcher as every run, and the check prints it beside the run's own record."""
    tool = shutil.which("cpuid")
    if tool is None:
        raise SystemExit("error: --launcher needs the `cpuid` tool to record the emulated CPU (apt-get install cpuid)")
    done = subprocess.run([*launcher, tool, "-1"], capture_output=True, text=True)
    found = dict(re.findall(r'^\s*(vendor_id|brand) = "(.*)"', done.stdout, re.MULTILINE))
    if done.returncode != 0 or "vendor_id" not in found:
        raise SystemExit(
            f"error: `{shlex.join([*launcher, 'cpuid', '-1'])}` failed: {(done.stderr.strip() or '?').splitlines()[-1]}"
        )
    return {"vendor": found["vendor_id"], "model": found.get("brand", "unknown")}


def run_all(launcher: list[str], names: list[str], jobs: int, numerics: str) -> dict[str, dict]:
    with tempfile.TemporaryDirectory(prefix="fingerprint_") as workdir:

        def run(name: str) -> tuple[str, dict]:
            folder = os.path.join(workdir, name)
            os.makedirs(folder)
            return name, one_run(name, launcher, folder, numerics)

        with ThreadPoolExecutor(max_workers=jobs) as pool:
            results = dict(pool.map(run, names))
    if launcher:
        emulated = launcher_cpu(launcher)
        for result in results.values():
            result["emulated_cpu"] = emulated
    return results


def cpu_line(result: dict) -> str:
    cpu = result["cpu"]
    seen = (
        f"{result['emulated_cpu']['vendor']} {result['emulated_cpu']['model']!r} (emulated; the host's record: "
        f"{cpu['vendor']} {cpu['model']!r})"
        if "emulated_cpu" in result
        else f"{cpu['vendor']} {cpu['model']!r}"
    )
    return f"{seen}, torch {cpu['torch_cpu_capability']}, numerics {result['numerics']['mode']}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=["make", "check"])
    parser.add_argument("--launcher", default="", help='a command before each run\'s python, e.g. "qemu-x86_64 -cpu EPYC"')
    parser.add_argument("--runs", nargs="+", choices=list(RUNS), default=list(RUNS), help="a subset of the runs")
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time (one core each)")
    parser.add_argument(
        "--numerics",
        choices=["portable", "native"],
        default="portable",
        help="check: the runs' --numerics (native shows what the portable mode changes on this CPU)",
    )
    parser.add_argument("--fingerprint", default=FINGERPRINT, help="the file that make writes and check reads")
    args = parser.parse_args()
    launcher = shlex.split(args.launcher)
    if args.command == "check" and not os.path.exists(args.fingerprint):
        sys.exit(f"error: no fingerprint at {args.fingerprint}: `python benchmarks/fingerprint.py make` writes one")
    if args.command == "make" and args.numerics != "portable":
        sys.exit("error: the fingerprint is of --numerics portable, the same on every CPU: make takes no --numerics native")
    results = run_all(launcher, args.runs, max(args.jobs, 1), args.numerics)
    if args.command == "make":
        with open(args.fingerprint, "w") as f:
            json.dump({"runs": results}, f, indent=2, sort_keys=True)
            f.write("\n")
        for name, result in results.items():
            print(f"{name}: made on {cpu_line(result)}")
        print(f"wrote {os.path.relpath(args.fingerprint)}")
        return
    with open(args.fingerprint) as f:
        expected = json.load(f)["runs"]
    differ = 0
    for name, result in results.items():
        wanted = expected.get(name)
        if wanted is None:
            print(f"{name}: not in {os.path.relpath(args.fingerprint)}")
            differ += 1
            continue
        parts = [part for part in ("returns", "parameters") if result[f"{part}_sha256"] != wanted[f"{part}_sha256"]]
        if parts:
            differ += 1
            print(
                f"{name}: {' and '.join(parts)} differ on {cpu_line(result)} (the fingerprint was made on {cpu_line(wanted)})"
            )
        else:
            print(f"{name}: matches, on {cpu_line(result)}")
    print(f"{len(results) - differ} of {len(results)} runs match the fingerprint")
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
