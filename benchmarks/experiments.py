"""The experiment matrix of benchmarks/sweep.py, as data: what each experiment asks and what it runs.

An experiment is a dict:
  name        its name (`sweep.py run --experiments NAME`), the first part of its runs' ids;
  about       the question it answers, in a line;
  env         the scenario's flags, shared by its runs (a run may give its own);
  n_agents    the number of agents (runs.csv's n_agents for the time estimate; a run may give its own);
  episodes    the episodes per run at --scale 1;
  own_budget  True: --paper-budget leaves `episodes` as it is (a timing, or a budget that is the
              condition studied); else --paper-budget gives the paper's PAPER_EPISODES;
  seeds       which of the --seeds it runs: "all", "first", "first 3", or "at least 6" (--seeds,
              then the next ones, up to the paper's six);
  runs        per seed, in this order, each a dict: script, label (its curve), flags (after the env's),
              and pinned (maddpg_ps.py: the paper's reading of what flags leave unsaid; see ps()).
Each seed's runs follow each other, so that a sweep stopped part way has every configuration of the
seeds it reached, and two jobs run the two scripts of a seed side by side. sweep.experiments() turns
this into the Run objects; the order here is the order of `list` and `run --all`.
"""

from __future__ import annotations

PS_DEFAULT = ["--share-every", "100", "--alpha", "0.95"]  # MADDPG-PS's sharing flags in every experiment
PAPER_EPISODES = 60000  # the paper's budget per run (--paper-budget)
REMEDY = [*PS_DEFAULT, "--share-optimizer-state"]  # receivers take the sender's Adam moments too

SPREAD3 = ["--env", "simple_spread", "--n-agents", "3"]
TAG = ["--env", "simple_tag", "--n-adversaries", "3", "--n-good", "1"]
WORLDCOMM = ["--env", "simple_world_comm", "--n-good", "2", "--n-adversaries", "4"]


def spread(n_agents: int) -> list[str]:
    return ["--env", "simple_spread", "--n-agents", str(n_agents)]


def maddpg(flags: list[str] | tuple[str, ...] = ()) -> dict:
    return {"script": "maddpg.py", "label": "MADDPG", "flags": list(flags)}


# MADDPG-PS's defaults were the paper's reading when most of these experiments ran: receivers kept
# their own Adam moments and shared critics went as sent. Now the default is I6's optimizer state with
# I9's critics (docs/implementation.md; the second rule), so every maddpg_ps.py run states the reading it leaves unsaid
# as the paper's: `pinned`, passed to the script and left out of the run's id, so that the
# committed results keep their ids and every experiment runs what it ran.
PAPER_READING = {"--share-optimizer-state": ["--no-share-optimizer-state"], "--critic-slots": ["--critic-slots", "sender"]}


def ps(flags: list[str], label: str = "MADDPG-PS") -> dict:
    pinned = [word for flag, words in PAPER_READING.items() if flag not in flags for word in words]
    return {"script": "maddpg_ps.py", "label": label, "flags": list(flags), "pinned": pinned}


def both(ps_flags: list[str]) -> list[dict]:
    """MADDPG, then MADDPG-PS with `ps_flags`: the pair that most experiments compare."""
    return [maddpg(), ps(ps_flags)]


EXPERIMENTS: list[dict] = [
    {
        "name": "fig4_spread",
        "about": "Figs. 4 and 5: cooperative navigation, N=3",
        "env": SPREAD3,
        "n_agents": 3,
        "episodes": 10000,
        "runs": both(PS_DEFAULT),
    },
    {
        "name": "fig4_tag",
        "about": "Figs. 4 and 5: predator-prey, the adversaries share",
        "env": TAG,
        "n_agents": 4,
        "episodes": 5000,
        "runs": both([*PS_DEFAULT, "--ps-classes", "adversary"]),
    },
    {
        "name": "fig4_worldcomm",
        "about": "Figs. 4 and 5: covert chasing, the good agents share (the slowest env)",
        "env": WORLDCOMM,
        "n_agents": 6,
        "episodes": 3000,
        "runs": both([*PS_DEFAULT, "--ps-classes", "agent"]),
    },
    *[
        {
            "name": f"fig67_spread_n{n}",
            "about": f"Figs. 6 and 7: cooperative navigation, N={n}",
            "env": spread(n),
            "n_agents": n,
            "episodes": 10000,
            "runs": both(PS_DEFAULT),
        }
        for n in (2, 4, 5)
    ],
    {
        "name": "time_n",
        "about": "time per 1000 episodes for N up to 10, one seed (no returns)",
        "episodes": 1000,
        "own_budget": True,
        "seeds": "first",
        "runs": [
            {**run, "env": spread(n), "n_agents": n}
            for n in (2, 3, 4, 5, 6, 8, 10)
            for run in (maddpg(["--learning-starts", "1024"]), ps([*PS_DEFAULT, "--learning-starts", "1024"]))
        ],
    },
    {
        "name": "ablation",
        "about": "the sharing flags one at a time, simple_spread N=3, against the defaults",
        "env": SPREAD3,
        "n_agents": 3,
        "episodes": 3000,
        "seeds": "first 3",
        "runs": [
            ps(PS_DEFAULT, "MADDPG-PS defaults"),
            ps(
                ["--share-every", "1000", "--alpha", "0.95", "--share-schedule", "constant"],
                "MADDPG-PS --share-every 1000 --alpha 0.95 --share-schedule constant",
            ),
            ps(["--share-every", "100", "--alpha", "0.5"], "MADDPG-PS --share-every 100 --alpha 0.5"),
            ps(["--share-every", "100", "--alpha", "1.0"], "MADDPG-PS --share-every 100 --alpha 1.0"),
            ps([*PS_DEFAULT, "--share-nets", "actor"], "MADDPG-PS --share-nets actor"),
            ps(
                [*PS_DEFAULT, "--share-nets", "target_actor", "target_critic"],
                "MADDPG-PS --share-nets target_actor target_critic",
            ),
            ps([*PS_DEFAULT, "--share-noise", "0.01"], "MADDPG-PS --share-noise 0.01"),
            ps([*PS_DEFAULT, "--share-schedule", "constant"], "MADDPG-PS --share-schedule constant"),
        ],
    },
    {
        "name": "gap_spread60k_team",
        "about": "the gap at the paper's budget and shared reward",
        "env": [*SPREAD3, "--reward", "team"],
        "n_agents": 3,
        "episodes": 60000,
        "own_budget": True,
        "runs": both(PS_DEFAULT),
    },
    {
        "name": "gap_spread_team",
        "about": "the gap with the shared reward",
        "env": [*SPREAD3, "--reward", "team"],
        "n_agents": 3,
        "episodes": 10000,
        "own_budget": True,
        "runs": both(PS_DEFAULT),
    },
    {
        "name": "gap_spread_agentid",
        "about": "the gap with the agent's id in its observation",
        "env": [*SPREAD3, "--agent-id"],
        "n_agents": 3,
        "episodes": 10000,
        "own_budget": True,
        "runs": both(PS_DEFAULT),
    },
    {
        "name": "gap_spread_n5_team",
        "about": "the gap with the shared reward, N=5",
        "env": [*spread(5), "--reward", "team"],
        "n_agents": 5,
        "episodes": 10000,
        "own_budget": True,
        "runs": both(PS_DEFAULT),
    },
    {
        "name": "gap_spread_schedule",
        "about": "the share schedule with its remainder carried; its MADDPG runs are "
        "the reference of the MADDPG-PS-only gap experiments",
        "env": SPREAD3,
        "n_agents": 3,
        "episodes": 10000,
        "own_budget": True,
        "runs": both(PS_DEFAULT),
    },
    {
        "name": "gap_spread_train33",
        "about": "MADDPG-PS with a policy evolution every 33 steps",
        "env": SPREAD3,
        "n_agents": 3,
        "episodes": 10000,
        "own_budget": True,
        "runs": [ps([*PS_DEFAULT, "--train-every", "33"])],
    },
    {
        "name": "gap_spread_optstate",
        "about": "MADDPG-PS whose receivers take the sender's Adam moments",
        "env": SPREAD3,
        "n_agents": 3,
        "episodes": 10000,
        "own_budget": True,
        "runs": [ps(REMEDY)],
    },
    {
        "name": "gap_spread60k_team_optstate",
        "about": "the same at the paper's budget and shared reward (PettingZoo backend, as gap_spread60k_team ran)",
        "env": [*SPREAD3, "--reward", "team", "--env-backend", "pettingzoo"],
        "n_agents": 3,
        "episodes": 60000,
        "own_budget": True,
        "runs": [ps(REMEDY)],
    },
    {
        "name": "gap_worldcomm_aligned",
        "about": "chasing with aligned critic slots, on the constant schedule",
        "env": WORLDCOMM,
        "n_agents": 6,
        "episodes": 3000,
        "own_budget": True,
        "runs": [ps([*PS_DEFAULT, "--ps-classes", "agent", "--share-schedule", "constant", "--critic-slots", "aligned"])],
    },
    {
        "name": "ablation_schedule",
        "about": "the share schedules, with the remainder carried, at the ablation's budget",
        "env": SPREAD3,
        "n_agents": 3,
        "episodes": 3000,
        "seeds": "first 3",
        "runs": [
            ps(PS_DEFAULT, "MADDPG-PS linear 100->50, remainder carried"),
            ps(["--share-every", "75", "--alpha", "0.95", "--share-schedule", "constant"], "MADDPG-PS constant 75"),
            ps(["--share-every", "50", "--alpha", "0.95", "--share-schedule", "constant"], "MADDPG-PS constant 50"),
        ],
    },
    *[
        {
            "name": f"remedy_spread_n{n}",
            "about": f"the remedy (--share-optimizer-state), cooperative navigation, N={n}",
            "env": spread(n),
            "n_agents": n,
            "episodes": 10000,
            "runs": both(REMEDY),
        }
        for n in (2, 3, 4, 5)
    ],
    {
        "name": "remedy_tag",
        "about": "the remedy, predator-prey",
        "env": TAG,
        "n_agents": 4,
        "episodes": 5000,
        "runs": both([*REMEDY, "--ps-classes", "adversary"]),
    },
    {
        "name": "remedy_worldcomm",
        "about": "chasing: the remedy, the aligned critic slots, and both",
        "env": WORLDCOMM,
        "n_agents": 6,
        "episodes": 3000,
        "runs": [
            maddpg(),
            ps([*PS_DEFAULT, "--ps-classes", "agent", "--share-optimizer-state"], "MADDPG-PS --share-optimizer-state"),
            ps([*PS_DEFAULT, "--ps-classes", "agent", "--critic-slots", "aligned"], "MADDPG-PS --critic-slots aligned"),
            ps(
                [*PS_DEFAULT, "--ps-classes", "agent", "--share-optimizer-state", "--critic-slots", "aligned"],
                "MADDPG-PS both",
            ),
        ],
    },
    *[
        {
            "name": f"remedy_both_spread_n{n}",
            "about": f"both remedies (the optimizer state and the aligned critic slots), "
            f"cooperative navigation, N={n}; the reference: remedy_spread_n{n}'s MADDPG",
            "env": spread(n),
            "n_agents": n,
            "episodes": 10000,
            "own_budget": True,
            "runs": [ps([*REMEDY, "--critic-slots", "aligned"])],
        }
        for n in (2, 3, 4, 5)
    ],
    {
        "name": "remedy_both_tag",
        "about": "both remedies, predator-prey; the reference: remedy_tag's MADDPG",
        "env": TAG,
        "n_agents": 4,
        "episodes": 5000,
        "own_budget": True,
        "runs": [ps([*REMEDY, "--critic-slots", "aligned", "--ps-classes", "adversary"])],
    },
    {
        "name": "remedy_spread60k_team",
        "about": "the default (both remedies) at the paper's budget, shared reward and six seeds",
        "env": [*SPREAD3, "--reward", "team"],
        "n_agents": 3,
        "episodes": PAPER_EPISODES,
        "own_budget": True,
        "seeds": "at least 6",
        "runs": both([*REMEDY, "--critic-slots", "aligned"]),
    },
    {
        "name": "remedy_spread60k_team_optstate",
        "about": "the optimizer state alone (critics as sent; also "
        "--critic-slots auto here, I9) at the paper's budget and shared "
        "reward, one of the second rule's runs; the reference: "
        "remedy_spread60k_team's MADDPG",
        "env": [*SPREAD3, "--reward", "team"],
        "n_agents": 3,
        "episodes": PAPER_EPISODES,
        "own_budget": True,
        "seeds": "at least 6",
        "runs": [ps(REMEDY)],
    },
    {
        "name": "card60k",
        "about": "the card's command (simple_spread N=4, mpe2 reward, the paper's 60000 episodes) against "
        "MADDPG, with the optimizer state alone beside it: the second rule's runs (docs/results.md)",
        "env": spread(4),
        "n_agents": 4,
        "episodes": PAPER_EPISODES,
        "own_budget": True,
        "seeds": "at least 6",
        "runs": [maddpg(), ps([*REMEDY, "--critic-slots", "aligned"]), ps(REMEDY, "MADDPG-PS --share-optimizer-state")],
    },
    {
        "name": "mechanism_spread",
        "about": "why the optimizer state matters: the optimizer diagnostics every 5 "
        "policy evolutions (collect with --scalars)",
        "env": SPREAD3,
        "n_agents": 3,
        "episodes": 3000,
        "seeds": "first 3",
        "runs": [
            maddpg(["--log-every", "500"]),
            ps([*PS_DEFAULT, "--log-every", "500"]),
            ps([*REMEDY, "--log-every", "500"], "MADDPG-PS --share-optimizer-state"),
        ],
    },
    {
        "name": "mechanism_worldcomm",
        "about": "why the optimizer state alone loses on chasing: the optimizer "
        "diagnostics of the good agents, with and without the aligned critic slots",
        "env": WORLDCOMM,
        "n_agents": 6,
        "episodes": 3000,
        "seeds": "first 3",
        "runs": [
            maddpg(["--log-every", "500"]),
            ps([*REMEDY, "--ps-classes", "agent", "--log-every", "500"], "MADDPG-PS --share-optimizer-state"),
            ps([*REMEDY, "--ps-classes", "agent", "--critic-slots", "aligned", "--log-every", "500"], "MADDPG-PS both"),
        ],
    },
]


def chosen_seeds(rule: str, seeds: list[int]) -> list[int]:
    """The seeds an experiment runs, of the sweep's --seeds (see the module's docstring)."""
    if rule == "all":
        return list(seeds)
    if rule == "first":
        return list(seeds[:1])
    if rule == "first 3":
        return list(seeds[:3])
    if rule == "at least 6":
        return (list(seeds) + list(range(max(seeds) + 1, max(seeds) + 7)))[: max(len(seeds), 6)]
    raise ValueError(f"unknown seeds rule {rule!r}")
