"""The environment layer: scenarios, count flags, agent classes, action layouts, task metrics."""

import numpy as np
import pytest

import mpe_utils
from mpe_utils import ConfigError

pytestmark = pytest.mark.unit


def classes_and_specs(env_id, **counts):
    env = mpe_utils.make_env(env_id, counts)
    specs = mpe_utils.agent_specs(env)
    return mpe_utils.agent_classes(specs), specs


def test_simple_spread_is_one_class_of_n():
    classes, specs = classes_and_specs("simple_spread", n_agents=4)
    assert classes == {"agent": [0, 1, 2, 3]}
    assert all(spec.action_parts == (5,) for spec in specs)


def test_simple_tag_separates_predators_and_prey():
    classes, specs = classes_and_specs("simple_tag", n_good=2, n_adversaries=3)
    assert classes == {"adversary": [0, 1, 2], "agent": [3, 4]}
    # prey and predators see different things
    assert specs[0].obs_dim != specs[3].obs_dim


def test_world_comm_leader_is_its_own_class_with_two_action_parts():
    classes, specs = classes_and_specs("simple_world_comm")
    assert classes == {"leadadversary": [0], "adversary": [1, 2, 3], "agent": [4, 5]}
    assert specs[0].action_parts == (5, 4)
    assert specs[1].action_parts == (5,)


@pytest.mark.parametrize("env_id", sorted(mpe_utils.SCENARIOS))
def test_every_scenario_builds_with_a_consistent_layout(env_id):
    env = mpe_utils.make_env(env_id)
    obs, _ = env.reset(seed=0)
    specs = mpe_utils.agent_specs(env)
    classes = mpe_utils.agent_classes(specs)
    assert sorted(i for idx in classes.values() for i in idx) == list(range(len(specs)))
    for spec in specs:
        assert obs[spec.name].shape == (spec.obs_dim,)
        assert env.action_space(spec.name).shape == (spec.action_dim,)
    for indices in classes.values():  # a class shares shapes
        assert len({(specs[i].obs_dim, specs[i].action_parts) for i in indices}) == 1


def test_counts_change_the_agents():
    _, specs = classes_and_specs("simple_world_comm", n_good=3, n_adversaries=2)
    assert [s.role for s in specs] == ["leadadversary", "adversary", "agent", "agent", "agent"]


@pytest.mark.parametrize(
    "env_id, counts, message",
    [
        ("nope", {}, "unknown --env 'nope'; choose one of: simple,"),
        (
            "simple_tag",
            {"n_agents": 3},
            "--n-agents does not apply to --env simple_tag (it takes: --n-good, --n-adversaries, --n-obstacles)",
        ),
        ("simple_push", {"n_good": 2}, "--n-good does not apply to --env simple_push (it takes: no count flags)"),
        ("simple_spread", {"n_agents": 0}, "--n-agents must be >= 1, got 0"),
        ("simple_tag", {"n_obstacles": -1}, "--n-obstacles must be >= 0, got -1"),
    ],
)
def test_bad_counts_are_one_clear_error(env_id, counts, message):
    with pytest.raises(ConfigError) as error:
        mpe_utils.scenario_kwargs(env_id, counts)
    assert str(error.value).startswith(message)


def test_classes_must_be_contiguous():
    specs = [
        mpe_utils.AgentSpec("agent_0", "agent", 4, (5,)),
        mpe_utils.AgentSpec("adversary_0", "adversary", 4, (5,)),
        mpe_utils.AgentSpec("agent_1", "agent", 4, (5,)),
    ]
    with pytest.raises(ConfigError, match="not listed together"):
        mpe_utils.agent_classes(specs)


def test_same_role_with_other_spaces_is_another_class():
    specs = [mpe_utils.AgentSpec("agent_0", "agent", 4, (5,)), mpe_utils.AgentSpec("agent_1", "agent", 6, (5,))]
    assert len(mpe_utils.agent_classes(specs)) == 2


def test_env_config_compares_agents_not_flags():
    env = mpe_utils.make_env("simple_spread", {})
    specs = mpe_utils.agent_specs(env)
    default = mpe_utils.env_config("simple_spread", {}, 25, specs)
    explicit = mpe_utils.env_config("simple_spread", {"n_agents": 3}, 25, specs)
    mpe_utils.check_env_config(default, explicit, "x.pt")  # same agents: fine
    other = mpe_utils.env_config("simple_spread", {}, 50, specs)
    with pytest.raises(ConfigError, match="max_cycles 25 .* not the requested .* max_cycles 50"):
        mpe_utils.check_env_config(default, other, "x.pt")


def test_task_metrics_of_simple_spread_and_tag():
    env = mpe_utils.make_env("simple_spread", {}, benchmark_data=True)
    env.reset(seed=0)
    names = env.possible_agents
    _, _, _, _, infos = env.step({n: np.full(5, 0.2, np.float32) for n in names})
    metrics = mpe_utils.step_task_metrics("simple_spread", infos, names)
    assert set(metrics) == {"collisions", "min_dist_sum", "occupied_landmarks"}
    assert metrics["min_dist_sum"] > 0
    env = mpe_utils.make_env("simple_tag", {}, benchmark_data=True)
    env.reset(seed=0)
    names = env.possible_agents
    _, _, _, _, infos = env.step({n: np.full(5, 0.2, np.float32) for n in names})
    assert set(mpe_utils.step_task_metrics("simple_tag", infos, names)) == {"touches"}
    summary = mpe_utils.summarize_task_metrics(
        "simple_spread",
        [
            {"collisions": 2.0, "min_dist_sum": 50.0, "occupied_landmarks": 0.0},
            {"collisions": 4.0, "min_dist_sum": 25.0, "occupied_landmarks": 25.0},
        ],
        25,
    )
    assert summary == {
        "collisions_per_episode": 3.0,
        "mean_min_dist_sum_per_step": 1.5,
        "mean_occupied_landmarks_per_step": 0.5,
    }


def original_team_reward(env_id, world):
    """The original environments' shared reward, written from their scenario code on the world's
    state: every agent's original reward, summed (environment.py's shared_reward)."""

    def dist(a, b):
        return np.sqrt(np.sum(np.square(a.state.p_pos - b.state.p_pos)))

    total = 0.0
    for agent in world.agents:
        if env_id == "simple_spread":  # -sum of landmark distances, -1 per collision, itself included
            reward = -sum(min(dist(a, landmark) for a in world.agents) for landmark in world.landmarks)
            reward -= sum(1 for a in world.agents if dist(a, agent) < a.size + agent.size)
        elif env_id == "simple_speaker_listener":  # both: -(listener to goal)^2
            first = world.agents[0]
            reward = -(dist(first.goal_a, first.goal_b) ** 2)
        else:  # simple_reference: -(the other agent to its goal)^2
            reward = -(dist(agent.goal_a, agent.goal_b) ** 2)
        total += reward
    return total


@pytest.mark.parametrize(
    "env_id, counts",
    [
        ("simple_spread", {"n_agents": 3}),
        ("simple_spread", {"n_agents": 4}),
        ("simple_speaker_listener", {}),
        ("simple_reference", {}),
    ],
)
def test_team_reward_is_the_originals_shared_reward(env_id, counts):
    env = mpe_utils.make_env(env_id, counts)
    env.reset(seed=3)
    names = env.possible_agents
    rng = np.random.default_rng(0)
    for step in range(300):
        actions = {name: rng.random(env.action_space(name).shape[0], dtype=np.float32) for name in names}
        _, rewards, _, truncations, _ = env.step(actions)
        team = mpe_utils.team_reward(env_id, env, np.array([rewards[name] for name in names]))
        assert team == pytest.approx(original_team_reward(env_id, env.unwrapped.world), abs=1e-9)
        if any(truncations.values()):
            env.reset()
    mpe_utils.check_team_reward(env_id)


def test_team_reward_of_other_scenarios_is_one_clear_error():
    for env_id in ("simple_tag", "simple_world_comm", "simple_push", "simple_adversary"):
        with pytest.raises(ConfigError, match=f"--reward team applies to .* not {env_id}; use --reward env"):
            mpe_utils.check_team_reward(env_id)


@pytest.mark.parametrize("env_id", list(mpe_utils.SCENARIOS))
def test_fast_backend_returns_exactly_what_pettingzoo_returns(env_id):
    """FastParallelEnv against mpe2's parallel_env: the same seeds and random actions, seeded and
    unseeded resets, several episodes; every observation, reward, flag and info equal, types too."""
    benchmark = mpe_utils.task_metrics_supported(env_id)
    slow, fast = (mpe_utils.make_env(env_id, {}, 10, benchmark_data=benchmark, backend=b) for b in ("pettingzoo", "fast"))
    assert fast.possible_agents == slow.possible_agents
    rng = np.random.default_rng(0)

    def same(a, b):
        assert a.keys() == b.keys()
        for key in a:
            if isinstance(a[key], np.ndarray):
                assert a[key].dtype == b[key].dtype and np.array_equal(a[key], b[key]), key
            else:
                assert repr(a[key]) == repr(b[key]), (key, a[key], b[key])

    for episode in range(4):
        seed = 11 if episode == 0 else None  # then the env's own stream, as the scripts reset it
        for x, y in zip(slow.reset(seed=seed), fast.reset(seed=seed)):
            same(x, y)
        while slow.agents:
            actions = {name: rng.random(slow.action_space(name).shape[0], dtype=np.float32) for name in slow.agents}
            for x, y in zip(slow.step(dict(actions)), fast.step(dict(actions))):
                same(x, y)
            assert slow.agents == fast.agents
    assert fast.unwrapped.np_random.bit_generator.state == slow.unwrapped.np_random.bit_generator.state


def test_fast_backend_clips_like_pettingzoo(caplog):
    slow, fast = (mpe_utils.make_env("simple_spread", {}, backend=b) for b in ("pettingzoo", "fast"))
    slow.reset(seed=0)
    fast.reset(seed=0)
    actions = {name: np.array([0.0, 1.5, -0.2, 0.3, 0.1]) for name in slow.agents}  # float64, out of bounds
    fast_obs = fast.step(dict(actions))[0]
    assert "outside action space" in caplog.text
    assert all(np.array_equal(fast_obs[k], v) for k, v in slow.step(dict(actions))[0].items())
    with pytest.raises(AssertionError, match="nan action"):
        fast.step({name: np.full(5, np.nan, np.float32) for name in slow.possible_agents})


def test_unknown_backend_is_one_clear_error():
    with pytest.raises(ConfigError, match="unknown --env-backend 'gym'; choose one of: fast, pettingzoo"):
        mpe_utils.make_env("simple_spread", {}, backend="gym")


def test_fast_backend_renders_the_same_frames():
    slow, fast = (mpe_utils.make_env("simple_spread", {}, render_mode="rgb_array", backend=b) for b in ("pettingzoo", "fast"))
    slow.reset(seed=0)
    fast.reset(seed=0)
    assert np.array_equal(slow.render(), fast.render())
    actions = {name: np.full(5, 0.3, np.float32) for name in slow.possible_agents}
    slow.step(dict(actions))
    fast.step(dict(actions))
    assert np.array_equal(slow.render(), fast.render())


# The counts that give every class of more than one agent a second member (simple_tag's prey too)
SHARED_REWARD_COUNTS = {"simple_tag": {"n_good": 2}, "simple_adversary": {"n_good": 3}}


@pytest.mark.parametrize("env_id", [e for e in mpe_utils.SCENARIOS])
def test_shared_reward_classes_match_what_the_env_pays(env_id):
    """I9 decides from SHARED_REWARD_CLASSES: a class listed there must pay all its agents the same
    reward at every step of random play, and every other class of two or more must not."""
    env = mpe_utils.make_env(env_id, SHARED_REWARD_COUNTS.get(env_id, {}))
    specs = mpe_utils.agent_specs(env)
    classes = {c: idx for c, idx in mpe_utils.agent_classes(specs).items() if len(idx) > 1}
    rng = np.random.default_rng(0)
    differs = dict.fromkeys(classes, False)
    for episode in range(10):
        env.reset(seed=episode)
        for _ in range(25):
            actions = {a: rng.random(env.action_space(a).shape).astype(np.float32) for a in env.agents}
            _, rewards, *_ = env.step(actions)
            for c, idx in classes.items():
                differs[c] |= len({float(rewards[specs[i].name]) for i in idx}) > 1
    for c in classes:
        assert mpe_utils.class_rewards_shared(env_id, c, "env") == (not differs[c]), (env_id, c, differs[c])


def test_class_rewards_shared_per_condition_of_the_paper():
    """The conditions the project runs, as I9 reads them (docs/implementation.md)."""
    assert not mpe_utils.class_rewards_shared("simple_spread", "agent", "env")  # own collisions, local_ratio 0.5
    assert mpe_utils.class_rewards_shared("simple_spread", "agent", "team")  # D6: one sum for all
    assert mpe_utils.class_rewards_shared("simple_tag", "adversary", "env")  # +10 per touch, whoever touched
    assert not mpe_utils.class_rewards_shared("simple_world_comm", "agent", "env")  # own touches, bounds, food
    assert not mpe_utils.class_rewards_shared("simple_world_comm", "adversary", "env")  # own distance shaping
