"""The twins: below the banner, maddpg.py and maddpg_ps.py are the same code but for the hunks listed
here, each with its reason. A fix made in one script's bookkeeping and not the other's fails this test;
a deliberate difference is added to ALLOWED with its reason. The kit's copy of the share beyond the
paper (classroom/assign.py, share_within_class_extras_) is held to maddpg_ps.py's share by its numbers."""

import difflib
import os
from typing import NamedTuple

import numpy as np
import pytest
import torch

from helpers import ROOT

pytestmark = pytest.mark.unit
BANNER = "run bookkeeping (not the algorithm)"


class Hunk(NamedTuple):
    why: str
    maddpg: tuple[str, ...]  # the lines as they stand in maddpg.py (none: MADDPG-PS adds them)
    maddpg_ps: tuple[str, ...]


ALLOWED = [
    Hunk(
        "the sharing classes' parameter spread, a diagnostic that only MADDPG-PS logs (sharing/param_distance_*)",
        maddpg=(),
        maddpg_ps=(
            "",
            "",
            "def mean_pairwise_distance(modules: list[nn.Module]) -> float:",
            '    """The mean L2 distance between the flattened parameters of every pair of the modules."""',
            "    flat = torch.stack([torch.cat([p.flatten() for p in module.parameters()]) for module in modules])",
            "    return torch.pdist(flat).mean().item()",
        ),
    ),
    Hunk(
        "--evaluate refuses MADDPG-PS's sharing flags, which only training uses",
        maddpg=(),
        maddpg_ps=(
            '    "ps_classes",',
            '    "share_every",',
            '    "alpha",',
            '    "share_nets",',
            '    "share_schedule",',
            '    "share_every_end",',
            '    "share_schedule_fraction",',
            '    "share_noise",',
            '    "critic_slots",',
            '    "share_optimizer_state",',
        ),
    ),
    Hunk(
        "the least values of MADDPG-PS's integer sharing flags",
        maddpg=(),
        maddpg_ps=('    "share_every": 1,', '    "share_every_end": 1,'),
    ),
    Hunk(
        "the checks of MADDPG-PS's sharing flags",
        maddpg=(),
        maddpg_ps=(
            '    need(0.0 <= args.alpha <= 1.0, f"--alpha must be in [0, 1], got {args.alpha}")',
            "    need(",
            "        len(args.share_nets) >= 1 and len(set(args.share_nets)) == len(args.share_nets),",
            "        f\"--share-nets takes distinct names among {', '.join(SHARE_NETS)}, got {' '.join(args.share_nets) or 'none'}\",",
            "    )",
            "    need(",
            "        0.0 < args.share_schedule_fraction <= 1.0,",
            '        f"--share-schedule-fraction must be in (0, 1], got {args.share_schedule_fraction}",',
            "    )",
            '    for field in ("share_every_end", "share_schedule_fraction") if args.share_schedule == "constant" else []:',
            "        need(",
            "            getattr(args, field) == getattr(defaults, field),",
            '            f"{mpe_utils.flag_name(field)} does not apply to --share-schedule constant",',
            "        )",
            '    need(np.isfinite(args.share_noise) and args.share_noise >= 0, f"--share-noise must be >= 0, got {args.share_noise}")',
            '    typed, shares = flags_on_command_line(sys.argv[1:]), args.ps_classes != ["none"]  # flags that apply to some runs only',
            "    for field, applies, reason in (",
            '        ("critic_slots", shares and any(n.endswith("critic") for n in args.share_nets), "no critic is shared"),',
            "        (",
            '            "share_optimizer_state",',
            '            shares and bool({"actor", "critic"} & set(args.share_nets)),',
            '            "no network with an optimizer is shared",',
            "        ),",
            "    ):",
            '        switch = "--no-share-optimizer-state" if field == "share_optimizer_state" and not args.share_optimizer_state else None',
            "        need(",
            "            applies or field not in typed,",
            '            f"{switch or mpe_utils.flag_name(field)} does not apply here: {reason} "',
            "            f\"(--ps-classes {' '.join(args.ps_classes or ['(all)'])}, --share-nets {' '.join(args.share_nets)})\",",
            "        )",
        ),
    ),
    Hunk(
        "a resume compares --ps-classes and --share-nets as MADDPG-PS reads them (None is every class; a set of networks)",
        maddpg=(),
        maddpg_ps=(
            '        if field == "ps_classes":  # the default (None) is every class: `--ps-classes agent` on simple_spread is the same',
            '            return sorted(checkpoint["agent_classes"]) if value is None else sorted(value)',
            '        if field == "share_nets":  # a set of networks: the order they are named in means nothing',
            "            return sorted(value)",
        ),
    ),
    Hunk(
        "the run holds the share schedule [Alg1 L12], whose state goes into the checkpoint",
        maddpg=(),
        maddpg_ps=("        schedule: ShareSchedule,",),
    ),
    Hunk(
        "the run holds the share schedule [Alg1 L12], whose state goes into the checkpoint",
        maddpg=(),
        maddpg_ps=("        self.schedule = schedule  # [Alg1 L12]'s state, saved with the run's",),
    ),
    Hunk(
        "each agent's last update, for the staleness diagnostic (sharing/staleness)",
        maddpg=(),
        maddpg_ps=("        self.last_update: dict[int, int] = {}  # agent: the policy evolution of its last update",),
    ),
    Hunk(
        "a resume restores the last updates and the share schedule",
        maddpg=(),
        maddpg_ps=(
            '            self.last_update = checkpoint.get("last_update", {})',
            "            schedule.load_state_dict(checkpoint)",
        ),
    ),
    Hunk(
        "the checkpoint saves the last updates and the share schedule",
        maddpg=(),
        maddpg_ps=('            "last_update": self.last_update,', "            **self.schedule.state_dict(),"),
    ),
    Hunk(
        "the summary's sharing record: the shares' seconds",
        maddpg=(),
        maddpg_ps=('            "sharing_seconds": self.schedule.seconds,  # part of policy_evolution_seconds',),
    ),
    Hunk(
        "the summary's sharing record: the share counts and the sharing configuration",
        maddpg=(),
        maddpg_ps=(
            '            "shares": self.schedule.shares,',
            '            "sharing": {',
            '                "ps_classes": self.schedule.sharing,',
            '                "share_every": args.share_every,',
            '                "alpha": args.alpha,',
            '                "share_nets": list(args.share_nets),',
            '                "share_schedule": args.share_schedule,',
            '                "share_every_end": args.share_every_end,',
            '                "share_schedule_fraction": args.share_schedule_fraction,',
            '                "share_noise": args.share_noise,',
            '                "share_step": "environment steps (I3)",',
            '                "critic_slots": args.critic_slots,',
            '                "critic_slots_per_class": {',
            "                    c: class_critic_slots(args.critic_slots, args.env, args.reward, c) for c in self.schedule.sharing",
            "                },",
            '                "share_optimizer_state": args.share_optimizer_state,',
            '                "schedule_episodes": self.schedule.episodes,',
            '                "final_share_interval": self.schedule.interval(self.episode),',
            "            },",
        ),
    ),
    Hunk(
        "the sharing classes' parameter spread, a diagnostic that only MADDPG-PS logs (sharing/param_distance_*)",
        maddpg=(),
        maddpg_ps=(
            "    def distances(self, sharing_classes: list[str]) -> dict[str, dict[str, float]]:",
            '        """Per sharing class of two or more agents, the mean pairwise parameter distance of its actors',
            '        and critics (a diagnostic: not part of the method, nor of its time)."""',
            "        networks, classes = self.networks, self.classes",
            "        return {",
            '            c: {kind: mean_pairwise_distance([networks[kind][k] for k in classes[c]]) for kind in ("actor", "critic")}',
            "            for c in sharing_classes",
            "            if len(classes[c]) > 1",
            "        }",
            "",
        ),
    ),
    Hunk(
        "the losses' log also takes the share interval and the spread before the evolution",
        maddpg=(),
        maddpg_ps=("        interval: int,", "        distances_before: dict[str, dict[str, float]],"),
    ),
    Hunk(
        "the losses' log also reports staleness, the schedule and the spread",
        maddpg=('        cosine between its Adam first moment before the step and the gradient applied."""',),
        maddpg_ps=(
            "        cosine between its Adam first moment before the step and the gradient applied, and their",
            "        staleness (policy evolutions since each one's optimizer last stepped); the sharing schedule and",
            '        the parameter distances around this policy evolution."""',
        ),
    ),
    Hunk(
        "the staleness diagnostic (sharing/staleness)",
        maddpg=(),
        maddpg_ps=(
            "            self.scalar(",
            '                f"sharing/staleness/{class_name}",',
            "                np.mean([self.policy_evolutions - self.last_update.get(i, 0) for i in updated]),",
            "            )",
        ),
    ),
    Hunk(
        "the spread, the interval and the share counts (sharing/*)",
        maddpg=(),
        maddpg_ps=(
            "        for class_name, after in self.distances(list(distances_before)).items():",
            '            for kind in ("actor", "critic"):',
            '                self.scalar(f"sharing/param_distance_before/{kind}/{class_name}", distances_before[class_name][kind])',
            '                self.scalar(f"sharing/param_distance_after/{kind}/{class_name}", after[kind])',
            "        for class_name in self.schedule.sharing:",
            '            self.scalar(f"sharing/interval/{class_name}", interval)',
            "        for class_name, count in self.schedule.shares.items():",
            '            self.scalar(f"sharing/shares/{class_name}", count)',
        ),
    ),
    Hunk(
        "the shares' time (charts/sharing_seconds), part of the policy evolution's",
        maddpg=(),
        maddpg_ps=('        self.scalar("charts/sharing_seconds", self.schedule.seconds)',),
    ),
]


def bookkeeping(script: str) -> list[str]:
    with open(os.path.join(ROOT, script)) as f:
        lines = f.read().splitlines()
    (start,) = [i for i, line in enumerate(lines) if line.startswith("# ====") and BANNER in line]
    return lines[start:]


def unlisted_hunks(maddpg: list[str], maddpg_ps: list[str]) -> list[tuple[int, tuple[str, ...], tuple[str, ...]]]:
    """The hunks of difflib's line diff that ALLOWED does not list: (line below the banner, maddpg's
    lines, maddpg_ps's lines)."""
    allowed = {(hunk.maddpg, hunk.maddpg_ps) for hunk in ALLOWED}
    matcher = difflib.SequenceMatcher(None, maddpg, maddpg_ps, autojunk=False)
    return [
        (i1, tuple(maddpg[i1:i2]), tuple(maddpg_ps[j1:j2]))
        for tag, i1, i2, j1, j2 in matcher.get_opcodes()
        if tag != "equal" and (tuple(maddpg[i1:i2]), tuple(maddpg_ps[j1:j2])) not in allowed
    ]


def test_below_the_banner_the_scripts_differ_only_in_the_listed_hunks():
    maddpg, maddpg_ps = bookkeeping("maddpg.py"), bookkeeping("maddpg_ps.py")
    unlisted = unlisted_hunks(maddpg, maddpg_ps)
    assert not unlisted, "\n".join(
        f"below the banner, line {line}: maddpg.py has {list(a) or 'nothing'}, maddpg_ps.py has {list(b) or 'nothing'}; "
        f"make the twins the same, or list the hunk in tests/test_twins.py with its reason"
        for line, a, b in unlisted
    )
    matcher = difflib.SequenceMatcher(None, maddpg, maddpg_ps, autojunk=False)
    seen = {(tuple(maddpg[i1:i2]), tuple(maddpg_ps[j1:j2])) for tag, i1, i2, j1, j2 in matcher.get_opcodes() if tag != "equal"}
    stale = [hunk.why for hunk in ALLOWED if (hunk.maddpg, hunk.maddpg_ps) not in seen]
    assert not stale, f"listed hunks that no longer differ (remove them): {stale}"


@pytest.mark.parametrize("one_side", ["maddpg", "maddpg_ps"])
def test_a_change_to_one_twin_alone_is_caught(one_side):
    """A line of the shared bookkeeping changed in one script only (here: the exit status of a write
    error) is a hunk that ALLOWED does not list."""
    maddpg, maddpg_ps = bookkeeping("maddpg.py"), bookkeeping("maddpg_ps.py")
    changed = maddpg if one_side == "maddpg" else maddpg_ps
    (line,) = [i for i, text in enumerate(changed) if text.startswith("def fail(message: str, status: int = 2)")]
    changed[line] = changed[line].replace("status: int = 2", "status: int = 3")
    (unlisted,) = unlisted_hunks(maddpg, maddpg_ps)
    assert changed[line] in unlisted[1 if one_side == "maddpg" else 2]


def test_the_kits_given_share_computes_maddpg_ps_share():
    """classroom/assign.py hands students the share's parts beyond the paper (noise, aligned critic
    columns, optimizer state) in a copy of their own; with the reference update inside, it must give
    maddpg_ps.share_within_class_'s numbers, moments and parameters, for every part at once."""
    import sys

    sys.path.insert(0, os.path.join(ROOT, "classroom"))
    import assign
    import maddpg_ps

    def networks_and_optimizers(seed: int):
        torch.manual_seed(seed)
        networks = {
            "actor": [maddpg_ps.Actor(4, 5, 8) for _ in range(3)],
            "critic": [maddpg_ps.Critic(12, 15, 8) for _ in range(3)],
        }
        optimizers = {kind: [torch.optim.Adam(net.parameters(), lr=0.01) for net in nets] for kind, nets in networks.items()}
        for kind, nets in networks.items():  # a step each, so that every receiver has moments to move
            for net, optimizer in zip(nets, optimizers[kind]):
                inputs = torch.randn(6, 4) if kind == "actor" else (torch.randn(6, 12), torch.randn(6, 15))
                out = net(inputs) if kind == "actor" else net(*inputs)
                out.pow(2).mean().backward()
                optimizer.step()
        return networks, optimizers

    namespace = dict(vars(maddpg_ps))
    exec(assign.SHARE_EXTRAS, namespace)
    columns = lambda i, k: maddpg_ps.aligned_critic_columns(  # noqa: E731
        27,
        [slice(4 * a, 4 * a + 4) for a in range(3)],  # noqa: E731
        [slice(5 * a, 5 * a + 5) for a in range(3)],
        i,
        k,
    )
    results = []
    for share in (maddpg_ps.share_within_class_, namespace["share_within_class_extras_"]):
        networks, optimizers = networks_and_optimizers(0)
        share(networks, [0, 1, 2], 1, ("actor", "critic"), 0.7, 0.05, np.random.default_rng(3), columns, optimizers)
        results.append(
            (
                [p.clone() for nets in networks.values() for net in nets for p in net.parameters()],
                [
                    s.clone()
                    for opts in optimizers.values()
                    for opt in opts
                    for state in opt.state.values()
                    for s in state.values()
                ],
            )
        )
    for ours, theirs in zip(*[params + moments for params, moments in results]):
        assert torch.allclose(ours, theirs, atol=1e-7, rtol=0)
