"""The sweep runner: runs a matrix, skips finished runs, collects tidy CSVs."""

import csv
import os
import subprocess
import sys

import pytest

from helpers import ENV, ROOT

SWEEP = [sys.executable, os.path.join(ROOT, "benchmarks", "sweep.py")]


@pytest.mark.slow
def test_sweep_runs_skips_and_collects(tmp_path):
    # a cap left in the driver's shell (another mode, a node's own setting) does not reach the runs
    env = {**ENV, "SWEEP_ROOT": str(tmp_path), "OPENBLAS_CORETYPE": "Sandybridge"}
    # fig4_spread at 1/1000 of its budget: 10 episodes per run, MADDPG and MADDPG-PS, one seed
    tiny = ["--experiments", "fig4_spread", "--seeds", "1", "--scale", "0.001", "--checkpoint-every", "4"]
    first = subprocess.run([*SWEEP, "run", *tiny], capture_output=True, text=True, env=env, timeout=300)
    assert first.returncode == 0, first.stderr
    assert "2 runs, 0 already finished, 2 to run" in first.stdout and "[2/2]" in first.stdout
    second = subprocess.run([*SWEEP, "run", *tiny], capture_output=True, text=True, env=env, timeout=300)
    assert "2 runs, 2 already finished, 0 to run" in second.stdout
    listing = subprocess.run([*SWEEP, "list", *tiny], capture_output=True, text=True, env=env, timeout=60)
    assert listing.stdout.count("finished") == 2
    collect = subprocess.run([*SWEEP, "collect", *tiny, "--block", "5"], capture_output=True, text=True, env=env, timeout=120)
    assert collect.returncode == 0, collect.stderr
    with open(tmp_path / "results" / "runs.csv") as f:
        runs = list(csv.DictReader(f))
    assert sorted(r["label"] for r in runs) == ["MADDPG", "MADDPG-PS"]
    assert all(r["episodes"] == "10" and float(r["seconds_per_1000_episodes"]) > 0 for r in runs)
    # every run recorded the sweep's numerics (the default, portable) and the CPU it ran on
    assert {(r["numerics"], r["cpu_capability"]) for r in runs} == {("portable", "AVX2")} and all(r["cpu"] for r in runs)
    with open(tmp_path / "results" / "curves.csv") as f:
        curves = list(csv.DictReader(f))
    assert len(curves) == 4 and {c["episode"] for c in curves} == {"5", "10"}


@pytest.mark.unit
def test_welch_t_against_known_values():
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import stats

    result = stats.welch([1, 2, 3, 4], [2, 3, 4, 5.5])
    # by hand: diff 1.125, se sqrt(1.6667/4 + 2.2292/4) = 0.9869, t 1.140, Welch-Satterthwaite
    # dof (0.41667 + 0.55729)^2 / (0.41667^2 / 3 + 0.55729^2 / 3) = 0.94860 / 0.16140 = 5.877
    assert abs(result["diff"] - 1.125) < 1e-9 and abs(result["t"] - 1.1399) < 1e-3
    assert abs(result["dof"] - 5.877) < 0.001
    # printed t tables: t(0.975; 5.877) lies between t(0.975; 5) = 2.571 and t(0.975; 6) = 2.447
    half = (result["high"] - result["low"]) / 2
    assert 2.447 * 0.9869 < half < 2.571 * 0.9869 and abs((result["high"] + result["low"]) / 2 - 1.125) < 1e-9
    # two-sided p: P(|T| > 1.14) with about 6 dof lies between the tables' 0.2 (t 1.440) and 0.5 (t 0.718)
    assert 0.2 < result["p"] < 0.5
    # an exact case: equal variances and sizes make Welch's t Student's: a = 0, 1, 2; b = 3, 4, 5:
    # t = 3 / sqrt(2/3) = 3.674, dof 4; the tables: P(T4 > 3.747) = 0.01, so p is a little above 0.02
    exact = stats.welch([0, 1, 2], [3, 4, 5])
    assert abs(exact["t"] - 3.6742) < 1e-3 and abs(exact["dof"] - 4.0) < 1e-9 and 0.02 < exact["p"] < 0.03


@pytest.mark.unit
def test_stats_helpers_by_hand():
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import stats

    # y = 3 x^2 exactly, and y = x with noise-free points: slopes 2 and 1
    assert abs(stats.loglog_slope([2, 4, 8], [12, 48, 192]) - 2.0) < 1e-12
    assert abs(stats.loglog_slope([2, 3, 10], [2, 3, 10]) - 1.0) < 1e-12
    # blocks keyed by their last episode: 4100..5000 are the ten blocks of episodes 4001-5000
    blocks = {end: float(end) for end in range(100, 10001, 100)}
    assert stats.window_mean(blocks, 4000, 5000) == sum(range(4100, 5001, 100)) / 10
    try:
        stats.window_mean(blocks, 20000, 21000)
        raise AssertionError("an empty window must raise")
    except ValueError as error:
        assert "20001..21000" in str(error)


@pytest.mark.unit
def test_stats_time_n_and_ablation_tables():
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import stats

    rows = []
    for n in (2, 4, 8):  # MADDPG's policy evolution as N^2, MADDPG-PS's as N
        for label, pe in (("MADDPG", 0.5 * n * n), ("MADDPG-PS", 0.5 * n)):
            rows.append(
                {
                    "experiment": "time_n",
                    "label": label,
                    "n_agents": str(n),
                    "episodes": "1000",
                    "policy_evolution_seconds": str(pe),
                    "seconds_per_1000_episodes": str(10 + pe),
                }
            )
    text = "\n".join(stats.time_n_lines(rows))
    assert "MADDPG: policy evolution grows as N^2.00" in text and "MADDPG-PS: policy evolution grows as N^1.00" in text
    assert "| 4 | 8.0 | 2.0 | 0.25 (0.25) |" in text

    runs = [
        {"experiment": "ablation", "label": label, "episodes": "2000", "final_return_agent": str(value)}
        for label, values in (("MADDPG-PS defaults", (-10, -11, -12)), ("MADDPG-PS --alpha 1.0", (-12, -13, -14)))
        for value in values
    ]
    curves = [
        {
            "experiment": "fig4_spread",
            "label": "MADDPG",
            "class": "agent",
            "seed": str(seed),
            "episode": str(end),
            "return": str(-9.0 if end > 1000 else -30.0),
        }
        for seed in (1, 2)
        for end in range(100, 3001, 100)
    ]
    text = "\n".join(stats.ablation_lines(runs, curves))
    assert "episodes 1001-2000" in text
    assert "| MADDPG (fig4_spread runs, same episodes) | 2 | -9.00 +/- 0.00 |" in text
    assert "| MADDPG-PS --alpha 1.0 | 3 | -13.00 +/- 1.00 | -2.00 [" in text


@pytest.mark.unit
def test_time_to_target_by_hand():
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import stats

    # blocks of 100 episodes whose return climbs by 1 each; a trailing mean of 3 blocks
    blocks = {end: end / 100 for end in range(100, 1001, 100)}  # 1, 2, ..., 10
    elapsed = {end: end / 10 for end in blocks}  # 10 s per 100 episodes
    means = stats.trailing_means(blocks, 3)
    assert min(means) == 300 and means[300] == 2.0 and means[1000] == 9.0
    # the trailing mean first reaches 5 at the block ending at 600 (mean of 4, 5, 6), 60 s in
    assert stats.time_to_target(blocks, elapsed, 5.0, 3) == (600, 60.0)
    assert stats.time_to_target(blocks, elapsed, 9.5, 3) is None
    mean, low, high = stats.mean_interval([1.0, 2.0, 3.0])
    # t(0.975; 2) = 4.303 from the tables, the standard error 1 / sqrt(3)
    assert mean == 2.0 and abs(high - mean - 4.303 / 3**0.5) < 1e-3 and abs((low + high) / 2 - 2.0) < 1e-12


@pytest.mark.slow
def test_collect_keeps_other_runs_and_replaces_the_same_seed(tmp_path):
    """Rows of runs not on this machine stay; a run of the same (experiment, label, seed) replaces its
    earlier row (one run per seed), whatever its budget."""
    env = {**ENV, "SWEEP_ROOT": str(tmp_path)}
    results = tmp_path / "results"
    results.mkdir()
    fields = ["experiment", "label", "script", "run_id", "seed", "final_return_agent"]
    with open(results / "runs.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerow(
            {
                "experiment": "fig4_tag",
                "label": "MADDPG",
                "script": "maddpg.py",
                "run_id": "elsewhere",
                "seed": "1",
                "final_return_agent": "-1",
            }
        )
        writer.writerow(
            {
                "experiment": "fig4_spread",
                "label": "MADDPG",
                "script": "maddpg.py",
                "run_id": "old_budget",
                "seed": "1",
                "final_return_agent": "-2",
            }
        )
    tiny = ["--experiments", "fig4_spread", "--seeds", "1", "--scale", "0.001"]
    assert subprocess.run([*SWEEP, "run", *tiny], capture_output=True, text=True, env=env, timeout=300).returncode == 0
    assert subprocess.run([*SWEEP, "collect", *tiny], capture_output=True, text=True, env=env, timeout=120).returncode == 0
    with open(results / "runs.csv") as f:
        ids = [r["run_id"] for r in csv.DictReader(f)]
    assert "elsewhere" in ids and "old_budget" not in ids and len(ids) == 3


@pytest.mark.unit
def test_welch_of_constant_samples():
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import stats

    same = stats.welch([2.0, 2.0, 2.0], [2.0, 2.0])
    assert same["p"] == 1.0 and same["diff"] == 0.0 and same["low"] == same["high"] == 0.0
    assert stats.welch([1.0, 1.0], [3.0, 3.0])["diff"] == 2.0


@pytest.mark.slow
def test_sweep_passes_its_numerics_mode_and_drops_inherited_caps(monkeypatch, tmp_path):
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import sweep

    caps = sweep.numerics_caps()
    assert caps == ["ATEN_CPU_CAPABILITY", "MKL_CBWR", "ONEDNN_MAX_CPU_ISA", "OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES"]
    for name in caps:
        monkeypatch.setenv(name, "left-over")
    env = sweep.run_environment()
    assert env["OMP_NUM_THREADS"] == "1" and not set(caps) & set(env)  # the run's --numerics alone decides
    # a portable run gets the caps themselves, so that the script need not start itself again
    assert {name: sweep.run_environment("portable")[name] for name in caps} == sweep.portable_numerics()
    monkeypatch.setattr(sweep, "SWEEP_DIR", str(tmp_path))
    run = sweep.experiments([1], 0.001)["fig4_spread"][0]
    for mode in ("portable", "native"):
        command = sweep.command_of(run, 4, mode)
        assert command[command.index("--numerics") + 1] == mode
    (tmp_path / run.run_id).mkdir()
    (tmp_path / run.run_id / "checkpoint.pt").write_bytes(b"")
    resume = sweep.command_of(run, 4, "native")  # a resumed run is told its mode too
    assert "--resume" in resume and resume[resume.index("--numerics") + 1] == "native"


@pytest.mark.unit
def test_an_experiment_not_measured_is_estimated_from_the_same_script_on_the_same_env(tmp_path):
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import sweep

    timings = tmp_path / "runs.csv"
    timings.write_text(
        "experiment,label,n_agents,env,seconds_per_1000_episodes\n"
        "old,MADDPG-PS,3,simple_spread,20.0\nold,MADDPG-PS,3,simple_spread,40.0\nold,MADDPG,3,simple_spread,90\n"
    )
    spread3 = ("--env", "simple_spread", "--n-agents", "3")
    new = sweep.Run("new", "maddpg_ps.py", spread3, (), 1, 10000, "MADDPG-PS both", {"n_agents": 3})
    other_env = sweep.Run("new", "maddpg_ps.py", ("--env", "simple_tag"), (), 1, 10000, "MADDPG-PS both", {"n_agents": 3})
    seconds, similar = sweep.measured_seconds(str(timings)), sweep.similar_seconds(str(timings))
    # 10000 episodes at the mean 30 s per 1000 of MADDPG-PS on simple_spread N=3 (not MADDPG's 90)
    assert sweep.core_hours([new], seconds, similar) == (30 * 10 / 3600, 0)
    assert sweep.core_hours([new, other_env], seconds, similar) == (30 * 10 / 3600, 1)
    assert sweep.core_hours([new], seconds) == (0.0, 1)  # without the fallback: no measurement
    assert sweep.todo_estimate([new], str(timings)).startswith("under 0.1 core-hours to run, from the timings in")
    # nothing known: says so, rather than "under 0.1 core-hours"
    assert sweep.todo_estimate([other_env], str(timings)) == (
        "no estimate of the time: none of the 1 runs has a timing in benchmarks/results/runs.csv"
    )


@pytest.mark.unit
def test_a_collected_run_counts_as_done_only_with_skip_collected(tmp_path):
    # a new machine: the committed runs.csv holds a run whose folder is not here
    env = {**ENV, "SWEEP_ROOT": str(tmp_path)}
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import sweep

    runs = sweep.experiments([1], 0.001)["fig4_spread"]
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "runs.csv").write_text(f"experiment,label,run_id\nfig4_spread,MADDPG,{runs[0].run_id}\n")
    tiny = ["--experiments", "fig4_spread", "--seeds", "1", "--scale", "0.001"]
    listing = subprocess.run([*SWEEP, "list", *tiny], capture_output=True, text=True, env=env, timeout=60)
    assert listing.returncode == 0, listing.stderr
    assert f"collected  {runs[0].run_id}" in listing.stdout and f"new        {runs[1].run_id}" in listing.stdout
    # with both collected, the flag leaves nothing to run; without it both would run (a reproduction
    # on a new machine reruns what the repository holds)
    (tmp_path / "results" / "runs.csv").write_text(
        "experiment,label,run_id\n" + "".join(f"fig4_spread,{run.label},{run.run_id}\n" for run in runs)
    )
    skipped = subprocess.run([*SWEEP, "run", *tiny, "--skip-collected"], capture_output=True, text=True, env=env, timeout=60)
    assert skipped.returncode == 0, skipped.stderr
    assert "2 runs, 0 already finished, 2 already in " in skipped.stdout and ", 0 to run" in skipped.stdout
    assert not (tmp_path / "sweeps" / "runs" / runs[0].run_id).exists()
    collected = {runs[0].run_id}
    monkey_dir = str(tmp_path / "sweeps" / "runs")
    old_dir, sweep.SWEEP_DIR = sweep.SWEEP_DIR, monkey_dir
    try:
        assert [sweep.status(run, collected) for run in runs] == ["collected", "new"]
        assert [sweep.status(run) for run in runs] == ["new", "new"]
        os.makedirs(runs[0].run_dir)
        with open(os.path.join(runs[0].run_dir, "checkpoint.pt"), "wb"):
            pass
        assert sweep.status(runs[0], collected) == "resumable"  # a folder's own word comes first
        # the line both backends print (sweep_ray's too): a collected run is not "already finished"
        todo, counts = sweep.plan(runs, {runs[1].run_id})
        assert todo == [runs[0]] and counts.startswith("2 runs, 0 already finished, 1 already in ")
        assert counts.endswith("runs.csv, 1 to run")
    finally:
        sweep.SWEEP_DIR = old_dir


@pytest.mark.unit
def test_the_default_rule_picks_the_reading_below_maddpg_nowhere():
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import stats

    conditions = [condition for _, condition, _, _ in stats.READING_CONDITIONS]

    def cell(diff, low, high):
        return {"diff": diff, "low": low, "high": high, "p": 0.5, "seeds": (5, 5)}

    differences = {}
    for condition in conditions:
        differences[(condition, "the paper's")] = cell(-1.0, -1.5, -0.5)  # below everywhere
        differences[(condition, "--share-optimizer-state")] = cell(+2.0, +1.0, +3.0)
        differences[(condition, "both")] = cell(+0.5, -0.5, +1.5)
    # the larger mean difference wins among the readings that qualify
    assert stats.chosen_reading(differences)[0] == "--share-optimizer-state"
    # one condition's interval wholly below zero disqualifies a reading, however large its mean
    differences[(conditions[-1], "--share-optimizer-state")] = cell(-2.0, -3.0, -0.1)
    default, verdicts = stats.chosen_reading(differences)
    assert default == "both" and verdicts["--share-optimizer-state"] == f"below MADDPG on {conditions[-1]}"
    # an interval that touches zero is not below it
    differences[(conditions[0], "both")] = cell(-0.5, -1.0, 0.0)
    assert stats.chosen_reading(differences)[0] == "both"
    # no default while a condition has not been run
    del differences[(conditions[0], "both")]
    default, verdicts = stats.chosen_reading(differences)
    assert default is None and verdicts["both"] == f"not run on {conditions[0]}"
    # none qualifying: none
    differences[(conditions[0], "both")] = cell(-1.0, -2.0, -0.2)
    assert stats.chosen_reading(differences)[0] is None


@pytest.mark.unit
def test_every_reading_names_runs_the_matrix_defines_and_the_figures_draw_the_same_pairs():
    """stats.READING_CONDITIONS pairs each reading with its runs; plots.reading_runs draws them. A
    renamed experiment or label would drop a cell of the default's rule without an error."""
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import plots
    import stats
    import sweep

    defined = {(name, run.label) for name, runs in sweep.experiments([1], 1.0).items() for run in runs}
    for key, condition, class_name, readings in stats.READING_CONDITIONS:
        assert set(readings) == set(stats.READING_NAMES), condition
        for ps_experiment, ps_label, maddpg_experiment in readings.values():
            assert (ps_experiment, ps_label) in defined and (maddpg_experiment, "MADDPG") in defined, condition
        curves = plots.reading_runs(key)
        assert [(experiment, label) for experiment, label, *_ in curves] == [
            (readings["--share-optimizer-state"][2], "MADDPG"),
            *[readings[name][:2] for name in stats.READING_NAMES],
        ]


@pytest.mark.unit
def test_long_run_critic_loss_by_hand(tmp_path):
    """The last 20% of each run's steps, averaged over its agents' critics, then over seeds."""
    import gzip

    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import stats

    rows = [
        {
            "run_id": f"r{seed}",
            "experiment": "remedy_spread60k_team",
            "label": "MADDPG-PS",
            "seed": str(seed),
            "final_return_agent": str(-150.0 + seed * 3),
        }
        for seed in (1, 2)
    ]
    path = tmp_path / "scalars.csv.gz"
    with gzip.open(path, "wt") as f:
        f.write("run_id,tag,step,value\n")
        for step in range(0, 101, 10):  # steps 80, 90, 100 are the last 20%
            f.write(f"r1,losses/qf_loss/agent_0,{step},{step}\nr1,losses/qf_loss/agent_1,{step},{step + 3}\n")
            f.write(f"r2,losses/qf_loss/agent_0,{step},1.0\nr2,charts/SPS,{step},500\n")
    lines = stats.long_run_critic_lines(rows, str(path))
    # r1: mean of 80, 90, 100, 83, 93, 103 = 91.5; r2: 1.0; over seeds 46.25 [1.00, 91.50]; return
    # (-147 - 144) / 2 / 3 = -48.50
    row = next(line for line in lines if line.startswith("| remedy_spread60k_team | both remedies"))
    assert row == "| remedy_spread60k_team | both remedies (the default) | 2 | 46.25 [1.00, 91.50] | -48.50 |"


@pytest.mark.unit
def test_the_second_rule_by_hand():
    """docs/results.md, "The second rule": qualify by no interval wholly below zero, then the larger
    mean; if none qualifies, the fewest conditions below, then the mean; ties to today's default."""
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import stats

    conditions = [condition for _, condition, _, _, _ in stats.SECOND_RULE_CONDITIONS]
    both, auto, optstate = stats.SECOND_RULE_READINGS

    def cell(diff, low, high, seeds=6):
        return {"diff": diff, "low": low, "high": high, "p": 0.5, "seeds": (seeds, seeds)}

    differences = {}
    for condition in conditions:
        differences[(condition, both)] = cell(+0.5, -0.5, +1.5)
        differences[(condition, auto)] = cell(+1.0, -0.5, +2.5)
        differences[(condition, optstate)] = cell(+2.0, +1.0, +3.0)
    winner, verdicts, final = stats.second_rule(differences)
    assert (winner, final) == (optstate, True) and verdicts[optstate] == "qualifies; mean difference +2.00"
    differences[(conditions[5], optstate)] = cell(-2.0, -3.0, -0.1)  # chasing, as measured
    winner, verdicts, _ = stats.second_rule(differences)
    assert winner == auto and verdicts[optstate].startswith(f"below MADDPG on {conditions[5]}; ")
    # none qualifies: the fewest conditions below wins (both, the optimizer state: one; auto: two), then the mean
    differences[(conditions[6], both)] = differences[(conditions[6], auto)] = cell(-2.0, -4.0, -0.3)
    differences[(conditions[7], auto)] = cell(-1.0, -1.5, -0.2)
    assert stats.second_rule(differences)[0] == optstate
    # however the means compare
    differences[(conditions[7], optstate)] = cell(-1.0, -1.5, -0.2)
    assert stats.second_rule(differences)[0] == both
    # a tie in the count and the mean goes to today's default
    differences = {
        (condition, reading): cell(+0.5, -0.5, +1.5) for condition in conditions for reading in (both, auto, optstate)
    }
    assert stats.second_rule(differences)[0] == stats.SECOND_RULE_DEFAULT == both
    # provisional while a 60000-episode cell has fewer than six seeds; no winner while one is missing
    differences[(conditions[7], auto)] = cell(+1.0, -0.5, +2.5, seeds=2)
    assert stats.second_rule(differences)[2] is False
    del differences[(conditions[6], optstate)]
    winner, verdicts, final = stats.second_rule(differences)
    assert winner is None and verdicts[optstate] == f"not run on {conditions[6]}" and not final


@pytest.mark.unit
def test_the_second_rules_cells_name_runs_of_their_reading():
    """Every cell of the second rule names runs the matrix defines, and I9's cell names the runs whose
    critic slots are what --critic-slots auto gives in that condition's scenario and reward."""
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import maddpg_ps
    import stats
    import sweep

    runs_by_name = {(name, run.label): run for name, runs in sweep.experiments([1], 1.0).items() for run in runs}
    for key, condition, class_name, (env_id, reward), runs in stats.SECOND_RULE_CONDITIONS:
        cells = stats.second_rule_runs(class_name, (env_id, reward), runs)
        assert set(cells) == set(stats.SECOND_RULE_READINGS), condition
        for reading, (ps_experiment, ps_label, maddpg_experiment) in cells.items():
            assert (maddpg_experiment, "MADDPG") in runs_by_name, condition
            run = runs_by_name[(ps_experiment, ps_label)]
            words = [*run.env_args, *run.extra, *run.pinned]  # what the script is given
            assert "--share-optimizer-state" in words and "--no-share-optimizer-state" not in words, (condition, reading)
            assert words[words.index("--env") + 1] == env_id and ("team" in words) == (reward == "team"), condition
            slots = words[len(words) - 1 - words[::-1].index("--critic-slots") + 1]
            expected = {
                "both": "aligned",
                "--share-optimizer-state": "sender",
                "--critic-slots auto": maddpg_ps.class_critic_slots("auto", env_id, reward, class_name),
            }[reading]
            assert slots == expected, (condition, reading, slots)
