"""benchmarks/speed.py's arithmetic and its in-process env timer, and benchmarks/timing.py's
protocol (no timing is asserted: speed targets live in the benchmarks, not in tests)."""

import argparse
import os
import sys

import pytest

from helpers import ROOT

sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
import speed  # noqa: E402


@pytest.mark.slow
def test_buffer_row_bytes_by_hand():
    # simple_spread, N agents: each observes its velocity and position (4), N landmarks (2N) and the
    # other agents' positions and messages (4 (N - 1)): 6N floats; actions 5 each; float32 row:
    # obs and next obs of all agents, actions, rewards, terminated
    for n in (2, 3, 10):
        assert speed.buffer_row_bytes("simple_spread", n, 25) == 4 * (2 * n * 6 * n + 5 * n + n + 1)
    assert speed.buffer_row_bytes("simple_spread", 3, 25) == 508


@pytest.mark.slow
def test_timed_run_reports_its_env_seconds_within_its_wall_time():
    args = argparse.Namespace(env="simple_spread", learning_starts=50, max_cycles=25, episodes=4)
    timed = speed.run_script(args, "maddpg.py", 2, [], time_env=True)
    plain = speed.run_script(args, "maddpg.py", 2, [])
    assert "env_seconds" in timed and "env_seconds" not in plain
    # learning ran (once: at step 100, the first multiple of 100 with 50 transitions stored), and
    # the env's own time is part of the run's
    assert timed["policy_evolutions"] == plain["policy_evolutions"] == 1
    assert 0 < timed["env_seconds"] < timed["wall_seconds"] - timed["policy_evolution_seconds"]
    assert timed["peak_rss_bytes"] > 100 * 2**20  # torch alone is more than 100 MB resident


@pytest.mark.unit
def test_timing_rounds_alternate_and_ratios_stay_within_a_round():
    import timing

    assert list(timing.alternating_rounds(["a", "b", "c"], 3)) == [
        (0, ["a", "b", "c"]),
        (1, ["c", "b", "a"]),
        (2, ["a", "b", "c"]),
    ]
    # round by round: 2/1, 6/3, 4/4; their median and range (not a ratio of medians: 4/3)
    assert timing.ratios([2.0, 6.0, 4.0], [1.0, 3.0, 4.0]) == [2.0, 2.0, 1.0]
    assert timing.median_range([2.0, 2.0, 1.0]) == {"median": 2.0, "low": 1.0, "high": 2.0}
    with pytest.raises(ValueError, match="not one per round"):
        timing.ratios([1.0, 2.0], [1.0])
    assert timing.one_thread_env({"PATH": "/bin", "OMP_NUM_THREADS": "8"}) == {
        "PATH": "/bin",
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
    }


@pytest.mark.unit
def test_machine_stamp_names_the_machine_and_the_commit():
    import timing

    stamp = timing.machine_stamp()
    assert {"cpu_model", "cpu_count", "python", "torch", "numpy", "commit", "dirty"} <= set(stamp)
    assert stamp["cpu_count"] >= 1 and stamp["torch"] != "not installed" and stamp["numpy"] != "not installed"
    assert stamp["commit"] is None or (len(stamp["commit"]) == 40 and isinstance(stamp["dirty"], bool))
