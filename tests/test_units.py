"""The exercise-sized steps of both scripts, against hand-computed values.

Every test runs on maddpg.py and on maddpg_ps.py (the same functions, copied on purpose)."""

import importlib

import numpy as np
import pytest
import torch

from helpers import returned

pytestmark = pytest.mark.unit
SCRIPTS = ["maddpg", "maddpg_ps"]


@pytest.fixture(params=SCRIPTS)
def algo(request):
    return importlib.import_module(request.param)


def test_critic_target_hand_values(algo):
    rewards = torch.tensor([[1.0], [2.0], [-1.0]])
    next_q = torch.tensor([[10.0], [20.0], [4.0]])
    terminated = torch.tensor([[0.0], [1.0], [0.0]])
    y = returned(algo.critic_target(rewards, next_q, terminated, 0.9), torch.Tensor)
    # 1 + 0.9*10 = 10; terminated: 2; -1 + 0.9*4 = 2.6
    assert torch.allclose(y, torch.tensor([[10.0], [2.0], [2.6]]))


def test_critic_target_other_values_drawn_now(algo):
    """Values drawn afresh at each run (no seed): an answer with gamma, or any value, fixed to the
    hand case's fails."""
    rng = np.random.default_rng()
    for batch in (1, 5, 64):
        gamma = float(rng.uniform(0.05, 0.99))
        rewards, next_q = (torch.tensor(rng.normal(0, 5, (batch, 1)), dtype=torch.float32) for _ in range(2))
        terminated = torch.tensor(rng.integers(0, 2, (batch, 1)), dtype=torch.float32)
        y = returned(algo.critic_target(rewards, next_q, terminated, gamma), torch.Tensor)
        assert y.shape == (batch, 1)
        for row in range(batch):  # one row at a time, by hand: r, or r + gamma Q' when not terminated
            want = rewards[row, 0].item() + (0.0 if terminated[row, 0] else gamma * next_q[row, 0].item())
            assert y[row, 0].item() == pytest.approx(want, rel=1e-5, abs=1e-5), (gamma, row)


def test_critic_loss_is_mean_squared_error_without_half(algo):
    q = torch.tensor([[1.0], [3.0]])
    y = torch.tensor([[0.0], [1.0]])
    assert returned(algo.critic_loss(q, y), torch.Tensor).item() == pytest.approx((1 + 4) / 2)


def test_critic_loss_other_values_drawn_now(algo):
    """Batches and values drawn afresh at each run: an answer fitted to the hand case fails."""
    rng = np.random.default_rng()
    for batch in (1, 7, 256):
        q, y = (rng.normal(0, 10, (batch, 1)) for _ in range(2))
        loss = returned(
            algo.critic_loss(torch.tensor(q, dtype=torch.float32), torch.tensor(y, dtype=torch.float32)), torch.Tensor
        )
        assert loss.shape == () and loss.item() == pytest.approx(sum((q - y)[:, 0] ** 2) / batch, rel=1e-4)


def test_actor_loss_other_values_drawn_now(algo):
    """q, logits and the regularisation weight drawn afresh: -mean(q) + c * mean(logits^2), by hand."""
    rng = np.random.default_rng()
    for batch, width in ((1, 5), (9, 9), (64, 5)):
        q, logits, weight = rng.normal(0, 3, (batch, 1)), rng.normal(0, 2, (batch, width)), float(rng.uniform(1e-4, 0.5))
        loss = returned(
            algo.actor_loss(torch.tensor(q, dtype=torch.float32), torch.tensor(logits, dtype=torch.float32), weight),
            torch.Tensor,
        )
        want = -sum(q[:, 0]) / batch + weight * sum(v * v for v in logits.flatten()) / logits.size
        assert loss.item() == pytest.approx(want, rel=1e-4, abs=1e-5), (batch, width, weight)


def test_replace_agent_action_other_layouts_drawn_now(algo):
    """Agents' action widths, the replaced agent and the batch drawn afresh: only that agent's
    columns change, to the policy's action."""
    rng = np.random.default_rng()
    widths = [int(w) for w in rng.integers(2, 7, size=int(rng.integers(2, 6)))]
    agent, batch = int(rng.integers(len(widths))), int(rng.integers(1, 9))
    start = sum(widths[:agent])
    joint = torch.tensor(rng.normal(size=(batch, sum(widths))), dtype=torch.float32)
    policy = torch.tensor(rng.normal(size=(batch, widths[agent])), dtype=torch.float32, requires_grad=True)
    out = returned(algo.replace_agent_action(joint, slice(start, start + widths[agent]), policy), torch.Tensor)
    assert isinstance(out, torch.Tensor) and out.shape == joint.shape
    for column in range(sum(widths)):
        inside = start <= column < start + widths[agent]
        expected = policy[:, column - start] if inside else joint[:, column]
        assert torch.equal(out[:, column].detach(), expected.detach()), (widths, agent, column)
    # the actor's gradient flows through its own columns ([L13]): a weight per column, back to the policy
    weights = torch.tensor(rng.normal(size=sum(widths)), dtype=torch.float32)
    (out * weights).sum().backward()
    assert policy.grad is not None, "no gradient reaches the policy's action: is it detached?"
    assert torch.allclose(policy.grad, weights[start : start + widths[agent]].expand(batch, -1))


def test_actor_loss_hand_values(algo):
    q = torch.tensor([[2.0], [4.0]])
    logits = torch.tensor([[1.0, -1.0], [2.0, 0.0]])
    # -mean(q) + 1e-3 * mean(logits^2) = -3 + 1e-3 * (1 + 1 + 4 + 0) / 4
    assert returned(algo.actor_loss(q, logits, 1e-3), torch.Tensor).item() == pytest.approx(-3 + 1e-3 * 1.5)


def test_replace_agent_action_changes_only_agent_i_and_carries_its_gradient(algo):
    joint = torch.arange(12, dtype=torch.float32).reshape(1, 12)  # 3 agents: 5 + 4 + 3 columns
    policy = torch.full((1, 4), -1.0, requires_grad=True)
    out = returned(algo.replace_agent_action(joint, slice(5, 9), policy), torch.Tensor)
    assert torch.equal(out[:, :5], joint[:, :5]) and torch.equal(out[:, 9:], joint[:, 9:])
    assert torch.equal(out[:, 5:9], policy.detach())
    out.sum().backward()
    assert torch.equal(policy.grad, torch.ones(1, 4))


def test_clip_is_per_tensor_like_tf_clip_by_norm(algo):
    big = torch.nn.Parameter(torch.zeros(2))
    small = torch.nn.Parameter(torch.zeros(2))
    big.grad = torch.tensor([3.0, 4.0])  # norm 5 -> scaled to norm 0.5
    small.grad = torch.tensor([0.3, 0.0])  # norm 0.3 < 0.5 -> untouched
    algo.clip_grad_norm_per_tensor_([big, small], 0.5)
    assert torch.allclose(big.grad, torch.tensor([0.3, 0.4]))
    assert torch.allclose(small.grad, torch.tensor([0.3, 0.0]))  # a global norm would have shrunk it


def test_clip_scales_each_tensor_to_its_own_norm(algo):
    torch.manual_seed(0)
    critic = algo.Critic(6, 4, 8)
    grads = [torch.randn_like(p) * scale for p, scale in zip(critic.parameters(), (0.1, 3.0, 0.2, 5.0, 0.01, 2.0))]
    for p, g in zip(critic.parameters(), grads):
        p.grad = g.clone()
    algo.clip_grad_norm_per_tensor_(list(critic.parameters()), 0.5)
    for p, g in zip(critic.parameters(), grads):
        expected = g * 0.5 / g.norm() if g.norm() > 0.5 else g  # tf.clip_by_norm, tensor by tensor
        assert torch.allclose(p.grad, expected, rtol=1e-6, atol=0)
    assert any(g.norm() < 0.5 for g in grads) and any(g.norm() > 0.5 for g in grads)  # both cases drawn


def test_soft_update_hand_values(algo):
    target, source = torch.nn.Linear(1, 1), torch.nn.Linear(1, 1)
    with torch.no_grad():
        target.weight.fill_(1.0), target.bias.fill_(0.0)
        source.weight.fill_(3.0), source.bias.fill_(10.0)
    algo.soft_update_(target, source, 0.01)
    assert target.weight.item() == pytest.approx(0.99 * 1 + 0.01 * 3)
    assert target.bias.item() == pytest.approx(0.1)
    assert source.weight.item() == 3.0


def test_soft_update_other_tau_drawn_now(algo):
    """tau and the weights drawn afresh at each run: an answer with tau fixed to 0.01 fails."""
    rng = np.random.default_rng()
    tau = float(rng.uniform(0.02, 0.9))
    target, source = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    before = [p.detach().clone() for p in target.parameters()]
    algo.soft_update_(target, source, tau)
    for after, old, new in zip(target.parameters(), before, source.parameters()):
        assert torch.allclose(after, (1 - tau) * old + tau * new, atol=1e-6), tau


def test_gumbel_softmax_matches_the_formula_and_sums_to_one_per_part(algo):
    logits = torch.tensor([[1.0, 2.0, 0.0, -1.0, 0.5, 3.0, 0.0, 1.0, 2.0]])
    torch.manual_seed(0)
    out = returned(algo.gumbel_softmax_sample(logits, (5, 4)), torch.Tensor)
    torch.manual_seed(0)
    u = torch.rand_like(logits)
    noisy = logits - torch.log(-torch.log(u))
    expected = torch.cat([torch.softmax(noisy[:, :5], -1), torch.softmax(noisy[:, 5:], -1)], -1)
    assert torch.allclose(out, expected, atol=1e-6)
    assert torch.allclose(out[:, :5].sum(), torch.tensor(1.0)) and torch.allclose(out[:, 5:].sum(), torch.tensor(1.0))
    # one softmax over all 9 would not sum to one per part
    assert not torch.allclose(torch.softmax(noisy, -1)[:, :5].sum(), torch.tensor(1.0))
    noise_free = returned(algo.gumbel_softmax_sample(logits, (5, 4), noise=False), torch.Tensor)
    assert torch.allclose(noise_free[:, :5], torch.softmax(logits[:, :5], -1))


def test_gumbel_softmax_gradient_flows_to_logits(algo):
    logits = torch.zeros(4, 5, requires_grad=True)
    (returned(algo.gumbel_softmax_sample(logits, (5,)), torch.Tensor) * torch.arange(5.0)).sum().backward()
    assert logits.grad.abs().sum() > 0


LOGITS = torch.tensor([1.0, 2.0, 0.0, -1.0, 0.5, 3.0, 0.0, 1.0, 2.0])  # a leader's move (5) and say (4) parts


def reference_gumbel_means(rows: int, seed: int) -> torch.Tensor:
    """The mean of softmax(logits + g) per part over `rows` Gumbel draws g, from this test's own stream."""
    generator = torch.Generator().manual_seed(seed)
    gumbel = -torch.log(-torch.log(torch.rand(rows, 9, generator=generator)))
    noisy = LOGITS + gumbel
    return torch.cat([torch.softmax(noisy[:, :5], -1), torch.softmax(noisy[:, 5:], -1)], -1).mean(0)


def test_gumbel_softmax_has_the_distribution_of_the_formula_per_part(algo):
    """MADDPG [L5]: softmax(logits - log(-log u)) per action part, temperature 1. The draws are the
    answer's own (F.gumbel_softmax per part is right too): over 40000 samples, each part sums to one,
    its mean is the formula's (to 0.01), and each action comes out on top as often as softmax(logits)
    says (the Gumbel-max property, to 0.01). Without noise: the per-part softmax."""
    torch.manual_seed(11)
    out = returned(algo.gumbel_softmax_sample(LOGITS.expand(40000, 9).clone(), (5, 4)), torch.Tensor)
    assert isinstance(out, torch.Tensor) and out.shape == (40000, 9)
    assert torch.allclose(out[:, :5].sum(-1), torch.ones(40000), atol=1e-5) and torch.allclose(
        out[:, 5:].sum(-1), torch.ones(40000), atol=1e-5
    )
    assert torch.allclose(out.mean(0), reference_gumbel_means(200000, 5), atol=0.01), out.mean(0)
    for part in (slice(0, 5), slice(5, 9)):
        frequencies = torch.bincount(out[:, part].argmax(-1), minlength=part.stop - part.start) / 40000
        assert torch.allclose(frequencies, torch.softmax(LOGITS[part], -1), atol=0.01), (part, frequencies)
    noise_free = returned(algo.gumbel_softmax_sample(LOGITS[None], (5, 4), noise=False), torch.Tensor)
    expected = torch.cat([torch.softmax(LOGITS[:5], -1), torch.softmax(LOGITS[5:], -1)])[None]
    assert torch.allclose(noise_free, expected, atol=1e-6)


def test_gumbel_softmax_gradient_is_the_softmax_jacobian_per_part(algo):
    """Gradients flow through the softmax of each part: for a sample y of a part, d(w . y)/dlogits =
    y * (w - y . w), whatever the noise was. And the noise is the right way round: each action is on
    top as often as softmax(logits) says, to 0.04 over 4000 samples (the sign flipped: 0.65 for 0.56)."""
    torch.manual_seed(12)
    logits = LOGITS.expand(4000, 9).clone().requires_grad_(True)
    out = returned(algo.gumbel_softmax_sample(logits, (5, 4)), torch.Tensor)
    weights = torch.linspace(-1.0, 2.0, 9)
    (out * weights).sum().backward()
    assert logits.grad is not None, "no gradient reaches the logits"
    y = out.detach()
    expected = torch.cat(
        [
            y[:, part] * (weights[part] - (y[:, part] * weights[part]).sum(-1, keepdim=True))
            for part in (slice(0, 5), slice(5, 9))
        ],
        -1,
    )
    assert torch.allclose(logits.grad, expected, atol=1e-5)
    for part in (slice(0, 5), slice(5, 9)):
        frequencies = torch.bincount(y[:, part].argmax(-1), minlength=part.stop - part.start) / 4000
        assert torch.allclose(frequencies, torch.softmax(LOGITS[part], -1), atol=0.04), (part, frequencies)


def test_numpy_acting_equals_the_torch_actor(algo):
    torch.manual_seed(0)
    actors = [algo.Actor(6, 9, 16) for _ in range(3)]
    weights = algo.actors_to_numpy(actors)
    obs = np.random.default_rng(0).standard_normal((3, 6)).astype(np.float32)
    out = algo.act_numpy(weights, obs, (5, 4), None)
    for k, actor in enumerate(actors):
        expected = returned(
            algo.gumbel_softmax_sample(actor(torch.from_numpy(obs[k : k + 1])), (5, 4), noise=False), torch.Tensor
        )
        assert np.allclose(out[k], expected.detach().numpy()[0], atol=1e-5)
    # with noise: the same formula with the generator's uniforms
    noisy = algo.act_numpy(weights, obs, (5, 4), np.random.default_rng(3))
    u = np.random.default_rng(3).random((3, 9), dtype=np.float32)
    logits = torch.stack([actor(torch.from_numpy(obs[k])) for k, actor in enumerate(actors)]).detach()
    expected = returned(
        algo.gumbel_softmax_sample(logits - torch.log(-torch.log(torch.from_numpy(u))), (5, 4), noise=False), torch.Tensor
    )
    assert np.allclose(noisy, expected.numpy(), atol=1e-5)


def test_networks_are_glorot_with_zero_bias_and_two_hidden_layers(algo):
    torch.manual_seed(0)
    actor = algo.Actor(10, 5, 64)
    linears = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(10, 64), (64, 64), (64, 5)]
    assert all(torch.all(m.bias == 0) for m in linears)
    bound = np.sqrt(6 / (10 + 64))
    assert linears[0].weight.abs().max() <= bound and linears[0].weight.abs().max() > 0.9 * bound
    critic = algo.Critic(20, 15, 64)
    assert critic(torch.zeros(7, 20), torch.zeros(7, 15)).shape == (7, 1)


def test_buffer_wraps_around_and_keeps_agents_joint(algo):
    buffer = algo.ReplayBuffer(3, [2, 1], [2, 2])
    for t in range(5):
        buffer.add(np.full(3, t), np.full(4, t), np.array([t, -t]), np.full(3, t + 1), t == 4)
    assert buffer.size == 3 and buffer.pos == 2
    assert sorted(buffer.obs[:, 0]) == [2, 3, 4]  # 0 and 1 were overwritten
    assert buffer.rewards[1].tolist() == [4, -4] and buffer.terminated[1, 0] == 1.0
    obs, actions, rewards, next_obs, terminated = buffer.sample(500, np.random.default_rng(0), torch.device("cpu"))
    assert obs.shape == (500, 3) and actions.shape == (500, 4) and rewards.shape == (500, 2) and terminated.shape == (500, 1)
    assert set(obs[:, 0].tolist()) == {2.0, 3.0, 4.0}  # every stored row is drawn, nothing else
    assert torch.equal(next_obs[:, 0], obs[:, 0] + 1) and torch.equal(rewards[:, 1], -obs[:, 0])  # rows stay whole
    copy = algo.ReplayBuffer(3, [2, 1], [2, 2])
    copy.load_state_dict(buffer.state_dict())
    assert copy.size == 3 and copy.pos == 2
    # a restored buffer, wrapped around, draws the same rows from the same generator
    for a, b in zip(
        buffer.sample(8, np.random.default_rng(1), torch.device("cpu")),
        copy.sample(8, np.random.default_rng(1), torch.device("cpu")),
    ):
        assert torch.equal(a, b)
    copy.add(np.full(3, 9), np.full(4, 9), np.zeros(2), np.zeros(3), False)  # overwrites the oldest (2)
    assert sorted(copy.obs[:, 0]) == [3, 4, 9]


def test_buffer_draws_whole_rows_as_indexing_would(algo):
    # one gather of joint rows: every field of a drawn transition is the row's own, as if each
    # array were indexed apart with the same indices (one array per field)
    rng = np.random.default_rng(3)
    buffer = algo.ReplayBuffer(50, [3, 2], [2, 3])
    fields = [rng.random((40, width), dtype=np.float32) for width in (5, 5, 2, 5, 1)]
    for row in range(40):
        buffer.add(*[field[row] for field in fields[:4]], bool(fields[4][row, 0] > 0.5))
    batch = buffer.sample(64, np.random.default_rng(7), torch.device("cpu"))
    index = np.random.default_rng(7).integers(0, 40, size=64)
    fields[4] = (fields[4] > 0.5).astype(np.float32)
    for drawn, field in zip(batch, fields):
        assert torch.equal(drawn, torch.from_numpy(field[index]))


def make_agents(algo, n=3, obs_dim=4, parts=(5,), hidden=8, seed=0):
    torch.manual_seed(seed)
    action_dim = sum(parts)
    actors = [algo.Actor(obs_dim, action_dim, hidden) for _ in range(n)]
    critics = [algo.Critic(n * obs_dim, n * action_dim, hidden) for _ in range(n)]
    target_actors = [algo.Actor(obs_dim, action_dim, hidden) for _ in range(n)]
    target_critics = [algo.Critic(n * obs_dim, n * action_dim, hidden) for _ in range(n)]
    actor_opts = [torch.optim.Adam(a.parameters(), lr=1e-2) for a in actors]
    critic_opts = [torch.optim.Adam(c.parameters(), lr=1e-2) for c in critics]
    obs_slices = [slice(k * obs_dim, (k + 1) * obs_dim) for k in range(n)]
    action_slices = [slice(k * action_dim, (k + 1) * action_dim) for k in range(n)]
    batch = (
        torch.randn(32, n * obs_dim),
        torch.rand(32, n * action_dim),
        torch.randn(32, n),
        torch.randn(32, n * obs_dim),
        torch.zeros(32, 1),
    )
    return (
        actors,
        critics,
        target_actors,
        target_critics,
        actor_opts,
        critic_opts,
        obs_slices,
        action_slices,
        [parts] * n,
        batch,
    )


def flat(module):
    return torch.cat([p.detach().flatten() for p in module.parameters()])


def test_update_agent_changes_only_agent_i(algo):
    (actors, critics, target_actors, target_critics, actor_opts, critic_opts, obs_slices, action_slices, parts, batch) = (
        make_agents(algo)
    )
    before = {
        kind: [flat(m) for m in nets]
        for kind, nets in {
            "actor": actors,
            "critic": critics,
            "target_actor": target_actors,
            "target_critic": target_critics,
        }.items()
    }
    agents = algo.Agents(
        actors, critics, target_actors, target_critics, actor_opts, critic_opts, obs_slices, action_slices, parts
    )
    algo.update_agent(1, batch, agents, algo.Args())
    after = {
        kind: [flat(m) for m in nets]
        for kind, nets in {
            "actor": actors,
            "critic": critics,
            "target_actor": target_actors,
            "target_critic": target_critics,
        }.items()
    }
    for kind in before:
        for k in range(3):
            changed = not torch.equal(before[kind][k], after[kind][k])
            assert changed == (k == 1), (kind, k)
    # the targets moved by tau towards the updated online networks
    expected = 0.99 * before["target_actor"][1] + 0.01 * after["actor"][1]
    assert torch.allclose(after["target_actor"][1], expected, atol=1e-6)


def test_update_agent_critic_step_matches_a_hand_built_target(algo):
    """One critic step from the update equals one Adam step on mean((Q - y)^2) with y built by hand."""
    (actors, critics, target_actors, target_critics, actor_opts, critic_opts, obs_slices, action_slices, parts, batch) = (
        make_agents(algo, n=2)
    )
    obs, actions, rewards, next_obs, terminated = batch
    reference = [type(c)(8, 10, 8) for c in critics]
    reference[0].load_state_dict(critics[0].state_dict())
    reference_opt = torch.optim.Adam(reference[0].parameters(), lr=1e-2)
    rng_state = torch.get_rng_state()
    with torch.no_grad():
        next_actions = torch.cat(
            [
                torch.softmax(target_actors[k](next_obs[:, obs_slices[k]]) - torch.log(-torch.log(torch.rand(32, 5))), -1)
                for k in range(2)
            ],
            -1,
        )
        y = rewards[:, :1] + 0.95 * target_critics[0](next_obs, next_actions)
    loss = ((reference[0](obs, actions) - y) ** 2).mean()
    reference_opt.zero_grad()
    loss.backward()
    for p in reference[0].parameters():  # per-tensor clipping at 0.5
        p.grad.mul_(0.5 / max(p.grad.norm().item(), 0.5))
    reference_opt.step()
    torch.set_rng_state(rng_state)
    agents = algo.Agents(
        actors, critics, target_actors, target_critics, actor_opts, critic_opts, obs_slices, action_slices, parts
    )
    qf_loss, _, _ = algo.update_agent(0, batch, agents, algo.Args())
    assert qf_loss == pytest.approx(loss.item(), rel=1e-5)
    assert torch.allclose(flat(critics[0]), flat(reference[0]), atol=1e-6)
    # the actor step that follows leaves the critic's gradient as the critic step made it
    for p, q in zip(critics[0].parameters(), reference[0].parameters()):
        assert torch.allclose(p.grad, q.grad, atol=1e-6)
    assert all(p.grad is None for p in critics[1].parameters())


def test_agent_id_features_are_one_hots_within_each_class(algo):
    features = algo.agent_id_features({"adversary": [0, 1, 2], "agent": [3]}, 4)
    assert [f.tolist() for f in features] == [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1]]
    obs = {
        "adversary_0": np.array([5.0, 6.0], np.float32),
        "adversary_1": np.array([7.0, 8.0], np.float32),
        "adversary_2": np.array([9.0, 9.5], np.float32),
        "agent_0": np.array([1.0], np.float32),
    }
    names = list(obs)
    assert algo.joint_observation(obs, names, None).tolist() == [5, 6, 7, 8, 9, 9.5, 1]
    assert algo.joint_observation(obs, names, features).tolist() == [5, 6, 1, 0, 0, 7, 8, 0, 1, 0, 9, 9.5, 0, 0, 1, 1, 1]


def test_team_reward_gives_every_agent_the_shared_reward(algo):
    rewards = {"agent_0": -1.0, "agent_1": -2.0, "agent_2": -0.5}
    names = list(rewards)
    assert algo.received_rewards(rewards, names, "env", "simple_spread", None).tolist() == [-1.0, -2.0, -0.5]
    # simple_spread: 2 * sum(mpe2 rewards) - N
    assert algo.received_rewards(rewards, names, "team", "simple_spread", None).tolist() == [-10.0] * 3


class ZeroDraws:
    """An rng whose uniform draws are all exactly 0 but the last of each row: what a float32 draw is
    about once in 2**24, a few times in a 60000-episode run."""

    def random(self, shape, dtype):
        draws = np.zeros(shape, dtype=dtype)
        draws[:, -1] = 0.5
        return draws


@pytest.mark.parametrize("module_name", ["maddpg", "maddpg_ps"])
def test_a_zero_uniform_draw_gives_its_action_probability_zero_without_a_warning(module_name):
    """-log(-log 0) is -inf: those parts get probability 0 (the limit, as in the original code) and the
    drawn one all of it, with no RuntimeWarning on the console."""
    import warnings

    module = importlib.import_module(module_name)
    torch.manual_seed(0)
    weights = module.actors_to_numpy([module.Actor(4, 5, 8), module.Actor(4, 5, 8)])
    obs = np.random.default_rng(0).normal(size=(2, 4)).astype(np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        actions = module.act_numpy(weights, obs, (5,), ZeroDraws())
    assert np.array_equal(actions, np.array([[0, 0, 0, 0, 1], [0, 0, 0, 0, 1]], dtype=actions.dtype))
