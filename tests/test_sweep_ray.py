"""The sweep on Ray: the local backend's numbers, a killed task resumed, Ctrl-C on the
driver continued by the same command, a node without the sweep folder, bad input. The tests that
start Ray are marked `ray` (`pytest -m "not ray"` leaves them out) and skip where it is not installed
(requirements-cluster.txt; CI installs it)."""

import csv
import glob
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from helpers import ENV, ROOT

SWEEP = [sys.executable, os.path.join(ROOT, "benchmarks", "sweep.py")]
# a mark, not importorskip in the test: the reference fixture (the local runs) is then not run for
# nothing, and Ray is not imported into the test process (it puts its own packages on sys.path)
pytestmark = pytest.mark.xdist_group("ray")  # one worker runs them all: never two local Rays at once
skip_without_ray = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None, reason="Ray is not installed: pip install -r requirements-cluster.txt"
)


def needs_ray(test):
    """A test that starts Ray: marked `ray`, and skipped where Ray is not installed."""
    return pytest.mark.ray(skip_without_ray(test))


# fig4_spread at 11/100 of its budget: 1100 episodes per run, past learning_starts (1024 episodes),
# so that the runs learn, share and resume a buffer that matters; MADDPG and MADDPG-PS, seed 1
SMALL = ["--experiments", "fig4_spread", "--seeds", "1", "--scale", "0.11", "--checkpoint-every", "100"]
MADDPG_ID = "fig4_spread_maddpg_env_simple_spread_nagents_3_ep1100_s1"
PS_ID = "fig4_spread_ps_env_simple_spread_nagents_3_shareevery_100_alpha_0.95_ep1100_s1"
# what differs between two runs of the same seed: the clock, and where and how each was started
NOT_COMPARED = {"wall_seconds", "seconds_per_1000_episodes", "policy_evolution_seconds", "sharing_seconds", "run_name", "args"}


def sweep_env(root):
    return {**ENV, "SWEEP_ROOT": str(root)}


def outcome(root, run_id):
    """A run's summary without its timings, and its returns.csv without the elapsed seconds."""
    run_dir = os.path.join(str(root), "sweeps", "runs", run_id)
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    with open(os.path.join(run_dir, "returns.csv")) as f:
        rows = [row for row in csv.reader(f)]
    elapsed = rows[0].index("elapsed_seconds")
    return {k: v for k, v in summary.items() if k not in NOT_COMPARED}, [r[:elapsed] + r[elapsed + 1 :] for r in rows]


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """The reference: the same two runs on the local backend."""
    root = tmp_path_factory.mktemp("local")
    result = subprocess.run([*SWEEP, "run", *SMALL], capture_output=True, text=True, env=sweep_env(root), timeout=300)
    assert result.returncode == 0, result.stderr
    return root


@needs_ray
@pytest.mark.slow
def test_ray_backend_gives_the_local_backends_runs(tmp_path, local_sweep):
    result = subprocess.run(
        [*SWEEP, "run", *SMALL, "--backend", "ray", "--jobs", "2"],
        capture_output=True,
        text=True,
        env=sweep_env(tmp_path),
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2 runs, 0 already finished, 2 to run, on Ray: 2 CPUs on 1 node" in result.stdout
    assert "[2/2]" in result.stdout and "done 2, running 0, failed 0, pending 0" in result.stdout
    assert "2 finished, 0 failed" in result.stdout
    for run_id in (MADDPG_ID, PS_ID):
        ray_summary, ray_returns = outcome(tmp_path, run_id)
        local_summary, local_returns = outcome(local_sweep, run_id)
        assert ray_summary["policy_evolutions"] > 0  # the runs learned (and MADDPG-PS shared)
        assert ray_summary == local_summary and ray_returns == local_returns, run_id
    # the token that told the workers they see this folder is gone with the driver
    assert not glob.glob(str(tmp_path / "sweeps" / "runs" / ".ray-*"))
    again = subprocess.run(
        [*SWEEP, "run", *SMALL, "--backend", "ray"], capture_output=True, text=True, env=sweep_env(tmp_path), timeout=300
    )
    assert "2 runs, 2 already finished, 0 to run" in again.stdout


def process_state(pid):
    """'R', 'S', 'T' (stopped), 'Z' (dead, not yet reaped), or None once gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return None


def parent_of(pid):
    with open(f"/proc/{pid}/stat") as f:
        return int(f.read().rsplit(")", 1)[1].split()[1])


def wait_until(condition, timeout=120, what=""):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


@needs_ray
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the run dies with its worker on Linux (prctl)")
@pytest.mark.slow
def test_killed_task_resumes_and_ctrl_c_is_continued_by_the_same_command(tmp_path, local_sweep):
    """After their first checkpoint, the MADDPG run's worker is killed (as when a node dies: the run
    dies with it, and Ray retries the task) and the MADDPG-PS run itself is killed (as by the OOM
    killer: the task raises RunLost, which Ray retries); each retry resumes the checkpoint. Then
    Ctrl-C on the driver: the runs checkpoint and stop, exit 130, and the same command finishes
    them. Each ends with the numbers of the uninterrupted local run."""
    runs = tmp_path / "sweeps" / "runs"
    command = [*SWEEP, "run", *SMALL, "--backend", "ray"]
    # its own process group, as a terminal's foreground job, and Ctrl-C's default action even where
    # the tests run with SIGINT ignored (a background CI job)
    driver = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=sweep_env(tmp_path),
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    child = None
    killed = {}
    try:
        # a first attempt's folder still has the scripts' name ({env}__{exp_name}__{seed}__{time})
        wait_until(lambda: glob.glob(str(runs / f"*__{MADDPG_ID}__*" / "checkpoint.pt")), what="a first checkpoint")
        with open(runs / f"{MADDPG_ID}.pid") as f:
            child = int(f.read())
        os.kill(child, signal.SIGSTOP)  # frozen where it is, so that it cannot end before the kill
        worker = parent_of(child)
        killed[MADDPG_ID] = time.time()
        os.kill(worker, signal.SIGKILL)
        wait_until(lambda: process_state(child) in (None, "Z"), timeout=10, what="the run to die with its worker")
        wait_until(lambda: glob.glob(str(runs / f"*__{PS_ID}__*" / "checkpoint.pt")), what="MADDPG-PS's checkpoint")
        with open(runs / f"{PS_ID}.pid") as f:
            killed[PS_ID] = time.time()
            os.kill(int(f.read()), signal.SIGKILL)
        # each retry renames the first attempt's folder to the run id (keeping its checkpoint's
        # time), resumes it there and writes a checkpoint of its own
        for run_id, when in killed.items():
            resumed = runs / run_id / "checkpoint.pt"
            wait_until(
                lambda: os.path.exists(resumed) and os.path.getmtime(resumed) > when, what=f"{run_id}'s retry's own checkpoint"
            )
        os.killpg(driver.pid, signal.SIGINT)
        stdout, _ = driver.communicate(timeout=120)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
        if child is not None and process_state(child) == "T":
            os.kill(child, signal.SIGKILL)
    assert driver.returncode == 130, stdout
    assert "stopping: each running run checkpoints and stops" in stdout and "Traceback" not in stdout
    for run_id in (MADDPG_ID, PS_ID):
        with open(runs / f"{run_id}.log") as f:
            assert f.read().count("run directory") == 2, run_id  # killed once, then resumed
        assert not glob.glob(str(runs / f"*__{run_id}__*"))  # the retry adopted the first attempt's folder
    with open(runs / f"{MADDPG_ID}.log") as f:
        assert "SIGINT: stopping after this episode" in f.read()
    with open(runs / MADDPG_ID / "summary.json") as f:
        stopped = json.load(f)
    assert stopped["status"] == "interrupted" and 100 <= stopped["episodes"] < 1100
    again = subprocess.run(command, capture_output=True, text=True, env=sweep_env(tmp_path), timeout=300)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "2 finished, 0 failed" in again.stdout or "1 finished, 0 failed" in again.stdout
    for run_id in (MADDPG_ID, PS_ID):
        assert outcome(tmp_path, run_id) == outcome(local_sweep, run_id), run_id
    with open(runs / MADDPG_ID / "summary.json") as f:
        assert json.load(f)["args"]["resume"].endswith(os.path.join(MADDPG_ID, "checkpoint.pt"))


@pytest.mark.slow
def test_a_node_without_the_sweep_folder_sends_the_run_back(tmp_path, monkeypatch):
    """No shared storage: the task, finding no token, runs in its node's folder and returns the
    run's small files; the driver writes them where `collect` reads them. (In process, as a worker
    on another machine would: this needs no Ray.)"""
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import sweep

    driver_dir = str(tmp_path / "driver" / "sweeps" / "runs")
    monkeypatch.setattr(sweep, "SWEEP_DIR", driver_dir)
    run = sweep.experiments([1], 0.001)["fig4_spread"][0]  # MADDPG, 10 episodes
    job = {
        "run": {
            name: getattr(run, name)
            for name in ("experiment", "script", "env_args", "extra", "seed", "episodes", "label", "tags")
        },
        "checkpoint_every": 4,
        "numerics": "portable",
        "sweep_dir": driver_dir,
        "token": ".ray-not-here",
        "node_dir": str(tmp_path / "node"),
        "board": None,
    }
    result = sweep.ray_task(job)
    node_runs = sweep.SWEEP_DIR  # the task's folder on its node
    assert node_runs.startswith(str(tmp_path / "node")) and result["shared"] is False and result["code"] == 0
    assert os.path.exists(os.path.join(node_runs, run.run_id, "checkpoint.pt"))
    assert "checkpoint.pt" not in result["files"] and {"summary.json", "returns.csv"} <= set(result["files"])
    monkeypatch.setattr(sweep, "SWEEP_DIR", driver_dir)  # back on the driver
    sweep.write_back(run, result["files"])
    assert sweep.status(run) == "finished" and os.path.exists(os.path.join(driver_dir, f"{run.run_id}.log"))
    assert glob.glob(os.path.join(driver_dir, run.run_id, "events.out.tfevents.*"))
    assert not os.path.exists(os.path.join(driver_dir, run.run_id, "checkpoint.pt"))
    collect = subprocess.run(
        [*SWEEP, "collect", "--experiments", "fig4_spread", "--seeds", "1", "--scale", "0.001", "--scalars"],
        capture_output=True,
        text=True,
        env=sweep_env(tmp_path / "driver"),
        timeout=120,
    )
    assert collect.returncode == 0, collect.stderr
    with open(tmp_path / "driver" / "results" / "runs.csv") as f:
        assert [r["run_id"] for r in csv.DictReader(f)] == [run.run_id]


@pytest.mark.unit
def test_backend_ray_without_ray_is_one_line():
    # `import ray` fails as where it is not installed
    code = (
        "import runpy, sys; sys.modules['ray'] = None; sys.argv = ['sweep.py', 'run', '--backend', 'ray', "
        f"'--experiments', 'fig4_spread']; runpy.run_path({os.path.join(ROOT, 'benchmarks', 'sweep.py')!r}, "
        "run_name='__main__')"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=60)
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr == "error: --backend ray needs Ray: pip install -r requirements-cluster.txt\n"


@pytest.mark.parametrize("flag", [["--address", "auto"], ["--node-dir", "/tmp"]])
@pytest.mark.unit
def test_ray_flags_without_backend_ray_are_refused(flag):
    result = subprocess.run(
        [*SWEEP, "run", "--experiments", "fig4_spread", *flag], capture_output=True, text=True, env=ENV, timeout=60
    )
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.startswith(f"error: {flag[0]} needs --backend ray") and len(result.stderr.splitlines()) == 1


@pytest.mark.unit
def test_paper_budget_sets_the_papers_episodes_and_seeds_by_hand():
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import sweep

    paper = sweep.experiments([1, 2], 1.0, paper_budget=True)
    assert {r.episodes for r in paper["fig4_worldcomm"] + paper["fig67_spread_n5"] + paper["ablation"]} == {60000}
    # a timing per 1000 episodes and the gap study's conditions keep their budgets
    assert {r.episodes for r in paper["time_n"]} == {1000} and {r.episodes for r in paper["gap_spread_team"]} == {10000}
    assert {r.episodes for r in sweep.experiments([1], 0.01, paper_budget=True)["fig4_tag"]} == {600}
    # 2 runs of 60000 episodes at 30 and 18 s per 1000 episodes: (30 + 18) * 60 / 3600 = 0.8 core-hours;
    # the runs of another N have no measurement
    seconds = {("fig4_spread", "MADDPG", 3): 30.0, ("fig4_spread", "MADDPG-PS", 3): 18.0}
    hours, unmeasured = sweep.core_hours([r for r in paper["fig4_spread"] if r.seed == 1], seconds)
    assert abs(hours - 0.8) < 1e-12 and unmeasured == 0
    assert sweep.core_hours(paper["fig67_spread_n2"], seconds) == (0.0, 4)


@pytest.mark.slow
def test_list_paper_budget_prints_the_estimate(tmp_path):
    result = subprocess.run(
        [*SWEEP, "list", "--experiments", "fig4_spread", "fig4_tag", "--paper-budget"],
        capture_output=True,
        text=True,
        env=sweep_env(tmp_path),
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert sum(line.startswith("new ") for line in lines) == 24  # 6 seeds (the paper's), 2 scripts, 2 experiments
    fig4 = next(line for line in lines if line.strip().startswith("fig4_spread "))
    assert "12 runs x  60000 episodes: about" in fig4 and fig4.endswith("core-hours")
    assert float(fig4.split("about")[1].split()[0]) > 0
    assert lines[-1].startswith("  in all: about") and "still to run: 24 runs" in lines[-1]
