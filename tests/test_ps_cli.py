"""MADDPG-PS through its command line: what sharing does to whole runs, its summary and logs, bad
input, and resuming with the schedule."""

import os

import pytest
import torch

from helpers import SHORT, only_run_dir, run, run_in_process, scalar_tags, summary_of
from test_cli import assert_one_line_error
from test_ps import KINDS

pytestmark = pytest.mark.slow


def final(run_dir):
    checkpoint = torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)
    return summary_of(run_dir)["final_return_per_agent"], checkpoint


def assert_same_networks(a, b):
    for kind in KINDS:
        for x, y in zip(a[kind], b[kind]):
            assert all(torch.equal(x[k], y[k]) for k in x), kind


@pytest.mark.parametrize(
    "env_args",
    [
        ["--env", "simple_push"],  # every class has a single agent
        ["--env", "simple_spread", "--ps-classes", "none"],  # no class shares
    ],
)
def test_equals_maddpg_when_nothing_is_shared(env_args, tmp_path):
    common = [*SHORT, "--save-model", "--seed", "2"]
    maddpg = run("maddpg.py", *[a for a in env_args if a not in ("--ps-classes", "none")], *common, output_dir=tmp_path / "m")
    ps = run("maddpg_ps.py", *env_args, *common, output_dir=tmp_path / "p")
    assert maddpg.returncode == 0 and ps.returncode == 0, ps.stderr
    returns_m, checkpoint_m = final(only_run_dir(tmp_path / "m"))
    returns_p, checkpoint_p = final(only_run_dir(tmp_path / "p"))
    assert returns_m == returns_p
    assert_same_networks(checkpoint_m, checkpoint_p)


def test_only_the_drawn_agent_learns_in_a_policy_evolution(tmp_path):
    # one policy evolution (at step 200), alpha 0 so that sharing changes nothing
    one = [
        "--total-episodes",
        "8",
        "--batch-size",
        "64",
        "--train-every",
        "200",
        "--alpha",
        "0",
        "--save-model",
        "--share-schedule",
        "constant",
    ]
    assert run("maddpg_ps.py", *one, "--learning-starts", "200", output_dir=tmp_path / "one").returncode == 0
    assert run("maddpg_ps.py", *one, "--learning-starts", "100000", output_dir=tmp_path / "none").returncode == 0
    _, trained = final(only_run_dir(tmp_path / "one"))
    _, initial = final(only_run_dir(tmp_path / "none"))
    for kind in KINDS:
        changed = [not all(torch.equal(a[k], b[k]) for k in a) for a, b in zip(trained[kind], initial[kind])]
        assert sum(changed) == 1, (kind, changed)


def test_alpha_one_makes_a_class_identical_and_leaves_the_other(tmp_path):
    # critics as sent (I8's paper reading): the default, aligned, sends each receiver a column-permuted copy
    result = run(
        "maddpg_ps.py",
        "--env",
        "simple_tag",
        *SHORT,
        "--alpha",
        "1",
        "--share-schedule",
        "constant",
        "--ps-classes",
        "adversary",
        "--critic-slots",
        "sender",
        "--save-model",
        output_dir=tmp_path / "all",
    )
    assert result.returncode == 0, result.stderr
    _, checkpoint = final(only_run_dir(tmp_path / "all"))
    for kind in KINDS:
        adversaries = checkpoint[kind][:3]
        assert all(torch.equal(adversaries[0][k], other[k]) for other in adversaries[1:] for k in other), kind
    result = run(
        "maddpg_ps.py",
        "--env",
        "simple_tag",
        *SHORT,
        "--alpha",
        "1",
        "--share-schedule",
        "constant",
        "--share-nets",
        "actor",
        "--save-model",
        output_dir=tmp_path / "actor",
    )
    assert result.returncode == 0, result.stderr
    _, checkpoint = final(only_run_dir(tmp_path / "actor"))
    actors, critics = checkpoint["actor"][:3], checkpoint["critic"][:3]
    assert all(torch.equal(actors[0][k], other[k]) for other in actors[1:] for k in other)
    assert not all(torch.equal(critics[0][k], critics[1][k]) for k in critics[0])


def test_main_command_runs_and_reports_sharing(tmp_path):
    result = run(
        "maddpg_ps.py",
        "--env",
        "simple_spread",
        "--n-agents",
        "4",
        "--share-every",
        "100",
        "--alpha",
        "0.95",
        *SHORT,
        output_dir=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    run_dir = only_run_dir(tmp_path)
    summary = summary_of(run_dir)
    assert summary["algorithm"] == "maddpg_ps" and summary["sharing"]["ps_classes"] == ["agent"]
    assert summary["sharing"]["alpha"] == 0.95 and summary["sharing"]["share_every"] == 100
    assert 0 < summary["sharing_seconds"] < summary["policy_evolution_seconds"]
    tags = scalar_tags(run_dir)
    for tag in [
        "sharing/param_distance_before/actor/agent",
        "sharing/param_distance_after/critic/agent",
        "sharing/interval/agent",
        "charts/sharing_seconds",
        "charts/policy_evolution_seconds",
    ]:
        assert tag in tags


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["--env", "simple_tag", "--ps-classes", "good"],
            "--ps-classes good is not a class of simple_tag; its classes are: adversary, agent",
        ),
        (["--alpha", "1.5"], "--alpha must be in [0, 1], got 1.5"),
        (["--share-every", "0"], "--share-every must be >= 1"),
        (["--share-every-end", "0"], "--share-every-end must be >= 1"),
        (
            ["--share-schedule", "constant", "--share-every-end", "500"],
            "--share-every-end does not apply to --share-schedule constant",
        ),
        (["--share-schedule-fraction", "0"], "--share-schedule-fraction must be in (0, 1]"),
        (["--share-noise", "-0.1"], "--share-noise must be >= 0"),
        (["--share-nets", "actor", "actor"], "--share-nets takes distinct names"),
        # sharing flags that cannot apply (issue 31.8)
        (["--ps-classes", "none", "--critic-slots", "sender"], "--critic-slots does not apply here: no critic is shared"),
        (
            ["--ps-classes", "none", "--no-share-optimizer-state"],
            "--no-share-optimizer-state does not apply here: no network with an optimizer is shared",
        ),
        (["--critic-slots", "aligned", "--share-nets", "actor"], "--critic-slots does not apply here: no critic is shared"),
        (
            ["--share-optimizer-state", "--share-nets", "target_actor", "target_critic"],
            "--share-optimizer-state does not apply here: no network with an optimizer is shared",
        ),
    ],
)
def test_sharing_bad_input(args, message, tmp_path):
    out = tmp_path / "runs"
    assert_one_line_error(run_in_process("maddpg_ps.py", *args, output_dir=out), message)
    assert not out.exists()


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


def test_resume_takes_flags_that_mean_the_checkpoints_values(tmp_path):
    """--ps-classes agent on a simple_spread run made with the default (every class), and
    --share-nets in another order, say what the run has: a resume accepts them."""
    made = run("maddpg_ps.py", "--env", "simple_spread", *SHORT, "--total-episodes", "10", "--save-model", output_dir=tmp_path)
    assert made.returncode == 0, made.stderr
    checkpoint = os.path.join(only_run_dir(tmp_path), "checkpoint.pt")
    resumed = run(
        "maddpg_ps.py",
        "--resume",
        checkpoint,
        "--total-episodes",
        "12",
        "--ps-classes",
        "agent",
        "--share-nets",
        "target_critic",
        "critic",
        "target_actor",
        "actor",
    )
    assert resumed.returncode == 0, resumed.stderr
    refused = run("maddpg_ps.py", "--resume", checkpoint, "--total-episodes", "14", "--share-nets", "actor")
    assert refused.returncode == 2
    assert "--share-nets actor differs from the checkpoint's" in refused.stderr


@pytest.mark.parametrize(
    "env_args, slots",
    [
        (["--env", "simple_spread"], {"agent": "aligned"}),  # the card's scenario: own collisions
        (["--env", "simple_spread", "--reward", "team"], {"agent": "sender"}),  # one sum for all
        # +10 to every predator per touch; the one prey has nobody to share with
        (["--env", "simple_tag"], {"adversary": "sender", "agent": "aligned"}),
    ],
)
def test_default_run_sends_critics_as_the_reward_decides(env_args, slots, tmp_path):
    """The second rule's default, on the path users run (no --critic-slots typed): I9 decides per
    class from the scenario's reward, says so at the start, and records it in the summary."""
    result = run("maddpg_ps.py", *env_args, *SHORT, output_dir=tmp_path)
    assert result.returncode == 0, result.stderr
    summary = summary_of(only_run_dir(tmp_path))
    sharing = summary["sharing"]
    assert sharing["critic_slots"] == "auto"
    assert {c: sharing["critic_slots_per_class"][c] for c in slots} == slots
    for c, decided in slots.items():
        if c not in summary["shares"]:  # a class of one: the summary keeps I9's decision, the line says why it is moot
            assert f"({c}: one agent, nothing to share)" in result.stdout and f"{c}: critics" not in result.stdout
        else:
            assert f"{c}: critics {decided}, I9" in result.stdout
