"""MADDPG-PS's sharing routine, its schedule and the invariants the paper implies, by hand (no script run)."""

import numpy as np
import pytest
import torch

import maddpg_ps
from helpers import returned

pytestmark = pytest.mark.unit


KINDS = ("actor", "critic", "target_actor", "target_critic")


def make_networks(n=4, seed=0):
    torch.manual_seed(seed)
    return {
        "actor": [maddpg_ps.Actor(3, 5, 8) for _ in range(n)],
        "critic": [maddpg_ps.Critic(6, 10, 8) for _ in range(n)],
        "target_actor": [maddpg_ps.Actor(3, 5, 8) for _ in range(n)],
        "target_critic": [maddpg_ps.Critic(6, 10, 8) for _ in range(n)],
    }


def flat(module):
    return torch.cat([p.detach().flatten() for p in module.parameters()])


def snapshot(networks):
    return {kind: [flat(m) for m in nets] for kind, nets in networks.items()}


def test_alpha_one_copies_within_the_class_only():
    networks = make_networks()
    before = snapshot(networks)
    # class {0, 1, 2}, source 1; agent 3 is another class
    maddpg_ps.share_within_class_(networks, [0, 1, 2], 1, KINDS, 1.0, 0.0, np.random.default_rng(0))
    after = snapshot(networks)
    for kind in KINDS:
        # to float32's rounding: p + alpha (s - p), the docstring's own form, is exact only up to it
        assert torch.allclose(after[kind][0], before[kind][1], atol=1e-6, rtol=0)
        assert torch.allclose(after[kind][2], before[kind][1], atol=1e-6, rtol=0)
        assert torch.equal(after[kind][1], before[kind][1])  # the source is unchanged
        assert torch.equal(after[kind][3], before[kind][3])  # never across classes


def test_alpha_zero_changes_nothing():
    networks = make_networks()
    before = snapshot(networks)
    maddpg_ps.share_within_class_(networks, [0, 1, 2, 3], 0, KINDS, 0.0, 0.0, np.random.default_rng(0))
    after = snapshot(networks)
    assert all(torch.equal(a, b) for kind in KINDS for a, b in zip(before[kind], after[kind]))
    # and which way a share goes: the receivers toward the source, never the source toward them
    maddpg_ps.share_within_class_(networks, [0, 1, 2, 3], 0, KINDS, 0.25, 0.0, np.random.default_rng(0))
    after = snapshot(networks)
    for kind in KINDS:
        assert torch.equal(after[kind][0], before[kind][0])
        expected = before[kind][1] + 0.25 * (before[kind][0] - before[kind][1])
        assert torch.allclose(after[kind][1], expected, atol=1e-6)


def test_soft_sharing_hand_values():
    networks = make_networks(n=2)
    before = snapshot(networks)
    maddpg_ps.share_within_class_(networks, [0, 1], 0, KINDS, 0.95, 0.0, np.random.default_rng(0))
    expected = 0.95 * before["critic"][0] + 0.05 * before["critic"][1]
    assert torch.allclose(flat(networks["critic"][1]), expected, atol=1e-7)


def test_repeated_shares_move_each_listed_network_geometrically():
    for share_nets, alpha, source in ((KINDS, 0.95, 2), (("actor", "target_critic"), 0.5, 0), (KINDS, 1.0, 3)):
        networks = make_networks(n=4, seed=1)
        before = snapshot(networks)
        for _ in range(2):
            maddpg_ps.share_within_class_(networks, [0, 1, 2, 3], source, share_nets, alpha, 0.0, np.random.default_rng(0))
        after = snapshot(networks)
        for kind in share_nets:
            for receiver in set(range(4)) - {source}:
                # two shares: the receiver has moved 1 - (1 - alpha)^2 of the way to the (unchanged) sender
                expected = before[kind][receiver] + (1 - (1 - alpha) ** 2) * (before[kind][source] - before[kind][receiver])
                assert torch.allclose(after[kind][receiver], expected, atol=1e-6)
            assert torch.equal(after[kind][source], before[kind][source])
        for kind in set(KINDS) - set(share_nets):
            assert all(torch.equal(a, b) for a, b in zip(before[kind], after[kind]))


def test_share_nets_actor_leaves_the_critics_alone():
    networks = make_networks()
    before = snapshot(networks)
    maddpg_ps.share_within_class_(networks, [0, 1, 2, 3], 2, ("actor",), 1.0, 0.0, np.random.default_rng(0))
    after = snapshot(networks)
    assert all(torch.allclose(after["actor"][k], before["actor"][2], atol=1e-6, rtol=0) for k in range(4))
    for kind in ("critic", "target_actor", "target_critic"):
        assert all(torch.equal(a, b) for a, b in zip(before[kind], after[kind]))


def test_share_noise_is_added_to_what_each_agent_receives():
    networks = make_networks(n=3)
    before = snapshot(networks)
    maddpg_ps.share_within_class_(networks, [0, 1, 2], 0, ("critic",), 1.0, 0.1, np.random.default_rng(0))
    after = snapshot(networks)
    received = [after["critic"][k] - before["critic"][0] for k in (1, 2)]
    assert torch.equal(after["critic"][0], before["critic"][0])
    for noise in received:
        assert noise.std().item() == pytest.approx(0.1, rel=0.15) and abs(noise.mean().item()) < 0.02
    assert not torch.equal(received[0], received[1])  # each receiver its own noise


def test_share_noise_is_part_of_what_is_sent_so_alpha_scales_it():
    """I7 on a share that is not a copy: k moves to alpha (theta_i + eps) + (1 - alpha) theta_k, so the
    noise it keeps has std alpha * sigma. Noise added after the soft update would keep all of sigma.
    The draws' order is free: this checks the distribution, on a layer of 40000 weights."""
    torch.manual_seed(3)
    networks = {"critic": [torch.nn.Linear(200, 200) for _ in range(3)]}
    before = [torch.cat([p.detach().flatten() for p in net.parameters()]) for net in networks["critic"]]
    alpha, sigma = 0.4, 0.1
    maddpg_ps.share_within_class_(networks, [0, 1, 2], 0, ("critic",), alpha, sigma, np.random.default_rng(0))
    for k in (1, 2):
        after = torch.cat([p.detach().flatten() for p in networks["critic"][k].parameters()])
        kept = after - (alpha * before[0] + (1 - alpha) * before[k])
        assert kept.std().item() == pytest.approx(alpha * sigma, rel=0.03) and abs(kept.mean().item()) < 0.002


def test_share_interval_schedule():
    assert returned(maddpg_ps.share_interval(0.7, 100, 1000, "constant", 1.0), int) == 100
    assert returned(maddpg_ps.share_interval(0.0, 100, 1000, "linear", 1.0), int) == 100
    assert returned(maddpg_ps.share_interval(0.5, 100, 1000, "linear", 1.0), int) == 550
    assert returned(maddpg_ps.share_interval(1.0, 100, 1000, "linear", 1.0), int) == 1000
    assert returned(maddpg_ps.share_interval(0.25, 100, 1000, "linear", 0.5), int) == 550
    assert returned(maddpg_ps.share_interval(0.9, 100, 1000, "linear", 0.5), int) == 1000
    assert returned(maddpg_ps.share_interval(0.5, 1000, 100, "linear", 1.0), int) == 550  # the other reading: shrinking
    assert (
        returned(maddpg_ps.share_interval(0.5, 100, 50, "linear", 0.5), int) == 50
    )  # the default ends, moving over half the run


def test_mean_pairwise_distance():
    a, b, c = torch.nn.Linear(1, 1), torch.nn.Linear(1, 1), torch.nn.Linear(1, 1)
    with torch.no_grad():
        for module, (w, bias) in zip((a, b, c), ((0.0, 0.0), (3.0, 4.0), (0.0, 0.0))):
            module.weight.fill_(w), module.bias.fill_(bias)
    assert maddpg_ps.mean_pairwise_distance([a, b, c]) == pytest.approx((5 + 0 + 5) / 3)


def test_resolve_ps_classes():
    classes = {"adversary": [0, 1, 2], "agent": [3]}
    assert maddpg_ps.resolve_ps_classes(None, classes, "simple_tag") == ["adversary", "agent"]
    assert maddpg_ps.resolve_ps_classes(["none"], classes, "simple_tag") == []
    assert maddpg_ps.resolve_ps_classes(["adversary"], classes, "simple_tag") == ["adversary"]
    with pytest.raises(
        maddpg_ps.ConfigError, match="--ps-classes good is not a class of simple_tag; its classes are: adversary, agent"
    ):
        maddpg_ps.resolve_ps_classes(["good"], classes, "simple_tag")


def test_shares_due_counts_intervals_and_carries_the_remainder():
    assert returned(maddpg_ps.shares_due(None, 0, 100), int, int) == (1, 0)  # the class never shared
    assert returned(maddpg_ps.shares_due(100, 0, 100), int, int) == (1, 0)
    assert returned(maddpg_ps.shares_due(99, 0, 100), int, int) == (0, 99)
    assert returned(maddpg_ps.shares_due(100, 0, 50), int, int) == (
        2,
        0,
    )  # late in the default schedule: two shares per evolution
    assert returned(maddpg_ps.shares_due(100, 25, 75), int, int) == (1, 50)  # 125 steps of credit: one share, 50 carried
    assert returned(maddpg_ps.shares_due(200, 0, 150), int, int) == (1, 50)


def evolve(intervals, spacing=100):
    """The main loop's bookkeeping over evolutions `spacing` steps apart: the shares of each."""
    last, carried, counts = None, 0, []
    for number, interval in enumerate(intervals):
        step = spacing * (number + 1)
        due, remainder = returned(maddpg_ps.shares_due(None if last is None else step - last, carried, interval), int, int)
        if due:
            last, carried = step, remainder
        counts.append(due)
    return counts


def test_any_interval_is_kept_on_average():
    assert evolve([75] * 7) == [1, 1, 1, 2, 1, 1, 2]  # after the first: 4 shares in every 3 evolutions
    assert evolve([150] * 7) == [1, 0, 1, 1, 0, 1, 1]  # one every 150 steps
    assert evolve([100] * 4) == [1, 1, 1, 1] and evolve([50] * 3) == [1, 2, 2]


def test_linear_schedule_ramps_from_one_share_per_evolution_to_two():
    evolutions = 1000
    intervals = [returned(maddpg_ps.share_interval(k / evolutions, 100, 50, "linear", 1.0), int) for k in range(evolutions)]
    counts = evolve(intervals)
    first, last = sum(counts[1:101]) / 100, sum(counts[-100:]) / 100
    assert 1.0 <= first <= 1.05 and 1.9 <= last <= 2.0
    # in total about the integral of 100/interval: 1000 * ln(2) / (1 - 1/2) = 1386
    assert abs(sum(counts) - 1386) < 10
    # --share-schedule-fraction 0.5: two shares per evolution from halfway on
    halfway = evolve(
        [returned(maddpg_ps.share_interval(k / evolutions, 100, 50, "linear", 0.5), int) for k in range(evolutions)]
    )
    assert (
        sum(halfway[500:600]) / 100 == 2.0 and 1.75 <= sum(halfway[400:500]) / 100 < 1.9
    )  # ignoring the fraction: 1.38, 1.29


def test_aligned_critic_columns_swap_the_two_agents_slots():
    torch.manual_seed(0)
    obs_slices = [slice(0, 2), slice(2, 4), slice(4, 6)]  # three agents, 2 observations each
    action_slices = [slice(0, 1), slice(1, 2), slice(2, 3)]  # and 1 action each, after the observations
    assert maddpg_ps.aligned_critic_columns(9, obs_slices, action_slices, 0, 2).tolist() == [4, 5, 2, 3, 0, 1, 8, 7, 6]
    sender = maddpg_ps.Critic(6, 3, 8)
    receiver = maddpg_ps.Critic(6, 3, 8)
    networks = {"critic": [sender, maddpg_ps.Critic(6, 3, 8), receiver]}
    columns = lambda i, k: maddpg_ps.aligned_critic_columns(9, obs_slices, action_slices, i, k)  # noqa: E731
    maddpg_ps.share_within_class_(networks, [0, 2], 0, ("critic",), 1.0, 0.0, np.random.default_rng(0), columns)
    obs, actions = torch.randn(5, 6), torch.randn(5, 3)
    swapped_obs = obs[:, [4, 5, 2, 3, 0, 1]]
    swapped_actions = actions[:, [2, 1, 0]]
    # the receiver values, in its own slot, what the sender valued in the sender's slot
    assert torch.allclose(receiver(obs, actions), sender(swapped_obs, swapped_actions), atol=1e-6)
    assert not torch.allclose(receiver(obs, actions), sender(obs, actions), atol=1e-3)


def test_shared_optimizer_state_moves_like_the_parameters():
    networks = make_networks(n=2)
    optimizers = {"actor": [torch.optim.Adam(a.parameters(), lr=0.01) for a in networks["actor"]]}
    for step in range(3):  # the sender steps 3 times, the receiver once
        for k in [0, 1] if step == 0 else [0]:
            optimizers["actor"][k].zero_grad()
            networks["actor"][k](torch.randn(4, 3)).pow(2).sum().backward()
            optimizers["actor"][k].step()
    first = lambda k: optimizers["actor"][k].state[next(networks["actor"][k].parameters())]  # noqa: E731
    before = {k: {key: value.clone() for key, value in first(k).items()} for k in (0, 1)}
    params_before = snapshot(networks)["actor"]
    maddpg_ps.share_within_class_(networks, [0, 1], 0, ("actor",), 0.95, 0.0, np.random.default_rng(0), optimizers=optimizers)
    params_after = snapshot(networks)["actor"]  # the parameters move as without the moments: the receiver's
    assert torch.equal(params_after[0], params_before[0])
    assert torch.allclose(params_after[1], 0.95 * params_before[0] + 0.05 * params_before[1], atol=1e-6)
    for key in ("exp_avg", "exp_avg_sq"):
        assert torch.allclose(first(1)[key], 0.95 * before[0][key] + 0.05 * before[1][key], atol=1e-7)
        assert torch.equal(first(0)[key], before[0][key])
    assert float(first(1)["step"]) == 3.0
    # without optimizers, the receiver keeps its own moments (I6)
    maddpg_ps.share_within_class_(networks, [0, 1], 0, ("actor",), 0.95, 0.0, np.random.default_rng(0))
    assert float(first(1)["step"]) == 3.0


def test_two_soft_shares_leave_a_squared_gap():
    networks = make_networks(n=2)
    before = snapshot(networks)
    for _ in range(2):
        maddpg_ps.share_within_class_(networks, [0, 1], 0, ("actor",), 0.95, 0.0, np.random.default_rng(0))
    gap = flat(networks["actor"][1]) - before["actor"][0]
    assert torch.allclose(gap, 0.05**2 * (before["actor"][1] - before["actor"][0]), atol=1e-6)


def test_critic_slots_auto_decides_per_class_from_the_reward():
    """I9: auto sends critics as they are where the class's rewards are one, re-slotted elsewhere;
    sender and aligned apply as they are, whatever the scenario."""
    decide = maddpg_ps.class_critic_slots
    assert decide("auto", "simple_spread", "env", "agent") == "aligned"
    assert decide("auto", "simple_spread", "team", "agent") == "sender"
    assert decide("auto", "simple_tag", "env", "adversary") == "sender"
    assert decide("auto", "simple_world_comm", "env", "agent") == "aligned"
    assert decide("auto", "simple_world_comm", "env", "adversary") == "aligned"
    for fixed in ("sender", "aligned"):
        assert decide(fixed, "simple_spread", "team", "agent") == fixed
        assert decide(fixed, "simple_tag", "env", "adversary") == fixed
