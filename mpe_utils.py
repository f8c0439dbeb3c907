"""Building and wrapping the mpe2 environments: the only code maddpg.py and maddpg_ps.py share.

What lives here is about the environment, not the algorithm:
- which mpe2 scenarios exist and which count flags (--n-agents, --n-good, ...) each takes;
- each agent's observation size and action layout (movement part, communication part);
- the agent classes of the paper (same reward function, same spaces);
- the scenario's task metrics (simple_spread's benchmark data, predator-prey touches);
- writing an episode as a GIF.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import os
from typing import Any

import numpy as np

# mpe2 draws with pygame-ce; nothing here opens a window, so never ask for a display.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


class ConfigError(ValueError):
    """Bad user input: the scripts print it as one line and exit with status 2."""


# Scenario name -> (mpe2 module, {count flag of our CLI: keyword of the mpe2 constructor}).
# The count flags are our names, so that a flag means the same thing in every scenario.
SCENARIOS: dict[str, tuple[str, dict[str, str]]] = {
    "simple": ("simple_v3", {}),
    "simple_adversary": ("simple_adversary_v3", {"n_good": "N"}),
    "simple_crypto": ("simple_crypto_v3", {}),
    "simple_push": ("simple_push_v3", {}),
    "simple_reference": ("simple_reference_v3", {}),
    "simple_speaker_listener": ("simple_speaker_listener_v4", {}),
    "simple_spread": ("simple_spread_v3", {"n_agents": "N"}),
    "simple_tag": (
        "simple_tag_v3",
        {"n_good": "num_good", "n_adversaries": "num_adversaries", "n_obstacles": "num_obstacles"},
    ),
    "simple_world_comm": (
        "simple_world_comm_v3",
        {
            "n_good": "num_good",
            "n_adversaries": "num_adversaries",  # mpe2 counts the leader among them
            "n_obstacles": "num_obstacles",
            "n_food": "num_food",
            "n_forests": "num_forests",
        },
    ),
    "simple_formation": ("simple_formation_v1", {"n_agents": "N"}),
    "simple_line": ("simple_line_v1", {"n_agents": "N"}),
    "collect_treasure": (
        "collect_treasure_v1",
        {"n_collectors": "num_collectors", "n_deposits": "num_deposits", "n_treasures": "num_treasures"},
    ),
}

# Every count flag any scenario takes (the CLI has one field for each).
COUNT_FLAGS = sorted({flag for _, flags in SCENARIOS.values() for flag in flags})

# Counts that may be 0 (a scenario without obstacles, food or forests still works).
_MAY_BE_ZERO = {"n_obstacles", "n_food", "n_forests"}


def flag_name(field: str) -> str:
    return "--" + field.replace("_", "-")


def scenario_kwargs(env_id: str, counts: dict[str, int | None]) -> dict[str, int]:
    """The mpe2 constructor's count keywords for `counts` (our flag names, None = not given).

    Raises ConfigError for an unknown scenario, a count flag the scenario does not take,
    or a count out of range."""
    if env_id not in SCENARIOS:
        raise ConfigError(f"unknown --env {env_id!r}; choose one of: {', '.join(SCENARIOS)}")
    _, accepted = SCENARIOS[env_id]
    kwargs: dict[str, int] = {}
    for flag, value in counts.items():
        if value is None:
            continue
        if flag not in accepted:
            takes = ", ".join(flag_name(f) for f in accepted) or "no count flags"
            raise ConfigError(f"{flag_name(flag)} does not apply to --env {env_id} (it takes: {takes})")
        low = 0 if flag in _MAY_BE_ZERO else 1
        if value < low:
            raise ConfigError(f"{flag_name(flag)} must be >= {low}, got {value}")
        kwargs[accepted[flag]] = int(value)
    return kwargs


def default_counts(env_id: str) -> dict[str, int]:
    """mpe2's value of each count flag that `env_id` takes, where the flag is not given (the keyword
    defaults of its raw_env): what a count left at None means, e.g. when a resumed run compares flags."""
    module_name, accepted = SCENARIOS[env_id]
    parameters = inspect.signature(importlib.import_module(f"mpe2.{module_name}").raw_env.__init__).parameters
    return {flag: parameters[keyword].default for flag, keyword in accepted.items()}


ENV_BACKENDS = ("fast", "pettingzoo")
# FastParallelEnv calls mpe2 internals (SimpleEnv's current_actions, _execute_world_step, steps);
# it is tested equal to the PettingZoo path on this version only.
FAST_MPE2_VERSION = "1.1.1"


def make_env(
    env_id: str,
    counts: dict[str, int | None] | None = None,
    max_cycles: int = 25,
    render_mode: str | None = None,
    benchmark_data: bool = False,
    backend: str = "fast",
) -> Any:
    """An mpe2 parallel env with continuous (soft) actions and `max_cycles`-step episodes.

    backend "pettingzoo": mpe2's own `parallel_env` (PettingZoo's AEC-to-parallel conversion over
    its wrappers); "fast": FastParallelEnv over the same raw env, which returns exactly the same
    numbers (tests/test_mpe_utils.py steps every scenario through both) in less time (docs/speed.md).

    DEVIATION D2: mpe2's v3 scenarios, not openai/multiagent-particle-envs: the same soft action
    vector goes to the env, but mpe2 integrates positions with the old velocity, gives
    simple_spread agents a half-local reward, flips the sign of simple_world_comm's food term, and
    maps a soft move vector to a mirrored force (learning is indifferent to the mirror)."""
    kwargs = scenario_kwargs(env_id, counts or {})
    if backend not in ENV_BACKENDS:
        raise ConfigError(f"unknown --env-backend {backend!r}; choose one of: {', '.join(ENV_BACKENDS)}")
    module = importlib.import_module(f"mpe2.{SCENARIOS[env_id][0]}")
    extra: dict[str, Any] = {"benchmark_data": True} if benchmark_data else {}
    env = module.parallel_env(continuous_actions=True, max_cycles=max_cycles, render_mode=render_mode, **kwargs, **extra)
    if backend == "fast":
        check_fast_backend()
        return FastParallelEnv(env)
    return env


def check_fast_backend() -> None:
    import mpe2

    if getattr(mpe2, "__version__", None) != FAST_MPE2_VERSION:
        raise ConfigError(
            f"--env-backend fast is tested on mpe2 {FAST_MPE2_VERSION}, this is mpe2 "
            f"{getattr(mpe2, '__version__', 'unknown')}; use --env-backend pettingzoo"
        )


class FastParallelEnv:
    """mpe2's parallel env, stepped once per joint action: every agent's action is set on the raw
    env and the world steps once, as the last agent's AEC step does; observations, rewards,
    terminations, truncations and infos are read from the raw env as PettingZoo's conversion reads
    them. What is skipped is the conversion's agent-by-agent loop through the wrappers (a large part
    of a step's time; docs/speed.md), not any computation that produces a number.

    The action check is the ClipOutOfBoundsWrapper's: an action outside its Box (or not float32)
    is clipped to it, with PettingZoo's warning; a NaN action or a wrong shape is PettingZoo's error.
    Equal means: everything returned, and the env's random stream. The raw env's own AEC bookkeeping
    (agents, agent_selection, _cumulative_rewards) is not advanced, and render_mode "human" is not
    drawn at every step: the scripts use neither."""

    def __init__(self, parallel_env: Any):
        self._parallel = parallel_env  # spaces, metadata, render, close
        self.raw = parallel_env.unwrapped
        self.possible_agents = list(self.raw.possible_agents)
        self.agents: list[str] = []
        self._spaces = [self.raw.action_space(name) for name in self.possible_agents]

    @property
    def unwrapped(self) -> Any:
        return self.raw

    def observation_space(self, agent: str) -> Any:
        return self._parallel.observation_space(agent)

    def action_space(self, agent: str) -> Any:
        return self._parallel.action_space(agent)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        self.raw.reset(seed=seed, options=options)
        self.agents = self.possible_agents[:]
        return (
            {name: self.raw.observe(name) for name in self.agents},
            {name: dict(info) for name, info in self.raw.infos.items()},
        )

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        from pettingzoo.utils.env_logger import EnvLogger

        raw = self.raw
        for index, (name, space) in enumerate(zip(self.possible_agents, self._spaces)):
            action = actions[name]
            if not space.contains(action):
                if np.isnan(action).any():
                    EnvLogger.error_nan_action()
                assert space.shape == action.shape, f"action should have shape {space.shape}, has shape {action.shape}"
                EnvLogger.warn_action_out_of_bound(action=action, action_space=space, backup_policy="clipping to space")
                action = np.clip(action, space.low, space.high)
            raw.current_actions[index] = action
        raw._execute_world_step()  # as SimpleEnv.step does after the last agent's action
        raw.steps += 1
        if raw.steps >= raw.max_cycles:
            for name in self.agents:
                raw.truncations[name] = True
        elif raw.scenario.is_terminal(raw.world):
            for name in self.agents:
                raw.terminations[name] = True
        observations = {name: raw.observe(name) for name in self.agents}
        rewards = {name: raw.rewards[name] for name in self.agents}
        terminations, truncations = dict(raw.terminations), dict(raw.truncations)
        infos = dict(raw.infos)
        if any(terminations.values()) or any(truncations.values()):
            self.agents = []  # as the conversion does once every agent is done
        return observations, rewards, terminations, truncations, infos

    def render(self) -> Any:
        return self.raw.render()  # the wrappers' order check would not know of the raw env's reset

    def close(self) -> None:
        self._parallel.close()


@dataclasses.dataclass(frozen=True)
class AgentSpec:
    name: str
    role: str  # the name without its number: agent, adversary, leadadversary, speaker, ...
    obs_dim: int
    action_parts: tuple[int, ...]  # sizes of the one-hot-like parts: (5,) move, (5, 4) move+say

    @property
    def action_dim(self) -> int:
        return sum(self.action_parts)


def agent_specs(env: Any) -> list[AgentSpec]:
    """One AgentSpec per agent, in env.possible_agents order."""
    world = env.unwrapped.world
    by_name = {agent.name: agent for agent in world.agents}
    specs = []
    for name in env.possible_agents:
        agent = by_name[name]
        parts = []
        if agent.movable:
            parts.append(world.dim_p * 2 + 1)  # no-op, -x, +x, -y, +y
        if not agent.silent:
            parts.append(world.dim_c)
        assert sum(parts) == env.action_space(name).shape[0], (name, parts)
        specs.append(
            AgentSpec(
                name=name,
                role=name.rsplit("_", 1)[0],
                obs_dim=int(env.observation_space(name).shape[0]),
                action_parts=tuple(parts),
            )
        )
    return specs


def agent_classes(specs: list[AgentSpec]) -> dict[str, list[int]]:
    """The paper's classes: agents with the same reward function (the role in the name) and
    the same observation and action spaces, so that one agent's networks fit another's.

    Returns {class name: agent indices}, in the order the classes first appear."""
    classes: dict[str, list[int]] = {}
    shapes: dict[str, tuple[int, tuple[int, ...]]] = {}
    for index, spec in enumerate(specs):
        key = spec.role
        shape = (spec.obs_dim, spec.action_parts)
        if key in shapes and shapes[key] != shape:
            # Same role, other spaces (no mpe2 scenario does this today): keep them apart.
            key = f"{spec.role}_obs{spec.obs_dim}_act{'x'.join(map(str, spec.action_parts))}"
        shapes.setdefault(key, shape)
        classes.setdefault(key, []).append(index)
    for key, indices in classes.items():
        # the scripts act per class on a contiguous block of the joint observation
        if indices != list(range(indices[0], indices[-1] + 1)):
            raise ConfigError(f"the agents of class {key} are not listed together: {[specs[i].name for i in indices]}")
    return classes


def env_config(env_id: str, counts: dict[str, int | None], max_cycles: int, specs: list[AgentSpec]) -> dict[str, Any]:
    """What identifies an environment configuration: saved in checkpoints, compared on load.
    The agents' names and shapes, not the flags, decide (an explicit --n-agents 3 is the default)."""
    return {
        "env": env_id,
        "counts": scenario_kwargs(env_id, counts),
        "max_cycles": int(max_cycles),
        "agents": [[spec.name, spec.obs_dim, list(spec.action_parts)] for spec in specs],
    }


def check_env_config(saved: dict[str, Any], requested: dict[str, Any], path: str) -> None:
    """ConfigError unless the checkpoint at `path` was made for the requested environment."""

    def describe(config: dict[str, Any]) -> str:
        agents = ", ".join(f"{name} (obs {obs})" for name, obs, _ in config["agents"])
        return f"{config['env']} with max_cycles {config['max_cycles']} and agents {agents}"

    same = all(saved[key] == requested[key] for key in ("env", "max_cycles", "agents"))
    if not same:
        raise ConfigError(
            f"checkpoint {path!r} is for {describe(saved)}, not the requested {describe(requested)}; "
            f"pass the checkpoint's --env, count flags and --max-cycles"
        )


# --------------------------------------------------------------------------- the original's shared reward
# DEVIATION D6 (--reward team): openai/multiagent-particle-envs gave every agent of a scenario with
# world.collaborative = True the sum of all agents' rewards (environment.py: shared_reward). These
# are its collaborative scenarios; mpe2 gives their agents individual or half-local rewards instead.
TEAM_REWARD_SCENARIOS = ("simple_spread", "simple_reference", "simple_speaker_listener")


def check_team_reward(env_id: str) -> None:
    if env_id not in TEAM_REWARD_SCENARIOS:
        raise ConfigError(
            f"--reward team applies to the scenarios the original code made collaborative "
            f"({', '.join(TEAM_REWARD_SCENARIOS)}), not {env_id}; use --reward env"
        )


def team_reward(env_id: str, env: Any, rewards: np.ndarray) -> float:
    """The original environments' shared reward after a step, from mpe2's rewards of that step
    (`rewards`, in agent order) and, where they do not determine it, from the world's state.

    simple_spread: the original gave agent i  -D - (c_i + 1), D the summed distance from each
    landmark to its nearest agent and c_i agent i's collisions with the others (it counted each
    agent's collision with itself); mpe2 gives  -D/2 - c_i/2  (local_ratio 0.5, no self-collision).
    So the shared reward is  sum_i (-D - c_i - 1) = 2 * sum_i r_i - N.
    simple_speaker_listener: both agents get -d^2 (listener to goal) in both versions: 2 * (-d^2).
    simple_reference: the original gave agent i -d_i^2, d_i the distance from the agent it guides to
    that agent's goal landmark; mpe2 a mix of -d_i and the mean of -d_j (unsquared), so the sum of
    -d_i^2 is computed from the world."""
    if env_id == "simple_spread":
        return float(2.0 * rewards.sum() - len(rewards))
    if env_id == "simple_speaker_listener":
        return float(rewards.sum())
    if env_id == "simple_reference":
        world = env.unwrapped.world
        return float(-sum(np.sum(np.square(agent.goal_a.state.p_pos - agent.goal_b.state.p_pos)) for agent in world.agents))
    raise ConfigError(f"--reward team does not apply to {env_id}")


# --------------------------------------------------------------------------- whose rewards are shared
# The classes (roles) of more than one agent whose agents all receive the same reward at every step
# under mpe2's own reward (--reward env), read off each scenario's reward function; every other class
# of more than one agent has a term of each agent's own (tests/test_mpe_utils.py steps every scenario
# and checks both). Under --reward team every agent gets the same sum, so every class shares it.
#   simple_adversary  agent: -(the good agents' nearest distance to the goal) + the adversaries' distances
#   simple_tag        adversary: +10 for every predator-prey touch, whichever predator touched (no shaping)
#   simple_formation, simple_line: one formation error for all
# and, with a term of their own: simple_spread's agents (each its own collisions, local_ratio 0.5),
# simple_reference's (half its own distance), simple_tag's prey (its own touches and bounds),
# simple_world_comm's adversaries (own distance shaping) and good agents (own touches, bounds and
# food), collect_treasure's collectors and deposits.
SHARED_REWARD_CLASSES: dict[str, tuple[str, ...]] = {
    "simple_adversary": ("agent",),
    "simple_tag": ("adversary",),
    "simple_formation": ("agent",),
    "simple_line": ("agent",),
}


def class_rewards_shared(env_id: str, class_name: str, reward: str) -> bool:
    """True when every agent of `class_name` receives the same reward at every step of `env_id`
    under `reward` ("env": mpe2's own; "team": D6's shared sum): then all of them value one function."""
    return reward == "team" or class_name in SHARED_REWARD_CLASSES.get(env_id, ())


# --------------------------------------------------------------------------- task metrics
def task_metrics_supported(env_id: str) -> bool:
    return env_id in ("simple_spread", "simple_tag", "simple_world_comm")


def step_task_metrics(env_id: str, infos: dict[str, Any], agent_names: list[str]) -> dict[str, float]:
    """One step's task metrics from the env's benchmark data (make_env(benchmark_data=True)).

    simple_spread: collisions (summed over agents, so each colliding pair counts twice, as
    mpe2 reports them), the sum over landmarks of the nearest agent's distance, and the
    number of occupied landmarks. simple_tag, simple_world_comm: touches, the number of
    (adversary, good agent) pairs in contact."""
    if env_id == "simple_spread":
        data = [infos[name]["benchmark_data"] for name in agent_names]
        # every agent reports the same landmark terms; take agent 0's
        return {
            "collisions": float(sum(d[1] for d in data)),
            "min_dist_sum": float(data[0][2]),
            "occupied_landmarks": float(data[0][3]),
        }
    if env_id in ("simple_tag", "simple_world_comm"):
        return {"touches": float(sum(infos[name]["benchmark_data"] for name in agent_names))}
    return {}


def summarize_task_metrics(env_id: str, episodes: list[dict[str, float]], max_cycles: int) -> dict[str, float]:
    """Means over episodes of per-episode sums (and, for distances, per-step means)."""
    if not episodes:
        return {}
    keys = episodes[0].keys()
    out = {f"{key}_per_episode": float(np.mean([ep[key] for ep in episodes])) for key in keys}
    if "min_dist_sum_per_episode" in out:
        out["mean_min_dist_sum_per_step"] = out.pop("min_dist_sum_per_episode") / max_cycles
    if "occupied_landmarks_per_episode" in out:
        out["mean_occupied_landmarks_per_step"] = out.pop("occupied_landmarks_per_episode") / max_cycles
    return out


def write_gif(frames: list[np.ndarray], path: str, fps: int = 10) -> None:
    """Frames (H, W, 3 uint8) as an animated GIF (Pillow ships with matplotlib)."""
    from PIL import Image

    images = [Image.fromarray(frame) for frame in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
