"""BenchMARL's MADDPG on mpe2's simple_spread, with maddpg.py's settings as far as its API allows:
its return per episode, a noise-free evaluation with the project's task metrics, and its time.

Run it with the Python of the BenchMARL virtual environment (benchmarks/peers/README.md), never the
project's: BenchMARL brings TorchRL, tensordict and hydra.

    /work/venv-benchmarl/bin/python benchmarks/peers/benchmarl_maddpg.py --episodes 10000 --seed 1   # or $BENCHMARL_PYTHON

What it runs is BenchMARL 1.5.2's own `Experiment` with `MaddpgConfig` on `PettingZooTask.SIMPLE_SPREAD`
(TorchRL's PettingZooEnv over mpe2's `parallel_env`, continuous actions), one env, no evaluation
during training, no logger. The settings are maddpg.py's defaults where BenchMARL has them: N=3,
25 steps, gamma 0.95, Adam lr 1e-2, soft target updates with tau 0.01, gradient clipping at 0.5,
one learning step (a batch of 1024) every 100 env steps, random actions for the first 25600
transitions, a 1e6 buffer, 64-64 ReLU networks, one actor and one critic per agent (no parameter
sharing), one torch thread, CPU. Where it cannot match (benchmarks/peers/README.md, "How BenchMARL's
MADDPG differs"), it runs BenchMARL's own way: continuous tanh actions with Gaussian exploration
annealed over the first third of the frames, no target actor, one minibatch for all agents, a global
gradient norm, and learning from the first batch of 100 transitions: `off_policy_init_random_frames`
makes TorchRL's collector act at random for those frames but does not hold back the learning steps
(BenchMARL 1.5.2's `_collection_loop` trains after every batch), so a 10000-episode run makes 2500
learning steps, 255 of them before 25600 transitions are stored, where maddpg.py makes 2245. The JSON says where
its first learning step came and how many there were (`first_learn_at_frame`, `learn_steps`).

mpe2 under BenchMARL: TorchRL's PettingZooEnv imports `pettingzoo.mpe` and catches only
ModuleNotFoundError, while pettingzoo 1.27's `pettingzoo.mpe` raises a plain ImportError (the MPE
moved to mpe2). `alias_mpe2()` puts mpe2 under the old names in `sys.modules` before BenchMARL
loads; no installed file is edited.

The last stdout line is one JSON object: the settings, the versions, per-episode returns (mean over
agents), the final return (the last 1000 episodes), the evaluation and the seconds."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from importlib import metadata

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def alias_mpe2() -> None:
    """TorchRL finds mpe2's scenarios where PettingZoo kept them before 1.27 (see the docstring)."""
    import mpe2
    import mpe2.all_modules

    sys.modules["pettingzoo.mpe"] = mpe2
    sys.modules["pettingzoo.mpe.all_modules"] = mpe2.all_modules


def versions() -> dict[str, str]:
    names = ("benchmarl", "torchrl", "tensordict", "torch", "pettingzoo", "mpe2", "numpy")
    return {name: metadata.version(name) for name in names}


alias_mpe2()
from benchmarl.experiment.callback import Callback  # noqa: E402 (after the alias)


class EpisodeReturns(Callback):
    """Each finished episode's return, mean over agents, and the seconds since training began; the
    frames collected at each learning step (one per group and optimizer step); and per collected
    batch, the seconds when it was handed over and when its training ended (simple_spread has one
    group, "agent", so one of each per batch): the second minus the first is the batch's learning,
    with its write to the replay buffer."""

    def __init__(self) -> None:
        super().__init__()
        self.returns: list[float] = []
        self.seconds: list[float] = []
        self.learn_frames: list[int] = []
        self.batch_seconds: list[float] = []
        self.train_end_seconds: list[float] = []
        self.started = time.perf_counter()

    def on_train_step(self, batch, group: str) -> None:
        self.learn_frames.append(int(self.experiment.total_frames))

    def on_train_end(self, training_td, group: str) -> None:
        self.train_end_seconds.append(time.perf_counter() - self.started)

    def on_batch_collected(self, batch) -> None:
        done = batch.get(("next", "agent", "done"))  # [envs, frames, agents, 1]: every agent's episode ends together
        agents = done.shape[-2]
        done = done.reshape(-1, agents)[:, 0]
        episode_reward = batch.get(("next", "agent", "episode_reward")).reshape(-1, agents)
        now = time.perf_counter() - self.started
        self.batch_seconds.append(now)
        for row in done.nonzero().flatten().tolist():
            self.returns.append(float(episode_reward[row].mean()))
            self.seconds.append(now)


def evaluate(policy, n_agents: int, episodes: int, seed: int, max_cycles: int) -> dict:
    """The project's noise-free evaluation (evaluation.py) with BenchMARL's policy acting
    deterministically (its exploration off)."""
    import numpy as np
    import torch
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    sys.path[:0] = [ROOT, os.path.dirname(os.path.abspath(__file__))]
    import evaluation
    import mpe_utils

    env = mpe_utils.make_env("simple_spread", {"n_agents": n_agents}, max_cycles=max_cycles, benchmark_data=True)
    names = list(env.possible_agents)

    def act(obs: dict) -> dict:
        observation = torch.as_tensor(np.stack([obs[name] for name in names]), dtype=torch.float32)
        action = policy(TensorDict({("agent", "observation"): observation}, batch_size=[]))["agent", "action"].numpy()
        return {name: action[i] for i, name in enumerate(names)}

    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        return evaluation.evaluate(
            env, act, episodes, seed, "simple_spread", max_cycles, "BenchMARL's policy, ExplorationType.DETERMINISTIC"
        )


def run(args: argparse.Namespace) -> dict:
    import torch

    torch.set_num_threads(args.torch_threads)
    from benchmarl.algorithms import MaddpgConfig
    from benchmarl.environments import PettingZooTask
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    task = PettingZooTask.SIMPLE_SPREAD.get_from_yaml()
    task.config.update(max_cycles=args.max_cycles, N=args.n_agents, local_ratio=0.5)
    config = ExperimentConfig.get_from_yaml()
    frames = args.episodes * args.max_cycles
    settings = {
        "share_policy_params": False,
        "gamma": args.gamma,
        "lr": args.lr,
        "polyak_tau": args.tau,
        "soft_target_update": True,
        "clip_grad_norm": True,
        "clip_grad_val": args.clip,
        "max_n_frames": frames,
        "off_policy_collected_frames_per_batch": args.learn_step,
        "off_policy_n_envs_per_worker": 1,
        "off_policy_n_optimizer_steps": 1,
        "off_policy_train_batch_size": args.batch_size,
        "off_policy_memory_size": args.buffer_size,
        "off_policy_init_random_frames": args.learning_starts,
        "evaluation": False,
        "render": False,
        "loggers": [],
        "create_json": False,
        "checkpoint_at_end": False,
        "save_folder": args.work_dir,
    }
    for key, value in settings.items():
        setattr(config, key, value)
    os.makedirs(args.work_dir, exist_ok=True)
    algorithm = MaddpgConfig.get_from_yaml()
    algorithm.share_param_critic = False
    model = MlpConfig.get_from_yaml()
    model.num_cells = [args.hidden, args.hidden]
    model.activation_class = torch.nn.ReLU
    recorder = EpisodeReturns()
    experiment = Experiment(
        task=task,
        algorithm_config=algorithm,
        model_config=model,
        critic_model_config=model,
        seed=args.seed,
        config=config,
        callbacks=[recorder],
    )
    started = time.perf_counter()
    experiment.run()
    seconds = time.perf_counter() - started
    evaluation = evaluate(experiment.policy, args.n_agents, args.eval_episodes, args.seed, args.max_cycles)
    last = recorder.returns[-1000:]
    return {
        "implementation": "benchmarl",
        "seed": args.seed,
        "episodes": len(recorder.returns),
        "final_return_agent": sum(last) / max(len(last), 1),
        "learn_steps": len(recorder.learn_frames),
        "first_learn_at_frame": recorder.learn_frames[0] if recorder.learn_frames else None,
        "seconds": seconds,
        "seconds_per_1000_episodes": 1000 * seconds / max(len(recorder.returns), 1),
        "evaluation": evaluation,
        "returns": recorder.returns,
        "return_seconds": recorder.seconds,
        "batch_seconds": recorder.batch_seconds,
        "train_end_seconds": recorder.train_end_seconds,
        "settings": {**settings, "n_agents": args.n_agents, "max_cycles": args.max_cycles, "hidden": args.hidden},
        "versions": versions(),
        "command": sys.argv,
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=10000, help="training episodes (frames / 25)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--n-agents", type=int, default=3)
    parser.add_argument("--max-cycles", type=int, default=25)
    parser.add_argument(
        "--learning-starts",
        type=int,
        default=25600,
        help="transitions collected with random actions (BenchMARL learns from the first batch all the same)",
    )
    parser.add_argument("--batch-size", type=int, default=1024)
    parser.add_argument("--lr", type=float, default=1e-2)
    parser.add_argument("--gamma", type=float, default=0.95)
    parser.add_argument("--tau", type=float, default=0.01)
    parser.add_argument("--clip", type=float, default=0.5, help="gradient norm (BenchMARL: global, per loss)")
    parser.add_argument("--learn-step", type=int, default=100, help="env steps between learning steps")
    parser.add_argument("--buffer-size", type=int, default=1_000_000)
    parser.add_argument("--hidden", type=int, default=64)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--torch-threads", type=int, default=1)
    parser.add_argument("--work-dir", default=os.path.join(os.environ.get("TMPDIR", "/tmp"), "benchmarl-work"))
    args = parser.parse_args(argv)
    for name in ("episodes", "n_agents", "max_cycles", "batch_size", "learn_step", "hidden", "torch_threads"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    return args


def main() -> None:
    print(json.dumps(run(parse_args())))


if __name__ == "__main__":
    main()
