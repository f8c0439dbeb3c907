"""AgileRL's MADDPG on the mpe2 env maddpg.py trains on, with maddpg.py's settings, timed.

Run it with the Python of the AgileRL virtual environment (benchmarks/peers/README.md), never the
project's: agilerl 2.58 needs pettingzoo<1.27 and brings its own dependencies.

    .venv-agilerl/bin/python benchmarks/peers/agilerl_maddpg.py --episodes 1000   # or $AGILERL_PYTHON

What it runs is AgileRL's own single-agent-population path without evolution: one MADDPG object,
AgileRL's ReplayBuffer, Sampler, MultiAgentTransition and PzDummyVecEnv, and the inner loop of
agilerl.training.train_multi_agent_off_policy (get_action, step, add, learn every learn_step steps
once learning_delay transitions are stored, reset the OU noise at the end of an episode); no
mutation, no tournament, no evaluation episodes, no logging. The settings are maddpg.py's
defaults: batch 1024, lr 1e-2 for actor and critic, gamma 0.95, tau 0.01, learn every 100 env
steps, learning from 25600 stored transitions, buffer 1e6, 64-unit layers, one torch thread, CPU;
the env is mpe_utils.make_env (mpe2 simple_spread_v3, continuous actions, 25 steps), the same
backend as maddpg.py's (--env-backend).

Networks: AgileRL's net_config with 64 units everywhere, without its default LayerNorm
(--layer-norm puts it back). AgileRL's actor is an encoder MLP plus a head MLP, each with at
least one hidden layer, so its actor has three hidden layers (obs-64-64-64-act, tanh) against
two in maddpg.py; its critic is obs-64, then [64, all actions]-64-1 (two hidden layers, the
actions enter at the second). AgileRL groups agents whose ids share a prefix (agent_0, agent_1,
agent_2 -> "agent") into ONE actor and critic; by default the agents are renamed here (agent0,
agent1, ...) so that each gets its own networks, as in MADDPG and maddpg.py. --grouped keeps
AgileRL's grouping.

Timing: `--warmup-episodes` episodes (default: until --learning-starts transitions are stored,
1024 episodes of 25 steps) run first; the next `--episodes` episodes are the measured window,
which therefore has learning on all the way (250 learn calls per 1000 episodes). The time of the
learn calls (sampling included) inside the window is reported on its own. The last stdout line is
one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from importlib import metadata

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


class RenamedAgents:
    """A parallel env whose agents are called by other names: AgileRL shares one actor and one
    critic among agents whose ids share a prefix before `_`; renaming agent_0 to agent0 gives
    each agent its own networks. Only the dict keys change."""

    def __init__(self, env, names: list[str]):
        self.env = env
        self.possible_agents = list(names)
        self.agents = list(names)
        self.to_env = dict(zip(names, env.possible_agents))
        self.from_env = dict(zip(env.possible_agents, names))
        self.render_mode = getattr(env, "render_mode", None)
        self.metadata = getattr(env, "metadata", {})

    def observation_space(self, agent: str):
        return self.env.observation_space(self.to_env[agent])

    def action_space(self, agent: str):
        return self.env.action_space(self.to_env[agent])

    def _rename(self, values: dict) -> dict:
        return {self.from_env[name]: value for name, value in values.items()}

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return self._rename(obs), self._rename(infos)

    def step(self, actions: dict):
        results = self.env.step({self.to_env[name]: action for name, action in actions.items()})
        return tuple(self._rename(values) for values in results)

    def render(self):
        return self.env.render()

    def close(self):
        self.env.close()


def versions() -> dict[str, str]:
    found = {}
    for package in ("agilerl", "torch", "mpe2", "pettingzoo", "numpy", "tensordict", "gymnasium"):
        try:
            found[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            found[package] = "not installed"
    return found


def net_config(hidden: int, layer_norm: bool) -> dict:
    """AgileRL's net_config for 64-unit layers (see the module docstring for the shapes)."""
    return {
        "encoder_config": {"hidden_size": [hidden], "layer_norm": layer_norm},
        "head_config": {"hidden_size": [hidden], "layer_norm": layer_norm},
        "latent_dim": hidden,
    }


def evaluate(agent, args: argparse.Namespace, mpe_utils) -> dict:
    """The project's noise-free evaluation (evaluation.py) with AgileRL's actors in evaluation mode
    (no OU noise), on the same env with benchmark data."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import evaluation

    env = mpe_utils.make_env(args.env, {"n_agents": args.n_agents}, args.max_cycles, benchmark_data=True)
    if not args.grouped:
        env = RenamedAgents(env, [name.replace("_", "") for name in env.possible_agents])
    names = list(env.possible_agents)

    def act(obs: dict) -> dict:
        action, _ = agent.get_action(obs={name: obs[name][None] for name in names}, infos=None)
        return {name: action[name][0] for name in names}

    agent.set_training_mode(False)
    try:
        return evaluation.evaluate(
            env, act, args.eval_episodes, args.seed, args.env, args.max_cycles,
            "AgileRL's actors, training mode off (no exploration noise)",
        )  # fmt: skip
    finally:
        agent.set_training_mode(True)


def run(args: argparse.Namespace) -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import numpy as np
    import torch

    torch.set_num_threads(args.torch_threads)
    sys.path.insert(0, ROOT)
    from agilerl.algorithms import MADDPG
    from agilerl.components.data import MultiAgentTransition, transition_to_tensordict
    from agilerl.components.replay_buffer import ReplayBuffer
    from agilerl.components.sampler import Sampler
    from agilerl.vector import PzDummyVecEnv

    import mpe_utils

    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    env = mpe_utils.make_env(args.env, {"n_agents": args.n_agents}, args.max_cycles, backend=args.env_backend)
    if not args.grouped:
        env = RenamedAgents(env, [name.replace("_", "") for name in env.possible_agents])
    agent_ids = list(env.possible_agents)
    agent = MADDPG(
        observation_spaces=[env.observation_space(name) for name in agent_ids],
        action_spaces=[env.action_space(name) for name in agent_ids],
        agent_ids=agent_ids,
        net_config=net_config(args.hidden, args.layer_norm),
        batch_size=args.batch_size,
        lr_actor=args.lr,
        lr_critic=args.lr,
        learn_step=args.learn_step,
        gamma=args.gamma,
        tau=args.tau,
        device="cpu",
    )  # exploration: AgileRL's default, OU noise (O_U_noise=True, expl_noise 0.1, theta 0.15, dt 0.01)
    vec_env = PzDummyVecEnv(env)
    memory = ReplayBuffer(max_size=args.buffer_size)
    sampler = Sampler(memory=memory)
    learning_delay = args.learning_starts - 1  # AgileRL learns once memory.counter > learning_delay

    warmup = args.warmup_episodes
    if warmup is None:
        warmup = math.ceil(args.learning_starts / args.max_cycles)
    total_episodes = warmup + args.episodes
    agent.set_training_mode(True)
    obs, info = vec_env.reset(seed=args.seed)
    episode = 0
    window_start = time.perf_counter() if warmup == 0 else None
    learn_seconds = sample_seconds = act_seconds = step_seconds = store_seconds = 0.0
    learn_calls = 0
    first_learn_step = None
    run_start = time.perf_counter()
    idx_step = 0
    returns, return_seconds, episode_return = [], [], 0.0  # per episode, mean over agents (--eval-episodes' run)
    while episode < total_episodes:
        # the inner loop of agilerl.training.train_multi_agent_off_policy, one env
        t0 = time.perf_counter()
        action, raw_action = agent.get_action(obs=obs, infos=info)
        t1 = time.perf_counter()
        next_obs, reward, termination, truncation, info = vec_env.step(action)
        t2 = time.perf_counter()
        transition = transition_to_tensordict(
            MultiAgentTransition(obs=obs, action=raw_action, reward=reward, next_obs=next_obs, done=termination)
        )
        transition.batch_size = torch.Size([1])
        memory.add(transition)
        if window_start is not None:
            act_seconds += t1 - t0
            step_seconds += t2 - t1
            store_seconds += time.perf_counter() - t2
        if idx_step % args.learn_step == 0 and len(memory) >= agent.batch_size and memory.counter > learning_delay:
            start = time.perf_counter()
            experiences = sampler.sample(agent.batch_size)
            sampled = time.perf_counter()
            agent.learn(experiences)
            if window_start is not None:
                sample_seconds += sampled - start
                learn_seconds += time.perf_counter() - start
                learn_calls += 1
            if first_learn_step is None:
                first_learn_step = idx_step + 1  # env steps done when learning first ran
        obs = next_obs
        idx_step += 1
        episode_return += float(np.mean([reward[name][0] for name in agent.agent_ids]))
        done = all(bool(termination[name][0]) or bool(truncation[name][0]) for name in agent.agent_ids)
        if done:
            agent.reset_action_noise([0])
            episode += 1
            returns.append(episode_return)
            return_seconds.append(time.perf_counter() - run_start)
            episode_return = 0.0
            if episode == warmup:
                window_start = time.perf_counter()
                warmup_seconds = window_start - run_start
    window_seconds = time.perf_counter() - window_start
    if warmup == 0:
        warmup_seconds = 0.0
    evaluation = evaluate(agent, args, mpe_utils) if args.eval_episodes else None
    last = returns[-1000:]
    return {
        "algorithm": "agilerl.MADDPG",
        "env": args.env,
        "n_agents": args.n_agents,
        "env_backend": args.env_backend,
        "grouped": args.grouped,
        "networks": "one actor and critic per group" if args.grouped else "per agent",
        "layer_norm": args.layer_norm,
        "warmup_episodes": warmup,
        "episodes": args.episodes,
        "learning_starts": args.learning_starts,
        "first_learn_at_env_step": first_learn_step,
        "window_seconds": window_seconds,
        "seconds_per_1000_episodes": window_seconds / args.episodes * 1000,
        "learn_seconds": learn_seconds,
        "learn_s_per_1000_episodes": learn_seconds / args.episodes * 1000,
        "sample_seconds": sample_seconds,
        "learn_calls": learn_calls,
        # the rest of the window, per 1000 episodes: get_action, vec_env.step (PzDummyVecEnv over the
        # env, its auto-reset included), building the transition and adding it to the buffer
        "get_action_s_per_1000_episodes": act_seconds / args.episodes * 1000,
        "vec_env_step_s_per_1000_episodes": step_seconds / args.episodes * 1000,
        "store_s_per_1000_episodes": store_seconds / args.episodes * 1000,
        "learn_ms_per_call": learn_seconds / max(learn_calls, 1) * 1000,
        "warmup_seconds": warmup_seconds,
        "env_steps": idx_step,
        "torch_threads": torch.get_num_threads(),
        # the whole run, episode by episode (return-at-equal-episodes runs: --warmup-episodes 0)
        "returns": returns,
        "return_seconds": return_seconds,
        "final_return_agent": float(np.mean(last)) if last else None,
        "run_seconds": time.perf_counter() - run_start,
        "evaluation": evaluation,
        "versions": versions(),
        "settings": {
            "batch_size": args.batch_size,
            "lr_actor": args.lr,
            "lr_critic": args.lr,
            "gamma": args.gamma,
            "tau": args.tau,
            "learn_step": args.learn_step,
            "buffer_size": args.buffer_size,
            "net_config": net_config(args.hidden, args.layer_norm),
            "seed": args.seed,
            "max_cycles": args.max_cycles,
        },
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="simple_spread")
    parser.add_argument("--n-agents", type=int, default=3)
    parser.add_argument("--max-cycles", type=int, default=25)
    parser.add_argument(
        "--env-backend",
        default="fast",
        choices=["fast", "pettingzoo"],
        help="mpe_utils.make_env backend (maddpg.py's default: fast)",
    )
    parser.add_argument("--episodes", type=int, default=1000, help="episodes in the timed window")
    parser.add_argument(
        "--warmup-episodes",
        type=int,
        default=None,
        help="untimed episodes first (default: until --learning-starts transitions are stored)",
    )
    parser.add_argument("--learning-starts", type=int, default=25600, help="transitions stored before learning")
    parser.add_argument("--batch-size", type=int, default=1024)
    parser.add_argument("--lr", type=float, default=1e-2, help="lr_actor and lr_critic")
    parser.add_argument("--gamma", type=float, default=0.95)
    parser.add_argument("--tau", type=float, default=0.01)
    parser.add_argument("--learn-step", type=int, default=100, help="env steps between learn calls")
    parser.add_argument("--buffer-size", type=int, default=1_000_000)
    parser.add_argument("--hidden", type=int, default=64)
    parser.add_argument("--layer-norm", action="store_true", help="AgileRL's default LayerNorm in the MLPs")
    parser.add_argument(
        "--grouped",
        action="store_true",
        help="keep AgileRL's grouping: agents agent_0..agent_N-1 share one actor and one critic",
    )
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=0,
        help="after training, this many noise-free episodes on the project's evaluation (task metrics); 0: none",
    )
    parser.add_argument("--torch-threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.env != "simple_spread":
        parser.error("only simple_spread is wired here (its --n-agents); other scenarios need their count flags")
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    return args


def main() -> None:
    result = run(parse_args())
    print(
        f"AgileRL MADDPG: {result['seconds_per_1000_episodes']:.2f} s/1000 episodes over {result['episodes']} "
        f"episodes after {result['warmup_episodes']} warm-up episodes; learn calls "
        f"{result['learn_s_per_1000_episodes']:.2f} s/1000 episodes ({result['learn_calls']} calls, "
        f"{result['learn_ms_per_call']:.1f} ms each); get_action {result['get_action_s_per_1000_episodes']:.2f}, "
        f"vec_env.step {result['vec_env_step_s_per_1000_episodes']:.2f}, transition + buffer add "
        f"{result['store_s_per_1000_episodes']:.2f}",
        file=sys.stderr,
        flush=True,
    )
    print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
