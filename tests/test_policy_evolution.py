"""The policy evolution of each script, by hand: who takes a gradient step, who moves by sharing."""

import copy
import dataclasses
import functools
import importlib

import numpy as np
import pytest
import torch

pytestmark = pytest.mark.unit
OBS, ACT = 4, 5


def setup(module, n_agents, seed=0):
    """Networks, optimizers and a filled buffer for n_agents of OBS observations and ACT actions."""
    torch.manual_seed(seed)
    joint_obs, joint_act = OBS * n_agents, ACT * n_agents
    networks = {
        "actor": [module.Actor(OBS, ACT, 16) for _ in range(n_agents)],
        "critic": [module.Critic(joint_obs, joint_act, 16) for _ in range(n_agents)],
        "target_actor": [module.Actor(OBS, ACT, 16) for _ in range(n_agents)],
        "target_critic": [module.Critic(joint_obs, joint_act, 16) for _ in range(n_agents)],
    }
    optimizers = {
        kind: [torch.optim.Adam(net.parameters(), lr=0.01) for net in networks[kind]] for kind in ("actor", "critic")
    }
    buffer = module.ReplayBuffer(100, [OBS] * n_agents, [ACT] * n_agents)
    rng = np.random.default_rng(seed)
    for _ in range(100):
        buffer.add(
            rng.normal(size=joint_obs), rng.random(joint_act), rng.normal(size=n_agents), rng.normal(size=joint_obs), False
        )
    slices = lambda size: [slice(size * i, size * (i + 1)) for i in range(n_agents)]  # noqa: E731
    args = module.Args(batch_size=16, hidden_dim=16)
    agents = module.Agents(
        networks["actor"],
        networks["critic"],
        networks["target_actor"],
        networks["target_critic"],
        optimizers["actor"],
        optimizers["critic"],
        slices(OBS),
        slices(ACT),
        [(ACT,)] * n_agents,
    )
    return agents, networks, optimizers, buffer, args


def flat(module):
    return torch.cat([p.detach().flatten() for p in module.parameters()])


def snapshot(networks):
    return {kind: [flat(net) for net in nets] for kind, nets in networks.items()}


def steps_taken(optimizers, kind, i):
    state = optimizers[kind][i].state
    return int(max((float(s["step"]) for s in state.values()), default=0))


def test_maddpg_updates_every_agent_once_in_order(monkeypatch):
    maddpg = importlib.import_module("maddpg")
    agents, networks, optimizers, buffer, args = setup(maddpg, 3)
    spied = copy.deepcopy(agents)
    before = snapshot(networks)
    torch.manual_seed(7)  # the Gumbel noise of the target and policy actions
    losses = maddpg.policy_evolution(buffer, agents, np.random.default_rng(5), args, torch.device("cpu"))
    assert sorted(losses) == [0, 1, 2] and all(len(values) == 3 for values in losses.values())
    after = snapshot(networks)
    for i in range(3):
        assert steps_taken(optimizers, "actor", i) == 1 and steps_taken(optimizers, "critic", i) == 1
        assert not torch.equal(before["actor"][i], after["actor"][i])
        # [L15] each target moved by tau toward its freshly updated network
        for kind in ("actor", "critic"):
            expected = (1 - args.tau) * before[f"target_{kind}"][i] + args.tau * after[kind][i]
            assert torch.allclose(after[f"target_{kind}"][i], expected, atol=1e-6)
    # [L9]-[L10]: agent by agent, each on a minibatch of its own from the stream, in order (agent k's
    # target uses the targets that j < k have just updated). Checked by the numbers, not the calls: an
    # answer that draws every minibatch first and then updates gives these very numbers.
    torch.manual_seed(7)
    rng = np.random.default_rng(5)
    for i in range(3):
        maddpg.update_agent(i, buffer.sample(args.batch_size, rng, torch.device("cpu")), spied, args)
    assert all(torch.equal(a, b) for kind in after for a, b in zip(after[kind], snapshot(spied.networks())[kind]))


def test_maddpg_with_one_minibatch_for_all_agents_is_not_maddpg():
    """The check above can fail: one minibatch for every agent gives other numbers."""
    maddpg = importlib.import_module("maddpg")
    agents, networks, _, buffer, args = setup(maddpg, 3)
    shared = copy.deepcopy(agents)
    torch.manual_seed(7)
    maddpg.policy_evolution(buffer, agents, np.random.default_rng(5), args, torch.device("cpu"))
    torch.manual_seed(7)
    batch = buffer.sample(args.batch_size, np.random.default_rng(5), torch.device("cpu"))
    for i in range(3):
        maddpg.update_agent(i, batch, shared, args)
    assert not torch.equal(snapshot(agents.networks())["actor"][2], snapshot(shared.networks())["actor"][2])


@pytest.mark.parametrize("due", [0, 1, 2])
def test_maddpg_ps_draws_one_agent_updates_it_and_shares_it(due):
    ps = importlib.import_module("maddpg_ps")
    agents, networks, optimizers, buffer, args = setup(ps, 5)
    # Algorithm 1 as published: receivers keep their own Adam state (I6) and critics go as sent (I8)
    args = dataclasses.replace(args, share_optimizer_state=False, critic_slots="sender")
    classes = {"agent": [0, 1, 2], "adversary": [3, 4]}  # only "agent" shares; "adversary" trains as in MADDPG
    drawn = [0, 1, 2][np.random.default_rng(9).integers(3)]  # the draw of [Alg1 L8], from the same stream
    # [Alg1 L12]: the class last shared 100 * due steps ago, and shares every 100 steps: `due` shares fall due
    schedule = ps.ShareSchedule(
        classes,
        ["agent"],
        np.random.default_rng(9),
        share_every=100,
        share_every_end=50,
        schedule="constant",
        episodes=1.0,
        last_share_step={"agent": 1000 - 100 * due},
        share_credit={"agent": 0},
        shares={"agent": 0},
    )
    before = snapshot(networks)
    losses = ps.policy_evolution(buffer, agents, np.random.default_rng(5), args, torch.device("cpu"), schedule, 1000, 0)
    after = snapshot(networks)
    assert sorted(losses) == sorted([drawn, 3, 4])
    # exactly the drawn agent of the sharing class takes a gradient step; both of the other class do
    for i in range(5):
        expected_steps = 1 if i in (drawn, 3, 4) else 0
        assert steps_taken(optimizers, "actor", i) == expected_steps == steps_taken(optimizers, "critic", i)
    assert schedule.shares == {"agent": due}  # recorded, and the class's clock restarts now if it shared
    assert schedule.last_share_step == {"agent": 1000} and schedule.share_credit == {"agent": 0}
    # classmates move by alpha toward the drawn agent, `due` times: gap * (1 - alpha)^due, all four networks
    for kind in after:
        for k in (0, 1, 2):
            if k == drawn:
                continue
            expected = after[kind][drawn] + (1 - args.alpha) ** due * (before[kind][k] - after[kind][drawn])
            assert torch.allclose(after[kind][k], expected, atol=1e-6), (kind, k)
    # the other class is not shared: its two agents stay apart
    assert not torch.allclose(after["actor"][3], after["actor"][4])


@pytest.mark.parametrize("reward, same_as", [("team", "sender"), ("env", "aligned")])
def test_maddpg_ps_auto_critic_slots_share_as_the_reward_decides(reward, same_as):
    """I9 in the policy evolution: --critic-slots auto on simple_spread gives the very numbers of
    sender under the shared reward and of aligned under mpe2's, and the two differ."""
    ps = importlib.import_module("maddpg_ps")
    results = {}
    for slots in ("auto", "sender", "aligned"):
        agents, networks, _, buffer, args = setup(ps, 3)
        args = dataclasses.replace(args, env="simple_spread", reward=reward, critic_slots=slots)
        schedule = ps.ShareSchedule(
            {"agent": [0, 1, 2]},
            ["agent"],
            np.random.default_rng(9),
            share_every=100,
            share_every_end=50,
            schedule="constant",
            episodes=1.0,
            last_share_step={"agent": 900},
            share_credit={"agent": 0},
            shares={"agent": 0},
        )
        ps.policy_evolution(buffer, agents, np.random.default_rng(5), args, torch.device("cpu"), schedule, 1000, 0)
        results[slots] = snapshot(networks)["critic"]
    assert all(torch.equal(a, b) for a, b in zip(results["auto"], results[same_as]))
    assert not all(torch.equal(a, b) for a, b in zip(results["sender"], results["aligned"]))


def test_maddpg_ps_on_its_defaults_draws_updates_and_shares_what_the_card_runs():
    """The path the card's command runs: Args' defaults (receivers take the sender's Adam moments, a
    shared critic is re-slotted: I9 on simple_spread's mpe2 reward), the linear schedule halfway (interval 75) with 20 steps carried from
    before, a class that shares and one that does not. Expected, step by step from the given parts: the
    drawn agent's update on its own minibatch; 110 + 20 steps of credit give one share and carry 55;
    the share moves each receiver's parameters and Adam moments alpha of the way to the sender's, a
    critic's first-layer columns aligned; then each agent of the other class on a minibatch of its own."""
    ps = importlib.import_module("maddpg_ps")
    agents, networks, optimizers, buffer, args = setup(ps, 5)
    assert (args.share_optimizer_state, args.critic_slots, args.share_schedule) == (True, "auto", "linear")
    # I9 on the card's scenario: each agent's collisions are its own, so the shared critic is re-slotted
    assert ps.class_critic_slots(args.critic_slots, args.env, args.reward, "agent") == "aligned"
    classes = {"agent": [0, 1, 2], "adversary": [3, 4]}
    schedule = ps.ShareSchedule(
        classes,
        ["agent"],
        np.random.default_rng(9),
        share_every=args.share_every,
        share_every_end=args.share_every_end,
        schedule=args.share_schedule,
        episodes=100.0,
        last_share_step={"agent": 890},
        share_credit={"agent": 20},
        shares={"agent": 0},
    )
    assert schedule.interval(50) == 75  # halfway from 100 to 50
    expected = copy.deepcopy(agents)
    torch.manual_seed(7)
    ps.policy_evolution(buffer, agents, np.random.default_rng(5), args, torch.device("cpu"), schedule, 1000, 50)

    torch.manual_seed(7)
    rng, cpu = np.random.default_rng(5), torch.device("cpu")
    drawn = [0, 1, 2][np.random.default_rng(9).integers(3)]  # [Alg1 L8], from the schedule's stream
    ps.update_agent(drawn, buffer.sample(args.batch_size, rng, cpu), expected, args)
    slices = lambda size: [slice(size * i, size * (i + 1)) for i in range(5)]  # noqa: E731
    columns = functools.partial(ps.aligned_critic_columns, 5 * (OBS + ACT), slices(OBS), slices(ACT))
    ps.share_within_class_(
        expected.networks(),
        [0, 1, 2],
        drawn,
        args.share_nets,
        args.alpha,
        0.0,
        np.random.default_rng(0),
        columns,
        expected.optimizers(),
    )
    for i in (3, 4):
        ps.update_agent(i, buffer.sample(args.batch_size, rng, cpu), expected, args)

    assert schedule.shares == {"agent": 1} and schedule.share_credit == {"agent": 55}
    assert schedule.last_share_step == {"agent": 1000}
    for kind, nets in networks.items():
        for i, (ours, theirs) in enumerate(zip(nets, expected.networks()[kind])):
            assert torch.allclose(flat(ours), flat(theirs), atol=1e-6), (kind, i)
    for kind, opts in optimizers.items():
        for i, (ours, theirs) in enumerate(zip(opts, expected.optimizers()[kind])):
            for p_ours, p_theirs in zip(ours.param_groups[0]["params"], theirs.param_groups[0]["params"]):
                state_ours, state_theirs = ours.state.get(p_ours, {}), theirs.state.get(p_theirs, {})
                assert state_ours.keys() == state_theirs.keys(), (kind, i)
                for key in state_ours:
                    assert torch.allclose(state_ours[key], state_theirs[key], atol=1e-6), (kind, i, key)
