# MADDPG-PS: MADDPG via parameter sharing among homogeneous agents, the method of "A Novel Method
# for Improving the Training Efficiency of Deep Multi-Agent Reinforcement Learning" (IEEE Access
# 2019; shared/paper), on the mpe2 particle environments. This file is maddpg.py with only what the
# method changes: `diff maddpg.py maddpg_ps.py` reads as the paper's contribution.
# docs/implementation.md lists every departure (DEVIATION Dn below) and every choice
# where the paper is open (In below). Two of those choices go beyond the paper by default, because
# its own reading ends below MADDPG (docs/results.md, "How the default is chosen" and "The second
# rule"): receivers take the sender's Adam moments (I6), and a shared critic is re-slotted to its
# receiver where the class's agents get rewards of their own, sent as it is where they all get the
# same reward (I9, over I8's two readings). `--no-share-optimizer-state --critic-slots sender` runs
# the paper's reading.
#
# Algorithm 1 of the paper (MADDPG via Parameters Sharing), as the lines are tagged in this file:
#  [Alg1 L1]  Initialize environment, agents network parameters
#  [Alg1 L2]  for episode = 1 to max episode do
#  [Alg1 L3]    for step = 1 to max step do
#  [Alg1 L4]      each agent k, a_k = mu x_k
#  [Alg1 L5]      x', r <- (a_1, ..., a_n) at state x
#  [Alg1 L6]      replay buffer D <- (x, a, r, x')
#  [Alg1 L7]      for class = 1 to sum class do
#  [Alg1 L8]        for each class, agent i = random(agent_class)
#  [Alg1 L9]        sample minibatch (x, a, r, x') from D
#  [Alg1 L10]       update the critic network: Eqs. (5)-(6), grad L(theta'_ij) =
#                     E[(Q_i(s_11..s_nk, a_11..a_nk | theta'_ij) - Q_target)^2 dQ_i/dtheta'_ij]
#  [Alg1 L11]       update the actor network: Eq. (4), grad J(mu_ij) =
#                     E[grad mu_ij(a_ij|o_ij) grad_{a_ij} Q_i(s_11..s_nk, a_11..a_nk)]|_{a_ij = mu_ij(o_ij)}
#  [Alg1 L12]       if every n episodes then
#  [Alg1 L13]         for agent in class do
#  [Alg1 L14]           net var(agent) = net_parameters(agent_i) * a + net_parameters(agent) * (1 - a)
#  [Alg1 L15]         end for
#  [Alg1 L16]       end if
#  [Alg1 L17]     end for
#  [Alg1 L18]   end for
#  [Alg1 L19] end for
# [Alg1 L7]-[Alg1 L16] run at each policy evolution, once every `train_every` (100) environment
# steps as in MADDPG. The MADDPG steps that the method keeps carry the tags of MADDPG's algorithm:
#
# MADDPG, Algorithm 1 of Lowe et al. (2017), as the lines are tagged in this file:
#  [L1]  for episode = 1 to M do
#  [L2]    initialize a random process N for action exploration
#          (here: Gumbel noise in a Gumbel-Softmax sample of each actor's logits)
#  [L3]    receive initial state x
#  [L4]    for t = 1 to max-episode-length do
#  [L5]      for each agent i, select action a_i = mu_theta_i(o_i) + N_t w.r.t. the current policy
#  [L6]      execute actions a = (a_1, ..., a_N) and observe reward r and new state x'
#  [L7]      store (x, a, r, x') in replay buffer D
#  [L8]      x <- x'
#  [L9]      for agent i = 1 to N do
#  [L10]       sample a random minibatch of S samples (x^j, a^j, r^j, x'^j) from D
#  [L11]       set y^j = r_i^j + gamma * Q'_i(x'^j, a'_1, ..., a'_N) |_{a'_k = mu'_k(o_k^j)}
#  [L12]       update the critic by minimizing L(theta_i) = 1/S sum_j (y^j - Q_i(x^j, a_1^j..a_N^j))^2
#  [L13]       update the actor using the sampled policy gradient
#              grad J ~ 1/S sum_j grad mu_i(o_i^j) grad_{a_i} Q_i(x^j, a_1^j..a_i..a_N^j)|_{a_i=mu_i(o_i^j)}
#  [L14]     end for
#  [L15]     update target network parameters for each agent i: theta'_i <- tau theta_i + (1-tau) theta'_i
#  [L16]   end for
#  [L17] end for
# As in openai/maddpg, [L9]-[L15] run once every `train_every` (100) environment steps, and each
# agent's targets are soft-updated right after its own actor step, inside the [L9] loop.
import contextlib
import functools
import hashlib
import json
import os
import platform
import random
import re
import shlex
import shutil
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass, fields, replace
from dataclasses import field as dataclass_field
from typing import Any, Callable, Literal, NoReturn, Optional

# SIGHUP (a closed terminal) exists on POSIX systems only; Windows has SIGINT and SIGTERM
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))
if __name__ == "__main__":  # until the run's own handlers (StopRequest): a stop while torch loads exits quietly
    for _signum in STOP_SIGNALS:
        signal.signal(_signum, lambda signum, frame: sys.exit(128 + signum))

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro

import mpe_utils
from mpe_utils import ConfigError

ALGORITHM = "maddpg_ps"


@dataclass
class Args:
    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment (part of the run directory's name)"""
    seed: int = 1
    """seed of the experiment (networks, exploration noise, minibatches, environment)"""
    torch_deterministic: bool = True
    """if toggled, `torch.backends.cudnn.deterministic=True` (CleanRL)"""
    cuda: bool = False
    """if toggled, networks and updates run on CUDA (off by default: 64-unit MLPs are faster on the CPU)"""
    torch_threads: int = 1
    """torch intra-op threads; 1 is fastest for these small networks and safe for parallel runs"""
    numerics: Literal["native", "portable"] = "native"
    """portable: the same floats on every x86-64 CPU with AVX2, Intel or AMD, at some cost in time (docs/running.md, Reproducibility; docs/speed.md); native: each library's fastest kernels for this CPU"""
    track: bool = False
    """if toggled, the run is tracked with Weights and Biases (needs `pip install wandb`)"""
    wandb_project_name: str = "maddpg_ps"
    """the wandb project name"""
    wandb_entity: Optional[str] = None
    """the entity (team) of wandb's project"""
    capture_video: bool = False
    """if toggled, a noise-free episode is saved as a GIF in the run's `videos/` folder at the end"""
    save_model: bool = False
    """if toggled, the final agents are saved to `runs/{run_name}/checkpoint.pt` and evaluated"""
    output_dir: str = "runs"
    """the folder that holds run directories"""

    # Environment (mpe2)
    env: str = "simple_spread"
    """the mpe2 scenario: simple_spread, simple_tag, simple_world_comm, or any other of mpe_utils.SCENARIOS"""
    n_agents: Optional[int] = None
    """simple_spread, simple_formation, simple_line: number of agents (mpe2 default: 3, 4, 4)"""
    n_good: Optional[int] = None
    """simple_tag (default 1), simple_world_comm (2), simple_adversary (2): number of good agents"""
    n_adversaries: Optional[int] = None
    """simple_tag (default 3), simple_world_comm (4, counting the leader): number of adversaries"""
    n_obstacles: Optional[int] = None
    """simple_tag (default 2), simple_world_comm (1): number of obstacles"""
    n_food: Optional[int] = None
    """simple_world_comm: number of food landmarks (default 2)"""
    n_forests: Optional[int] = None
    """simple_world_comm: number of forests (default 2)"""
    n_collectors: Optional[int] = None
    """collect_treasure: number of collectors (default 6)"""
    n_deposits: Optional[int] = None
    """collect_treasure: number of deposits (default 2)"""
    n_treasures: Optional[int] = None
    """collect_treasure: number of treasures (default 6)"""
    max_cycles: int = 25
    """episode length in environment steps (openai/maddpg: max_episode_len 25)"""
    reward: Literal["env", "team"] = "env"
    """env: mpe2's rewards; team: every agent receives the original environments' shared reward, the sum of all agents' rewards (openai/multiagent-particle-envs, scenarios with world.collaborative: simple_spread, simple_reference, simple_speaker_listener; D6)"""
    env_backend: Literal["fast", "pettingzoo"] = "fast"
    """fast: mpe_utils.FastParallelEnv, one world step per joint action; pettingzoo: mpe2's parallel_env. The same numbers (tested); fast is the quicker (docs/speed.md)"""
    agent_id: bool = False
    """if toggled, each agent's observation gets a one-hot of its index within its class appended (beyond both papers: Gupta et al. 2017; Terry et al. 2020; D7)"""

    # Algorithm
    total_episodes: int = 60000
    """number of training episodes (openai/maddpg: num_episodes 60000)"""
    learning_rate: float = 1e-2
    """Adam learning rate of actors and critics (paper V.A.2 and openai/maddpg: 1e-2)"""
    gamma: float = 0.95
    """discount factor gamma (paper V.A.2 and openai/maddpg: 0.95)"""
    tau: float = 0.01
    """target smoothing coefficient (paper V.A.2: p = 0.01; openai/maddpg: polyak 1 - 1e-2)"""
    batch_size: int = 1024
    """minibatch size of each agent's update (openai/maddpg: 1024)"""
    buffer_size: int = 1_000_000
    """replay buffer capacity in transitions (openai/maddpg: 1e6)"""
    learning_starts: int = 25600
    """transitions in the buffer before updates start (openai/maddpg: batch_size * max_episode_len)"""
    train_every: int = 100
    """environment steps between policy evolutions (paper V.A.2 and openai/maddpg: 100)"""
    hidden_dim: int = 64
    """units in each of the two hidden layers (paper V.A.2 and openai/maddpg: 64)"""
    grad_clip: float = 0.5
    """each gradient tensor is clipped to this norm on its own (openai/maddpg: grad_norm_clipping 0.5)"""
    logit_reg: float = 1e-3
    """weight of the mean squared actor logits in the actor loss (openai/maddpg: 1e-3)"""

    # Parameter sharing (the paper, IV.B and V.A.2)
    ps_classes: Optional[list[str]] = None
    """the classes that share (default: all; `none`: no class shares, which is MADDPG); the others train as in maddpg.py"""
    share_every: int = 100
    """environment steps between shares of a class at the start of training (paper V.A.2: 100 steps; I3)"""
    alpha: float = 0.95
    """soft sharing factor: theta_k <- alpha theta_i + (1 - alpha) theta_k (paper V.A.2: 0.95; I1)"""
    share_nets: tuple[Literal["actor", "critic", "target_actor", "target_critic"], ...] = (
        "actor",
        "critic",
        "target_actor",
        "target_critic",
    )
    """the networks that are shared (paper IV: all four; its future work (1): only some; I2)"""
    share_schedule: Literal["linear", "constant"] = "linear"
    """how the share interval changes: from --share-every to --share-every-end (paper V.A.2; I4)"""
    share_every_end: int = 50
    """the share interval, in environment steps, that the linear schedule reaches (I4: 50, two shares per evolution)"""
    share_schedule_fraction: float = 1.0
    """the fraction of --total-episodes over which the linear schedule moves, then stays (I4)"""
    share_noise: float = 0.0
    """std of Gaussian noise added to the transmitted parameters (paper VII, future work (2))"""
    critic_slots: Literal["sender", "aligned", "auto"] = "auto"
    """per class by its reward (auto: as sent where the class's agents all get the same reward, else aligned; beyond the paper; I9, the second rule's choice), a shared critic with the first-layer columns of the sender's and the receiver's observation and action blocks swapped, so that it values the receiver's slot (aligned; beyond the paper; I8), or as sent (sender; the paper)"""
    share_optimizer_state: bool = True
    """receivers' Adam moments are shared like their parameters (beyond the paper; I6); --no-share-optimizer-state: each keeps its own (the paper)"""

    # Progress, logging, checkpoints, evaluation
    print_every: int = 500
    """episodes between progress lines in the terminal"""
    log_every: int = 1000
    """environment steps between TensorBoard logs of losses and SPS"""
    checkpoint_every: int = 0
    """episodes between checkpoints (0: only at the end with --save-model, and on Ctrl-C/SIGTERM)"""
    checkpoint_buffer: bool = False
    """if toggled, checkpoints also hold the replay buffer, so a resumed run continues exactly"""
    resume: Optional[str] = None
    """path of a checkpoint.pt to continue, in its own run directory, with its own configuration"""
    evaluate: Optional[str] = None
    """path of a checkpoint.pt to evaluate without exploration noise instead of training"""
    eval_episodes: int = 10
    """episodes of a noise-free evaluation (--evaluate, and --save-model at the end)"""


SHARE_NETS = ("actor", "critic", "target_actor", "target_critic")


# ---------------------------------------------------------------------------- networks
def mlp(in_dim: int, out_dim: int, hidden_dim: int) -> nn.Sequential:
    """openai/maddpg's mlp_model: two ReLU hidden layers, linear output, Glorot-uniform weights
    and zero biases (TF's fully_connected defaults)."""
    net = nn.Sequential(
        nn.Linear(in_dim, hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, out_dim)
    )
    for layer in net:
        if isinstance(layer, nn.Linear):
            nn.init.xavier_uniform_(layer.weight)
            nn.init.zeros_(layer.bias)
    return net


class Actor(nn.Module):
    """mu_i: own observation -> action logits (one block of logits per action part)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden_dim: int):
        super().__init__()
        self.net = mlp(obs_dim, action_dim, hidden_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class Critic(nn.Module):
    """Q_i: all agents' observations, then all agents' actions -> one value (centralized critic)."""

    def __init__(self, joint_obs_dim: int, joint_action_dim: int, hidden_dim: int):
        super().__init__()
        self.net = mlp(joint_obs_dim + joint_action_dim, 1, hidden_dim)

    def forward(self, joint_obs: torch.Tensor, joint_actions: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([joint_obs, joint_actions], dim=-1))


# ---------------------------------------------------------------------------- exercise-sized steps
def gumbel_softmax_sample(logits: torch.Tensor, action_parts: tuple[int, ...], noise: bool = True) -> torch.Tensor:
    """[L5] openai/maddpg's SoftCategoricalPd.sample: softmax(logits - log(-log u)), u ~ U[0, 1),
    temperature 1, one softmax per action part (world_comm leader: move 5 + say 4).
    Gradients flow through the softmax. noise=False gives the noise-free softmax(logits)."""
    if noise:
        logits = logits - torch.log(-torch.log(torch.rand_like(logits)))
    if len(action_parts) == 1:
        return softmax_rows(logits)
    return torch.cat([softmax_rows(part) for part in logits.split(list(action_parts), dim=-1)], dim=-1)


def softmax_rows(logits: torch.Tensor) -> torch.Tensor:
    """F.softmax(logits, dim=-1). Computed over dim 0 of the transpose because torch's CPU kernel
    is slower over a last dimension of 5 than over a first one (same values; docs/speed.md)."""
    return F.softmax(logits.t(), dim=0).t()


def critic_target(rewards: torch.Tensor, next_q: torch.Tensor, terminated: torch.Tensor, gamma: float) -> torch.Tensor:
    """[L11] Eq. (6): y = r_i + gamma * Q'_i(x', a'). Episodes that end by the time limit are not
    terminated, so they bootstrap (openai/maddpg stores done = False)."""
    return rewards + gamma * (1.0 - terminated) * next_q


def critic_loss(q: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """[L12] mean((Q_i(x, a) - y)^2), no 1/2 factor (openai/maddpg)."""
    return ((q - y) ** 2).mean()


def actor_loss(q: torch.Tensor, logits: torch.Tensor, logit_reg: float) -> torch.Tensor:
    """[L13] -mean(Q_i(x, a_1..mu_i(o_i)..a_N)) + logit_reg * mean(logits^2) (openai/maddpg)."""
    return -q.mean() + logit_reg * (logits**2).mean()


def replace_agent_action(joint_actions: torch.Tensor, agent_slice: slice, action: torch.Tensor) -> torch.Tensor:
    """[L13] a_1..mu_i(o_i)..a_N: agent i's columns replaced by its policy's action (which carries
    the gradient), every other agent's action as sampled from the buffer."""
    return torch.cat([joint_actions[:, : agent_slice.start], action, joint_actions[:, agent_slice.stop :]], dim=-1)


@torch.no_grad()
def clip_grad_norm_per_tensor_(parameters: list[torch.Tensor], max_norm: float) -> None:
    """tf.clip_by_norm on every gradient tensor on its own: g <- g * max_norm / max(||g||, max_norm).
    (Not torch's clip_grad_norm_, which scales all tensors by one global norm.)"""
    for param in parameters:
        if param.grad is not None:
            param.grad.mul_(max_norm / param.grad.norm().clamp(min=max_norm))


@torch.no_grad()
def soft_update_(target: nn.Module, source: nn.Module, tau: float) -> None:
    """[L15] theta' <- tau * theta + (1 - tau) * theta'."""
    for target_param, param in zip(target.parameters(), source.parameters()):
        target_param.lerp_(param, tau)


# ---------------------------------------------------------------------------- parameter sharing
def resolve_ps_classes(ps_classes: Optional[list[str]], classes: dict[str, list[int]], env_id: str) -> list[str]:
    """The classes that share: all by default, none with `none`, else the named ones."""
    if ps_classes is None:
        return list(classes)
    if ps_classes == ["none"]:
        return []
    for name in ps_classes:
        if name not in classes:
            raise ConfigError(
                f"--ps-classes {name} is not a class of {env_id}; its classes are: {', '.join(classes)} (or none)"
            )
    return [name for name in classes if name in ps_classes]


def share_interval(progress: float, start: int, end: int, schedule: str, fraction: float) -> int:
    """[Alg1 L12] Environment steps between two shares of a class when `progress` (in [0, 1]) of
    the training episodes is done (I4): constant, or linear from start to end over `fraction`."""
    if schedule == "constant":
        return start
    return int(round(start + (end - start) * min(progress / fraction, 1.0)))


def shares_due(steps_since_last_share: Optional[int], carried_steps: int, interval: int) -> tuple[int, int]:
    """[Alg1 L12] How many shares fall due at a policy evolution, and the environment steps carried
    on to the next (I3, I4). One if the class never shared; else one per `interval` steps in the
    steps since its last share plus those carried from before it, and the remainder is carried on.
    So every interval is kept on average: 75 gives 4 shares in 3 evolutions 100 steps apart, 150 one
    every 150 steps, 50 two per evolution (nothing moves the parameters between evolutions)."""
    if steps_since_last_share is None:
        return 1, 0
    credit = steps_since_last_share + carried_steps
    return credit // interval, credit % interval


def aligned_critic_columns(
    n_inputs: int, obs_slices: list[slice], action_slices: list[slice], sender: int, receiver: int
) -> torch.Tensor:
    """I8, --critic-slots aligned: the order of a critic's input columns that makes the sender's
    first layer read the receiver's slot where it read its own. The joint input is every agent's
    observation, then every action; the sender's and the receiver's observation blocks trade
    places, and so do their action blocks (the agents' blocks have equal sizes within a class).
    Then W[:, columns] applied to (x, a) is W applied to (x, a) with the two agents swapped."""
    columns = torch.arange(n_inputs)
    n_obs = obs_slices[-1].stop
    for slices, offset in ((obs_slices, 0), (action_slices, n_obs)):
        mine = columns[offset + slices[sender].start : offset + slices[sender].stop].clone()
        theirs = columns[offset + slices[receiver].start : offset + slices[receiver].stop].clone()
        columns[offset + slices[sender].start : offset + slices[sender].stop] = theirs
        columns[offset + slices[receiver].start : offset + slices[receiver].stop] = mine
    return columns


def class_critic_slots(critic_slots: str, env_id: str, reward: str, class_name: str) -> str:
    """I9, --critic-slots auto: how class `class_name` sends a shared critic, "sender" or "aligned".
    A critic sent as it is (I8 sender) is exact where every agent of the class receives the same
    reward, since their critics then fit one function of the joint state and actions; where each
    agent's reward has a term of its own, re-slotting (I8 aligned) is the closer approximation.
    So auto decides from the scenario's reward definition (mpe_utils.class_rewards_shared), not
    from results; "sender" and "aligned" apply to every class as they are."""
    if critic_slots != "auto":
        return critic_slots
    return "sender" if mpe_utils.class_rewards_shared(env_id, class_name, reward) else "aligned"


@dataclass
class ShareSchedule:
    """[Alg1 L8] and [Alg1 L12]: which classes share, and when. At a policy evolution it says how
    many shares fall due for a class (shares_due, share_interval), records the shares done, and its
    state goes into the checkpoint (state_dict), so that a resumed run shares when an uninterrupted one would."""

    classes: dict[str, list[int]]  # every class: its agents' indices
    sharing: list[str]  # the classes that share (--ps-classes)
    rng: np.random.Generator  # I5: the draws of [Alg1 L8] and the sharing noise, a stream of their own
    share_every: int
    share_every_end: int
    schedule: str
    episodes: float  # I4: the episodes the linear schedule moves over, fixed at the run's start
    last_share_step: dict[str, int] = dataclass_field(default_factory=dict)
    share_credit: dict[str, int] = dataclass_field(default_factory=dict)  # steps carried to the next share
    shares: dict[str, int] = dataclass_field(default_factory=dict)  # per class that can share: shares so far
    seconds: float = 0.0  # time spent sharing, part of the policy evolutions'

    @classmethod
    def start(
        cls, args: "Args", classes: dict[str, list[int]], sharing: list[str], rng: np.random.Generator
    ) -> "ShareSchedule":
        return cls(
            classes,
            sharing,
            rng,
            args.share_every,
            args.share_every_end,
            args.share_schedule,
            args.share_schedule_fraction * args.total_episodes,
            shares={c: 0 for c in sharing if len(classes[c]) > 1},
        )

    def interval(self, episode: int) -> int:
        """[Alg1 L12] I4: the share interval after `episode` training episodes."""
        return share_interval(episode / self.episodes, self.share_every, self.share_every_end, self.schedule, 1.0)

    def due(self, class_name: str, global_step: int, interval: int) -> tuple[int, int]:
        """[Alg1 L12] I3: the shares due now, in environment steps since the class's last share, and the steps carried."""
        since = global_step - self.last_share_step[class_name] if class_name in self.last_share_step else None
        return shares_due(since, self.share_credit.get(class_name, 0), interval)

    def record(self, class_name: str, global_step: int, carried: int, count: int, seconds: float) -> None:
        self.last_share_step[class_name], self.share_credit[class_name] = global_step, carried
        self.shares[class_name] += count
        self.seconds += seconds

    def state_dict(self) -> dict[str, Any]:
        return {
            "sharing_seconds": self.seconds,
            "schedule_episodes": self.episodes,
            "last_share_step": self.last_share_step,
            "share_credit": self.share_credit,
            "shares": self.shares,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        # a larger --total-episodes on resume does not stretch the schedule
        self.seconds, self.episodes = state["sharing_seconds"], state["schedule_episodes"]
        self.last_share_step, self.share_credit, self.shares = state["last_share_step"], state["share_credit"], state["shares"]


@torch.no_grad()
def share_within_class_(
    networks: dict[str, list[nn.Module]],
    indices: list[int],
    source: int,
    share_nets: tuple[str, ...],
    alpha: float,
    noise_std: float,
    rng: np.random.Generator,
    critic_columns: Optional[Callable[[int, int], torch.Tensor]] = None,
    optimizers: Optional[dict[str, list[torch.optim.Optimizer]]] = None,
) -> None:
    """[Alg1 L13]-[Alg1 L15] Soft sharing from the updated agent i to every other agent k of its
    class: theta_k <- alpha * theta_i + (1 - alpha) * theta_k (I1), for each network in share_nets
    (I2). With noise_std > 0 what is transmitted is theta_i + eps, eps ~ N(0, noise_std^2) drawn
    for each k (the paper's future work), so that k moves to alpha * (theta_i + eps) + (1 - alpha)
    * theta_k. Optimizer states are left as they are (I6), unless `optimizers` is given: then each
    receiver's Adam moments move the same way, m_k <- alpha m_i + (1 - alpha) m_k (likewise v), and
    it takes the sender's step count. critic_columns(i, k), where given (I8 aligned), reorders the
    first-layer columns of a shared critic (and of its moments) before they are sent to k."""
    for kind in share_nets:
        for k in indices:
            if k == source:
                continue
            receiving, sending = list(networks[kind][k].parameters()), list(networks[kind][source].parameters())
            columns = critic_columns(source, k) if critic_columns is not None and kind.endswith("critic") else None
            if optimizers is not None and kind in optimizers:
                share_adam_moments_(optimizers[kind][k], receiving, optimizers[kind][source], sending, alpha, columns)
            if columns is not None:
                sending = [sending[0][:, columns], *sending[1:]]  # the first Linear's weight
            for received, sent in zip(receiving, sending):
                if noise_std > 0:
                    sent = sent + torch.from_numpy(rng.standard_normal(sent.shape, dtype=np.float32) * noise_std).to(
                        sent.device
                    )
                # received <- received + alpha * (sent - received): at alpha 1 an exact copy, at 0 no change
                received.lerp_(sent, alpha)


@torch.no_grad()
def share_adam_moments_(
    receiver: torch.optim.Optimizer,
    receiver_params: list[torch.Tensor],
    sender: torch.optim.Optimizer,
    sender_params: list[torch.Tensor],
    alpha: float,
    first_columns: Optional[torch.Tensor],
) -> None:
    """I6, --share-optimizer-state: the receiver's Adam moments of each parameter move toward the
    sender's like the parameter itself, and the receiver takes the sender's step count. A receiver
    that never stepped starts from the sender's state."""
    for position, (param_k, param_i) in enumerate(zip(receiver_params, sender_params)):
        if param_i not in sender.state:
            continue
        state_i = dict(sender.state[param_i])
        if position == 0 and first_columns is not None:
            state_i["exp_avg"], state_i["exp_avg_sq"] = (
                state_i["exp_avg"][:, first_columns],
                state_i["exp_avg_sq"][:, first_columns],
            )
        if param_k not in receiver.state:
            receiver.state[param_k] = {key: value.clone() for key, value in state_i.items()}
            continue
        state_k = receiver.state[param_k]
        state_k["exp_avg"].lerp_(state_i["exp_avg"], alpha)
        state_k["exp_avg_sq"].lerp_(state_i["exp_avg_sq"], alpha)
        state_k["step"].copy_(state_i["step"])


# ---------------------------------------------------------------------------- acting
# Acting runs every environment step on one observation per agent, where torch's per-call
# overhead costs more than a plain numpy forward pass (docs/speed.md). So each class's actors are copied to numpy,
# stacked (they have the same shapes), and the class acts in one batched pass. The copies are
# refreshed after every policy evolution, so they always equal the torch actors.
def actors_to_numpy(actors: list[Actor]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per layer: weights (k, in, out) and biases (k, 1, out) of k same-shaped actors."""
    per_actor = [[m for m in actor.net if isinstance(m, nn.Linear)] for actor in actors]
    return [
        (
            np.stack([layers[depth].weight.detach().cpu().numpy().T for layers in per_actor]),
            np.stack([layers[depth].bias.detach().cpu().numpy()[None, :] for layers in per_actor]),
        )
        for depth in range(len(per_actor[0]))
    ]


def act_numpy(
    weights: list[tuple[np.ndarray, np.ndarray]],
    obs: np.ndarray,
    action_parts: tuple[int, ...],
    rng: Optional[np.random.Generator],
) -> np.ndarray:
    """[L5] gumbel_softmax_sample in numpy for k agents of one class, one observation each:
    obs (k, obs_dim) -> actions (k, action_dim). rng=None gives the noise-free softmax(logits)."""
    hidden = obs[:, None, :]
    for depth, (weight, bias) in enumerate(weights):
        hidden = hidden @ weight + bias
        if depth < len(weights) - 1:
            hidden = np.maximum(hidden, 0.0)
    logits = hidden[:, 0, :]
    if rng is not None:
        # a float32 uniform draw is exactly 0 about once in 2**24: then -log(-log u) is -inf and that action
        # part gets probability 0, the right limit (as in the original code); numpy would warn of it mid-run
        with np.errstate(divide="ignore"):
            logits = logits - np.log(-np.log(rng.random(logits.shape, dtype=np.float32)))
    actions = np.exp(logits - logits.max(axis=1, keepdims=True))  # softmax of a single part
    if len(action_parts) == 1:
        return actions / actions.sum(axis=1, keepdims=True)
    start = 0
    for size in action_parts:  # one softmax per part
        part = np.exp(logits[:, start : start + size] - logits[:, start : start + size].max(axis=1, keepdims=True))
        actions[:, start : start + size] = part / part.sum(axis=1, keepdims=True)
        start += size
    return actions


def act_joint(
    class_weights: list[list[tuple[np.ndarray, np.ndarray]]],
    joint_obs: np.ndarray,
    class_layouts: list[tuple[slice, int, tuple[int, ...]]],
    rng: Optional[np.random.Generator],
) -> np.ndarray:
    """[L5] Every agent's action, concatenated in agent order (mpe2 lists a class's agents together).
    class_layouts: per class, the slice of the joint observation, the agent count, the action parts."""
    actions = [
        act_numpy(weights, joint_obs[span].reshape(count, -1), parts, rng).reshape(-1)
        for weights, (span, count, parts) in zip(class_weights, class_layouts)
    ]
    return actions[0] if len(actions) == 1 else np.concatenate(actions)


# ---------------------------------------------------------------------------- replay buffer
class ReplayBuffer:
    """[L7] Transitions of all agents, stored joint: one row holds every agent's observation (in
    agent order, concatenated), every action, every reward, every next observation and the
    termination flag, side by side in one array, so that a minibatch is one gather of contiguous
    rows (on a full 1e6-row buffer each row drawn is one miss of the memory cache, not five).
    `obs`, `actions`, `rewards`, `next_obs` and `terminated` are named views of its columns.
    Overwrites the oldest row when full."""

    FIELDS = ("obs", "actions", "rewards", "next_obs", "terminated")

    @staticmethod
    def widths(obs_dims: list[int], action_dims: list[int]) -> tuple[int, ...]:
        return sum(obs_dims), sum(action_dims), len(obs_dims), sum(obs_dims), 1

    def __init__(self, capacity: int, obs_dims: list[int], action_dims: list[int]):
        self.capacity = capacity
        widths = self.widths(obs_dims, action_dims)
        self.columns = slices_of(list(widths))  # the fields' columns, in FIELDS' order
        self.rows = np.zeros((capacity, sum(widths)), dtype=np.float32)
        self.obs, self.actions, self.rewards, self.next_obs, self.terminated = (self.rows[:, c] for c in self.columns)
        self.pos = 0
        self.size = 0

    def views(self) -> tuple[np.ndarray, ...]:
        return self.obs, self.actions, self.rewards, self.next_obs, self.terminated

    def add(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray, terminated: bool) -> None:
        self.obs[self.pos] = obs
        self.actions[self.pos] = actions
        self.rewards[self.pos] = rewards
        self.next_obs[self.pos] = next_obs
        self.terminated[self.pos] = terminated
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator, device: torch.device) -> tuple[torch.Tensor, ...]:
        """[L10] Uniform with replacement, like openai/maddpg's make_index. Returns (obs, actions,
        rewards, next_obs, terminated), column views of one gathered (batch_size, width) tensor."""
        index = rng.integers(0, self.size, size=batch_size)
        batch = torch.from_numpy(np.take(self.rows, index, axis=0)).to(
            device
        )  # np.take: faster than rows[index] (docs/speed.md)
        return tuple(batch[:, columns] for columns in self.columns)

    def state_dict(self) -> dict[str, Any]:
        # The filled rows where they are, with the write position: a restored buffer draws the
        # same minibatches from the same generator state, also after it has wrapped around.
        arrays = {name: torch.from_numpy(view[: self.size].copy()) for name, view in zip(self.FIELDS, self.views())}
        return {"capacity": self.capacity, "size": self.size, "pos": self.pos, **arrays}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state["capacity"] != self.capacity:
            raise ConfigError(
                f"the checkpoint's buffer holds {state['capacity']} transitions, --buffer-size is {self.capacity}"
            )
        for name, view in zip(self.FIELDS, self.views()):
            view[: state["size"]] = state[name].numpy()
        self.size, self.pos = state["size"], state["pos"]


# ---------------------------------------------------------------------------- the agents
@dataclass
class Agents:
    """Every agent's four networks and two Adam optimizers (index i: agent i), and the joint layout:
    where each agent's observation and action sit in a joint row, and its action's parts."""

    actors: list[Actor]
    critics: list[Critic]
    target_actors: list[Actor]
    target_critics: list[Critic]
    actor_optimizers: list[torch.optim.Optimizer]
    critic_optimizers: list[torch.optim.Optimizer]
    obs_slices: list[slice]
    action_slices: list[slice]
    action_parts: list[tuple[int, ...]]

    def networks(self) -> dict[str, list[nn.Module]]:
        """The networks by their checkpoint's names (for the bookkeeping)."""
        return {
            "actor": self.actors,
            "critic": self.critics,
            "target_actor": self.target_actors,
            "target_critic": self.target_critics,
        }

    def optimizers(self) -> dict[str, list[torch.optim.Optimizer]]:
        return {"actor": self.actor_optimizers, "critic": self.critic_optimizers}


def make_agents(
    obs_dims: list[int],
    action_dims: list[int],
    action_parts: list[tuple[int, ...]],
    hidden_dim: int,
    learning_rate: float,
    device: torch.device,
) -> Agents:
    """Every network with its own random initialization: openai/maddpg does not copy the online
    weights into the targets at the start."""
    n_agents = len(obs_dims)
    actors = [Actor(obs_dims[i], action_dims[i], hidden_dim).to(device) for i in range(n_agents)]
    critics = [Critic(sum(obs_dims), sum(action_dims), hidden_dim).to(device) for _ in range(n_agents)]
    target_actors = [Actor(obs_dims[i], action_dims[i], hidden_dim).to(device) for i in range(n_agents)]
    target_critics = [Critic(sum(obs_dims), sum(action_dims), hidden_dim).to(device) for _ in range(n_agents)]
    # DEVIATION D1: torch's Adam puts epsilon outside the bias correction of v (TF1's inside);
    # with eps = 1e-8 the two differ only when sqrt(v) is of the order of 1e-8.
    # fused=True: the same Adam in one kernel per step instead of a dozen (docs/speed.md)
    actor_optimizers = [torch.optim.Adam(a.parameters(), lr=learning_rate, fused=True) for a in actors]
    critic_optimizers = [torch.optim.Adam(c.parameters(), lr=learning_rate, fused=True) for c in critics]
    return Agents(
        actors,
        critics,
        target_actors,
        target_critics,
        actor_optimizers,
        critic_optimizers,
        slices_of(obs_dims),
        slices_of(action_dims),
        action_parts,
    )


# ---------------------------------------------------------------------------- one agent's update
class NonFiniteError(RuntimeError):
    """A loss or a parameter became NaN or infinite."""


def update_agent(i: int, batch: tuple[torch.Tensor, ...], agents: Agents, args: Args) -> tuple[float, float, float]:
    """[L11]-[L15] for agent i on its own minibatch. Returns (critic loss, actor loss, mean Q)."""
    obs, actions, rewards, next_obs, terminated = batch
    actors, critics, target_actors, target_critics = agents.actors, agents.critics, agents.target_actors, agents.target_critics
    obs_slices, action_slices, action_parts = agents.obs_slices, agents.action_slices, agents.action_parts
    n_agents = len(actors)

    # [L11] a'_k = Gumbel-Softmax sample of target actor k (openai/maddpg samples, with fresh noise)
    with torch.no_grad():
        next_actions = torch.cat(
            [gumbel_softmax_sample(target_actors[k](next_obs[:, obs_slices[k]]), action_parts[k]) for k in range(n_agents)],
            dim=-1,
        )
        next_q = target_critics[i](next_obs, next_actions)
        y = critic_target(rewards[:, i : i + 1], next_q, terminated, args.gamma)

    # [L12] critic step
    q = critics[i](obs, actions)
    qf_loss = critic_loss(q, y)
    agents.critic_optimizers[i].zero_grad()
    qf_loss.backward()
    clip_grad_norm_per_tensor_(list(critics[i].parameters()), args.grad_clip)
    agents.critic_optimizers[i].step()

    # [L13] actor step: only agent i's action is replaced by its policy's; the others come from D
    logits = actors[i](obs[:, obs_slices[i]])
    policy_action = gumbel_softmax_sample(logits, action_parts[i])
    joint_actions = replace_agent_action(actions, action_slices[i], policy_action)
    pg_loss = actor_loss(critics[i](obs, joint_actions), logits, args.logit_reg)
    actor_params = list(actors[i].parameters())
    agents.actor_optimizers[i].zero_grad()
    pg_loss.backward(inputs=actor_params)  # the critic gets no gradient from the actor loss
    clip_grad_norm_per_tensor_(actor_params, args.grad_clip)
    agents.actor_optimizers[i].step()

    # [L15] openai/maddpg soft-updates agent i's targets right after its own update
    soft_update_(target_actors[i], actors[i], args.tau)
    soft_update_(target_critics[i], critics[i], args.tau)
    return qf_loss.item(), pg_loss.item(), q.mean().item()


# ---------------------------------------------------------------------------- the policy evolution
def policy_evolution(
    buffer: ReplayBuffer,
    agents: Agents,
    minibatch_rng: np.random.Generator,
    args: Args,
    device: torch.device,
    schedule: ShareSchedule,
    global_step: int,
    episode: int,
) -> dict[int, tuple[float, float, float]]:
    """[Alg1 L7]-[Alg1 L16] One policy evolution of MADDPG-PS, at `global_step` after `episode`
    episodes. Per class: one agent drawn [Alg1 L8] and updated on its own minibatch and reward
    [Alg1 L9]-[Alg1 L11], then the shares that fall due from it to its classmates [Alg1 L12]-[Alg1 L15],
    recorded in `schedule`. A class that does not share trains as in MADDPG: every agent updated, in
    order. Returns {agent: (critic loss, actor loss, mean Q)} for the updated agents."""
    interval = schedule.interval(episode)  # [Alg1 L12] I4
    # I8: the columns a shared critic is sent with where the class's critics are aligned (I9: auto, per class)
    aligned_columns = functools.partial(
        aligned_critic_columns,
        agents.obs_slices[-1].stop + agents.action_slices[-1].stop,
        agents.obs_slices,
        agents.action_slices,
    )
    losses = {}
    for class_name, indices in schedule.classes.items():  # [Alg1 L7]
        sharing = class_name in schedule.sharing
        # [Alg1 L8] one agent of a sharing class; every agent of the others, as in MADDPG
        updated = [indices[schedule.rng.integers(len(indices))]] if sharing else indices
        for i in updated:  # [L9]
            batch = buffer.sample(args.batch_size, minibatch_rng, device)  # [L10] [Alg1 L9]
            # [Alg1 L10]-[Alg1 L11] agent i's own reward and critic over all agents
            losses[i] = update_agent(i, batch, agents, args)
        if not (sharing and len(indices) > 1):
            continue
        due, carried = schedule.due(class_name, global_step, interval)  # [Alg1 L12] I3
        if due:
            aligned = class_critic_slots(args.critic_slots, args.env, args.reward, class_name) == "aligned"
            critic_columns = aligned_columns if aligned else None
            share_start = time.perf_counter()
            networks, optimizers = agents.networks(), agents.optimizers() if args.share_optimizer_state else None
            for _ in range(due):
                share_within_class_(
                    networks,
                    indices,
                    updated[0],
                    args.share_nets,
                    args.alpha,
                    args.share_noise,
                    schedule.rng,
                    critic_columns,
                    optimizers,
                )  # [Alg1 L13]-[Alg1 L15]
            schedule.record(class_name, global_step, carried, due, time.perf_counter() - share_start)
    return losses


EVALUATION_SEED_OFFSET = 10_000  # the final evaluation's episodes are not the first training episodes


def evaluate(
    env: Any,
    actors: list[Actor],
    specs: list[mpe_utils.AgentSpec],
    episodes: int,
    seed: int,
    env_id: str,
    max_cycles: int,
    frames: Optional[list[np.ndarray]] = None,
    reward: str = "env",
    id_features: Optional[list[np.ndarray]] = None,
) -> dict[str, Any]:
    """DEVIATION D5 (openai/maddpg has no evaluation): noise-free episodes, each agent playing
    softmax(logits) per action part, without Gumbel noise.
    env must be built with benchmark_data=True where the scenario has task metrics."""
    names = [spec.name for spec in specs]
    classes = mpe_utils.agent_classes(specs)
    layouts = class_layouts_of(specs, classes)
    weights = [actors_to_numpy([actors[i] for i in idx]) for idx in classes.values()]
    action_slices = slices_of([spec.action_dim for spec in specs])
    returns = np.zeros((episodes, len(specs)))
    metrics = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        episode_metrics: dict[str, float] = {}
        for _ in range(max_cycles):
            if frames is not None and episode == 0:
                frames.append(env.render())
            joint_action = act_joint(weights, joint_observation(obs, names, id_features), layouts, None)
            obs, rewards, terminations, truncations, infos = env.step(env_actions(joint_action, names, action_slices))
            returns[episode] += received_rewards(rewards, names, reward, env_id, env)
            for key, value in mpe_utils.step_task_metrics(env_id, infos, names).items():
                episode_metrics[key] = episode_metrics.get(key, 0.0) + value
            if any(terminations.values()) or any(truncations.values()):
                break
        metrics.append(episode_metrics)
    return {
        "episodes": episodes,
        "action": "softmax(logits) per action part, no Gumbel noise",
        "return_per_agent": {name: float(returns[:, i].mean()) for i, name in enumerate(names)},
        "return_per_class": {c: float(returns[:, idx].mean()) for c, idx in classes.items()},
        "team_return": float(returns.sum(axis=1).mean()),
        "return_per_episode": returns.mean(axis=1).tolist(),  # mean over agents, one per episode
        "task_metrics": mpe_utils.summarize_task_metrics(env_id, metrics, max_cycles),
    }


# ---------------------------------------------------------------------------- the environment's side
def counts_of(args: Args) -> dict[str, Optional[int]]:
    return {flag: getattr(args, flag) for flag in mpe_utils.COUNT_FLAGS}


def agent_id_features(classes: dict[str, list[int]], n_agents: int) -> list[np.ndarray]:
    """DEVIATION D7 (--agent-id): per agent, the one-hot of its index within its class, which is
    appended to its observation so that agents with the same (or shared) networks can still act
    differently on the same observation."""
    features = [np.zeros(0, dtype=np.float32)] * n_agents
    for indices in classes.values():
        for position, i in enumerate(indices):
            features[i] = np.eye(len(indices), dtype=np.float32)[position]
    return features


def observed_specs(
    specs: list[mpe_utils.AgentSpec], classes: dict[str, list[int]], agent_id: bool
) -> tuple[list[mpe_utils.AgentSpec], Optional[list[np.ndarray]]]:
    """DEVIATION D7 (--agent-id): the networks see every observation with its one-hot appended, so
    each observation grows by its class's size; without the flag, the specs as they are."""
    if not agent_id:
        return specs, None
    features = agent_id_features(classes, len(specs))
    return [replace(spec, obs_dim=spec.obs_dim + len(feature)) for spec, feature in zip(specs, features)], features


def joint_observation(
    obs_dict: dict[str, np.ndarray], names: list[str], id_features: Optional[list[np.ndarray]]
) -> np.ndarray:
    """Every agent's observation, concatenated in agent order (with its one-hot under --agent-id)."""
    if id_features is None:
        return np.concatenate([obs_dict[name] for name in names])
    return np.concatenate([part for name, feature in zip(names, id_features) for part in (obs_dict[name], feature)])


def received_rewards(reward_dict: dict[str, float], names: list[str], reward: str, env_id: str, env: Any) -> np.ndarray:
    """[L6] The rewards the agents learn from: mpe2's, or under --reward team the original's shared
    reward, the same for every agent (DEVIATION D6)."""
    rewards = np.array([reward_dict[name] for name in names], dtype=np.float32)
    if reward == "team":
        rewards[:] = mpe_utils.team_reward(env_id, env, np.array([reward_dict[name] for name in names]))
    return rewards


def slices_of(sizes: list[int]) -> list[slice]:
    """Consecutive slices of the given sizes: each agent's columns in a joint row."""
    offsets = np.cumsum([0] + sizes)
    return [slice(int(offsets[i]), int(offsets[i + 1])) for i in range(len(sizes))]


def class_layouts_of(
    specs: list[mpe_utils.AgentSpec], classes: dict[str, list[int]]
) -> list[tuple[slice, int, tuple[int, ...]]]:
    """For act_joint: per class, its slice of the joint observation, its agent count, its action parts."""
    offsets = np.cumsum([0] + [spec.obs_dim for spec in specs])
    return [
        (slice(int(offsets[idx[0]]), int(offsets[idx[-1] + 1])), len(idx), specs[idx[0]].action_parts)
        for idx in classes.values()
    ]


def env_actions(
    joint_action: np.ndarray, names: list[str], action_slices: list[slice], global_step: Optional[int] = None
) -> dict[str, np.ndarray]:
    """[L6] The joint action as the env takes it, one array per agent. NonFiniteError naming the
    first agent whose action is NaN: finite but huge parameters (4e30 after --share-noise 1e30)
    overflow in the softmax, and the env would stop with a traceback instead."""
    actions = {name: joint_action[action_slices[i]] for i, name in enumerate(names)}
    if not np.isfinite(joint_action).all():
        bad = next(name for name in names if not np.isfinite(actions[name]).all())
        raise NonFiniteError(
            f"non-finite action of agent {bad}" + (f" at env step {global_step}" if global_step is not None else "")
        )
    return actions


def seed_everything(args: Args) -> None:
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic
    torch.set_num_threads(args.torch_threads)
    # huge parameters overflow in acting: env_actions reports it in one line, numpy's warnings would add four
    np.seterr(over="ignore", invalid="ignore")


def reset_env(env: Any, args: Args, checkpoint: Optional[dict[str, Any]]) -> dict[str, np.ndarray]:
    """The first reset, seeded; a resumed run continues the env's random stream where it stopped."""
    obs_dict, _ = env.reset(seed=args.seed)
    if args.resume:
        env.unwrapped.np_random.bit_generator.state = checkpoint["rng"]["env"]
        obs_dict, _ = env.reset()
    return obs_dict


# ---------------------------------------------------------------------------- the run
def train(args: Args, checkpoint: Optional[dict[str, Any]]) -> None:
    """A whole run, new or resumed from `checkpoint`: the networks, the training loop [L1]-[L17], the end
    of the run. The bookkeeping it calls (checkpoints, summaries, logs, signals) is below the banner."""
    seed_everything(args)
    device = torch.device("cuda" if args.cuda else "cpu")
    env = mpe_utils.make_env(args.env, counts_of(args), args.max_cycles, backend=args.env_backend)
    specs = mpe_utils.agent_specs(env)
    env_config = mpe_utils.env_config(args.env, counts_of(args), args.max_cycles, specs)
    if checkpoint is not None:
        guard(mpe_utils.check_env_config, checkpoint["env_config"], env_config, args.resume)
    names = [spec.name for spec in specs]
    n_agents = len(specs)
    classes = mpe_utils.agent_classes(specs)
    sharing_classes = guard(resolve_ps_classes, args.ps_classes, classes, args.env)
    specs, id_features = observed_specs(specs, classes, args.agent_id)  # D7
    obs_dims = [spec.obs_dim for spec in specs]
    action_dims = [spec.action_dim for spec in specs]
    action_parts = [spec.action_parts for spec in specs]

    # ---------------------------------------------------------------- networks [Alg1 L1]
    check_networks_fit(args.hidden_dim, obs_dims, action_dims)  # before torch allocates them
    agents = make_agents(obs_dims, action_dims, action_parts, args.hidden_dim, args.learning_rate, device)
    networks, optimizers = agents.networks(), agents.optimizers()  # by name, for the bookkeeping

    check_buffer_fits(args.buffer_size, obs_dims, action_dims)
    buffer = ReplayBuffer(args.buffer_size, obs_dims, action_dims)
    # DEVIATION D4: numpy generators instead of TF's and Python's `random`; the same draws in law
    # (uniform noise for the Gumbel samples; minibatch indices uniform with replacement)
    rngs = {
        "action": np.random.default_rng([args.seed, 0]),  # exploration noise [L2]
        "minibatch": np.random.default_rng([args.seed, 1]),  # minibatch indices [L10]
        # I5: the draws of [Alg1 L8] (and the sharing noise) have their own stream, so that the
        # rest of the run's randomness does not depend on them
        "share": np.random.default_rng([args.seed, 2]),
    }
    schedule = ShareSchedule.start(args, classes, sharing_classes, rngs["share"])
    stop = StopRequest()  # from here on a signal stops the run after an episode, with its checkpoint
    run = Run(args, checkpoint, env, env_config, names, classes, networks, optimizers, buffer, rngs, schedule)
    print(
        f"{ALGORITHM} on {args.env}: {n_agents} agents in classes "
        + ", ".join(f"{c} x{len(idx)}" for c, idx in classes.items())
        + f"; sharing: {', '.join(sharing_classes) or 'no class'}"
        + "".join(
            f" ({c}: critics {class_critic_slots(args.critic_slots, args.env, args.reward, c)}, I9)"
            for c in sharing_classes
            if args.critic_slots == "auto" and any(net.endswith("critic") for net in args.share_nets) and len(classes[c]) > 1
        )
        # a class of one has nobody to share with: it trains as in maddpg.py
        + "".join(f" ({c}: one agent, nothing to share)" for c in sharing_classes if len(classes[c]) == 1)
        + f"; {args.total_episodes} episodes; run directory {run.run_dir}",
        flush=True,
    )
    class_layouts = class_layouts_of(specs, classes)
    acting_weights = [actors_to_numpy([agents.actors[i] for i in idx]) for idx in classes.values()]
    obs_dict = reset_env(env, args, checkpoint)  # [L3]
    del checkpoint  # restored: its copy of the buffer (up to 0.5 GB) is not held for the rest of the run
    try:
        while run.episode < args.total_episodes:  # [L1] [Alg1 L2]
            obs = joint_observation(obs_dict, names, id_features)
            episode_return = np.zeros(n_agents)
            for step in range(args.max_cycles):  # [L4] [Alg1 L3]
                # [L5] [Alg1 L4] a_i = Gumbel-Softmax sample of mu_i(o_i)
                joint_action = act_joint(acting_weights, obs, class_layouts, rngs["action"])
                # [L6] [Alg1 L5]
                next_obs_dict, reward_dict, terminations, truncations, infos = env.step(
                    env_actions(joint_action, names, agents.action_slices, run.global_step)
                )
                next_obs = joint_observation(next_obs_dict, names, id_features)
                rewards = received_rewards(reward_dict, names, args.reward, args.env, env)
                # DEVIATION D3: a real termination is stored and not bootstrapped (openai/maddpg's
                # done was always False); no scenario here terminates, so this changes nothing
                terminated = any(terminations.values())
                # [L7] [Alg1 L6] the time limit (truncation) is not stored: it bootstraps
                buffer.add(obs, joint_action, rewards, next_obs, terminated)
                obs = next_obs  # [L8]
                episode_return += rewards
                run.global_step += 1

                if buffer.size >= args.learning_starts and run.global_step % args.train_every == 0:
                    distances_before = run.distances(sharing_classes) if run.log_due() else {}
                    before = run.optimizer_snapshot()  # at log steps only: a diagnostic
                    update_start = time.perf_counter()
                    losses = policy_evolution(
                        buffer, agents, rngs["minibatch"], args, device, schedule, run.global_step, run.episode
                    )  # [Alg1 L7]-[Alg1 L16]
                    acting_weights = [actors_to_numpy([agents.actors[i] for i in idx]) for idx in classes.values()]
                    run.policy_evolution_seconds += time.perf_counter() - update_start
                    run.policy_evolutions += 1
                    check_finite(losses, networks, names, run.global_step)
                    run.log_losses(losses, schedule.interval(run.episode), distances_before, before)
                    run.last_update.update({i: run.policy_evolutions for i in losses})

                if terminated or any(truncations.values()):
                    break

            run.end_episode(episode_return)
            if stop.signals or run.log_error:  # a signal, or a log that cannot be written (Run.log)
                break
            if args.checkpoint_every and run.episode % args.checkpoint_every == 0 and run.episode < args.total_episodes:
                run.checkpoint()
            if run.episode < args.total_episodes:
                obs_dict, _ = env.reset()  # [L3] after the checkpoint, which holds the env's stream before it
    except (NonFiniteError, WriteError) as error:  # diverged, or a full disk: one line, the last checkpoint kept
        run.fail(error)
    finish_run(run, stop, specs, id_features)


# ============================================================================ run bookkeeping (not the algorithm)
# The command line's checks and the resume rules, the numerics, --evaluate, the run directory,
# checkpoints, returns.csv, summary.json, signals, progress, diagnostics and TensorBoard logs:
# main() and train() call these, and none of it changes a number. Above this line the only
# bookkeeping is train()'s calls into `run` and `stop`, its first line of output and its timer of
# the policy evolutions, and in maddpg_ps.py policy_evolution's timer of the shares.
def fail(message: str, status: int = 2) -> NoReturn:
    """One `error:` line, then exit: 2 for bad input and for a run that diverged, 1 for a file that could not be written."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(status)


def guard(function: Callable[..., Any], *arguments: Any) -> Any:
    """function(*arguments), with a ConfigError turned into one `error:` line and exit status 2."""
    try:
        return function(*arguments)
    except ConfigError as error:
        fail(str(error))


# The diagnostics that the logs report (optimizer steps and moments, the sharing classes' spread,
# the first non-finite network); none of them changes a number.
@torch.no_grad()
def step_and_moment_cosine(
    network: nn.Module, params_before: list[torch.Tensor], moments_before: list[Optional[torch.Tensor]]
) -> tuple[float, float]:
    """After a network's optimizer step: the L2 size of the step, and the cosine between Adam's first
    moment before the step and the gradient the step applied (still in .grad); NaN before the
    network's first step, which has no moment yet."""
    params = list(network.parameters())
    step = torch.sqrt(sum(((p.detach() - before) ** 2).sum() for p, before in zip(params, params_before)))
    if any(m is None for m in moments_before) or any(p.grad is None for p in params):
        return step.item(), float("nan")
    gradient = torch.cat([p.grad.reshape(-1) for p in params])
    moment = torch.cat([m.reshape(-1) for m in moments_before])
    return step.item(), F.cosine_similarity(gradient, moment, dim=0).item()


def mean_pairwise_distance(modules: list[nn.Module]) -> float:
    """The mean L2 distance between the flattened parameters of every pair of the modules."""
    flat = torch.stack([torch.cat([p.flatten() for p in module.parameters()]) for module in modules])
    return torch.pdist(flat).mean().item()


def first_non_finite(named_modules: list[tuple[str, nn.Module]]) -> Optional[str]:
    for name, module in named_modules:
        for param in module.parameters():
            if not torch.isfinite(param).all():
                return name
    return None


# 3: a SHA-256 of the contents; 2: per-episode elapsed seconds, the policy-evolution count (and MADDPG-PS's share counts)
CHECKPOINT_FORMAT = 3
# Flags a resumed run may change; every other flag must match the checkpoint's value.
RESUME_OVERRIDABLE = {
    "total_episodes",
    "print_every",
    "log_every",
    "checkpoint_every",
    "checkpoint_buffer",
    "resume",
    "cuda",
    "torch_threads",
    "track",
    "save_model",
    "capture_video",
    "eval_episodes",
    "env_backend",
}
# Flags that make no sense with --evaluate: the run's bookkeeping and the algorithm's training settings
TRAINING_ONLY = {
    "resume",
    "checkpoint_every",
    "checkpoint_buffer",
    "save_model",
    "track",
    "total_episodes",
    "learning_rate",
    "gamma",
    "tau",
    "batch_size",
    "buffer_size",
    "learning_starts",
    "train_every",
    "grad_clip",
    "logit_reg",
    "ps_classes",
    "share_every",
    "alpha",
    "share_nets",
    "share_schedule",
    "share_every_end",
    "share_schedule_fraction",
    "share_noise",
    "critic_slots",
    "share_optimizer_state",
}
# The integer flags' least values
MINIMUMS = {
    "seed": 0,
    "max_cycles": 1,
    "total_episodes": 1,
    "batch_size": 1,
    "buffer_size": 1,
    "train_every": 1,
    "hidden_dim": 1,
    "logit_reg": 0,
    "torch_threads": 1,
    "print_every": 1,
    "log_every": 1,
    "checkpoint_every": 0,
    "eval_episodes": 1,
    "share_every": 1,
    "share_every_end": 1,
}
MAX_CYCLES = 10_000  # steps per episode at most: Ctrl-C ends a run at an episode's end, within seconds
EXP_NAME_MAX_BYTES = 200  # with the env, seed and time, the run directory's name stays under 255 bytes


def validate_args(args: Args) -> None:
    """One ConfigError naming the first bad value and its valid range."""

    def need(ok: bool, message: str) -> None:
        if not ok:
            raise ConfigError(message)

    def utf8(text: str) -> bool:  # argv's undecodable bytes arrive as lone surrogates, which UTF-8 cannot encode
        return not re.search("[\ud800-\udfff]", text)

    defaults = Args()
    mpe_utils.scenario_kwargs(args.env, counts_of(args))  # unknown env, inapplicable counts
    if args.env_backend == "fast":
        mpe_utils.check_fast_backend()
    if args.reward == "team":
        mpe_utils.check_team_reward(args.env)
    need(args.output_dir != "", "--output-dir must name a folder (default: runs)")
    need(utf8(args.output_dir), f"--output-dir is not valid UTF-8 ({args.output_dir!r}), which TensorBoard's writer needs")
    name, size = args.exp_name, len(args.exp_name.encode("utf-8", "surrogatepass"))
    shown = repr(name if len(name) <= 60 else name[:60] + "...")
    for bad, problem in (
        (not utf8(name), f"is not valid UTF-8 ({name!r})"),
        (not 1 <= size <= EXP_NAME_MAX_BYTES, f"must be 1 to {EXP_NAME_MAX_BYTES} bytes long, got {size}: {shown}"),
        ("/" in name or "\\" in name or os.sep in name, f"must not contain a path separator, got {shown}"),
        (".." in name, f"must not contain '..', got {shown}"),
        (not name.isprintable(), f"must be printable, got {shown}"),
    ):
        need(not bad, f"--exp-name {problem}; it names one folder inside --output-dir (e.g. my_run-2)")
    for field, minimum in MINIMUMS.items():
        need(getattr(args, field) >= minimum, f"{mpe_utils.flag_name(field)} must be >= {minimum}, got {getattr(args, field)}")
    need(
        np.isfinite(args.learning_rate) and args.learning_rate > 0,
        f"--learning-rate must be a finite number > 0, got {args.learning_rate}",
    )
    need(0.0 <= args.gamma <= 1.0, f"--gamma must be in [0, 1], got {args.gamma}")
    need(0.0 < args.tau <= 1.0, f"--tau must be in (0, 1], got {args.tau}")
    need(
        1 <= args.learning_starts <= args.buffer_size,
        f"--learning-starts must be in [1, --buffer-size={args.buffer_size}], got {args.learning_starts}",
    )
    need(args.grad_clip > 0, f"--grad-clip must be > 0, got {args.grad_clip}")
    need(
        args.seed <= 2**32 - 1 - EVALUATION_SEED_OFFSET,  # numpy's seeds stop at 2**32 - 1; the evaluation adds the offset
        f"--seed must be in [0, {2**32 - 1 - EVALUATION_SEED_OFFSET}], got {args.seed}",
    )
    need(
        args.batch_size <= args.buffer_size,
        f"--batch-size must be <= --buffer-size={args.buffer_size} (a minibatch is drawn from the buffer), got {args.batch_size}",
    )
    need(
        args.max_cycles <= MAX_CYCLES,
        f"--max-cycles must be in [1, {MAX_CYCLES}] (a stop waits for the episode's end), got {args.max_cycles}",
    )
    need(0.0 <= args.alpha <= 1.0, f"--alpha must be in [0, 1], got {args.alpha}")
    need(
        len(args.share_nets) >= 1 and len(set(args.share_nets)) == len(args.share_nets),
        f"--share-nets takes distinct names among {', '.join(SHARE_NETS)}, got {' '.join(args.share_nets) or 'none'}",
    )
    need(
        0.0 < args.share_schedule_fraction <= 1.0,
        f"--share-schedule-fraction must be in (0, 1], got {args.share_schedule_fraction}",
    )
    for field in ("share_every_end", "share_schedule_fraction") if args.share_schedule == "constant" else []:
        need(
            getattr(args, field) == getattr(defaults, field),
            f"{mpe_utils.flag_name(field)} does not apply to --share-schedule constant",
        )
    need(np.isfinite(args.share_noise) and args.share_noise >= 0, f"--share-noise must be >= 0, got {args.share_noise}")
    typed, shares = flags_on_command_line(sys.argv[1:]), args.ps_classes != ["none"]  # flags that apply to some runs only
    for field, applies, reason in (
        ("critic_slots", shares and any(n.endswith("critic") for n in args.share_nets), "no critic is shared"),
        (
            "share_optimizer_state",
            shares and bool({"actor", "critic"} & set(args.share_nets)),
            "no network with an optimizer is shared",
        ),
    ):
        switch = "--no-share-optimizer-state" if field == "share_optimizer_state" and not args.share_optimizer_state else None
        need(
            applies or field not in typed,
            f"{switch or mpe_utils.flag_name(field)} does not apply here: {reason} "
            f"(--ps-classes {' '.join(args.ps_classes or ['(all)'])}, --share-nets {' '.join(args.share_nets)})",
        )
    need(not (args.resume and args.evaluate), "--resume and --evaluate exclude each other; pick one")
    need(not args.cuda or torch.cuda.is_available(), "--cuda was given but torch finds no CUDA device")
    for field in sorted(TRAINING_ONLY) if args.evaluate else []:
        need(getattr(args, field) == getattr(defaults, field), f"{mpe_utils.flag_name(field)} does not apply to --evaluate")
    if args.track:
        import importlib.util  # whether wandb is there, without its slow import

        need(importlib.util.find_spec("wandb") is not None, "--track needs wandb, which is not installed (pip install wandb)")


def check_finite(
    losses: dict[int, tuple[float, ...]], networks: dict[str, list[nn.Module]], names: list[str], global_step: int
) -> None:
    """NonFiniteError naming the first agent whose loss is NaN or infinite, and its bad network."""
    bad_agents = [i for i, values in losses.items() if not np.isfinite(values).all()]
    if bad_agents:
        bad_net = first_non_finite([(kind, nets[bad_agents[0]]) for kind, nets in networks.items()])
        raise NonFiniteError(
            f"non-finite {'parameters in the ' + bad_net if bad_net else 'loss'} "
            f"of agent {names[bad_agents[0]]} at env step {global_step}"
        )


# Portable numerics (--numerics portable; docs/running.md, "Reproducibility"): the same floats on
# every x86-64 CPU with AVX2, Intel or AMD. Each library picks its kernels by the CPU it finds when
# it loads, so these caps must be in the environment before numpy and torch are imported: the sweep
# and the fingerprint set them in each run's environment, and a run started by hand without them
# starts itself again with them (enter_numerics). They make a run slower (MKL's compatible path
# makes the matrix products slower; docs/speed.md has the figures), so the default is native.
PORTABLE_NUMERICS = {
    "ATEN_CPU_CAPABILITY": "avx2",  # torch's vectorised kernels: AVX-512 CPUs would take avx512
    "MKL_CBWR": "COMPATIBLE",  # MKL: one code path on Intel and AMD (AVX2 differs between the two vendors)
    "ONEDNN_MAX_CPU_ISA": "AVX2",  # oneDNN's kernels
    "OPENBLAS_CORETYPE": "Haswell",  # numpy's OpenBLAS, the acting path's matmuls: kernels differ per core type
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",  # numpy's own SIMD loops stop at AVX2
}


def cpu_identity() -> dict[str, str]:
    """The CPU as the operating system reports it: vendor and model from /proc/cpuinfo (Linux), else
    Python's platform module, and the architecture. No instruction is run to ask the CPU itself, so
    under qemu-user (whose /proc/cpuinfo is the host's) this is the host: the fingerprint's emulated
    check asks the emulated CPU with the `cpuid` tool under the same launcher (benchmarks/fingerprint.py)."""
    fields_seen: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                fields_seen.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    return {
        "vendor": fields_seen.get("vendor_id") or "unknown",
        "model": fields_seen.get("model name") or platform.processor() or "unknown",
        "machine": platform.machine(),
    }


def cpu_has_avx2() -> bool:
    """Whether the caps can apply: an x86-64 CPU whose flags list AVX2 and FMA (elsewhere, native)."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line.split() for line in f if line.startswith("flags")), [])
    except OSError:
        return False
    return {"avx2", "fma"} <= set(flags)


def numerics_in_force() -> dict[str, Optional[str]]:
    return {name: os.environ.get(name) for name in PORTABLE_NUMERICS}


def numerics_settings(mode: str) -> dict[str, Optional[str]]:
    """What --numerics `mode` puts in force on this machine: the caps (portable, on an x86-64 CPU with
    AVX2 and FMA) or none of them (native, or a CPU where the caps cannot apply)."""
    portable = mode == "portable" and cpu_has_avx2()
    return {name: value if portable else None for name, value in PORTABLE_NUMERICS.items()}


def enter_numerics(wanted: dict[str, Optional[str]], why: str) -> None:
    """Make `wanted` the caps in force (None: unset). A cap set in the environment to another value is a
    ConfigError naming it, never overridden; caps that are only missing are added by starting the script
    again with them (os.execv keeps the process and its arguments), since numpy and torch read them when
    they load. `why` says whose numerics they are, for the messages."""
    in_force = numerics_in_force()
    for name, value in wanted.items():
        if in_force[name] is not None and in_force[name] != value:
            need = f"{name}={value}" if value is not None else f"{name} unset"
            raise ConfigError(
                f"{name}={in_force[name]} is set in the environment, but {why} needs {need}: "
                f"change it, so that the run computes the floats it should"
            )
    if in_force == wanted:
        return
    if os.name != "posix":  # Windows' exec starts another process: ask for the caps instead
        raise ConfigError(
            f"{why} needs "
            + " ".join(f"{n}={v}" for n, v in wanted.items() if v)
            + " in the environment before Python starts (docs/running.md, Reproducibility)"
        )
    print(
        "numerics: starting again with "
        + " ".join(f"{n}={v}" for n, v in wanted.items() if v and not in_force[n])
        + f" in the environment ({why})",
        flush=True,
    )
    os.execve(sys.executable, sys.orig_argv, {**os.environ, **{n: v for n, v in wanted.items() if v}})


def numerics_record() -> dict[str, Any]:
    """What decides a run's floats on a CPU (docs/running.md, "Reproducibility"): the mode, the caps in
    force, the CPU (cpu_identity), torch's kernels as torch chose them, and the libraries' versions."""
    mkl = re.search(r"Math Kernel Library Version ([0-9.]+)", torch.__config__.show())
    in_force = numerics_in_force()
    return {
        # what is in force, whatever set it: native (no cap: the default, or a CPU without AVX2),
        # portable (every cap), or custom (some, or other values, set by hand)
        "mode": "portable" if in_force == PORTABLE_NUMERICS else "native" if not any(in_force.values()) else "custom",
        "settings": in_force,
        **cpu_identity(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "mkl": mkl.group(1) if mkl else None,
    }


class WriteError(RuntimeError):
    """A file of the run could not be written (a full disk, a folder made read-only): one line names it and why."""


def write_atomically(path: str, write: Callable[[Any], Any]) -> None:
    """write(binary file) into a temporary beside `path`, then a rename: never half-written. A failed
    write is a WriteError, and the file stays as it was (the last good checkpoint)."""
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "wb") as f:
            try:
                write(f)
            except RuntimeError as error:  # torch.save's "enforce fail at inline_container.cc", which hides why
                if not isinstance(error.__context__, OSError):
                    raise
                raise error.__context__ from None
        os.replace(tmp, path)
    except OSError as error:
        raise WriteError(f"cannot write {path!r}: {error.strerror or error}") from None
    finally:
        with contextlib.suppress(OSError):  # where it cannot be removed now, the next resume removes it
            os.remove(tmp)


def write_json(path: str, data: dict[str, Any]) -> None:
    write_atomically(path, lambda f: f.write(json.dumps(data, indent=2).encode()))


def payload_digest(payload: Any) -> str:
    """The SHA-256 of a checkpoint's contents, whatever torch's file layout: every key, string and
    number, and every tensor's dtype, shape and bytes, in order. torch.load checks no sum, so one
    changed byte would otherwise load as a changed weight or random state, silently."""
    digest = hashlib.sha256()

    def feed(item: Any) -> None:
        if isinstance(item, dict):
            digest.update(b"{%d" % len(item))
            for key, value in item.items():
                feed(key)
                feed(value)
        elif isinstance(item, (list, tuple)):
            digest.update(b"%s%d" % (b"[" if isinstance(item, list) else b"(", len(item)))
            for value in item:
                feed(value)
        elif isinstance(item, torch.Tensor):
            flat = item.detach().cpu().contiguous().reshape(-1)
            digest.update(f"t{flat.dtype}{tuple(item.shape)}".encode())
            digest.update(flat.view(torch.uint8).numpy())
        elif isinstance(item, str):
            data = item.encode("utf-8", "surrogatepass")
            digest.update(b"s%d:" % len(data) + data)
        elif item is None or isinstance(item, (bool, int, float)):
            digest.update(f"{type(item).__name__}:{item!r};".encode())
        else:
            raise TypeError(f"a checkpoint cannot hold a {type(item).__name__}")

    feed(payload)
    return digest.hexdigest()


RUN_LOCKS: list[Any] = []  # locks taken before a run's folder is read (a resume's), held for the process's life


def lock_run_dir(run_dir: str) -> Any:
    """An exclusive lock on the run directory for this process's life (run.lock, holding the pid): a
    second process on the run is refused in one line; the kernel drops it however the process ends.
    None on Windows (no fcntl), where nothing guards a run directory."""
    try:
        import fcntl
    except ImportError:
        return None
    try:
        lock = open(os.path.join(run_dir, "run.lock"), "a+")
    except OSError as error:
        fail(f"cannot write into the run directory {run_dir!r}: {error.strerror}")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.seek(0)
        holder = lock.read().strip() or "?"
        lock.close()
        if holder == str(os.getpid()):  # this process, in an earlier run on the directory (a test, a notebook)
            return None
        fail(
            f"{run_dir!r} is being run by another process (pid {holder}, which holds its run.lock): wait for it to "
            f"end, or stop it (Ctrl-C or SIGTERM checkpoint it) and then resume"
        )
    with contextlib.suppress(OSError):  # the pid is for the message above; a full disk costs only that
        lock.seek(0)
        lock.truncate()
        lock.write(f"{os.getpid()}\n")
        lock.flush()
    return lock


def remove_stale_temporaries(run_dir: str) -> None:
    """Remove the temporaries (write_atomically's NAME.tmpPID, up to a checkpoint's size each) that a process
    killed while writing left; those of another live process are kept: it may be writing."""
    for name in os.listdir(run_dir):
        match = re.search(r"\.tmp(\d+)$", name)
        if not match:
            continue
        try:
            if int(match.group(1)) != os.getpid():  # this process writes nothing while it cleans up
                os.kill(int(match.group(1)), 0)
                continue  # alive: it may be writing
        except PermissionError:
            continue  # alive, another user's
        except (ProcessLookupError, OverflowError):
            pass
        with contextlib.suppress(OSError):
            os.remove(os.path.join(run_dir, name))


def check_networks_fit(hidden_dim: int, obs_dims: list[int], action_dims: list[int]) -> None:
    """Networks larger than the machine's memory are one line, not torch's allocation error: per agent
    an actor and a critic (two hidden layers) and their targets, the online ones with their gradients
    and Adam's two moments, in float32."""
    joint = sum(obs_dims) + sum(action_dims)
    online = sum(
        (obs + 1) * hidden_dim
        + (hidden_dim + 1) * hidden_dim
        + (hidden_dim + 1) * action  # actor
        + (joint + 1) * hidden_dim
        + (hidden_dim + 1) * hidden_dim
        + hidden_dim
        + 1  # critic
        for obs, action in zip(obs_dims, action_dims)
    )
    needed = 4 * online * (4 + 1)  # parameters, gradients, two moments; the targets' parameters
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not a POSIX system: torch's own error, then
        return
    if needed > memory:
        fail(
            f"--hidden-dim {hidden_dim} needs {needed / 2**30:.1f} GiB for the networks and their Adam state, more than "
            f"this machine's {memory / 2**30:.1f} GiB of memory (the default is 64)"
        )


def check_buffer_fits(capacity: int, obs_dims: list[int], action_dims: list[int]) -> None:
    """A buffer larger than the machine's memory is one line with the --buffer-size that fits, not
    numpy's allocation error. (A buffer only fills as the run goes, so one below the memory starts.)"""
    row_bytes = 4 * sum(ReplayBuffer.widths(obs_dims, action_dims))
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not a POSIX system: numpy's own error, then
        return
    if capacity * row_bytes > memory:
        fail(
            f"--buffer-size {capacity} needs {capacity * row_bytes / 2**30:.1f} GiB ({row_bytes} bytes per transition), "
            f"more than this machine's {memory / 2**30:.1f} GiB of memory; --buffer-size "
            f"{int(memory * 0.8) // row_bytes} fits in 80% of it"
        )


def load_checkpoint(path: str) -> dict[str, Any]:
    """The checkpoint at `path`, its SHA-256 checked; a ConfigError naming the file otherwise."""
    if os.path.isdir(path):
        inside = os.path.join(path, "checkpoint.pt")
        raise ConfigError(
            f"{path!r} is a directory, not a checkpoint" + (f"; pass {inside!r}" if os.path.isfile(inside) else "")
        )
    if not os.path.isfile(path):
        raise ConfigError(f"checkpoint {path!r} does not exist")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # a truncated or foreign file: say so in one line
        raise ConfigError(f"{path!r} is not a readable checkpoint ({type(error).__name__})")
    if not isinstance(checkpoint, dict) or "actor" not in checkpoint or not isinstance(checkpoint.get("format"), int):
        raise ConfigError(f"{path!r} is not a checkpoint of maddpg.py or maddpg_ps.py")
    if checkpoint["format"] != CHECKPOINT_FORMAT:
        raise ConfigError(
            f"{path!r} has checkpoint format {checkpoint['format']}; this version reads format {CHECKPOINT_FORMAT}"
        )
    saved_digest = checkpoint.pop("sha256", None)
    try:
        digest = payload_digest(checkpoint)
    except TypeError:  # an edited byte can turn a value into another type
        digest = None
    if digest is None or digest != saved_digest:
        raise ConfigError(
            f"{path!r} is corrupt: its contents do not match the SHA-256 saved with them; "
            f"use another checkpoint of the run or start it again"
        )
    return checkpoint


def flags_on_command_line(argv: list[str]) -> set[str]:
    """The Args fields that argv names, as tyro reads them: --flag-name or --flag_name, with the
    value after it or after `=`, and --no-flag for a switch."""
    names = {field.name for field in fields(Args)}
    switches = {field.name for field in fields(Args) if field.type is bool}
    named = set()
    for token in argv[: argv.index("--")] if "--" in argv else argv:
        name = token[2:].split("=", 1)[0].replace("-", "_") if token.startswith("--") else ""
        name = name[3:] if name not in names and name.startswith("no_") and name[3:] in switches else name
        if name in names:
            named.add(name)
    return named


def checked_args(args: Args) -> tuple[Args, Optional[dict[str, Any]]]:
    """The run's configuration and its checkpoint (--resume, --evaluate), checked before anything is
    written. A resumed run's is its checkpoint's, with the RESUME_OVERRIDABLE flags that were typed:
    what was typed decides, not whether it equals the default, and any other typed flag must equal the
    checkpoint's effective value (a count left at None is mpe2's default), else the error names both."""
    typed = flags_on_command_line(sys.argv[1:])
    try:
        checkpoint = None
        if args.resume and not args.evaluate:  # with both, validate_args says that they exclude each other
            if os.path.isfile(args.resume):  # the run's lock before its checkpoint is read: a live run is refused
                RUN_LOCKS.append(lock_run_dir(os.path.dirname(os.path.abspath(args.resume))))
            checkpoint = load_checkpoint(args.resume)
            if checkpoint["algorithm"] != ALGORITHM:
                raise ConfigError(
                    f"{args.resume!r} is a {checkpoint['algorithm']} checkpoint; resume it with {checkpoint['algorithm']}.py"
                )
            args = resumed_args(args, checkpoint, typed)
        validate_args(args)  # a resumed run's own values: its checkpoint's, with the typed overrides
        if checkpoint is not None:  # a resumed run goes on with the floats it was made with, or not at all
            enter_numerics(
                checkpoint.get("numerics_settings") or numerics_settings(args.numerics),
                f"this run (made with --numerics {args.numerics})",
            )
        elif args.numerics == "portable":
            enter_numerics(numerics_settings("portable"), "--numerics portable")
        if args.evaluate:
            checkpoint = load_checkpoint(args.evaluate)
            saved = checkpoint["args"]
            # the architecture is the checkpoint's, and so is the reward unless --reward is typed
            args.hidden_dim, args.agent_id = saved["hidden_dim"], saved["agent_id"]
            if "reward" not in typed:
                args.reward = saved["reward"]
            # and so is the scenario (its env, counts and episode length) unless --env names another:
            # `--evaluate runs/RUN/checkpoint.pt` evaluates a run of the card's --n-agents 4 as it is
            if "env" not in typed or args.env == saved["env"]:
                for field in ["env", "max_cycles", *mpe_utils.COUNT_FLAGS]:
                    if field not in typed and field in saved:
                        setattr(args, field, saved[field])
    except ConfigError as error:
        fail(str(error))
    return args, checkpoint


def resumed_args(args: Args, checkpoint: dict[str, Any], typed: set[str]) -> Args:
    saved = checkpoint["args"]
    default_counts = mpe_utils.default_counts(saved["env"])

    def effective(field: str, value: Any) -> Any:
        if field == "ps_classes":  # the default (None) is every class: `--ps-classes agent` on simple_spread is the same
            return sorted(checkpoint["agent_classes"]) if value is None else sorted(value)
        if field == "share_nets":  # a set of networks: the order they are named in means nothing
            return sorted(value)
        return default_counts.get(field) if value is None and field in mpe_utils.COUNT_FLAGS else value

    def shown(value: Any) -> str:
        return " ".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)

    for field in [f.name for f in fields(Args) if f.name in typed and f.name not in RESUME_OVERRIDABLE and f.name in saved]:
        ours, theirs = effective(field, getattr(args, field)), effective(field, saved[field])
        if ours == theirs:
            continue
        if theirs is None and field in mpe_utils.COUNT_FLAGS:
            raise ConfigError(f"{mpe_utils.flag_name(field)} does not apply to the checkpoint's --env {saved['env']}")
        raise ConfigError(
            f"{mpe_utils.flag_name(field)} {shown(ours)} differs from the checkpoint's {shown(theirs)}; "
            f"a resumed run keeps its configuration"
        )
    resumed = Args(**{**saved, **{field: getattr(args, field) for field in typed & RESUME_OVERRIDABLE}, "resume": args.resume})
    if resumed.total_episodes <= checkpoint["episode"]:
        raise ConfigError(
            f"the checkpoint has already run {checkpoint['episode']} episodes; pass --total-episodes "
            f"above that to continue (or --evaluate it to rerun its evaluation)"
        )
    return resumed


def load_networks(
    networks: dict[str, list[nn.Module]], optimizers: Optional[dict[str, list[torch.optim.Optimizer]]], state: dict[str, Any]
) -> None:
    """A checkpoint's networks (and, given `optimizers`, their Adam states) into the run's."""
    try:
        for kind, nets in networks.items():
            for net, net_state in zip(nets, state[kind], strict=True):
                net.load_state_dict(net_state)
        for kind, opts in (optimizers or {}).items():
            for opt, opt_state in zip(opts, state[f"{kind}_optimizers"], strict=True):
                opt.load_state_dict(opt_state)
    except (RuntimeError, ValueError, KeyError) as error:
        fail(f"the checkpoint's networks do not fit this configuration ({str(error).splitlines()[0]})")
    bad = first_non_finite(
        [(f"{kind} of agent {state['agent_names'][i]}", net) for kind, nets in networks.items() for i, net in enumerate(nets)]
    )
    if bad:
        fail(f"the checkpoint's {bad} has non-finite parameters: it can neither act nor train; use an earlier checkpoint")


def evaluate_agents(
    args: Args, actors: list[Actor], specs: list[mpe_utils.AgentSpec], id_features: Optional[list[np.ndarray]], seed: int
) -> tuple[dict[str, Any], Optional[list[np.ndarray]]]:
    """The noise-free evaluation of --evaluate and of a run's end, in an env with the task metrics that
    renders under --capture-video; and the frames of its first episode (None without --capture-video)."""
    env = mpe_utils.make_env(
        args.env,
        counts_of(args),
        args.max_cycles,
        render_mode="rgb_array" if args.capture_video else None,
        benchmark_data=mpe_utils.task_metrics_supported(args.env),
        backend=args.env_backend,
    )
    frames: Optional[list[np.ndarray]] = [] if args.capture_video else None
    return evaluate(
        env, actors, specs, args.eval_episodes, seed, args.env, args.max_cycles, frames, args.reward, id_features
    ), frames


def write_gif(frames: list[np.ndarray], path: str) -> None:
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        mpe_utils.write_gif(frames, path)
    except OSError as error:
        raise WriteError(f"cannot write {path!r}: {error.strerror or error}") from None


def evaluate_checkpoint(args: Args, checkpoint: dict[str, Any]) -> None:
    """--evaluate: the checkpoint's agents without exploration noise; evaluation.json beside it. A
    signal ends it at once, with nothing written (see the top of the file)."""
    seed_everything(args)
    specs = mpe_utils.agent_specs(mpe_utils.make_env(args.env, counts_of(args), args.max_cycles, backend=args.env_backend))
    guard(
        mpe_utils.check_env_config,
        checkpoint["env_config"],
        mpe_utils.env_config(args.env, counts_of(args), args.max_cycles, specs),
        args.evaluate,
    )
    specs, id_features = observed_specs(specs, mpe_utils.agent_classes(specs), args.agent_id)
    networks = make_agents(
        [spec.obs_dim for spec in specs],
        [spec.action_dim for spec in specs],
        [spec.action_parts for spec in specs],
        args.hidden_dim,
        args.learning_rate,
        torch.device("cpu"),
    ).networks()
    load_networks(networks, None, checkpoint)
    quiet_output()  # its lines may go to a reader that stops early (`| head -1`): evaluation.json is written all the same
    print(
        f"evaluating {args.evaluate} (its agents after episode {checkpoint['episode']}) over {args.eval_episodes} episodes",
        flush=True,
    )
    try:
        result, frames = evaluate_agents(args, networks["actor"], specs, id_features, args.seed)
    except NonFiniteError as error:
        fail(
            f"{error} in the evaluation of {args.evaluate!r}: its parameters are too large to act with; "
            f"use an earlier checkpoint"
        )
    run_dir = os.path.dirname(os.path.abspath(args.evaluate))
    remove_stale_temporaries(run_dir)
    print(f"evaluated {args.evaluate} over {args.eval_episodes} episodes ({result['action']})")
    for class_name, value in result["return_per_class"].items():
        print(f"  mean episode return per agent, class {class_name}: {value:.3f}")
    for key, value in result["task_metrics"].items():
        print(f"  {key}: {value:.3f}")
    try:
        write_json(
            os.path.join(run_dir, "evaluation.json"),
            {"checkpoint": args.evaluate, "checkpoint_episode": checkpoint["episode"], **result},
        )
        if frames:
            write_gif(frames, os.path.join(run_dir, "videos", "evaluation.gif"))
            print(f"  episode 0 written to {os.path.join(run_dir, 'videos', 'evaluation.gif')}")
    except WriteError as error:
        fail(str(error), 1)


class Run:
    """A run: its directory (made only once the input is valid; or the resumed run's, with everything its
    checkpoint holds restored), configuration, networks and counters (which its checkpoint keeps), and
    what it writes: checkpoints, returns.csv, summary.json, progress lines and TensorBoard logs."""

    COUNTERS = ("global_step", "episode", "wall_seconds", "policy_evolution_seconds", "policy_evolutions")

    def __init__(
        self,
        args: Args,
        checkpoint: Optional[dict[str, Any]],
        env: Any,
        env_config: dict[str, Any],
        names: list[str],
        classes: dict[str, list[int]],
        networks: dict[str, list[nn.Module]],
        optimizers: dict[str, list[torch.optim.Optimizer]],
        buffer: ReplayBuffer,
        rngs: dict[str, np.random.Generator],
        schedule: ShareSchedule,
    ) -> None:
        self.args, self.env, self.env_config, self.names, self.classes = args, env, env_config, names, classes
        self.networks, self.optimizers, self.buffer, self.rngs = networks, optimizers, buffer, rngs
        self.schedule = schedule  # [Alg1 L12]'s state, saved with the run's
        self.global_step = self.episode = self.policy_evolutions = 0
        self.wall_seconds = 0.0  # training time: first reset to last step, checkpoint writes excluded
        self.policy_evolution_seconds = 0.0
        self.episode_returns: list[np.ndarray] = []
        self.episode_end_steps: list[int] = []
        self.episode_elapsed: list[float] = []  # wall_seconds at each episode's end
        # the steps of the last logs of losses and of returns (and that episode) are the run's, in its
        # checkpoint, so that a resumed run logs at the steps of an uninterrupted one
        self.log_step = self.return_log_step = self.return_log_episode = 0
        self.last_update: dict[int, int] = {}  # agent: the policy evolution of its last update
        self.log_error: Optional[WriteError] = None
        self.numerics = numerics_record()  # now, so that the end of the run asks nothing more of the machine
        if checkpoint is not None:
            self.run_dir, self.run_name = os.path.dirname(os.path.abspath(args.resume)), checkpoint["run_name"]
            self.lock = lock_run_dir(self.run_dir)  # before anything in it is touched
            remove_stale_temporaries(self.run_dir)  # of a process killed while writing
            load_networks(networks, optimizers, checkpoint)
            for key in self.COUNTERS:
                setattr(self, key, checkpoint[key])
            self.episode_returns = list(checkpoint["episode_returns"].numpy())
            self.episode_end_steps = checkpoint["episode_end_steps"].tolist()
            self.episode_elapsed = checkpoint["episode_elapsed"].tolist()
            # checkpoints before the log steps were kept: the resumed run logs from its step
            self.log_step, self.return_log_step, self.return_log_episode = checkpoint.get(
                "log_steps", [checkpoint["global_step"], checkpoint["global_step"], checkpoint["episode"]]
            )
            self.last_update = checkpoint.get("last_update", {})
            schedule.load_state_dict(checkpoint)
            for name, rng in rngs.items():
                rng.bit_generator.state = checkpoint["rng"][name]
            torch.set_rng_state(checkpoint["rng"]["torch"])
            if args.cuda and checkpoint["rng"]["torch_cuda"]:
                torch.cuda.set_rng_state_all(checkpoint["rng"]["torch_cuda"])
            if "buffer" in checkpoint:
                guard(buffer.load_state_dict, checkpoint["buffer"])
        else:
            self.run_name = f"{args.env}__{args.exp_name}__{args.seed}__{int(time.time())}"
            self.run_dir = os.path.join(args.output_dir, self.run_name)
            try:
                os.makedirs(self.run_dir)
            except OSError as error:
                fail(f"cannot create the run directory {self.run_dir!r}: {error.strerror}")
            self.lock = lock_run_dir(self.run_dir)
        try:
            self.open_log()
        except BaseException:
            if checkpoint is None:  # nothing half-made: a run that cannot start leaves no directory
                shutil.rmtree(self.run_dir, ignore_errors=True)
            raise
        # the training clock, and the progress lines' and SPS's, which count from this process's start
        self.segment_start = self.print_start = self.last_log_time = time.perf_counter()
        self.print_episode, self.sps_step = self.episode, self.global_step

    def open_log(self) -> None:
        """The TensorBoard writer (and wandb's, with --track), its first events written at once: a folder
        that cannot take them (a path over the system's length limit, a full disk) is a one-line error
        at start-up, not a traceback later."""
        from torch.utils.tensorboard import SummaryWriter  # imported late: it is slow to import

        args = self.args
        if not os.access(self.run_dir, os.W_OK):
            fail(f"the run directory {self.run_dir!r} is not writable")
        if args.track:
            import wandb

            wandb.init(
                project=args.wandb_project_name,
                entity=args.wandb_entity,
                sync_tensorboard=True,
                config=vars(args),
                name=self.run_name,
                id=self.run_name,
                resume="allow",
                save_code=True,
            )
        previous_hook = threading.excepthook

        def hook(
            hook_args: Any,
        ) -> None:  # TensorBoard's writer thread prints a failed write as a traceback; log() says it in a line
            if not (isinstance(hook_args.exc_value, OSError) and type(hook_args.thread).__name__ == "_AsyncWriterThread"):
                previous_hook(hook_args)

        hook.quiet = True  # type: ignore[attr-defined]
        if not getattr(previous_hook, "quiet", False):  # one such hook, however many runs a process makes
            threading.excepthook = hook
        try:  # purge_step drops the events a killed run logged after its last checkpoint
            self.writer = SummaryWriter(self.run_dir, purge_step=self.global_step if args.resume else None)
        except OSError as error:
            fail(f"cannot write the TensorBoard log in {self.run_dir!r}: {error.strerror or error}")
        if not args.resume:
            self.log(
                "add_text",
                "hyperparameters",
                "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in vars(args).items()),
            )
        self.log("flush")
        if self.log_error:
            fail(str(self.log_error))

    def log(self, method: str, *arguments: Any) -> None:
        """The writer's add_scalar, add_text, flush or close until a write fails (a full disk): then the error is
        kept (log_error), with no exception in the training loop, which stops the run after the episode with
        its checkpoint, rather than train on for hours towards a checkpoint that the same disk would refuse."""
        if self.log_error is None:
            try:
                getattr(self.writer, method)(*arguments)
            except OSError as error:
                self.log_error = WriteError(f"cannot write the TensorBoard log in {self.run_dir!r}: {error.strerror or error}")

    def scalar(self, tag: str, value: float) -> None:
        self.log("add_scalar", tag, value, self.global_step)

    def stop_clock(self) -> None:
        """The training time so far into wall_seconds; the clock goes on from now."""
        now = time.perf_counter()
        self.wall_seconds += now - self.segment_start
        self.segment_start = now

    def checkpoint(self) -> str:
        """checkpoint.pt, with the SHA-256 of its contents (load_checkpoint checks it); writing it is not training time."""
        self.stop_clock()
        args, path = self.args, os.path.join(self.run_dir, "checkpoint.pt")
        checkpoint = {
            "format": CHECKPOINT_FORMAT,
            "algorithm": ALGORITHM,
            "args": asdict(args),
            "env_config": self.env_config,
            "run_name": self.run_name,
            "agent_names": self.names,
            "agent_classes": self.classes,
            "numerics_settings": self.numerics["settings"],  # a resume must compute with the same (enter_numerics)
            **{kind: [net.state_dict() for net in nets] for kind, nets in self.networks.items()},
            **{f"{kind}_optimizers": [opt.state_dict() for opt in opts] for kind, opts in self.optimizers.items()},
            **{key: getattr(self, key) for key in self.COUNTERS},
            "episode_returns": torch.tensor(np.array(self.episode_returns).reshape(-1, len(self.names))),
            "episode_end_steps": torch.tensor(self.episode_end_steps, dtype=torch.int64),
            "log_steps": [self.log_step, self.return_log_step, self.return_log_episode],
            "episode_elapsed": torch.tensor(self.episode_elapsed, dtype=torch.float64),
            "last_update": self.last_update,
            **self.schedule.state_dict(),
            "rng": {
                **{name: rng.bit_generator.state for name, rng in self.rngs.items()},
                "torch": torch.get_rng_state(),
                "env": self.env.unwrapped.np_random.bit_generator.state,
                "torch_cuda": torch.cuda.get_rng_state_all() if args.cuda else [],
            },
        }
        if args.checkpoint_buffer:
            checkpoint["buffer"] = self.buffer.state_dict()
        checkpoint["sha256"] = payload_digest(checkpoint)
        write_atomically(path, lambda f: torch.save(checkpoint, f))
        self.segment_start = time.perf_counter()
        return path

    def write_returns_csv(self) -> None:
        """Every episode's return per agent, for plots and sweeps (TensorBoard keeps means), with the
        training seconds at its end, for curves against time."""
        lines = [",".join(["episode", "env_step", "elapsed_seconds", *self.names]) + "\n"] + [
            f"{number},{end_step},{elapsed:.3f}," + ",".join(f"{value:.6g}" for value in returns) + "\n"
            for number, (end_step, elapsed, returns) in enumerate(
                zip(self.episode_end_steps, self.episode_elapsed, self.episode_returns), start=1
            )
        ]
        write_atomically(os.path.join(self.run_dir, "returns.csv"), lambda f: f.write("".join(lines).encode()))

    def summary(self, status: str) -> dict[str, Any]:
        args, names, n_agents = self.args, self.names, len(self.names)
        returns = np.array(self.episode_returns[-1000:]).reshape(-1, n_agents)
        final = returns.mean(axis=0) if len(returns) else np.full(n_agents, np.nan)
        return {
            "algorithm": ALGORITHM,
            "status": status,
            "run_name": self.run_name,
            "args": asdict(args),
            "env_config": self.env_config,
            "agent_classes": self.classes,
            "episodes": self.episode,
            "env_steps": self.global_step,
            "wall_seconds": self.wall_seconds,
            "seconds_per_1000_episodes": self.wall_seconds / max(self.episode, 1) * 1000,
            "policy_evolution_seconds": self.policy_evolution_seconds,
            "sharing_seconds": self.schedule.seconds,  # part of policy_evolution_seconds
            "policy_evolutions": self.policy_evolutions,
            "shares": self.schedule.shares,
            "sharing": {
                "ps_classes": self.schedule.sharing,
                "share_every": args.share_every,
                "alpha": args.alpha,
                "share_nets": list(args.share_nets),
                "share_schedule": args.share_schedule,
                "share_every_end": args.share_every_end,
                "share_schedule_fraction": args.share_schedule_fraction,
                "share_noise": args.share_noise,
                "share_step": "environment steps (I3)",
                "critic_slots": args.critic_slots,
                "critic_slots_per_class": {
                    c: class_critic_slots(args.critic_slots, args.env, args.reward, c) for c in self.schedule.sharing
                },
                "share_optimizer_state": args.share_optimizer_state,
                "schedule_episodes": self.schedule.episodes,
                "final_share_interval": self.schedule.interval(self.episode),
            },
            "final_return_episodes": len(returns),
            "final_return_per_agent": {name: float(final[i]) for i, name in enumerate(names)},
            "final_return_per_class": {c: float(final[idx].mean()) for c, idx in self.classes.items()},
            "final_team_return": float(final.sum()),
            "torch_threads": args.torch_threads,
            "device": "cuda" if args.cuda else "cpu",
            "torch_version": torch.__version__,
            "numerics": self.numerics,
        }

    def fail(self, error: Exception) -> NoReturn:
        """A non-finite value (exit status 2) or a write that failed (1): the run stops with one line, the
        last good checkpoint is kept, and returns.csv and a `failed` summary are written where they still can be."""
        self.stop_clock()
        self.log("close")
        unwritten = []
        for name, write in (
            ("returns.csv", self.write_returns_csv),
            (
                "summary.json",
                lambda: write_json(
                    os.path.join(self.run_dir, "summary.json"), {**self.summary("failed"), "error": str(error)}
                ),
            ),
        ):
            try:
                write()
            except WriteError:
                unwritten.append(name)
        fail(
            f"{error}; the run stopped, its last good checkpoint (if any) is kept"
            + (f"; {' and '.join(unwritten)} could not be written either" if unwritten else ""),
            1 if isinstance(error, WriteError) else 2,
        )

    def log_due(self) -> bool:
        return self.global_step - self.log_step >= self.args.log_every

    def distances(self, sharing_classes: list[str]) -> dict[str, dict[str, float]]:
        """Per sharing class of two or more agents, the mean pairwise parameter distance of its actors
        and critics (a diagnostic: not part of the method, nor of its time)."""
        networks, classes = self.networks, self.classes
        return {
            c: {kind: mean_pairwise_distance([networks[kind][k] for k in classes[c]]) for kind in ("actor", "critic")}
            for c in sharing_classes
            if len(classes[c]) > 1
        }

    def optimizer_snapshot(self) -> Optional[dict[str, list[tuple[list[torch.Tensor], list[Optional[torch.Tensor]]]]]]:
        """Before a policy evolution that falls on a log step: every agent's actor and critic
        parameters and Adam first moments (a diagnostic: outside the method, and outside its time)."""
        if not self.log_due():
            return None
        return {
            kind: [
                (
                    [p.detach().clone() for p in network.parameters()],
                    [
                        optimizer.state[p]["exp_avg"].clone() if "exp_avg" in optimizer.state.get(p, {}) else None
                        for p in network.parameters()
                    ],
                )
                for network, optimizer in zip(self.networks[kind], self.optimizers[kind])
            ]
            for kind in ("actor", "critic")
        }

    def log_losses(
        self,
        losses: dict[int, tuple[float, float, float]],
        interval: int,
        distances_before: dict[str, dict[str, float]],
        before: Optional[dict[str, list[tuple[list[torch.Tensor], list[Any]]]]] = None,
    ) -> None:
        """Every --log-every environment steps: the losses per agent, SPS, and given the snapshot `before`
        the evolution, per class the mean over its updated agents of each network's step size and of the
        cosine between its Adam first moment before the step and the gradient applied, and their
        staleness (policy evolutions since each one's optimizer last stepped); the sharing schedule and
        the parameter distances around this policy evolution."""
        if not self.log_due():
            return
        for class_name, indices in self.classes.items() if before is not None else []:
            updated = [i for i in indices if i in losses]
            if not updated:
                continue
            for kind in ("actor", "critic"):
                values = np.array([step_and_moment_cosine(self.networks[kind][i], *before[kind][i]) for i in updated])
                self.scalar(f"optimizer/param_step/{kind}/{class_name}", values[:, 0].mean())
                if not np.isnan(values[:, 1]).any():
                    self.scalar(f"optimizer/moment_cosine/{kind}/{class_name}", values[:, 1].mean())
            self.scalar(
                f"sharing/staleness/{class_name}",
                np.mean([self.policy_evolutions - self.last_update.get(i, 0) for i in updated]),
            )
        for i, (qf_loss, pg_loss, q_mean) in losses.items():
            self.scalar(f"losses/qf_loss/{self.names[i]}", qf_loss)
            self.scalar(f"losses/actor_loss/{self.names[i]}", pg_loss)
            self.scalar(f"losses/qf_values/{self.names[i]}", q_mean)
        for class_name, after in self.distances(list(distances_before)).items():
            for kind in ("actor", "critic"):
                self.scalar(f"sharing/param_distance_before/{kind}/{class_name}", distances_before[class_name][kind])
                self.scalar(f"sharing/param_distance_after/{kind}/{class_name}", after[kind])
        for class_name in self.schedule.sharing:
            self.scalar(f"sharing/interval/{class_name}", interval)
        for class_name, count in self.schedule.shares.items():
            self.scalar(f"sharing/shares/{class_name}", count)
        self.scalar("charts/policy_evolution_seconds", self.policy_evolution_seconds)
        self.scalar("charts/sharing_seconds", self.schedule.seconds)
        now = time.perf_counter()
        self.scalar("charts/SPS", (self.global_step - self.sps_step) / (now - self.last_log_time))
        self.log_step, self.sps_step, self.last_log_time = self.global_step, self.global_step, now

    def end_episode(self, episode_return: np.ndarray) -> None:
        """The episode's return into the run's lists, the mean returns to TensorBoard every
        --log-every steps, a progress line every --print-every episodes."""
        args = self.args
        self.stop_clock()
        self.episode += 1
        self.episode_returns.append(episode_return)
        self.episode_end_steps.append(self.global_step)
        self.episode_elapsed.append(self.wall_seconds)
        if self.global_step - self.return_log_step >= args.log_every:
            # the mean over the episodes that ended since the last log (an add_scalar per episode would cost time)
            recent = np.array(self.episode_returns[-(self.episode - self.return_log_episode) :])
            self.scalar("charts/episodic_return", recent.sum(axis=1).mean())
            for i, name in enumerate(self.names):
                self.scalar(f"charts/episodic_return/{name}", recent[:, i].mean())
            for class_name, indices in self.classes.items():
                self.scalar(f"charts/episodic_return_class/{class_name}", recent[:, indices].mean())
            self.return_log_step, self.return_log_episode = self.global_step, self.episode
        if self.episode % args.print_every == 0 or self.episode == args.total_episodes:
            now = time.perf_counter()
            per_1000 = (now - self.print_start) / max(self.episode - self.print_episode, 1) * 1000
            left = int(per_1000 * (args.total_episodes - self.episode) / 1000)
            recent = np.array(self.episode_returns[-args.print_every :])
            per_class = "  ".join(f"{c} {recent[:, idx].mean():.2f}" for c, idx in self.classes.items())
            left_text = f"{left // 3600}h{left % 3600 // 60:02d}m" if left >= 3600 else f"{left // 60}m{left % 60:02d}s"
            print(
                f"episode {self.episode}/{args.total_episodes}  step {self.global_step}  return/agent: {per_class}  "
                f"{per_1000:.1f} s/1000 ep  left {left_text}",
                flush=True,
            )
            self.print_start, self.print_episode = now, self.episode


class StopRequest:
    """Ctrl-C, SIGTERM and SIGHUP (a closed terminal) alike: the run finishes the current episode, then
    checkpoints, writes its summary and exits with the shell's status, 128 + the signal's number. With
    `at_once` (the final evaluation) a signal raises that SystemExit instead. A second signal kills at once."""

    def __init__(self) -> None:
        self.signals: list[int] = []
        self.at_once = False
        for signum in STOP_SIGNALS:
            signal.signal(signum, self.request)
        # the lines may go to a reader that is gone before the run ends: a closed terminal (SIGHUP), or
        # a pipe that the same Ctrl-C ended (`| tee train.log`); the run must still checkpoint
        quiet_output()

    def request(self, signum: int, frame: Any) -> None:
        if self.signals:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
        self.signals.append(signum)
        if self.at_once:
            raise SystemExit(128 + signum)
        print(f"\n{signal.Signals(signum).name}: stopping after this episode (again to kill at once)", flush=True)


class QuietStream:
    """sys.stdout or sys.stderr while a run trains: its reader may be gone (a closed terminal: EIO; a
    pipe's reader: EPIPE), so a print that fails is dropped, and the run still writes its checkpoint
    and summary."""

    def __init__(self, stream: Any) -> None:
        self.stream = stream

    def write(self, text: str) -> int:
        with contextlib.suppress(OSError):
            return self.stream.write(text)
        return len(text)

    def flush(self) -> None:
        with contextlib.suppress(OSError):
            self.stream.flush()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.stream, name)


def quiet_output() -> None:
    """From here on, sys.stdout and sys.stderr drop a print whose reader has gone (QuietStream)."""
    if not isinstance(sys.stdout, QuietStream):
        sys.stdout, sys.stderr = QuietStream(sys.stdout), QuietStream(sys.stderr)


def finish_run(run: Run, stop: StopRequest, specs: list[mpe_utils.AgentSpec], id_features: Optional[list[np.ndarray]]) -> None:
    """The end of a run, in the order that keeps the most of it if it is stopped part way: returns.csv, the
    checkpoint (interrupted, failed, --save-model, --checkpoint-every) and summary.json, and only then the
    noise-free evaluation of a finished run (--save-model, --capture-video), into summary.json. The exit
    status: 0 finished; 128 + the signal's number after a signal; 1, with one `error:` line, after a write error."""
    run.stop_clock()
    args, log_error = run.args, run.log_error  # the loop stopped on log_error: the run failed, with its checkpoint written now
    status = "failed" if log_error else "finished" if run.episode >= args.total_episodes else "interrupted"
    summary_path, path = os.path.join(run.run_dir, "summary.json"), None
    result = {**run.summary(status), **({"error": str(log_error)} if log_error else {})}  # computed, not asked of the machine
    try:
        run.write_returns_csv()  # first: the run's curve, whatever fails after it
        # a finished run rewrites a checkpoint it has (an interruption's, say), so that none is older than its summary
        if (
            status != "finished"
            or args.save_model
            or args.checkpoint_every
            or os.path.exists(os.path.join(run.run_dir, "checkpoint.pt"))
        ):
            path = run.checkpoint()
            print(
                f"checkpoint written to {path}" + (f"; continue with --resume {path}" if status != "finished" else ""),
                flush=True,
            )
        write_json(summary_path, result)  # before the evaluation: a signal or a kill during it keeps both
        if status == "finished" and (args.save_model or args.capture_video):
            result["evaluation"] = final_evaluation(run, stop, specs, id_features)
        run.log("close")
        if run.log_error and not log_error:  # the evaluation's scalars, the last events
            result["error"] = str(run.log_error)
        if "evaluation" in result or run.log_error and not log_error:
            write_json(summary_path, result)
    except (NonFiniteError, WriteError) as error:  # a full disk; an evaluation that cannot act
        run.fail(error)
    print(
        f"{status}: {run.episode} episodes, {run.global_step} steps, {result['seconds_per_1000_episodes']:.1f} "
        f"s/1000 episodes; final return/agent "
        + ", ".join(f"{c} {v:.2f}" for c, v in result["final_return_per_class"].items())
        + f"; summary in {summary_path}",
        flush=True,
    )
    run.env.close()
    if log_error:
        fail(f"{log_error}; the run stopped after episode {run.episode}; continue with --resume {path}", 1)
    if run.log_error:
        fail(f"{run.log_error}; the run finished and its other files are written", 1)
    if stop.signals:
        sys.exit(128 + stop.signals[0])


def final_evaluation(
    run: Run, stop: StopRequest, specs: list[mpe_utils.AgentSpec], id_features: Optional[list[np.ndarray]]
) -> dict[str, Any]:
    """The trained agents without exploration noise, once the run's files are written. A signal ends it at
    once; then the result says so, with the command that reruns it from the checkpoint into evaluation.json."""
    args = run.args
    counts = [
        word
        for field, value in counts_of(args).items()
        if value is not None
        for word in (mpe_utils.flag_name(field), str(value))
    ]
    rerun = (
        shlex.join(
            [
                "python",
                f"{ALGORITHM}.py",
                "--evaluate",
                os.path.join(run.run_dir, "checkpoint.pt"),
                "--env",
                args.env,
                *counts,
                "--max-cycles",
                str(args.max_cycles),
                "--reward",
                args.reward,
                "--seed",
                str(args.seed + EVALUATION_SEED_OFFSET),
                "--eval-episodes",
                str(args.eval_episodes),
            ]
            + ["--capture-video"] * args.capture_video
        )
        if args.save_model or args.checkpoint_every
        else None
    )
    print(f"evaluating over {args.eval_episodes} episodes without exploration noise (Ctrl-C ends it)", flush=True)
    try:
        stop.at_once = True
        if stop.signals:  # one came while the run ended: the evaluation does not start
            raise SystemExit(128 + stop.signals[0])
        evaluation, frames = evaluate_agents(
            args, run.networks["actor"], specs, id_features, args.seed + EVALUATION_SEED_OFFSET
        )
    except SystemExit:  # the signal's (StopRequest.at_once)
        name = signal.Signals(stop.signals[0]).name
        print(f"{name}: the evaluation stopped" + (f"; rerun it with: {rerun}" if rerun else ""), flush=True)
        return {"status": f"interrupted by {name}", "rerun": rerun}
    finally:
        stop.at_once = False
    for class_name, value in evaluation["return_per_class"].items():
        run.scalar(f"eval/episodic_return_class/{class_name}", value)
    if frames:
        write_gif(frames, os.path.join(run.run_dir, "videos", f"episode_{run.episode}.gif"))
    return evaluation


def main(args: Args) -> None:
    """The command line's choice: --evaluate a checkpoint, or train (a new run, or --resume one)."""
    args, checkpoint = checked_args(args)
    if args.evaluate:
        evaluate_checkpoint(args, checkpoint)
    else:
        train(args, checkpoint)


if __name__ == "__main__":
    try:
        main(tyro.cli(Args))
    except BrokenPipeError:  # `--help | head -1`: the reader has gone, which is no error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(0)
