"""MADDPG and MADDPG-PS learn: after a short training on simple_spread, the noise-free policy
beats uniformly random actions on the same evaluation episodes by a margin chance cannot explain."""

import numpy as np
import pytest

import mpe_utils
from helpers import SCRIPTS, only_run_dir, run, summary_of

pytestmark = pytest.mark.slow
# 400 paired episodes: with 100, correct code failed t > 5 in 4 of 24 runs (seeds 1-6, both scripts,
# with the reference's random stream and with a kit copy's), all maddpg_ps.py; with 400 the least t
# was 9.99 and the least gain 3.54 (benchmarks/results/learning_check_power.json, the paper's reading).
# maddpg_ps.py now trains the card's command on its defaults, what students run and the kit grades:
# 0 false fails in 12 runs, least t 8.04 and least gain 2.88 (benchmarks/results/learning_check_power_default.json,
# benchmarks/learning_check_power.py). The evaluation is noise-free and cheap; the bars stay.
EVAL_EPISODES = 400
# Faster than the defaults so that the test takes ~40 s: updates every 25 steps on 256 samples.
# MADDPG-PS updates one agent of the three per policy evolution, so it gets 1500 episodes.
EPISODES = {"maddpg.py": "1000", "maddpg_ps.py": "1500"}
BUDGET = [
    "--env",
    "simple_spread",
    "--learning-starts",
    "2000",
    "--batch-size",
    "256",
    "--train-every",
    "25",
    "--print-every",
    "250",
    "--save-model",
    "--eval-episodes",
    str(EVAL_EPISODES),
]


def random_policy_returns(seed: int) -> np.ndarray:
    """Per-episode return per agent of uniform random actions, on the evaluation's episode seeds."""
    env = mpe_utils.make_env("simple_spread", {})
    names = env.possible_agents
    rng = np.random.default_rng(0)
    returns = []
    for episode in range(EVAL_EPISODES):
        env.reset(seed=seed + episode)
        total = 0.0
        for _ in range(25):
            _, rewards, _, _, _ = env.step({n: rng.random(5, dtype=np.float32) for n in names})
            total += sum(rewards.values()) / len(names)
        returns.append(total)
    return np.array(returns)


@pytest.mark.parametrize("script", SCRIPTS)
def test_trained_policy_beats_random(script, tmp_path):
    # the card's command on the script's defaults (--share-optimizer-state, --critic-slots auto: aligned on simple_spread)
    extra = ["--share-every", "100", "--alpha", "0.95"] if script == "maddpg_ps.py" else []
    result = run(script, *BUDGET, "--total-episodes", EPISODES[script], *extra, output_dir=tmp_path, timeout=400)
    assert result.returncode == 0, result.stderr
    evaluation = summary_of(only_run_dir(tmp_path))["evaluation"]
    trained = np.array(evaluation["return_per_episode"])
    random_returns = random_policy_returns(seed=1 + 10_000)  # evaluate() uses seed + 10000 + episode
    # paired on the same start states: the mean gain, and its t statistic (t > 5: p < 1e-5 by chance)
    gain = trained - random_returns
    t_statistic = gain.mean() / (gain.std(ddof=1) / np.sqrt(EVAL_EPISODES))
    assert gain.mean() > 2.0 and t_statistic > 5.0, (trained.mean(), random_returns.mean(), t_statistic)
