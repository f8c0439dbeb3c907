"""Parts of a policy evolution on their own (docs/speed.md, "Where a policy evolution's time goes").

    python benchmarks/parts_speed.py

Each pair runs alternately, 400 times, one torch thread; medians in microseconds:
  matmul    a 1024x64 by 64x64 product, the update's commonest (and its GFLOP/s);
  gather    a 1024-row minibatch from a full 1e6-row buffer of simple_spread N=3: the buffer's one
            gather of whole rows (maddpg.ReplayBuffer.sample) against five gathers, one per field
            (the buffer before issue 10), from arrays of the same sizes;
  share     one share of MADDPG-PS at N=5 (simple_spread's network sizes, all four networks):
            share_within_class_ against share_within_class_fast_.
Writes benchmarks/results/parts_speed.json.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time
from typing import Callable

import numpy as np
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
import maddpg  # noqa: E402
import maddpg_ps  # noqa: E402


def alternate(pair: dict[str, Callable[[], object]], repeats: int = 400) -> dict[str, float]:
    """Median microseconds of each callable, run in alternating order."""
    seconds: dict[str, list[float]] = {name: [] for name in pair}
    for round_ in range(repeats):
        for name in (list(pair) if round_ % 2 == 0 else list(pair)[::-1]):
            start = time.perf_counter()
            pair[name]()
            seconds[name].append(time.perf_counter() - start)
    return {name: statistics.median(values) * 1e6 for name, values in seconds.items()}


def main() -> None:
    torch.set_num_threads(1)
    result: dict = {"command": "python benchmarks/parts_speed.py", "date": time.strftime("%Y-%m-%d"),
                    "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(), "torch": torch.__version__}}
    hidden, weight = torch.randn(1024, 64), torch.randn(64, 64)
    result["matmul_us"] = alternate({"1024x64 @ 64x64": lambda: hidden @ weight})
    result["matmul_gflops"] = 2 * 1024 * 64 * 64 / result["matmul_us"]["1024x64 @ 64x64"] / 1e3
    print(f"matmul 1024x64 @ 64x64: {result['matmul_us']['1024x64 @ 64x64']:.0f} us, "
          f"{result['matmul_gflops']:.0f} GFLOP/s", flush=True)

    obs_dims, action_dims = [18] * 3, [5] * 3  # simple_spread N=3
    buffer = maddpg.ReplayBuffer(1_000_000, obs_dims, action_dims)
    buffer.rows.fill(1.0)  # every page resident, as in a full buffer
    buffer.size = buffer.capacity
    fields = [np.ones((buffer.capacity, c.stop - c.start), dtype=np.float32) for c in buffer.columns.values()]
    rng = np.random.default_rng(0)

    def five_gathers() -> list[torch.Tensor]:
        index = rng.integers(0, buffer.size, size=1024)
        return [torch.from_numpy(np.take(field, index, axis=0)) for field in fields]

    result["gather_us"] = alternate({"one gather": lambda: buffer.sample(1024, rng, torch.device("cpu")),
                                     "five gathers": five_gathers})
    print("minibatch from a full buffer: " + ", ".join(f"{k} {v:.0f} us" for k, v in result["gather_us"].items()),
          flush=True)
    del buffer, fields

    n, obs_dim, action_dim = 5, 30, 5  # simple_spread N=5
    torch.manual_seed(0)
    networks = {
        "actor": [maddpg_ps.Actor(obs_dim, action_dim, 64) for _ in range(n)],
        "critic": [maddpg_ps.Critic(n * obs_dim, n * action_dim, 64) for _ in range(n)],
        "target_actor": [maddpg_ps.Actor(obs_dim, action_dim, 64) for _ in range(n)],
        "target_critic": [maddpg_ps.Critic(n * obs_dim, n * action_dim, 64) for _ in range(n)],
    }
    kinds = tuple(networks)
    result["share_us"] = alternate({
        "share_within_class_": lambda: maddpg_ps.share_within_class_(networks, list(range(n)), 0, kinds, 0.95, 0.0, rng),
        "share_within_class_fast_": lambda: maddpg_ps.share_within_class_fast_(networks, list(range(n)), 0, kinds, 0.95,
                                                                               0.0, rng)})
    print("one share at N=5: " + ", ".join(f"{k} {v:.0f} us" for k, v in result["share_us"].items()), flush=True)
    path = os.path.join(ROOT, "benchmarks", "results", "parts_speed.json")
    with open(path, "w") as f:
        json.dump(result, f, indent=2)
    print(f"written {path}")


if __name__ == "__main__":
    main()
