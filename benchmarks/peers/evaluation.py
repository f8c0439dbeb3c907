"""The project's noise-free evaluation for a peer's policy: maddpg.py's `evaluate` (its episode
seeds, its task metrics from mpe_utils) with the peer's own acting function, so that every
implementation in returns.py is evaluated on the same episodes and counted alike.

Imported by agilerl_maddpg.py and benchmarl_maddpg.py in their own venvs: numpy and mpe_utils only."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

EVALUATION_SEED_OFFSET = 10_000  # maddpg.py's: the evaluation's episodes are not the first training episodes


def evaluate(
    env: Any,
    act: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]],
    episodes: int,
    seed: int,
    env_id: str,
    max_cycles: int,
    action: str,
) -> dict:
    """`episodes` episodes of `env` (made with benchmark_data=True) with `act` (observations by agent
    -> actions by agent, without exploration noise): the mean return per agent and the task metrics."""
    import mpe_utils

    names = list(env.possible_agents)
    returns, metrics = np.zeros((episodes, len(names))), []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + EVALUATION_SEED_OFFSET + episode)
        totals: dict[str, float] = {}
        for _ in range(max_cycles):
            obs, rewards, terminations, truncations, infos = env.step(act(obs))
            returns[episode] += [rewards[name] for name in names]
            for key, value in mpe_utils.step_task_metrics(env_id, infos, names).items():
                totals[key] = totals.get(key, 0.0) + value
            if any(terminations.values()) or any(truncations.values()):
                break
        metrics.append(totals)
    return {
        "episodes": episodes,
        "action": action,
        "return_per_agent_mean": float(returns.mean()),
        "task_metrics": mpe_utils.summarize_task_metrics(env_id, metrics, max_cycles),
    }
