"""MADDPG-PS: the sharing routine, its schedule, and the invariants the paper implies."""

import os

import numpy as np
import pytest
import torch

import maddpg_ps
from helpers import SHORT, only_run_dir, run, run_in_process, scalar_tags, summary_of
from test_cli import assert_one_line_error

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


@pytest.mark.unit
def test_alpha_one_copies_within_the_class_only():
    networks = make_networks()
    before = snapshot(networks)
    # class {0, 1, 2}, source 1; agent 3 is another class
    maddpg_ps.share_within_class_(networks, [0, 1, 2], 1, KINDS, 1.0, 0.0, np.random.default_rng(0))
    after = snapshot(networks)
    for kind in KINDS:
        assert torch.equal(after[kind][0], before[kind][1]) and torch.equal(after[kind][2], before[kind][1])
        assert torch.equal(after[kind][1], before[kind][1])  # the source is unchanged
        assert torch.equal(after[kind][3], before[kind][3])  # never across classes


@pytest.mark.unit
def test_alpha_zero_changes_nothing():
    networks = make_networks()
    before = snapshot(networks)
    maddpg_ps.share_within_class_(networks, [0, 1, 2, 3], 0, KINDS, 0.0, 0.0, np.random.default_rng(0))
    after = snapshot(networks)
    assert all(torch.equal(a, b) for kind in KINDS for a, b in zip(before[kind], after[kind]))


@pytest.mark.unit
def test_soft_sharing_hand_values():
    networks = make_networks(n=2)
    before = snapshot(networks)
    maddpg_ps.share_within_class_(networks, [0, 1], 0, KINDS, 0.95, 0.0, np.random.default_rng(0))
    expected = 0.95 * before["critic"][0] + 0.05 * before["critic"][1]
    assert torch.allclose(flat(networks["critic"][1]), expected, atol=1e-7)


@pytest.mark.unit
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


@pytest.mark.unit
def test_share_nets_actor_leaves_the_critics_alone():
    networks = make_networks()
    before = snapshot(networks)
    maddpg_ps.share_within_class_(networks, [0, 1, 2, 3], 2, ("actor",), 1.0, 0.0, np.random.default_rng(0))
    after = snapshot(networks)
    assert all(torch.equal(after["actor"][k], before["actor"][2]) for k in range(4))
    for kind in ("critic", "target_actor", "target_critic"):
        assert all(torch.equal(a, b) for a, b in zip(before[kind], after[kind]))


@pytest.mark.unit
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


@pytest.mark.unit
def test_share_interval_schedule():
    assert maddpg_ps.share_interval(0.7, 100, 1000, "constant", 1.0) == 100
    assert maddpg_ps.share_interval(0.0, 100, 1000, "linear", 1.0) == 100
    assert maddpg_ps.share_interval(0.5, 100, 1000, "linear", 1.0) == 550
    assert maddpg_ps.share_interval(1.0, 100, 1000, "linear", 1.0) == 1000
    assert maddpg_ps.share_interval(0.25, 100, 1000, "linear", 0.5) == 550
    assert maddpg_ps.share_interval(0.9, 100, 1000, "linear", 0.5) == 1000
    assert maddpg_ps.share_interval(0.5, 1000, 100, "linear", 1.0) == 550  # the other reading: shrinking


@pytest.mark.unit
def test_mean_pairwise_distance():
    a, b, c = torch.nn.Linear(1, 1), torch.nn.Linear(1, 1), torch.nn.Linear(1, 1)
    with torch.no_grad():
        for module, (w, bias) in zip((a, b, c), ((0.0, 0.0), (3.0, 4.0), (0.0, 0.0))):
            module.weight.fill_(w), module.bias.fill_(bias)
    assert maddpg_ps.mean_pairwise_distance([a, b, c]) == pytest.approx((5 + 0 + 5) / 3)


@pytest.mark.unit
def test_resolve_ps_classes():
    classes = {"adversary": [0, 1, 2], "agent": [3]}
    assert maddpg_ps.resolve_ps_classes(None, classes, "simple_tag") == ["adversary", "agent"]
    assert maddpg_ps.resolve_ps_classes(["none"], classes, "simple_tag") == []
    assert maddpg_ps.resolve_ps_classes(["adversary"], classes, "simple_tag") == ["adversary"]
    with pytest.raises(maddpg_ps.ConfigError, match="--ps-classes good is not a class of simple_tag; its classes are: adversary, agent"):
        maddpg_ps.resolve_ps_classes(["good"], classes, "simple_tag")


def final(run_dir):
    checkpoint = torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)
    return summary_of(run_dir)["final_return_per_agent"], checkpoint


def assert_same_networks(a, b):
    for kind in KINDS:
        for x, y in zip(a[kind], b[kind]):
            assert all(torch.equal(x[k], y[k]) for k in x), kind


@pytest.mark.parametrize("env_args", [
    ["--env", "simple_push"],  # every class has a single agent
    ["--env", "simple_spread", "--ps-classes", "none"],  # no class shares
])
@pytest.mark.slow
def test_equals_maddpg_when_nothing_is_shared(env_args, tmp_path):
    common = [*SHORT, "--save-model", "--seed", "2"]
    maddpg = run("maddpg.py", *[a for a in env_args if a not in ("--ps-classes", "none")], *common, output_dir=tmp_path / "m")
    ps = run("maddpg_ps.py", *env_args, *common, output_dir=tmp_path / "p")
    assert maddpg.returncode == 0 and ps.returncode == 0, ps.stderr
    returns_m, checkpoint_m = final(only_run_dir(tmp_path / "m"))
    returns_p, checkpoint_p = final(only_run_dir(tmp_path / "p"))
    assert returns_m == returns_p
    assert_same_networks(checkpoint_m, checkpoint_p)


@pytest.mark.slow
def test_only_the_drawn_agent_learns_in_a_policy_evolution(tmp_path):
    # one policy evolution (at step 200), alpha 0 so that sharing changes nothing
    one = ["--total-episodes", "8", "--batch-size", "64", "--train-every", "200", "--alpha", "0", "--save-model",
           "--share-schedule", "constant"]
    assert run("maddpg_ps.py", *one, "--learning-starts", "200", output_dir=tmp_path / "one").returncode == 0
    assert run("maddpg_ps.py", *one, "--learning-starts", "100000", output_dir=tmp_path / "none").returncode == 0
    _, trained = final(only_run_dir(tmp_path / "one"))
    _, initial = final(only_run_dir(tmp_path / "none"))
    for kind in KINDS:
        changed = [not all(torch.equal(a[k], b[k]) for k in a) for a, b in zip(trained[kind], initial[kind])]
        assert sum(changed) == 1, (kind, changed)


@pytest.mark.slow
def test_alpha_one_makes_a_class_identical_and_leaves_the_other(tmp_path):
    result = run("maddpg_ps.py", "--env", "simple_tag", *SHORT, "--alpha", "1", "--share-schedule", "constant",
                 "--ps-classes", "adversary", "--save-model", output_dir=tmp_path / "all")
    assert result.returncode == 0, result.stderr
    _, checkpoint = final(only_run_dir(tmp_path / "all"))
    for kind in KINDS:
        adversaries = checkpoint[kind][:3]
        assert all(torch.equal(adversaries[0][k], other[k]) for other in adversaries[1:] for k in other), kind
    result = run("maddpg_ps.py", "--env", "simple_tag", *SHORT, "--alpha", "1", "--share-schedule", "constant",
                 "--share-nets", "actor", "--save-model", output_dir=tmp_path / "actor")
    assert result.returncode == 0, result.stderr
    _, checkpoint = final(only_run_dir(tmp_path / "actor"))
    actors, critics = checkpoint["actor"][:3], checkpoint["critic"][:3]
    assert all(torch.equal(actors[0][k], other[k]) for other in actors[1:] for k in other)
    assert not all(torch.equal(critics[0][k], critics[1][k]) for k in critics[0])


@pytest.mark.slow
def test_main_command_runs_and_reports_sharing(tmp_path):
    result = run("maddpg_ps.py", "--env", "simple_spread", "--n-agents", "4", "--share-every", "100", "--alpha", "0.95",
                 *SHORT, output_dir=tmp_path)
    assert result.returncode == 0, result.stderr
    run_dir = only_run_dir(tmp_path)
    summary = summary_of(run_dir)
    assert summary["algorithm"] == "maddpg_ps" and summary["sharing"]["ps_classes"] == ["agent"]
    assert summary["sharing"]["alpha"] == 0.95 and summary["sharing"]["share_every"] == 100
    assert 0 < summary["sharing_seconds"] < summary["policy_evolution_seconds"]
    tags = scalar_tags(run_dir)
    for tag in ["sharing/param_distance_before/actor/agent", "sharing/param_distance_after/critic/agent",
                "sharing/interval/agent", "charts/sharing_seconds", "charts/policy_evolution_seconds"]:
        assert tag in tags


@pytest.mark.parametrize("args, message", [
    (["--env", "simple_tag", "--ps-classes", "good"], "--ps-classes good is not a class of simple_tag; its classes are: adversary, agent"),
    (["--alpha", "1.5"], "--alpha must be in [0, 1], got 1.5"),
    (["--share-every", "0"], "--share-every must be >= 1"),
    (["--share-every-end", "0"], "--share-every-end must be >= 1"),
    (["--share-schedule", "constant", "--share-every-end", "500"], "--share-every-end does not apply to --share-schedule constant"),
    (["--share-schedule-fraction", "0"], "--share-schedule-fraction must be in (0, 1]"),
    (["--share-noise", "-0.1"], "--share-noise must be >= 0"),
    (["--share-nets", "actor", "actor"], "--share-nets takes distinct names"),
])
@pytest.mark.slow
def test_sharing_bad_input(args, message, tmp_path):
    out = tmp_path / "runs"
    assert_one_line_error(run_in_process("maddpg_ps.py", *args, output_dir=out), message)
    assert not out.exists()


@pytest.mark.unit
def test_shares_due_counts_intervals_and_carries_the_remainder():
    assert maddpg_ps.shares_due(None, 0, 100) == (1, 0)  # the class never shared
    assert maddpg_ps.shares_due(100, 0, 100) == (1, 0)
    assert maddpg_ps.shares_due(99, 0, 100) == (0, 99)
    assert maddpg_ps.shares_due(100, 0, 50) == (2, 0)  # late in the default schedule: two shares per evolution
    assert maddpg_ps.shares_due(100, 25, 75) == (1, 50)  # 125 steps of credit: one share, 50 carried
    assert maddpg_ps.shares_due(200, 0, 150) == (1, 50)


def evolve(intervals, spacing=100):
    """The main loop's bookkeeping over evolutions `spacing` steps apart: the shares of each."""
    last, carried, counts = None, 0, []
    for number, interval in enumerate(intervals):
        step = spacing * (number + 1)
        due, remainder = maddpg_ps.shares_due(None if last is None else step - last, carried, interval)
        if due:
            last, carried = step, remainder
        counts.append(due)
    return counts


@pytest.mark.unit
def test_any_interval_is_kept_on_average():
    assert evolve([75] * 7) == [1, 1, 1, 2, 1, 1, 2]  # after the first: 4 shares in every 3 evolutions
    assert evolve([150] * 7) == [1, 0, 1, 1, 0, 1, 1]  # one every 150 steps
    assert evolve([100] * 4) == [1, 1, 1, 1] and evolve([50] * 3) == [1, 2, 2]


@pytest.mark.unit
def test_linear_schedule_ramps_from_one_share_per_evolution_to_two():
    evolutions = 1000
    intervals = [maddpg_ps.share_interval(k / evolutions, 100, 50, "linear", 1.0) for k in range(evolutions)]
    counts = evolve(intervals)
    first, last = sum(counts[1:101]) / 100, sum(counts[-100:]) / 100
    assert 1.0 <= first <= 1.05 and 1.9 <= last <= 2.0
    # in total about the integral of 100/interval: 1000 * ln(2) / (1 - 1/2) = 1386
    assert abs(sum(counts) - 1386) < 10


@pytest.mark.unit
def test_aligned_critic_columns_swap_the_two_agents_slots():
    torch.manual_seed(0)
    obs_slices = [slice(0, 2), slice(2, 4), slice(4, 6)]  # three agents, 2 observations each
    action_slices = [slice(0, 1), slice(1, 2), slice(2, 3)]  # and 1 action each, after the observations
    assert maddpg_ps.aligned_critic_columns(9, obs_slices, action_slices, 0, 2).tolist() == [4, 5, 2, 3, 0, 1, 8, 7, 6]
    sender = maddpg_ps.Critic(6, 3, 8)
    receiver = maddpg_ps.Critic(6, 3, 8)
    networks = {"critic": [sender, maddpg_ps.Critic(6, 3, 8), receiver]}
    columns = lambda i, k: maddpg_ps.aligned_critic_columns(9, obs_slices, action_slices, i, k)
    maddpg_ps.share_within_class_(networks, [0, 2], 0, ("critic",), 1.0, 0.0, np.random.default_rng(0), columns)
    obs, actions = torch.randn(5, 6), torch.randn(5, 3)
    swapped_obs = obs[:, [4, 5, 2, 3, 0, 1]]
    swapped_actions = actions[:, [2, 1, 0]]
    # the receiver values, in its own slot, what the sender valued in the sender's slot
    assert torch.allclose(receiver(obs, actions), sender(swapped_obs, swapped_actions), atol=1e-6)
    assert not torch.allclose(receiver(obs, actions), sender(obs, actions), atol=1e-3)


@pytest.mark.unit
def test_shared_optimizer_state_moves_like_the_parameters():
    networks = make_networks(n=2)
    optimizers = {"actor": [torch.optim.Adam(a.parameters(), lr=0.01) for a in networks["actor"]]}
    for step in range(3):  # the sender steps 3 times, the receiver once
        for k in ([0, 1] if step == 0 else [0]):
            optimizers["actor"][k].zero_grad()
            networks["actor"][k](torch.randn(4, 3)).pow(2).sum().backward()
            optimizers["actor"][k].step()
    first = lambda k: optimizers["actor"][k].state[next(networks["actor"][k].parameters())]
    before = {k: {key: value.clone() for key, value in first(k).items()} for k in (0, 1)}
    maddpg_ps.share_within_class_(networks, [0, 1], 0, ("actor",), 0.95, 0.0, np.random.default_rng(0),
                                  optimizers=optimizers)
    for key in ("exp_avg", "exp_avg_sq"):
        assert torch.allclose(first(1)[key], 0.95 * before[0][key] + 0.05 * before[1][key], atol=1e-7)
        assert torch.equal(first(0)[key], before[0][key])
    assert float(first(1)["step"]) == 3.0
    # without optimizers, the receiver keeps its own moments (I6)
    maddpg_ps.share_within_class_(networks, [0, 1], 0, ("actor",), 0.95, 0.0, np.random.default_rng(0))
    assert float(first(1)["step"]) == 3.0


@pytest.mark.unit
def test_two_soft_shares_leave_a_squared_gap():
    networks = make_networks(n=2)
    before = snapshot(networks)
    for _ in range(2):
        maddpg_ps.share_within_class_(networks, [0, 1], 0, ("actor",), 0.95, 0.0, np.random.default_rng(0))
    gap = flat(networks["actor"][1]) - before["actor"][0]
    assert torch.allclose(gap, 0.05 ** 2 * (before["actor"][1] - before["actor"][0]), atol=1e-6)


@pytest.mark.slow
def test_resumed_run_with_more_episodes_keeps_its_schedule(tmp_path):
    first = run("maddpg_ps.py", *SHORT, "--total-episodes", "10", "--save-model", output_dir=tmp_path)
    assert first.returncode == 0, first.stderr
    run_dir = only_run_dir(tmp_path)
    second = run("maddpg_ps.py", "--resume", os.path.join(run_dir, "checkpoint.pt"), "--total-episodes", "20")
    assert second.returncode == 0, second.stderr
    summary = summary_of(run_dir)
    sharing = summary["sharing"]
    assert sharing["schedule_episodes"] == 10 and sharing["final_share_interval"] == 50  # the end of its schedule
    # evolutions every 50 steps once the buffer holds 200: at steps 200 and 250, then (the buffer
    # refills after a resume without it) at 450 and 500. The first evolution shares once; at 250 the
    # interval is 55 (9 of 10 episodes): 50 steps carried; at 450 the schedule has ended (50): 250
    # steps since the last share give 5 shares; at 500 one more
    assert summary["policy_evolutions"] == 4
    assert summary["shares"]["agent"] == 1 + 5 + 1


@pytest.mark.slow
def test_resume_takes_flags_that_mean_the_checkpoints_values(tmp_path):
    """--ps-classes agent on a simple_spread run made with the default (every class), and
    --share-nets in another order, say what the run has: a resume accepts them."""
    made = run("maddpg_ps.py", "--env", "simple_spread", *SHORT, "--total-episodes", "10", "--save-model",
               output_dir=tmp_path)
    assert made.returncode == 0, made.stderr
    checkpoint = os.path.join(only_run_dir(tmp_path), "checkpoint.pt")
    resumed = run("maddpg_ps.py", "--resume", checkpoint, "--total-episodes", "12", "--ps-classes", "agent",
                  "--share-nets", "target_critic", "critic", "target_actor", "actor")
    assert resumed.returncode == 0, resumed.stderr
    refused = run("maddpg_ps.py", "--resume", checkpoint, "--total-episodes", "14", "--share-nets", "actor")
    assert refused.returncode == 2
    assert "--share-nets actor differs from the checkpoint's" in refused.stderr
