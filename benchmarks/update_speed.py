"""The policy evolution alone: maddpg.py's update as it is (eager) against torch.compile of it.

Issue 10.2 asks whether torch.compile on the CPU pays for itself over a default run. This builds
the networks of simple_spread with N agents as maddpg.py does, fills a replay buffer with 30000
random transitions, and times policy evolutions in alternating blocks (eager, compiled, eager, ...),
each on its own copy of the same networks and optimizers, one torch thread. It reports the median
milliseconds per agent update of each, the compile time (the first compiled call), the break-even
against a default run (60000 episodes of 25 steps, one evolution every 100 steps), and whether the
compiled update gives the eager numbers and is deterministic (two compiled copies from the same
state, the same minibatches).

    python benchmarks/update_speed.py --n-agents 3 --blocks 10 --block-evolutions 20

    python benchmarks/update_speed.py --n-agents 3 --pauses 0 0.5 2 5 20 100 --no-compile --tag n3_pauses

--pauses: one agent update right after a busy-wait of each length (milliseconds, in turn, 40
times each; the first 5 rounds dropped), which touches no memory: how fast the update cools.

Writes benchmarks/results/update_speed_n<N>.json. The updates measured here run back to back, on
warm caches; in a run, the first after the environment's 100 steps costs more (docs/speed.md).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import statistics
import sys
import time

import numpy as np
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
import maddpg  # noqa: E402
import mpe_utils  # noqa: E402


def build(n_agents: int, seed: int) -> dict:
    """Networks, optimizers and a filled buffer, laid out as maddpg.train lays them out."""
    args = maddpg.Args(n_agents=n_agents)
    specs = mpe_utils.agent_specs(mpe_utils.make_env("simple_spread", {"n_agents": n_agents}, args.max_cycles))
    obs_dims, action_dims = [s.obs_dim for s in specs], [s.action_dim for s in specs]
    torch.manual_seed(seed)
    networks = {
        "actor": [maddpg.Actor(d, a, args.hidden_dim) for d, a in zip(obs_dims, action_dims)],
        "critic": [maddpg.Critic(sum(obs_dims), sum(action_dims), args.hidden_dim) for _ in specs],
        "target_actor": [maddpg.Actor(d, a, args.hidden_dim) for d, a in zip(obs_dims, action_dims)],
        "target_critic": [maddpg.Critic(sum(obs_dims), sum(action_dims), args.hidden_dim) for _ in specs],
    }
    optimizers = {kind: [torch.optim.Adam(m.parameters(), lr=args.learning_rate, fused=True) for m in networks[kind]]
                  for kind in ("actor", "critic")}
    buffer = maddpg.ReplayBuffer(100_000, obs_dims, action_dims)
    rng = np.random.default_rng(seed)
    for _ in range(30_000):
        buffer.add(rng.random(sum(obs_dims), dtype=np.float32), rng.random(sum(action_dims), dtype=np.float32),
                   -rng.random(n_agents, dtype=np.float32), rng.random(sum(obs_dims), dtype=np.float32), False)
    return {"args": args, "networks": networks, "optimizers": optimizers, "buffer": buffer,
            "layout": (maddpg.slices_of(obs_dims), maddpg.slices_of(action_dims), [s.action_parts for s in specs])}


def copy_of(setup: dict) -> dict:
    """The same networks and optimizer states, with optimizers bound to the copied parameters."""
    networks = copy.deepcopy(setup["networks"])
    optimizers = {}
    for kind, originals in setup["optimizers"].items():
        optimizers[kind] = []
        for module, original in zip(networks[kind], originals):
            optimizer = torch.optim.Adam(module.parameters(), lr=setup["args"].learning_rate, fused=True)
            optimizer.load_state_dict(original.state_dict())
            optimizers[kind].append(optimizer)
    return {**setup, "networks": networks, "optimizers": optimizers}


def evolve(setup: dict, update, minibatch_rng: np.random.Generator, evolutions: int) -> float:
    """`evolutions` policy evolutions of maddpg.policy_evolution with `update` as its agent update."""
    maddpg.update_agent = update
    obs_slices, action_slices, action_parts = setup["layout"]
    start = time.perf_counter()
    for _ in range(evolutions):
        maddpg.policy_evolution(setup["buffer"], setup["networks"], setup["optimizers"], obs_slices, action_slices,
                                action_parts, minibatch_rng, setup["args"], torch.device("cpu"))
    return time.perf_counter() - start


def parameters_of(setup: dict) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for kind in ("actor", "critic") for m in setup["networks"][kind]
                      for p in m.parameters()])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n-agents", type=int, default=3)
    parser.add_argument("--blocks", type=int, default=10, help="alternating blocks per variant")
    parser.add_argument("--block-evolutions", type=int, default=20, help="policy evolutions per block")
    parser.add_argument("--no-compile", action="store_true", help="time the eager update only")
    parser.add_argument("--pauses", type=float, nargs="*", default=[], help="ms of busy-wait before one update")
    parser.add_argument("--tag", default=None, help="results file: benchmarks/results/update_speed_<tag>.json")
    args = parser.parse_args()
    if min(args.n_agents, args.blocks, args.block_evolutions) < 1:
        parser.error("--n-agents, --blocks and --block-evolutions must be >= 1")
    torch.set_num_threads(1)
    eager_update = maddpg.update_agent
    setup = build(args.n_agents, seed=0)
    variants = {"eager": (copy_of(setup), eager_update, np.random.default_rng(1))}
    result: dict = {"command": " ".join(["python", "benchmarks/update_speed.py", *sys.argv[1:]]),
                    "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                                "python": platform.python_version(), "torch": torch.__version__},
                    "date": time.strftime("%Y-%m-%d"), "n_agents": args.n_agents}
    if not args.no_compile:
        # every agent's modules, in every copy, are a compiled entry of their own: keep them all
        for limit in ("cache_size_limit", "recompile_limit"):
            if hasattr(torch._dynamo.config, limit):
                setattr(torch._dynamo.config, limit, 256)
        compiled_update = torch.compile(eager_update)
        twin = copy_of(setup)
        variants["compiled"] = (copy_of(setup), compiled_update, np.random.default_rng(1))
        # the first call compiles (once per agent: each agent's modules are other objects)
        result["compile_seconds"] = evolve(variants["compiled"][0], compiled_update, variants["compiled"][2], 1)
        print(f"compile (first evolution): {result['compile_seconds']:.1f} s", flush=True)
        evolve(variants["eager"][0], eager_update, variants["eager"][2], 1)  # the same state for both
        # numbers: eager and compiled after the same 10 evolutions, and a second compiled copy
        check_eager, check_a, check_b = copy_of(setup), copy_of(setup), twin
        for state, update in ((check_eager, eager_update), (check_a, compiled_update), (check_b, compiled_update)):
            torch.manual_seed(123)  # the same Gumbel noise stream for each
            evolve(state, update, np.random.default_rng(9), 10)
        result["compiled_max_abs_difference_to_eager"] = float((parameters_of(check_a) - parameters_of(check_eager)).abs().max())
        result["compiled_deterministic"] = bool(torch.equal(parameters_of(check_a), parameters_of(check_b)))
    per_update = {name: [] for name in variants}
    for block in range(args.blocks):
        names = list(variants) if block % 2 == 0 else list(variants)[::-1]
        for name in names:
            state, update, rng = variants[name]
            seconds = evolve(state, update, rng, args.block_evolutions)
            per_update[name].append(seconds / args.block_evolutions / args.n_agents * 1000)
    maddpg.update_agent = eager_update
    if args.pauses:
        state = variants["eager"][0]
        obs_slices, action_slices, action_parts = state["layout"]
        after_pause: dict[float, list[float]] = {pause: [] for pause in args.pauses}
        for round_ in range(40):
            for pause in args.pauses:
                start = time.perf_counter()
                while time.perf_counter() - start < pause / 1000:
                    pass
                start = time.perf_counter()
                batch = state["buffer"].sample(state["args"].batch_size, variants["eager"][2], torch.device("cpu"))
                eager_update(0, batch, state["networks"]["actor"], state["networks"]["critic"],
                             state["networks"]["target_actor"], state["networks"]["target_critic"],
                             state["optimizers"]["actor"], state["optimizers"]["critic"], obs_slices, action_slices,
                             action_parts, state["args"])
                if round_ >= 5:
                    after_pause[pause].append((time.perf_counter() - start) * 1000)
        result["ms_per_update_after_pause"] = {str(pause): statistics.median(v) for pause, v in after_pause.items()}
        for pause, values in after_pause.items():
            print(f"after a {pause:6.1f} ms busy-wait: {statistics.median(values):.2f} ms per agent update (median)")
    for name, values in per_update.items():
        result[f"{name}_ms_per_agent_update"] = {"median": statistics.median(values), "low": min(values),
                                                 "high": max(values), "blocks": values}
        print(f"{name:9s} {statistics.median(values):.3f} ms per agent update (median of {len(values)} blocks; "
              f"{min(values):.3f}-{max(values):.3f})", flush=True)
    if "compiled" in variants:
        saved = result["eager_ms_per_agent_update"]["median"] - result["compiled_ms_per_agent_update"]["median"]
        updates = 60000 * 25 // 100 * args.n_agents  # a default run's agent updates
        result["default_run_seconds_saved_net_of_compile"] = saved / 1000 * updates - result["compile_seconds"]
        print(f"over a default run ({updates} agent updates): {result['default_run_seconds_saved_net_of_compile']:+.0f} s "
              f"saved net of compiling; compiled = eager numbers: max |difference| "
              f"{result['compiled_max_abs_difference_to_eager']:.2e}; deterministic: {result['compiled_deterministic']}")
    path = os.path.join(ROOT, "benchmarks", "results", f"update_speed_{args.tag or f'n{args.n_agents}'}.json")
    with open(path, "w") as f:
        json.dump(result, f, indent=2)
    print(f"written {path}")


if __name__ == "__main__":
    main()
