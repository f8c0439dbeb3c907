"""Runs survive interruption: signals, periodic checkpoints, exact resume, non-finite values, full disks."""

import builtins
import errno
import io
import json
import os
import queue
import shlex
import signal
import subprocess
import sys
import threading
import time

import pytest
import torch

from helpers import ENV, ROOT, SCRIPTS, SHORT, only_run_dir, run, run_in_process, summary_of

pytestmark = pytest.mark.slow


def final_state(run_dir):
    checkpoint = torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)
    return summary_of(run_dir), checkpoint


def interrupt_after(script, args, line_start, output_dir):
    """Start a run, send it SIGINT once it printed a line starting with `line_start`."""
    command = [sys.executable, os.path.join(ROOT, script), *args, "--output-dir", str(output_dir)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=ROOT)
    for line in process.stdout:
        if line.startswith(line_start):
            break
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=60)
    return process.returncode, stdout, stderr


@pytest.mark.parametrize("script", SCRIPTS)
def test_interrupted_and_resumed_run_ends_like_an_uninterrupted_one(script, tmp_path):
    common = [*SHORT, "--checkpoint-buffer", "--save-model", "--seed", "5", "--print-every", "4"]
    assert run(script, *common, output_dir=tmp_path / "whole").returncode == 0
    # the same run, Ctrl-C after episode 12 (past learning_starts), then resumed
    code, stdout, stderr = interrupt_after(script, common, "episode 12/24", tmp_path / "parts")
    assert code == 128 + signal.SIGINT and "continue with --resume" in stdout, stderr
    part_dir = only_run_dir(tmp_path / "parts")
    stopped_at = summary_of(part_dir)["episodes"]
    assert 12 <= stopped_at < 24
    second = run(script, "--resume", os.path.join(part_dir, "checkpoint.pt"))
    assert second.returncode == 0, second.stderr
    whole, whole_checkpoint = final_state(only_run_dir(tmp_path / "whole"))
    parts, parts_checkpoint = final_state(part_dir)
    assert parts["episodes"] == whole["episodes"] == 24 and parts["env_steps"] == whole["env_steps"]
    assert parts["final_return_per_agent"] == whole["final_return_per_agent"]
    for kind in ("actor", "critic", "target_actor", "target_critic"):
        for a, b in zip(whole_checkpoint[kind], parts_checkpoint[kind]):
            assert all(torch.equal(a[k], b[k]) for k in a), kind
    assert torch.equal(whole_checkpoint["episode_returns"], parts_checkpoint["episode_returns"])
    with open(os.path.join(part_dir, "returns.csv")) as f:
        assert len(f.read().splitlines()) == 25


@pytest.mark.parametrize("script", SCRIPTS)
def test_resume_without_buffer_refills_it(script, tmp_path):
    first = run(script, *SHORT, "--total-episodes", "10", "--save-model", output_dir=tmp_path)
    assert first.returncode == 0
    run_dir = only_run_dir(tmp_path)
    checkpoint = torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)
    assert "buffer" not in checkpoint  # it is large; --checkpoint-buffer keeps it
    second = run(script, "--resume", os.path.join(run_dir, "checkpoint.pt"), "--total-episodes", "20")
    assert second.returncode == 0, second.stderr
    summary = summary_of(run_dir)
    assert summary["episodes"] == 20 and summary["env_steps"] == 500 and summary["status"] == "finished"


@pytest.mark.parametrize("script", SCRIPTS)
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_with_checkpoint_and_summary(script, signum, tmp_path):
    command = [
        sys.executable,
        os.path.join(ROOT, script),
        *SHORT,
        "--total-episodes",
        "100000",
        "--print-every",
        "20",
        "--output-dir",
        str(tmp_path),
    ]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=ROOT)
    for line in process.stdout:  # wait until training is under way, past learning_starts
        if line.startswith("episode 20/"):
            break
    process.send_signal(signum)
    sent = time.monotonic()
    stdout, stderr = process.communicate(timeout=60)
    assert time.monotonic() - sent < 10
    assert process.returncode == 128 + signum, stderr  # as shells report a process stopped by the signal
    assert "continue with --resume" in stdout
    run_dir = only_run_dir(tmp_path)
    summary = summary_of(run_dir)
    assert summary["status"] == "interrupted" and 20 <= summary["episodes"] < 100000
    checkpoint = torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)
    assert checkpoint["episode"] == summary["episodes"]
    assert not [name for name in os.listdir(run_dir) if ".tmp" in name]  # nothing half-written
    resumed = run(script, "--resume", os.path.join(run_dir, "checkpoint.pt"), "--total-episodes", str(summary["episodes"] + 4))
    assert resumed.returncode == 0, resumed.stderr
    assert summary_of(run_dir)["episodes"] == summary["episodes"] + 4


@pytest.mark.parametrize("script", SCRIPTS)
def test_non_finite_values_stop_the_run_and_keep_the_last_good_checkpoint(script, tmp_path):
    # lr 1e30 sends the weights to inf within a few updates
    result = run(
        script,
        *SHORT,
        "--total-episodes",
        "200",
        "--learning-starts",
        "300",
        "--checkpoint-every",
        "4",
        "--learning-rate",
        "1e30",
        output_dir=tmp_path,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: non-finite") and "of agent agent_" in lines[0]
    assert "at env step" in lines[0] and "Traceback" not in result.stderr
    run_dir = only_run_dir(tmp_path)
    summary = summary_of(run_dir)
    assert summary["status"] == "failed" and "non-finite" in summary["error"]
    checkpoint = torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)
    assert checkpoint["episode"] <= summary["episodes"]
    assert all(torch.isfinite(t).all() for state in checkpoint["actor"] for t in state.values())


def test_resume_is_exact_with_the_gap_options(tmp_path):
    """MADDPG-PS's carried share credit, share counts, aligned critics and shared Adam moments survive
    a stop and resume: the resumed run ends with the uninterrupted run's numbers."""
    common = [
        *SHORT,
        "--checkpoint-buffer",
        "--save-model",
        "--seed",
        "7",
        "--print-every",
        "4",
        "--share-every",
        "75",
        "--share-schedule",
        "constant",
        "--reward",
        "team",
        "--agent-id",
        "--critic-slots",
        "aligned",
        "--share-optimizer-state",
    ]
    assert run("maddpg_ps.py", *common, output_dir=tmp_path / "whole").returncode == 0
    code, stdout, stderr = interrupt_after("maddpg_ps.py", common, "episode 12/24", tmp_path / "parts")
    assert "continue with --resume" in stdout, stderr
    part_dir = only_run_dir(tmp_path / "parts")
    assert run("maddpg_ps.py", "--resume", os.path.join(part_dir, "checkpoint.pt")).returncode == 0
    whole, whole_checkpoint = final_state(only_run_dir(tmp_path / "whole"))
    parts, parts_checkpoint = final_state(part_dir)
    assert parts["final_return_per_agent"] == whole["final_return_per_agent"]
    assert parts["shares"] == whole["shares"] and parts["policy_evolutions"] == whole["policy_evolutions"]
    # evolutions every 50 steps, an interval of 75: after the first, 2 shares in every 3 evolutions
    assert whole["shares"]["agent"] == 1 + (2 * (whole["policy_evolutions"] - 1)) // 3
    for kind in ("actor", "critic", "target_actor", "target_critic"):
        for a, b in zip(whole_checkpoint[kind], parts_checkpoint[kind]):
            assert all(torch.equal(a[k], b[k]) for k in a), kind


# ---------------------------------------------------------------------------- faults at the edges
def started(script, *args, output_dir, close_after=None):
    """A run in a subprocess, and a queue of its output lines (None at the end). With close_after,
    its stdout is closed after the line that starts so, like a terminal that is gone."""
    command = [sys.executable, os.path.join(ROOT, script), *args, "--output-dir", str(output_dir)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=ROOT)
    lines = queue.Queue()

    def read():
        for line in process.stdout:
            lines.put(line)
            if close_after and line.startswith(close_after):
                process.stdout.close()
                break
        lines.put(None)

    threading.Thread(target=read, daemon=True).start()
    return process, lines


def wait_for(lines, start, timeout=120):
    deadline = time.monotonic() + timeout
    while True:
        line = lines.get(timeout=max(deadline - time.monotonic(), 0.01))
        assert line is not None, f"the run ended before printing {start!r}"
        if line.startswith(start):
            return


def signal_after(process, lines, start, signum):
    """Send `signum` once the run prints a line starting with `start`; the run must then stop with
    status 128 + signum (as shells report a process stopped by the signal). Killed if it does not."""
    try:
        wait_for(lines, start)
        process.send_signal(signum)
        assert process.wait(timeout=30) == 128 + signum
    finally:
        process.kill()


def one_error_line(result):
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "Traceback" not in result.stderr + result.stdout
    return lines[0]


def full_disk(monkeypatch, root, fails):
    """From now on, a file opened for writing under `root` whose path `fails(path)` fails at its
    first write with ENOSPC, like a full disk (the open itself succeeds and leaves the file)."""
    real_open = builtins.open

    class Full(io.RawIOBase):
        def __init__(self, file):
            self.file = file

        def writable(self):
            return True

        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def close(self):
            self.file.close()
            super().close()

    def open_(file, mode="r", *args, **kwargs):
        opened = real_open(file, mode, *args, **kwargs)
        writing = any(flag in mode for flag in "wax")
        return Full(opened) if writing and str(file).startswith(str(root)) and fails(str(file)) else opened

    monkeypatch.setattr(builtins, "open", open_)


def test_a_full_disk_at_a_checkpoint_stops_the_run_and_keeps_the_last_good_one(tmp_path, monkeypatch):
    writes = []
    # every file but the first, and the run's lock (opened before any)
    full_disk(monkeypatch, tmp_path, lambda path: not path.endswith("run.lock") and (writes.append(path) or len(writes) > 1))
    result = run_in_process("maddpg.py", *SHORT, "--checkpoint-every", "4", "--checkpoint-buffer", output_dir=tmp_path)
    monkeypatch.undo()
    assert result.returncode == 1
    line = one_error_line(result)
    run_dir = only_run_dir(tmp_path)
    assert f"cannot write {os.path.join(run_dir, 'checkpoint.pt')!r}: No space left on device" in line
    assert "its last good checkpoint (if any) is kept; returns.csv and summary.json could not be written either" in line
    assert sorted(os.listdir(run_dir)) == sorted(
        ["checkpoint.pt", "run.lock", *[n for n in os.listdir(run_dir) if n.startswith("events")]]
    )
    assert torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)["episode"] == 4


def test_a_failed_checkpoint_write_still_leaves_a_failed_summary(tmp_path, monkeypatch):
    full_disk(monkeypatch, tmp_path, lambda path: "checkpoint.pt" in path)
    result = run_in_process("maddpg_ps.py", *SHORT, "--total-episodes", "6", "--save-model", output_dir=tmp_path)
    monkeypatch.undo()
    assert result.returncode == 1 and "checkpoint.pt" in one_error_line(result)
    summary = summary_of(only_run_dir(tmp_path))
    assert summary["status"] == "failed" and "No space left on device" in summary["error"] and summary["episodes"] == 6
    assert not [name for name in os.listdir(only_run_dir(tmp_path)) if ".tmp" in name or name == "checkpoint.pt"]


def test_a_tensorboard_write_error_stops_the_run_with_its_checkpoint(tmp_path, monkeypatch):
    """The event file fails in TensorBoard's writer thread (a full disk): one line, no traceback of
    the thread, and the run stops after the episode with a checkpoint that resumes."""
    from tensorboard.summary.writer.record_writer import RecordWriter

    real_write, calls = RecordWriter.write, []

    def write(self, data):
        calls.append(1)
        if len(calls) > 5:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_write(self, data)

    monkeypatch.setattr(RecordWriter, "write", write)
    result = run_in_process("maddpg.py", *SHORT, "--log-every", "25", output_dir=tmp_path)
    monkeypatch.undo()
    assert result.returncode == 1
    line = one_error_line(result)
    run_dir = only_run_dir(tmp_path)
    assert f"cannot write the TensorBoard log in {run_dir!r}: No space left on device" in line and "--resume" in line
    summary = summary_of(run_dir)
    assert summary["status"] == "failed" and "TensorBoard" in summary["error"] and summary["episodes"] < 24
    checkpoint = torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)
    assert checkpoint["episode"] == summary["episodes"]
    resumed = run_in_process("maddpg.py", "--resume", os.path.join(run_dir, "checkpoint.pt"))
    assert resumed.returncode == 0, resumed.stderr
    assert summary_of(run_dir)["status"] == "finished" and summary_of(run_dir)["episodes"] == 24


def test_non_finite_actions_stop_training_evaluation_and_resume_in_one_line(tmp_path):
    # noise of 1e30 on the shared parameters: finite weights whose actions overflow to NaN
    result = run("maddpg_ps.py", *SHORT, "--share-noise", "1e30", "--checkpoint-every", "1", output_dir=tmp_path)
    assert result.returncode == 2 and "non-finite action of agent agent_" in one_error_line(result)
    run_dir = only_run_dir(tmp_path)
    assert summary_of(run_dir)["status"] == "failed"
    checkpoint = os.path.join(run_dir, "checkpoint.pt")
    evaluated = run_in_process("maddpg_ps.py", "--evaluate", checkpoint)
    assert evaluated.returncode == 2 and "non-finite action" in one_error_line(evaluated)
    resumed = run_in_process("maddpg_ps.py", "--resume", checkpoint)
    assert resumed.returncode == 2 and "non-finite action" in one_error_line(resumed)
    # a checkpoint whose parameters are NaN (saved with a matching SHA-256) is refused at load
    import maddpg

    state = torch.load(checkpoint, weights_only=True)
    del state["sha256"]
    state["actor"][1]["net.0.weight"][0, 0] = float("nan")
    state["sha256"] = maddpg.payload_digest(state)
    torch.save(state, tmp_path / "nan.pt")
    refused = run_in_process("maddpg.py", "--evaluate", str(tmp_path / "nan.pt"))
    assert refused.returncode == 2 and "the checkpoint's actor of agent agent_1 has non-finite parameters" in one_error_line(
        refused
    )


def test_a_resume_removes_what_a_killed_write_left(tmp_path):
    first = run_in_process("maddpg.py", *SHORT, "--total-episodes", "4", "--save-model", output_dir=tmp_path)
    assert first.returncode == 0, first.stderr
    run_dir = only_run_dir(tmp_path)
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = os.path.join(run_dir, f"checkpoint.pt.tmp{dead.pid}")
    live = os.path.join(run_dir, f"summary.json.tmp{os.getppid()}")  # another process, still writing
    for path in (stale, live):
        with open(path, "wb") as f:
            f.write(b"\0" * 1000)
    resumed = run_in_process("maddpg.py", "--resume", os.path.join(run_dir, "checkpoint.pt"), "--total-episodes", "5")
    assert resumed.returncode == 0, resumed.stderr
    assert not os.path.exists(stale) and os.path.exists(live)


def test_a_signal_during_the_final_evaluation_ends_it_after_returns_and_summary(tmp_path):
    process, lines = started("maddpg.py", *SHORT, "--save-model", "--eval-episodes", "100000", output_dir=tmp_path)
    signal_after(process, lines, "checkpoint written", signal.SIGINT)
    run_dir = only_run_dir(tmp_path)
    summary = summary_of(run_dir)
    assert summary["status"] == "finished" and summary["episodes"] == 24
    assert summary["evaluation"]["status"] == "interrupted by SIGINT"
    with open(os.path.join(run_dir, "returns.csv")) as f:
        assert len(f.read().splitlines()) == 25
    # the evaluation reruns from the checkpoint with the command the summary gives
    words = shlex.split(summary["evaluation"]["rerun"])
    assert words[:3] == ["python", "maddpg.py", "--evaluate"]
    words[words.index("--eval-episodes") + 1] = "2"
    assert run_in_process(*words[1:]).returncode == 0
    with open(os.path.join(run_dir, "evaluation.json")) as f:
        assert json.load(f)["episodes"] == 2


def test_a_kill_during_the_final_evaluation_keeps_returns_and_summary(tmp_path):
    process, lines = started("maddpg_ps.py", *SHORT, "--save-model", "--eval-episodes", "100000", output_dir=tmp_path)
    try:
        wait_for(lines, "evaluating over 100000 episodes")
    finally:
        process.kill()
    process.wait()
    run_dir = only_run_dir(tmp_path)
    assert summary_of(run_dir)["status"] == "finished" and os.path.exists(os.path.join(run_dir, "returns.csv"))


@pytest.mark.parametrize("script", SCRIPTS)
def test_ctrl_c_through_tee_stops_with_checkpoint_and_summary(script, tmp_path):
    """`python maddpg_ps.py ... | tee train.log` and Ctrl-C: the same Ctrl-C ends tee, so the run's
    next lines meet a closed pipe. Before, the BrokenPipeError of the next progress line ended the run
    with a traceback, no checkpoint and no summary."""
    command = [sys.executable, os.path.join(ROOT, script), *SHORT, "--total-episodes", "100000", "--print-every", "2"]
    process = subprocess.Popen(
        [*command, "--output-dir", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV
    )
    try:
        for line in process.stdout:
            if line.startswith("episode 20/"):
                break
        process.stdout.close()  # tee has gone
        time.sleep(1.0)  # progress lines into the closed pipe
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=60) == 128 + signal.SIGINT
        assert "Traceback" not in process.stderr.read()
        run_dir = only_run_dir(tmp_path)
        summary = summary_of(run_dir)
        assert summary["status"] == "interrupted" and 20 <= summary["episodes"] < 100000
        assert torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)["episode"] == summary["episodes"]
    finally:
        process.kill()
        process.wait(timeout=30)


def test_sighup_stops_like_sigterm_even_without_a_terminal(tmp_path):
    # the terminal is gone: every print after the signal's fails
    process, lines = started(
        "maddpg_ps.py",
        *SHORT,
        "--total-episodes",
        "100000",
        "--print-every",
        "20",
        output_dir=tmp_path,
        close_after="SIGHUP: stopping after this episode",
    )
    signal_after(process, lines, "episode 20/", signal.SIGHUP)
    assert "Traceback" not in process.stderr.read()
    run_dir = only_run_dir(tmp_path)
    summary = summary_of(run_dir)
    assert summary["status"] == "interrupted" and 20 <= summary["episodes"] < 100000
    assert torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)["episode"] == summary["episodes"]


def test_signals_at_start_up_and_in_evaluate_leave_nothing_half_made(tmp_path):
    # Ctrl-C while torch is imported: status 130, no traceback, nothing written
    process, _ = started("maddpg.py", *SHORT, output_dir=tmp_path / "early")
    time.sleep(0.8)
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=60) == 128 + signal.SIGINT
    assert "Traceback" not in process.stderr.read()
    assert not os.path.exists(tmp_path / "early") or all(  # unless the signal came as training began
        summary_of(os.path.join(tmp_path / "early", d))["status"] == "interrupted" for d in os.listdir(tmp_path / "early")
    )
    # SIGTERM while the run directory is made: a whole interrupted run (one episode), not an empty folder
    script = (
        "import os, runpy, signal, sys; from torch.utils.tensorboard import SummaryWriter; init = SummaryWriter.__init__\n"
        "def slow(self, *a, **k): os.kill(os.getpid(), signal.SIGTERM); init(self, *a, **k)\n"
        "SummaryWriter.__init__ = slow; sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__')"
    )
    made = subprocess.run(
        [sys.executable, "-c", script, os.path.join(ROOT, "maddpg_ps.py"), *SHORT, "--output-dir", str(tmp_path / "made")],
        capture_output=True,
        text=True,
        env=ENV,
        cwd=ROOT,
    )
    assert made.returncode == 128 + signal.SIGTERM, made.stderr
    run_dir = only_run_dir(tmp_path / "made")
    assert summary_of(run_dir)["status"] == "interrupted" and summary_of(run_dir)["episodes"] == 1
    # Ctrl-C during --evaluate: status 130, no traceback, no evaluation.json
    process, lines = started(
        "maddpg_ps.py",
        "--evaluate",
        os.path.join(run_dir, "checkpoint.pt"),
        "--eval-episodes",
        "100000",
        output_dir=tmp_path / "unused",
    )
    signal_after(process, lines, "evaluating ", signal.SIGINT)
    assert "Traceback" not in process.stderr.read() and not os.path.exists(os.path.join(run_dir, "evaluation.json"))
