"""Portable numerics: what a run records of them, the mode's switch, and the fingerprint that
tells whether a machine computes the committed floats, natively and on emulated CPUs."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from helpers import ENV, ROOT, SCRIPTS, SHORT, only_run_dir, summary_of

sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
import fingerprint  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.numerics]  # apart from the default run, which must stay under 10 minutes
CAPS = ("ATEN_CPU_CAPABILITY", "MKL_CBWR", "ONEDNN_MAX_CPU_ISA", "OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES")


def run_with(script: str, variables: dict[str, str], *args: str, output_dir=None) -> subprocess.CompletedProcess:
    """The script with exactly `variables` among the caps (an earlier in-process run of a script may
    have set others in this process)."""
    env = {name: value for name, value in ENV.items() if name not in CAPS}
    command = [sys.executable, os.path.join(ROOT, script), *args, *(["--output-dir", str(output_dir)] if output_dir else [])]
    return subprocess.run(command, capture_output=True, text=True, timeout=240, env={**env, **variables}, cwd=ROOT)


PORTABLE = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "COMPATIBLE",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
}


@pytest.mark.parametrize("script", SCRIPTS)
def test_a_portable_run_records_its_numerics_and_resumes_only_in_its_mode(script, tmp_path):
    made = run_with(script, {}, *SHORT, "--numerics", "portable", "--save-model", output_dir=tmp_path)
    assert made.returncode == 0, made.stderr
    # typed by hand, without the caps in the environment: the script starts itself again with them
    assert made.stdout.splitlines()[0] == (
        "numerics: starting again with "
        + " ".join(f"{n}={v}" for n, v in PORTABLE.items())
        + " in the environment (--numerics portable)"
    )
    numerics = summary_of(only_run_dir(tmp_path))["numerics"]
    assert numerics["mode"] == "portable" and numerics["settings"] == PORTABLE
    assert numerics["torch_cpu_capability"] == "AVX2"  # every x86-64 machine with AVX2 runs torch's AVX2 kernels
    assert numerics["vendor"] in ("AuthenticAMD", "GenuineIntel") and numerics["model"] not in ("", "unknown")
    assert numerics["machine"] == "x86_64"
    assert numerics["torch"].startswith("2.13.0") and numerics["numpy"] and numerics["mkl"].startswith("20")

    checkpoint = os.path.join(only_run_dir(tmp_path), "checkpoint.pt")
    # a cap set to another value is refused in one line naming it, before anything is written
    for variables, name in (
        ({"MKL_CBWR": "AVX2"}, "MKL_CBWR=AVX2"),
        ({"ATEN_CPU_CAPABILITY": "default"}, "ATEN_CPU_CAPABILITY=default"),
    ):
        refused = run_with(script, variables, "--resume", checkpoint, "--total-episodes", "26")
        assert refused.returncode == 2 and refused.stderr.count("\n") == 1, refused.stderr
        assert refused.stderr.startswith(
            f"error: {name} is set in the environment, but this run (made with --numerics "
            f"portable) needs {name.split('=')[0]}={PORTABLE[name.split('=')[0]]}"
        )
    # resumed without the caps, or the flag: it goes on with the floats it was made with
    resumed = run_with(script, {}, "--resume", checkpoint, "--total-episodes", "26")
    assert resumed.returncode == 0, resumed.stderr
    assert "numerics: starting again" in resumed.stdout
    assert summary_of(only_run_dir(tmp_path))["numerics"]["mode"] == "portable"
    # with the caps already there (as the sweep and the fingerprint start runs), no second start
    resumed = run_with(script, PORTABLE, "--resume", checkpoint, "--total-episodes", "28", "--numerics", "portable")
    assert resumed.returncode == 0 and "numerics: starting again" not in resumed.stdout, resumed.stderr
    assert summary_of(only_run_dir(tmp_path))["numerics"]["mode"] == "portable"


@pytest.mark.parametrize("script", SCRIPTS)
def test_a_native_run_is_not_resumed_under_a_cap(script, tmp_path):
    made = run_with(script, {}, *SHORT, "--save-model", output_dir=tmp_path)
    assert made.returncode == 0, made.stderr
    checkpoint = os.path.join(only_run_dir(tmp_path), "checkpoint.pt")
    before = open(os.path.join(only_run_dir(tmp_path), "returns.csv")).read()
    refused = run_with(script, {"MKL_CBWR": "AVX2"}, "--resume", checkpoint, "--total-episodes", "26")
    assert refused.returncode == 2
    assert refused.stderr == (
        "error: MKL_CBWR=AVX2 is set in the environment, but this run (made with --numerics native) "
        "needs MKL_CBWR unset: change it, so that the run computes the floats it should\n"
    )
    assert open(os.path.join(only_run_dir(tmp_path), "returns.csv")).read() == before


@pytest.mark.parametrize("script", SCRIPTS)
def test_native_is_the_default_and_a_bad_mode_is_refused(script, tmp_path):
    native = run_with(script, {}, *SHORT, output_dir=tmp_path / "native")
    assert native.returncode == 0, native.stderr
    summary = summary_of(only_run_dir(tmp_path / "native"))
    assert summary["args"]["numerics"] == "native"
    assert summary["numerics"]["mode"] == "native" and set(summary["numerics"]["settings"].values()) == {None}
    bad = run_with(script, {}, *SHORT, "--numerics", "fast", output_dir=tmp_path / "bad")
    assert bad.returncode == 2 and "--numerics" in bad.stderr and "portable" in bad.stderr
    assert not os.path.exists(tmp_path / "bad") or not os.listdir(tmp_path / "bad")


def test_a_cap_set_by_hand_is_recorded_and_never_overridden(tmp_path):
    custom = run_with("maddpg.py", {"OPENBLAS_CORETYPE": "Sandybridge"}, *SHORT, output_dir=tmp_path)
    assert custom.returncode == 0, custom.stderr
    numerics = summary_of(only_run_dir(tmp_path))["numerics"]
    assert numerics["mode"] == "custom" and numerics["settings"] == {
        **{n: None for n in PORTABLE},
        "OPENBLAS_CORETYPE": "Sandybridge",
    }
    # --numerics portable means the caps' own values: another value is named, not replaced
    refused = run_with(
        "maddpg.py", {"OPENBLAS_CORETYPE": "Sandybridge"}, *SHORT, "--numerics=portable", output_dir=tmp_path / "portable"
    )
    assert refused.returncode == 2 and refused.stderr.startswith(
        "error: OPENBLAS_CORETYPE=Sandybridge is set in the environment, but --numerics portable needs OPENBLAS_CORETYPE=Haswell"
    )
    assert not os.path.exists(tmp_path / "portable")


# A stand-in for an ARM Linux machine (Docker on Apple silicon, Graviton, Raspberry Pi): Python's platform
# says aarch64 and /proc/cpuinfo reads as it does there (no vendor_id, no model name, no flags)
ARM_CPUINFO = "processor\t: 0\nBogoMIPS\t: 48.00\nFeatures\t: fp asimd evtstrm aes crc32\nCPU implementer\t: 0x61\n"


@pytest.mark.parametrize("script", SCRIPTS)
def test_a_run_on_a_non_x86_machine_writes_every_file(script, tmp_path):
    code = f"""
import builtins, io, platform, runpy, sys
real_open = builtins.open
builtins.open = lambda path, *a, **k: io.StringIO({ARM_CPUINFO!r}) if path == "/proc/cpuinfo" else real_open(path, *a, **k)
platform.machine = lambda: "aarch64"
platform.processor = lambda: ""
sys.argv = [{script!r}, *sys.argv[1:]]
runpy.run_path({script!r}, run_name="__main__")
"""
    env = {name: value for name, value in ENV.items() if name not in CAPS}
    done = subprocess.run(
        [sys.executable, "-c", code, *SHORT, "--save-model", "--numerics", "portable", "--output-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=240,
    )
    assert done.returncode == 0, done.stderr
    assert "numerics: starting again" not in done.stdout  # no AVX2 to cap: portable sets nothing there
    run_dir = only_run_dir(tmp_path)
    assert {"returns.csv", "summary.json", "checkpoint.pt"} <= set(os.listdir(run_dir))
    summary = summary_of(run_dir)
    assert summary["status"] == "finished" and "evaluation" in summary and summary["episodes"] == 24
    numerics = summary["numerics"]
    assert (numerics["machine"], numerics["vendor"], numerics["model"], numerics["mode"]) == (
        "aarch64",
        "unknown",
        "unknown",
        "native",
    )


@pytest.mark.parametrize("script", SCRIPTS)
def test_scripts_import_where_there_is_no_sighup(script):
    """Windows has SIGINT and SIGTERM but no SIGHUP: the scripts must import and stop on the others."""
    code = (
        f"import signal; del signal.SIGHUP; import runpy, sys; sys.argv = [{script!r}, '--help']; "
        f"runpy.run_path({script!r}, run_name='__main__')"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "--total-episodes" in result.stdout
    code = f"import signal; del signal.SIGHUP; import {script[:-3]} as m; print(sorted(int(s) for s in m.STOP_SIGNALS))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "[2, 15]"  # SIGINT, SIGTERM


def test_returns_digest_ignores_time_only(tmp_path):
    rows = ["episode,env_step,elapsed_seconds,agent_0", "1,25,0.010,-42.25", "2,50,0.024,-18.76"]
    paths = []
    for name, lines in (
        ("a", rows),
        ("slower", [rows[0], "1,25,0.500,-42.25", "2,50,0.900,-18.76"]),
        ("other", [rows[0], rows[1], "2,50,0.024,-18.77"]),
    ):
        paths.append(tmp_path / f"{name}.csv")
        paths[-1].write_text("\n".join(lines) + "\n")
    a, slower, other = (fingerprint.returns_digest(str(p)) for p in paths)
    assert a == slower and a != other


def test_committed_fingerprint_covers_the_runs_it_promises():
    with open(fingerprint.FINGERPRINT) as f:
        runs = json.load(f)["runs"]
    assert set(runs) == set(fingerprint.RUNS)
    flags = " ".join(" ".join(args) for _, args in fingerprint.RUNS.values())
    assert {script for script, _ in fingerprint.RUNS.values()} == set(SCRIPTS)
    assert "--share-optimizer-state" in flags and "simple_world_comm" in flags  # a multi-part action (the leader)
    assert all(run["numerics"]["mode"] == "portable" for run in runs.values())


def test_check_matches_natively_and_names_a_run_that_differs(tmp_path):
    """Two runs against a copy of the committed fingerprint in which one hash is changed: the other
    must match (this machine computes the committed floats), the changed one is named."""
    with open(fingerprint.FINGERPRINT) as f:
        tampered = json.load(f)
    tampered["runs"]["maddpg_spread3"]["parameters_sha256"] = "0" * 64
    path = tmp_path / "fingerprint.json"
    path.write_text(json.dumps(tampered))
    checked = subprocess.run(
        [
            sys.executable,
            "benchmarks/fingerprint.py",
            "check",
            "--runs",
            "maddpg_spread3",
            "ps_spread3_optstate",
            "--jobs",
            "2",
            "--fingerprint",
            str(path),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=ENV,
        timeout=400,
    )
    assert checked.returncode == 1, checked.stdout + checked.stderr
    lines = checked.stdout.strip().splitlines()
    assert lines[0].startswith("maddpg_spread3: parameters differ on ")
    assert lines[1].startswith("ps_spread3_optstate: matches, on ")
    assert lines[-1] == "1 of 2 runs match the fingerprint"


@pytest.mark.emulated
@pytest.mark.skipif(
    shutil.which("qemu-x86_64") is None or shutil.which("cpuid") is None,
    reason="qemu-x86_64 or cpuid is absent: `apt-get install qemu-user cpuid` (Debian) emulates the CPUs "
    "and asks the emulated one what it is",
)
@pytest.mark.parametrize(
    "cpu, vendor, model", [("Haswell", "GenuineIntel", "Haswell"), ("EPYC", "AuthenticAMD", "EPYC Processor")]
)
def test_check_passes_on_emulated_cpus(cpu, vendor, model):
    """An Intel AVX2 CPU and an AMD one (MKL reads the vendor) give the committed floats. Each run
    records the CPU it saw, so that an emulated pass cannot be a native one."""
    checked = subprocess.run(
        [sys.executable, "benchmarks/fingerprint.py", "check", "--launcher", f"qemu-x86_64 -cpu {cpu}"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=ENV,
        timeout=1800,
    )
    assert checked.returncode == 0, checked.stdout + checked.stderr[-2000:]
    lines = checked.stdout.strip().splitlines()
    assert lines[-1] == f"{len(fingerprint.RUNS)} of {len(fingerprint.RUNS)} runs match the fingerprint"
    for line in lines[:-1]:
        assert f"matches, on {vendor} " in line and model in line and "torch AVX2, numerics portable" in line, line
