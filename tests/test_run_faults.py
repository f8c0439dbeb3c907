"""Around one run: a second process on it, the scalars of a resumed run, a finished run's
checkpoint, a buffer larger than the machine. Each test failed before its fix, in both scripts."""

import glob
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from helpers import ENV, ROOT, SCRIPTS, SHORT, only_run_dir, run, run_in_process

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("script", SCRIPTS)
def test_a_second_process_on_a_running_run_is_refused(script, tmp_path):
    first = subprocess.Popen(
        [
            sys.executable,
            os.path.join(ROOT, script),
            "--env",
            "simple_spread",
            "--total-episodes",
            "5000",
            "--checkpoint-every",
            "5",
            "--output-dir",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        cwd=ROOT,
    )
    try:
        deadline = time.time() + 120
        while not glob.glob(os.path.join(str(tmp_path), "*", "checkpoint.pt")) and time.time() < deadline:
            time.sleep(0.2)
        (checkpoint,) = glob.glob(os.path.join(str(tmp_path), "*", "checkpoint.pt"))
        second = run(script, "--resume", checkpoint, "--total-episodes", "6000")
        assert second.returncode == 2
        line = second.stderr.strip()
        assert line.startswith("error: ") and "is being run by another process" in line and f"pid {first.pid}" in line
        assert "\n" not in line
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=60)
    assert first.returncode == 130
    resumed = run(
        script,
        "--resume",
        checkpoint,
        "--total-episodes",
        str(json.load(open(os.path.join(os.path.dirname(checkpoint), "summary.json")))["episodes"] + 1),
    )
    assert resumed.returncode == 0, resumed.stderr  # the lock went with its process


@pytest.mark.parametrize("script", SCRIPTS)
def test_a_resume_takes_the_runs_lock_before_it_reads_the_checkpoint(script, tmp_path):
    """A resume that read the checkpoint first, and took the lock once its networks were built, went on
    from a stale checkpoint after the live run ended, over its results. Here the folder's lock is held
    and its checkpoint unreadable: a resume that locks first names the holder, never the file."""
    import fcntl

    run_dir = tmp_path / "live_run"
    run_dir.mkdir()
    (run_dir / "checkpoint.pt").write_bytes(b"not yet written")
    with open(run_dir / "run.lock", "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        lock.write(f"{os.getpid()}\n")
        lock.flush()
        second = run(script, "--resume", str(run_dir / "checkpoint.pt"))
    assert second.returncode == 2
    assert second.stderr.startswith(f"error: {str(run_dir)!r} is being run by another process (pid {os.getpid()}, "), (
        second.stderr
    )
    assert second.stderr.count("\n") == 1 and sorted(os.listdir(run_dir)) == ["checkpoint.pt", "run.lock"]


def scalars(run_dir: str) -> dict[tuple[str, int], float]:
    """Every (tag, step) of the run's event files, the newest file's value where a resume repeats one."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    points = {}
    for events in sorted(glob.glob(os.path.join(run_dir, "events.out.tfevents.*"))):
        accumulator = EventAccumulator(events, size_guidance={"scalars": 0})
        accumulator.Reload()
        for tag in accumulator.Tags()["scalars"]:
            for event in accumulator.Scalars(tag):
                points[(tag, event.step)] = event.value
    return points


TIMING = ("charts/SPS", "charts/policy_evolution_seconds", "charts/sharing_seconds")


@pytest.mark.parametrize("script", SCRIPTS)
def test_a_resumed_run_logs_the_scalars_of_an_uninterrupted_one(script, tmp_path):
    # MADDPG-PS on the constant schedule: the linear one moves over the episodes a run starts with
    constant = ["--share-schedule", "constant"] if script == "maddpg_ps.py" else []
    flags = [
        "--env",
        "simple_spread",
        *SHORT,
        *constant,
        "--log-every",
        "130",
        "--checkpoint-buffer",
        "--checkpoint-every",
        "7",
    ]
    whole = run(script, *flags, output_dir=tmp_path / "whole")
    half = run(script, *flags[:-2], "--checkpoint-every", "7", "--total-episodes", "11", output_dir=tmp_path / "half")
    assert whole.returncode == 0 and half.returncode == 0, whole.stderr + half.stderr
    half_dir = only_run_dir(tmp_path / "half")
    resumed = run(script, "--resume", os.path.join(half_dir, "checkpoint.pt"), "--total-episodes", "24")
    assert resumed.returncode == 0, resumed.stderr
    expected, got = scalars(only_run_dir(tmp_path / "whole")), scalars(half_dir)
    assert {key for key in expected if key[0] not in TIMING} == {key for key in got if key[0] not in TIMING}
    for key, value in expected.items():
        if key[0] not in TIMING:
            assert got[key] == pytest.approx(value, rel=1e-6), key


@pytest.mark.parametrize("script", SCRIPTS)
def test_a_finished_run_leaves_no_older_checkpoint_and_evaluate_names_its_episode(script, tmp_path):
    made = run(script, "--env", "simple_spread", *SHORT, "--total-episodes", "12", "--save-model", output_dir=tmp_path)
    assert made.returncode == 0, made.stderr
    run_dir = only_run_dir(tmp_path)
    checkpoint = os.path.join(run_dir, "checkpoint.pt")
    # resumed to the end without --save-model or --checkpoint-every: the checkpoint of episode 12 must not stay
    resumed = run(script, "--resume", checkpoint, "--total-episodes", "20", "--no-save-model")
    assert resumed.returncode == 0, resumed.stderr
    assert torch.load(checkpoint, weights_only=False)["episode"] == 20
    evaluated = run(script, "--env", "simple_spread", "--evaluate", checkpoint, "--eval-episodes", "2")
    assert evaluated.returncode == 0, evaluated.stderr
    assert "its agents after episode 20" in evaluated.stdout
    with open(os.path.join(run_dir, "evaluation.json")) as f:
        assert json.load(f)["checkpoint_episode"] == 20


@pytest.mark.parametrize("script", SCRIPTS)
def test_a_buffer_larger_than_the_machine_is_one_line(script, tmp_path):
    # 10^9 transitions of simple_spread N=3: 473 GiB, more than any machine this runs on
    result = run_in_process(script, "--env", "simple_spread", "--buffer-size", "1000000000", output_dir=tmp_path)
    assert result.returncode == 2
    line = result.stderr.strip()
    assert (
        line.startswith("error: --buffer-size 1000000000 needs 473.1 GiB (508 bytes per transition), more than this machine's")
        and " fits in 80% of it" in line
        and "\n" not in line
    )
    assert not os.listdir(tmp_path)
