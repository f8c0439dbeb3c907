"""benchmarks/peers: the window arithmetic and the renaming wrapper (project Python), and a short
AgileRL run where its virtual environment exists (AGILERL_PYTHON, default .venv-agilerl in the checkout)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks", "peers"))

import agilerl_maddpg  # noqa: E402  (imports agilerl only inside run())
import compare  # noqa: E402
import mpe_utils  # noqa: E402

AGILERL_PYTHON = compare.AGILERL_PYTHON  # $AGILERL_PYTHON, else <checkout>/.venv-agilerl/bin/python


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


@pytest.mark.unit
def test_missing_agilerl_python_is_one_line(tmp_path):
    missing = str(tmp_path / "no-venv" / "bin" / "python")
    out = subprocess.run(
        [sys.executable, os.path.join(ROOT, "benchmarks", "peers", "compare.py"), "--kinds", "agilerl"],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "AGILERL_PYTHON": missing},
    )
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr == (
        f"error: no AgileRL python at {missing} (--agilerl-python or AGILERL_PYTHON; "
        "benchmarks/peers/README.md makes the venv)\n"
    )
