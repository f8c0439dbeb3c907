"""benchmarks/peers: the window arithmetic and the renaming wrapper (project Python), and a short
AgileRL run where its virtual environment exists (AGILERL_PYTHON, default .venv-agilerl in the checkout)."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks", "peers"))

import agilerl_maddpg  # noqa: E402  (imports agilerl only inside run())
import compare  # noqa: E402
import mpe_utils  # noqa: E402

AGILERL_PYTHON = compare.AGILERL_PYTHON  # $AGILERL_PYTHON, else <checkout>/.venv-agilerl/bin/python
BENCHMARL_PYTHON = os.environ.get("BENCHMARL_PYTHON") or os.path.join(ROOT, ".venv-benchmarl", "bin", "python")


@pytest.mark.unit
def test_evolutions_in_the_window_match_maddpg_py():
    # maddpg.py evolves at steps 25600, 25700, ...: the first is the warm-up's last step
    assert compare.evolutions_between(1, 25600, 25600, 100) == 1
    assert compare.evolutions_between(25601, 50600, 25600, 100) == 250
    assert compare.evolutions_between(1, 1025, 1024, 100) == 0  # the first, at step 1100, is in the window
    assert compare.evolutions_between(1026, 3525, 1024, 100) == 25
    assert compare.evolutions_between(1, 500, 1024, 100) == 0


@pytest.mark.unit
def test_renamed_agents_only_change_the_keys():
    plain = mpe_utils.make_env("simple_spread", {"n_agents": 3}, 25)
    renamed = agilerl_maddpg.RenamedAgents(
        mpe_utils.make_env("simple_spread", {"n_agents": 3}, 25), ["agent0", "agent1", "agent2"]
    )
    obs_a, _ = plain.reset(seed=3)
    obs_b, _ = renamed.reset(seed=3)
    assert list(obs_b) == ["agent0", "agent1", "agent2"]
    assert renamed.action_space("agent1") == plain.action_space("agent_1")
    action = np.full(5, 0.5, dtype=np.float32)
    out_a = plain.step({name: action for name in plain.possible_agents})
    out_b = renamed.step({name: action for name in renamed.possible_agents})
    for a, b in zip(out_a[:4], out_b[:4]):
        assert [np.asarray(v).tolist() for v in a.values()] == [np.asarray(v).tolist() for v in b.values()]


@pytest.mark.skipif(not os.path.exists(AGILERL_PYTHON), reason=f"no AgileRL venv at {AGILERL_PYTHON}")
@pytest.mark.slow
def test_agilerl_run_learns_in_its_window(tmp_path):
    out = subprocess.run(
        [
            AGILERL_PYTHON,
            os.path.join(ROOT, "benchmarks", "peers", "agilerl_maddpg.py"),
            "--episodes",
            "4",
            "--learning-starts",
            "100",
            "--batch-size",
            "32",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["warmup_episodes"] == 4 and result["episodes"] == 4 and result["env_steps"] == 200
    # learn calls at steps 101 and 201 (AgileRL checks idx_step % 100 before counting the step): 101 only
    assert result["learn_calls"] == 1 and result["first_learn_at_env_step"] == 101
    assert result["networks"] == "per agent"


@pytest.mark.skipif(not os.path.exists(BENCHMARL_PYTHON), reason=f"no BenchMARL venv at {BENCHMARL_PYTHON}")
@pytest.mark.slow
def test_benchmarl_run_records_every_episode_and_evaluates_on_the_projects_env(tmp_path):
    out = subprocess.run(
        [
            BENCHMARL_PYTHON,
            os.path.join(ROOT, "benchmarks", "peers", "benchmarl_maddpg.py"),
            *("--episodes", "40", "--learning-starts", "200", "--batch-size", "64", "--eval-episodes", "3"),
            *("--work-dir", str(tmp_path / "work")),
        ],
        capture_output=True,
        text=True,
        timeout=400,
        cwd=tmp_path,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    # 40 episodes of 25 steps: 1000 frames, collected 100 at a time; one return per episode, in time order
    assert result["episodes"] == 40 and len(result["returns"]) == 40 and len(result["return_seconds"]) == 40
    assert all(-200 < value < 0 for value in result["returns"])  # simple_spread pays distances: always negative
    assert result["return_seconds"] == sorted(result["return_seconds"]) and result["seconds"] > 0
    assert result["final_return_agent"] == pytest.approx(np.mean(result["returns"]))
    assert result["settings"]["share_policy_params"] is False and result["settings"]["off_policy_train_batch_size"] == 64
    # BenchMARL learns after every batch of 100 frames, the random-action ones included: 10 steps, the first
    # at frame 100, not after --learning-starts 200 (benchmarks/peers/README.md, "How BenchMARL's MADDPG differs")
    assert (result["learn_steps"], result["first_learn_at_frame"]) == (10, 100)
    evaluation = result["evaluation"]
    assert evaluation["episodes"] == 3 and set(evaluation["task_metrics"]) == {
        "collisions_per_episode",
        "mean_min_dist_sum_per_step",
        "mean_occupied_landmarks_per_step",
    }


@pytest.mark.unit
@pytest.mark.parametrize("peer, name", [("agilerl", "AgileRL"), ("benchmarl", "BenchMARL")])
def test_a_missing_peer_python_is_one_line(peer, name, tmp_path):
    missing = str(tmp_path / "no-venv" / "bin" / "python")
    out = subprocess.run(
        [sys.executable, os.path.join(ROOT, "benchmarks", "peers", "compare.py"), "--kinds", peer],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, f"{peer.upper()}_PYTHON": missing},
    )
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr == (
        f"error: no {name} python at {missing} (--{peer}-python or {peer.upper()}_PYTHON; "
        "benchmarks/peers/README.md makes the venv)\n"
    )


@pytest.mark.unit
def test_benchmarl_window_counts_the_batches_handed_over_inside_it():
    # 4 batches of 4 episodes; the warm-up is the first 8 episodes (2 batches), the window the next 8
    result = {
        "return_seconds": [1.0] * 4 + [2.0] * 4 + [4.0] * 4 + [7.0] * 4,
        "batch_seconds": [1.0, 2.0, 4.0, 7.0],
        "train_end_seconds": [1.5, 2.25, 4.5, 7.5],
    }
    window = compare.benchmarl_window(result, 8, 16)
    # from the end of episode 8 (2.0 s) to the end of episode 16 (7.0 s); the batches handed over at
    # 2.0 and 4.0 learn inside it (0.25 + 0.5 s), the last one's learning comes after its end
    assert window == {"wall_seconds": 5.0, "learn_seconds": 0.75, "learn_calls": 2}
    with pytest.raises(ValueError, match="recorded 16 episodes, expected 20"):
        compare.benchmarl_window(result, 8, 20)


@pytest.mark.unit
def test_a_benchmarl_window_off_its_batches_is_one_line():
    script = os.path.join(ROOT, "benchmarks", "peers", "compare.py")
    out = subprocess.run(
        [sys.executable, script, "--kinds", "benchmarl", "--benchmarl-python", sys.executable, "--episodes", "3"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.splitlines()[-1] == (
        "compare.py: error: benchmarl times whole batches of 100 frames: --warmup-episodes and "
        "--warmup-episodes + --episodes, times --max-cycles, must be multiples of 100"
    )


import returns as peer_returns  # noqa: E402


@pytest.mark.unit
def test_the_return_runs_rotate_their_order_per_seed():
    args = peer_returns.argparse.Namespace(implementations=["maddpg", "agilerl", "benchmarl"], seeds=[1, 2, 3, 4])
    order = peer_returns.planned(args)
    assert order[:3] == [("maddpg", 1), ("agilerl", 1), ("benchmarl", 1)]
    assert order[3:6] == [("agilerl", 2), ("benchmarl", 2), ("maddpg", 2)]
    assert order[6:9] == [("benchmarl", 3), ("maddpg", 3), ("agilerl", 3)]
    assert order[9] == ("maddpg", 4) and len(order) == 12
    # a second lane's seeds keep their own rotation
    lane = peer_returns.planned(
        peer_returns.argparse.Namespace(implementations=["maddpg", "agilerl", "benchmarl"], seeds=[2, 4])
    )
    assert lane == order[3:6] + order[9:12]


@pytest.mark.slow
def test_return_runs_collect_into_the_committed_columns_and_a_welch_table(tmp_path):
    """maddpg.py's run as the runner reads it, then synthetic peers: the CSV's columns, the 100-episode
    curves, and the table's Welch interval against maddpg.py (scipy's, recomputed here)."""
    from scipy import stats

    root, results = tmp_path / "runs", tmp_path / "results"
    root.mkdir(), results.mkdir()
    args = peer_returns.argparse.Namespace(episodes=200, root=str(root), agilerl_python=None, benchmarl_python=None)
    began = time.perf_counter()
    read = peer_returns.one_run("maddpg", 3, args)  # the runner's own path: maddpg.py in a subprocess, then its folder
    wall = time.perf_counter() - began
    assert read["episodes"] == 200 and len(read["returns"]) == 200
    assert set(read["evaluation"]["task_metrics"]) == set(peer_returns.METRICS)
    # the child's CPU seconds: more than its training (one thread, never idle), less than the wall time
    # around it on two cores (one torch thread)
    assert read["seconds"] * 0.5 < read["cpu_seconds_per_1000_episodes"] * 0.2 < 1.2 * wall, read
    assert read["process_seconds"] <= wall and len(read["load_average_1min"]) == 2
    finals = {"maddpg": [-20.0, -21.0, -19.5], "agilerl": [-23.0, -22.0, -24.5]}
    for name, values in finals.items():
        for seed, final in enumerate(values, 1):
            run = {
                "implementation": name, "seed": seed, "episodes": 200, "final_return_agent": final,
                "seconds_per_1000_episodes": 10.0 * (1 if name == "maddpg" else 4 + seed), "returns": [final] * 200,
                "cpu_seconds_per_1000_episodes": 9.0 * (1 if name == "maddpg" else 2 + seed), "load_average_1min": [1.0, 2.5],
                "process_seconds": 0.2 * 10.0 * (1 if name == "maddpg" else 4 + seed) + 1.0,
                "return_seconds": [0.05 * k for k in range(1, 201)], "commit": "abc", "machine": "test",
                "finished_at": "now", "evaluation": {"return_per_agent_mean": final, "task_metrics": read["evaluation"]["task_metrics"]},
            }  # fmt: skip
            (root / f"{name}_s{seed}.json").write_text(json.dumps(run))
    argv = ["--root", str(root), "--results", str(results)]
    for action in ("collect", "report"):
        out = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "peers", "returns.py"), action, *argv],
                             capture_output=True, text=True, timeout=120)  # fmt: skip
        assert out.returncode == 0, out.stderr
    with open(results / "peers_return.csv") as f:
        rows = list(peer_returns.csv.DictReader(f))
    assert {
        "implementation",
        "seed",
        "episodes",
        "final_return_agent",
        "seconds_per_1000_episodes",
        "cpu_seconds_per_1000_episodes",
    } <= set(rows[0])
    assert len(rows) == 6
    with open(results / "peers_curves.csv") as f:
        curves = list(peer_returns.csv.DictReader(f))
    assert len(curves) == 6 * 2  # a point per 100 episodes per run
    # maddpg.py seed 1 at episode 100: 5.0 wall seconds; its CPU share 1.8 s of CPU over 3.0 s of process
    first = curves[[row["implementation"] for row in curves].index("maddpg")]
    assert (first["episode"], float(first["seconds"]), float(first["cpu_seconds"])) == ("100", 5.0, pytest.approx(3.0))
    table = (results / "peers_return.md").read_text()
    test = stats.ttest_ind(finals["agilerl"], finals["maddpg"], equal_var=False)
    low, high = test.confidence_interval(0.95)
    assert f"-3.00 [{low:+.2f}, {high:+.2f}], p = {test.pvalue:.3f}" in table, table
    assert "| 6.00 (5.00-7.00) |" in table  # wall-time ratios per seed: 5, 6, 7
    assert "| 4.00 (3.00-5.00) |" in table  # CPU-time ratios per seed: 3, 4, 5
    assert (results / "peers_return.png").stat().st_size > 0


def synthetic_run(name: str, seed: int, final: float, episodes: int = 200) -> dict:
    metrics = {key: 1.0 for key in peer_returns.METRICS}
    return {
        "implementation": name, "seed": seed, "episodes": episodes, "final_return_agent": final,
        "seconds_per_1000_episodes": 10.0, "cpu_seconds_per_1000_episodes": 9.0, "load_average_1min": [1.0, 1.0],
        "process_seconds": 3.0, "returns": [final] * episodes, "return_seconds": [0.01 * k for k in range(1, episodes + 1)],
        "commit": "abc", "machine": "test", "finished_at": "now",
        "evaluation": {"return_per_agent_mean": final, "task_metrics": metrics},
    }  # fmt: skip


@pytest.mark.unit
def test_collect_keeps_the_committed_runs_of_other_sessions_and_run_skips_them(tmp_path, capsys):
    """A session's machine is gone with its JSONs: collecting the next session's runs must keep the
    rows (and curves) already committed, replace only the runs collected again, and `run`/`list` must
    not run again what peers_return.csv holds."""
    results = tmp_path / "results"
    results.mkdir()
    earlier, later = tmp_path / "earlier", tmp_path / "later"
    for root, runs in (
        (earlier, [("maddpg", 1, -15.0), ("agilerl", 1, -21.0)]),
        (later, [("maddpg", 1, -16.0), ("benchmarl", 2, -18.0)]),
    ):
        root.mkdir()
        for name, seed, final in runs:
            (root / f"{name}_s{seed}.json").write_text(json.dumps(synthetic_run(name, seed, final)))
    for root in (earlier, later):
        peer_returns.cmd_collect(peer_returns.argparse.Namespace(root=str(root), results=str(results)))
    with open(results / "peers_return.csv") as f:
        rows = [
            (row["implementation"], row["seed"], float(row["final_return_agent"])) for row in peer_returns.csv.DictReader(f)
        ]
    # agilerl seed 1 kept from the earlier session; maddpg seed 1 replaced by its run collected now; sorted
    assert rows == [("maddpg", "1", -16.0), ("agilerl", "1", -21.0), ("benchmarl", "2", -18.0)]
    with open(results / "peers_curves.csv") as f:
        curves = [(row["implementation"], row["seed"], row["episode"]) for row in peer_returns.csv.DictReader(f)]
    assert curves == [(name, seed, str(e)) for name, seed, _ in rows for e in (100, 200)]
    capsys.readouterr()  # collect's own lines
    empty = tmp_path / "new_machine"
    args = peer_returns.argparse.Namespace(
        implementations=["maddpg", "agilerl"], seeds=[1, 2], root=str(empty), results=str(results)
    )
    peer_returns.cmd_list(args)
    listed = capsys.readouterr().out.splitlines()
    assert [line.split(": ")[1] for line in listed] == ["collected", "collected", "to run", "to run"], listed
