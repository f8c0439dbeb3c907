"""The optimizer diagnostics (docs/results.md, "Why the optimizer state matters"): each network's
step and the cosine between Adam's first moment and the gradient it applies, by hand; the
tags a run logs; and that logging them changes no number of the run."""

import csv
import math
import os

import pytest
import torch
import torch.nn as nn

import maddpg
import maddpg_ps
from helpers import SCRIPTS, SHORT, only_run_dir, run, scalar_tags

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("algo", [maddpg, maddpg_ps])
def test_step_and_moment_cosine_by_hand(algo):
    layer = nn.Linear(2, 1)
    with torch.no_grad():
        layer.weight.copy_(torch.tensor([[1.0, 2.0]]))
        layer.bias.copy_(torch.tensor([0.5]))
    before = [torch.tensor([[1.0, 0.0]]), torch.tensor([0.5])]  # the weight moved by (0, 2): a step of 2
    layer.weight.grad, layer.bias.grad = torch.tensor([[3.0, 4.0]]), torch.tensor([0.0])
    moments = [torch.tensor([[4.0, -3.0]]), torch.tensor([5.0])]
    step, cosine = algo.step_and_moment_cosine(layer, before, moments)
    # g = (3, 4, 0), m = (4, -3, 5): g.m = 12 - 12 + 0 = 0
    assert step == pytest.approx(2.0) and cosine == pytest.approx(0.0, abs=1e-7)
    moments = [torch.tensor([[6.0, 8.0]]), torch.tensor([0.0])]  # along g: cosine 1
    assert algo.step_and_moment_cosine(layer, before, moments)[1] == pytest.approx(1.0)
    moments = [torch.tensor([[-3.0, 0.0]]), torch.tensor([4.0])]  # g.m = -9, |g| 5, |m| 5
    assert algo.step_and_moment_cosine(layer, before, moments)[1] == pytest.approx(-9 / 25)
    # before the first step Adam has no moment yet
    assert math.isnan(algo.step_and_moment_cosine(layer, before, [None, None])[1])


def returns_without_time(run_dir: str) -> list[list[str]]:
    with open(os.path.join(run_dir, "returns.csv")) as f:
        return [row[:2] + row[3:] for row in csv.reader(f)]


@pytest.mark.parametrize("script", SCRIPTS)
def test_diagnostics_are_logged_and_change_no_number(script, tmp_path):
    flags = ["--env", "simple_spread", "--n-agents", "4", *SHORT, "--save-model"]
    logged = run(script, *flags, output_dir=tmp_path / "logged")  # SHORT logs every 100 steps
    quiet = run(script, *flags, "--log-every", "100000", output_dir=tmp_path / "quiet")
    assert logged.returncode == 0 and quiet.returncode == 0, logged.stderr + quiet.stderr
    logged_dir, quiet_dir = only_run_dir(tmp_path / "logged"), only_run_dir(tmp_path / "quiet")
    tags = scalar_tags(logged_dir)
    for tag in [
        "optimizer/param_step/actor/agent",
        "optimizer/param_step/critic/agent",
        "optimizer/moment_cosine/actor/agent",
        "optimizer/moment_cosine/critic/agent",
    ]:
        assert tag in tags
    assert ("sharing/staleness/agent" in tags) == (script == "maddpg_ps.py")
    assert not {tag for tag in scalar_tags(quiet_dir) if tag.startswith("optimizer/")}
    assert returns_without_time(logged_dir) == returns_without_time(quiet_dir)
    final = [torch.load(os.path.join(d, "checkpoint.pt"), weights_only=False) for d in (logged_dir, quiet_dir)]
    for kind in ("actor", "critic"):
        for a, b in zip(final[0][kind], final[1][kind]):
            assert all(torch.equal(a[k], b[k]) for k in a)
    for a, b in zip(final[0]["actor_optimizers"], final[1]["actor_optimizers"]):
        for state_a, state_b in zip(a["state"].values(), b["state"].values()):
            assert all(torch.equal(state_a[k], state_b[k]) for k in state_a)
