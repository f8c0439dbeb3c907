"""The local sweep under faults: a signal to the driver (with the reader of its output gone too),
a killed driver, a failed run, two sweeps on one folder, damaged results, events repeated by a resume, a folder that cannot be renamed,
`list | head`. Each test failed before its fix."""

import csv
import glob
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from helpers import ENV, ROOT

pytestmark = pytest.mark.slow
SWEEP = [sys.executable, os.path.join(ROOT, "benchmarks", "sweep.py")]
TINY = ["--experiments", "fig4_spread", "--seeds", "1", "--scale", "0.001", "--checkpoint-every", "4"]  # 10 episodes
# 1200 episodes: long enough (learning from episode 1024) to be stopped while running
LONG = ["--experiments", "fig4_spread", "--seeds", "1", "--scale", "0.12", "--checkpoint-every", "100"]
IDS = [
    "fig4_spread_maddpg_env_simple_spread_nagents_3_ep{}_s1",
    "fig4_spread_ps_env_simple_spread_nagents_3_shareevery_100_alpha_0.95_ep{}_s1",
]


def sweep(root, *args, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*SWEEP, *args], capture_output=True, text=True, env={**ENV, "SWEEP_ROOT": str(root)}, timeout=timeout
    )


def start(root, *args) -> subprocess.Popen:
    return subprocess.Popen(
        [*SWEEP, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**ENV, "SWEEP_ROOT": str(root)}
    )


def runs_dir(root) -> str:
    return os.path.join(str(root), "sweeps", "runs")


def wait_for_episodes(root, budget: int, timeout: float = 120) -> list[int]:
    """Until both runs' processes have written their pid files and are past their start-up."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        pids = []
        for run_id in IDS:
            with_pid = os.path.join(runs_dir(root), run_id.format(budget) + ".pid")
            log = os.path.join(runs_dir(root), run_id.format(budget) + ".log")
            if os.path.exists(with_pid) and os.path.exists(log) and "run directory" in open(log).read():
                pids.append(int(open(with_pid).read()))
        if len(pids) == 2:
            time.sleep(1.0)  # into the episodes
            return pids
        time.sleep(0.2)
    raise AssertionError("the runs did not start")


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def summaries(root, budget: int) -> list[dict]:
    out = []
    for run_id in IDS:
        paths = glob.glob(os.path.join(runs_dir(root), f"*{run_id.format(budget)}*", "summary.json"))
        out.append(json.load(open(paths[0])) if paths else {})
    return out


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_driver_stops_its_runs_with_checkpoints(signum, tmp_path):
    """As `kill -INT PID`, `timeout` or a process manager sends it: to the driver alone."""
    driver = start(tmp_path, "run", *LONG, "--jobs", "2")
    pids = wait_for_episodes(tmp_path, 1200)
    began = time.time()
    driver.send_signal(signum)
    out, err = driver.communicate(timeout=60)
    assert driver.returncode == 128 + signum, out + err
    assert time.time() - began < 30  # not the runs' remaining minutes
    assert "stopping: each running run checkpoints and stops" in out
    assert not any(alive(pid) for pid in pids)
    for summary in summaries(tmp_path, 1200):
        assert summary["status"] == "interrupted" and summary["episodes"] < 1200
    listing = sweep(tmp_path, "list", *LONG)
    assert listing.stdout.count("resumable") == 2


def test_a_signal_stops_the_sweep_when_the_reader_of_its_output_has_gone(tmp_path):
    """`sweep.py run ... | tee sweep.log` and Ctrl-C: the terminal's SIGINT ends tee as well, so the
    driver's "stopping" line meets a closed pipe. Before, the BrokenPipeError left the loop before the
    runs were told, the driver exited 0 and its pool went on starting runs unseen."""
    driver = start(tmp_path, "run", *LONG, "--jobs", "2")
    try:
        pids = wait_for_episodes(tmp_path, 1200)
        driver.stdout.close()  # the reader has gone
        began = time.time()
        driver.send_signal(signal.SIGINT)
        driver.wait(timeout=60)
        assert driver.returncode == 130
        assert time.time() - began < 30
        assert "Traceback" not in driver.stderr.read()
        assert not any(alive(pid) for pid in pids)
        for summary in summaries(tmp_path, 1200):
            assert summary["status"] == "interrupted" and summary["episodes"] < 1200
    finally:
        driver.kill()
        driver.wait(timeout=30)


def test_a_killed_driver_takes_its_runs_down_and_the_same_command_resumes_them(tmp_path):
    driver = start(tmp_path, "run", *LONG, "--jobs", "2")
    pids = wait_for_episodes(tmp_path, 1200)
    deadline = time.time() + 120
    while len(glob.glob(os.path.join(runs_dir(tmp_path), "*", "checkpoint.pt"))) < 2 and time.time() < deadline:
        time.sleep(0.2)  # each run's first checkpoint (every 100 episodes)
    driver.kill()
    driver.communicate(timeout=30)
    deadline = time.time() + 30
    while any(alive(pid) for pid in pids) and time.time() < deadline:
        time.sleep(0.2)
    assert not any(alive(pid) for pid in pids)  # no orphan goes on writing (and timing) its folder
    listing = sweep(tmp_path, "list", *LONG)  # from their last checkpoints
    assert listing.stdout.count("resumable") == 2 and "new" not in listing.stdout, listing.stdout


def test_a_failed_run_is_failed_with_its_reason_and_the_sweep_exits_nonzero(tmp_path):
    # a checkpoint that is not one: the run's --resume is a one-line error, exit 2
    run_dir = os.path.join(runs_dir(tmp_path), IDS[0].format(10))
    os.makedirs(run_dir)
    with open(os.path.join(run_dir, "checkpoint.pt"), "wb") as f:
        f.write(b"not a checkpoint")
    result = sweep(tmp_path, "run", *TINY, "--jobs", "2")
    assert result.returncode == 1, result.stdout + result.stderr
    assert f"{IDS[0].format(10)}: failed (exit 2)" in result.stdout and "1 finished, 1 failed" in result.stdout
    listing = sweep(tmp_path, "list", *TINY)
    line = next(line for line in listing.stdout.splitlines() if IDS[0].format(10) in line)
    assert line.startswith("failed") and "exit 2: error:" in line and "checkpoint" in line
    assert listing.stdout.count("finished") == 1


def test_two_sweeps_on_one_folder_run_each_run_once(tmp_path):
    first = start(tmp_path, "run", *LONG, "--jobs", "2")
    wait_for_episodes(tmp_path, 1200)
    second = sweep(tmp_path, "run", *LONG, "--jobs", "2", timeout=120)
    assert second.returncode == 1
    assert second.stdout.count("another process runs it") == 2 and "Traceback" not in second.stderr
    listing = sweep(tmp_path, "list", *LONG)
    assert listing.stdout.count("running") == 2
    first.send_signal(signal.SIGINT)
    first.communicate(timeout=60)
    # one folder per run, no stray one beside it, and one start per log
    assert sorted(d for d in os.listdir(runs_dir(tmp_path)) if os.path.isdir(os.path.join(runs_dir(tmp_path), d))) == sorted(
        run_id.format(1200) for run_id in IDS
    )
    for run_id in IDS:
        with open(os.path.join(runs_dir(tmp_path), run_id.format(1200) + ".log")) as f:
            assert f.read().count("run directory") == 1


@pytest.fixture(scope="module")
def finished_tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny")
    result = sweep(root, "run", *TINY, "--jobs", "2")
    assert result.returncode == 0, result.stdout + result.stderr
    return root


def copy_of(root, tmp_path):
    shutil.copytree(root, tmp_path / "copy")
    return tmp_path / "copy"


def test_collect_says_what_it_found(finished_tiny, tmp_path):
    root = copy_of(finished_tiny, tmp_path)
    nothing = sweep(root, "collect", "--experiments", "fig4_spread", "--seeds", "1", "--scale", "0.002")
    assert nothing.returncode == 1
    assert "found 0 of the 2 selected runs' folders" in nothing.stdout and "2 of 10 episodes" in nothing.stdout
    both = sweep(root, "collect", *TINY)
    assert both.returncode == 0 and "2 finished and collected, 0 not finished, 0 damaged" in both.stdout


@pytest.mark.parametrize(
    "damage, message",
    [
        (("summary.json", ""), "summary.json is not valid JSON"),
        (("summary.json", '{"status": "fini'), "summary.json is not valid JSON"),
        (("returns.csv", None), "returns.csv cannot be read"),
        (("returns.csv", ""), "returns.csv is empty"),
        (("returns.csv", "cut mid-line"), "returns.csv has a row cut short"),
        (("returns.csv", "cut at a line"), "returns.csv holds 5 episodes where summary.json says 10"),
    ],
)
def test_collect_reports_a_damaged_run_and_collects_the_other(finished_tiny, tmp_path, damage, message):
    root = copy_of(finished_tiny, tmp_path)
    name, content = damage
    path = os.path.join(runs_dir(root), IDS[0].format(10), name)
    if content is None:
        os.remove(path)
    elif content.startswith("cut"):
        lines = open(path).read().splitlines(keepends=True)
        text = "".join(lines[:6])
        open(path, "w").write(text[:-4] if content == "cut mid-line" else text)
    else:
        open(path, "w").write(content)
    result = sweep(root, "collect", *TINY)
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr
    assert f"damaged: {IDS[0].format(10)}: {message}" in result.stderr
    with open(os.path.join(str(root), "results", "runs.csv")) as f:
        assert [row["run_id"] for row in csv.DictReader(f)] == [IDS[1].format(10)]
    listing = sweep(root, "list", *TINY)
    assert listing.returncode == 0 and "Traceback" not in listing.stderr


def test_scalars_repeated_by_a_resume_are_collected_once(tmp_path):
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    from torch.utils.tensorboard import SummaryWriter

    import sweep as sweep_module

    run = sweep_module.Run("e", "maddpg.py", (), (), 1, 10, "MADDPG")
    run_dir = tmp_path / "run"
    for attempt in range(3):  # the run, then two resumes of one checkpoint at step 2
        writer = SummaryWriter(str(run_dir), filename_suffix=f".{attempt}")
        for step in range(2 if attempt < 2 else 0, 5):
            writer.add_scalar("charts/x", step * 10 + attempt, step)
        writer.close()
        time.sleep(1.1)  # event file names carry the second they were opened
    original = sweep_module.Run.run_dir
    try:
        sweep_module.Run.run_dir = property(lambda self: str(run_dir))
        points = sweep_module.read_scalars(run)
    finally:
        sweep_module.Run.run_dir = original
    assert [(p["step"], p["value"]) for p in points] == [(0, 2.0), (1, 12.0), (2, 22.0), (3, 32.0), (4, 42.0)]


def test_a_folder_that_cannot_be_renamed_is_one_line(finished_tiny, tmp_path, monkeypatch):
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import sweep as sweep_module

    root = copy_of(finished_tiny, tmp_path)
    monkeypatch.setattr(sweep_module, "SWEEP_DIR", runs_dir(root))
    run = sweep_module.experiments([1], 0.001)["fig4_spread"][0]
    os.rename(run.run_dir, os.path.join(runs_dir(root), f"simple_spread__{run.run_id}__1__123"))  # as a killed sweep leaves it

    def refuse(source, target):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(sweep_module.os, "rename", refuse)
    line = sweep_module.status_line(run)
    assert line.startswith("failed") and "cannot rename" in line and "Operation not permitted" in line
    assert sweep_module.status_or_failed(run) == "failed"


def test_list_into_a_closed_pipe_ends_quietly(finished_tiny):
    command = f"{sys.executable} {os.path.join(ROOT, 'benchmarks', 'sweep.py')} list --all | head -1"
    result = subprocess.run(
        command, shell=True, capture_output=True, text=True, env={**ENV, "SWEEP_ROOT": str(finished_tiny)}, timeout=60
    )
    assert result.returncode == 0 and "Traceback" not in result.stderr and "BrokenPipe" not in result.stderr


def test_a_run_without_its_event_file_is_damaged_and_keeps_its_committed_scalars(finished_tiny, tmp_path):
    import gzip

    root = copy_of(finished_tiny, tmp_path)
    first = sweep(root, "collect", *TINY, "--scalars")
    assert first.returncode == 0, first.stderr
    scalars_path = os.path.join(str(root), "results", "scalars.csv.gz")

    def rows_of(run_id):
        with gzip.open(scalars_path, "rt", newline="") as f:
            return [row for row in csv.DictReader(f) if row["run_id"] == run_id]

    before = rows_of(IDS[0].format(10))
    assert before
    for events in glob.glob(os.path.join(runs_dir(root), IDS[0].format(10), "events.out.tfevents.*")):
        os.remove(events)
    again = sweep(root, "collect", *TINY, "--scalars")
    assert again.returncode == 1 and "Traceback" not in again.stderr
    assert f"damaged: {IDS[0].format(10)}: no TensorBoard event file (events.out.tfevents.*)" in again.stderr
    assert "1 damaged" in again.stdout and rows_of(IDS[0].format(10)) == before


def test_an_interrupted_collect_leaves_the_results_as_they_were(finished_tiny, tmp_path, monkeypatch, capsys):
    """Ctrl-C while collect writes its third file (scalars.csv.gz): before the fix, runs.csv and
    curves.csv were already rewritten in place and scalars.csv.gz was left cut."""
    import gzip

    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import sweep as sweep_module

    root = copy_of(finished_tiny, tmp_path)
    assert sweep(root, "collect", *TINY, "--scalars").returncode == 0
    results = os.path.join(str(root), "results")
    before = {name: open(os.path.join(results, name), "rb").read() for name in os.listdir(results)}
    # --block 5 below: curves.csv gets other points than the committed ones, so an in-place write would show
    monkeypatch.setattr(sweep_module, "SWEEP_DIR", runs_dir(root))
    monkeypatch.setattr(sweep_module, "RESULTS_DIR", results)
    real_open = gzip.open

    def interrupted(path, mode="rb", *args, **kwargs):
        if "w" in mode:
            raise KeyboardInterrupt
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr(sweep_module.gzip, "open", interrupted)
    monkeypatch.setattr(sys, "argv", ["sweep.py", "collect", *TINY, "--scalars", "--block", "5"])
    with pytest.raises(SystemExit) as stopped:
        sweep_module.main()
    assert stopped.value.code == 130
    assert capsys.readouterr().err.strip() == f"collect interrupted: the results in {results} are as they were"
    assert {name: open(os.path.join(results, name), "rb").read() for name in os.listdir(results)} == before


@pytest.mark.parametrize(
    "args, message",
    [
        (["run", "--experiments", "fig4_spread", "--seeds", "-1"], "error: --seeds must be in [0, 4294957295], got -1"),
        (["run", "--experiments", "fig4_spread", "--scale", "0"], "error: --scale must be a finite number > 0"),
        (["run", "--experiments", "fig4_spread", "--scale", "-5"], "error: --scale must be a finite number > 0"),
        (["run", "--experiments", "fig4_spread", "--scale", "nan"], "error: --scale must be a finite number > 0"),
        (["list", "--experiments", "fig4_spread", "--scale", "inf"], "error: --scale must be a finite number > 0"),
        (["collect", "--experiments", "fig4_spread", "--block", "0"], "error: --block must be >= 1"),
        (["collect", "--experiments", "fig4_spread", "--block", "-5"], "error: --block must be >= 1"),
    ],
)
def test_the_sweeps_bad_arguments_are_one_line_before_anything_runs(tmp_path, args, message):
    result = sweep(tmp_path, *args, timeout=60)
    assert result.returncode == 2 and result.stderr.startswith(message) and result.stderr.count("\n") == 1, result.stderr
    assert not os.path.exists(tmp_path / "sweeps") and not os.path.exists(tmp_path / "results")


@pytest.mark.parametrize(
    "content, message",
    [
        ("", "it is empty"),
        ("experiment,label,run_id,seed\n", "it holds a header and no rows"),
        (
            "experiment,label,run_id,seed,final_return_agent\nfig4_spread,MADDPG,x,1,-14.2\nfig4_spread,MADDPG-PS,y,1",
            "line 3 has fewer fields than the header (a file cut short?)",
        ),
    ],
)
def test_stats_and_plots_refuse_a_damaged_runs_csv_and_rewrite_nothing(tmp_path, content, message):
    (tmp_path / "benchmarks" / "results").mkdir(parents=True)
    for name in ("stats.py", "plots.py"):
        shutil.copy(os.path.join(ROOT, "benchmarks", name), tmp_path / "benchmarks" / name)
    shutil.copy(os.path.join(ROOT, "mpe_utils.py"), tmp_path / "mpe_utils.py")
    results = tmp_path / "benchmarks" / "results"
    (results / "runs.csv").write_text(content)
    (results / "stats.md").write_text("the committed tables\n")
    (results / "gap.png").write_bytes(b"the committed figure")
    for script in ("stats.py", "plots.py"):
        done = subprocess.run(
            [sys.executable, str(tmp_path / "benchmarks" / script)], capture_output=True, text=True, env=ENV, timeout=120
        )
        assert done.returncode == 2, (script, done.stdout, done.stderr)
        assert done.stderr.startswith(f"error: {results / 'runs.csv'}: {message}; the committed outputs are left as they are")
        assert done.stderr.count("\n") == 1, done.stderr
    assert (results / "stats.md").read_text() == "the committed tables\n"
    assert (results / "gap.png").read_bytes() == b"the committed figure" and sorted(os.listdir(results)) == [
        "gap.png",
        "runs.csv",
        "stats.md",
    ]
