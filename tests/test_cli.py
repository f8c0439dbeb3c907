"""Both scripts from the command line: training on the paper's three scenarios, saving,
evaluation, determinism, and every kind of bad input."""

import json
import os
import shlex
import shutil
import subprocess
import sys
import zipfile

import pytest
import torch

from helpers import ENV, ROOT, SCRIPTS, SHORT, only_run_dir, run, run_in_process, scalar_tags, summary_of

pytestmark = pytest.mark.slow
SUMMARY_KEYS = {
    "args",
    "episodes",
    "env_steps",
    "wall_seconds",
    "seconds_per_1000_episodes",
    "policy_evolution_seconds",
    "final_return_per_agent",
    "final_return_per_class",
    "status",
}


@pytest.fixture(scope="module", params=SCRIPTS)
def trained(request, tmp_path_factory):
    """One short simple_spread run per script, with --save-model and --capture-video."""
    out = tmp_path_factory.mktemp(request.param.replace(".py", ""))
    result = run(
        request.param,
        "--env",
        "simple_spread",
        *SHORT,
        "--save-model",
        "--capture-video",
        "--checkpoint-every",
        "8",
        output_dir=out,
    )
    assert result.returncode == 0, result.stderr
    return request.param, only_run_dir(out), result


@pytest.mark.parametrize("script", SCRIPTS)
@pytest.mark.parametrize(
    "env_args, classes",
    [
        (["--env", "simple_tag", "--n-adversaries", "3", "--n-good", "1"], {"adversary": 3, "agent": 1}),
        (["--env", "simple_world_comm"], {"leadadversary": 1, "adversary": 3, "agent": 2}),
    ],
)
def test_scenarios_train_and_save(script, env_args, classes, tmp_path):
    result = run(script, *env_args, *SHORT, "--save-model", output_dir=tmp_path)
    assert result.returncode == 0, result.stderr
    run_dir = only_run_dir(tmp_path)
    summary = summary_of(run_dir)
    assert SUMMARY_KEYS <= set(summary)
    assert summary["episodes"] == 24 and summary["env_steps"] == 24 * 25
    assert summary["policy_evolution_seconds"] > 0  # learning started
    assert {c: len(idx) for c, idx in summary["agent_classes"].items()} == classes
    assert set(summary["final_return_per_class"]) == set(classes)
    assert summary["evaluation"]["task_metrics"]["touches_per_episode"] >= 0
    assert torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)["episode"] == 24


def test_simple_spread_run_writes_everything_a_user_looks_at(trained):
    script, run_dir, result = trained
    summary = summary_of(run_dir)
    assert SUMMARY_KEYS <= set(summary) and summary["status"] == "finished"
    assert summary["seconds_per_1000_episodes"] == pytest.approx(summary["wall_seconds"] / 24 * 1000)
    assert 0 < summary["policy_evolution_seconds"] < summary["wall_seconds"]
    assert summary["final_return_episodes"] == 24
    assert set(summary["final_return_per_agent"]) == {"agent_0", "agent_1", "agent_2"}
    mean_of_agents = sum(summary["final_return_per_agent"].values()) / 3
    assert summary["final_return_per_class"]["agent"] == pytest.approx(mean_of_agents)
    # progress in the terminal: episodes, return per class, speed, time left
    lines = [line for line in result.stdout.splitlines() if line.startswith("episode ")]
    assert len(lines) == 3 and "episode 8/24" in lines[0]
    assert "return/agent: agent" in lines[0] and "s/1000 ep" in lines[0] and "left" in lines[0]
    tags = scalar_tags(run_dir)
    for tag in [
        "charts/episodic_return",
        "charts/episodic_return/agent_0",
        "charts/episodic_return_class/agent",
        "losses/qf_loss/agent_0",
        "losses/actor_loss/agent_2",
        "charts/SPS",
    ]:
        assert tag in tags
    assert os.path.getsize(os.path.join(run_dir, "videos", "episode_24.gif")) > 1000
    ev = summary["evaluation"]
    assert ev["episodes"] == 2 and set(ev["task_metrics"]) >= {"collisions_per_episode", "mean_min_dist_sum_per_step"}
    with open(os.path.join(run_dir, "returns.csv")) as f:
        rows = f.read().splitlines()
    assert rows[0] == "episode,env_step,elapsed_seconds,agent_0,agent_1,agent_2" and len(rows) == 25
    elapsed = [float(row.split(",")[2]) for row in rows[1:]]
    assert all(b >= a for a, b in zip(elapsed, elapsed[1:])) and 0 < elapsed[-1] <= summary["wall_seconds"] + 1e-3
    assert summary["policy_evolutions"] == (24 * 25 - 200) // 50 + 1  # every 50 steps once the buffer holds 200


def test_evaluate_command_prints_returns_and_metrics(trained, tmp_path):
    script, run_dir, _ = trained
    result = run(script, "--evaluate", os.path.join(run_dir, "checkpoint.pt"), "--eval-episodes", "3", "--capture-video")
    assert result.returncode == 0, result.stderr
    assert "over 3 episodes" in result.stdout and "class agent:" in result.stdout
    assert "collisions_per_episode" in result.stdout
    with open(os.path.join(run_dir, "evaluation.json")) as f:
        evaluation = json.load(f)
    assert evaluation["episodes"] == 3 and "no Gumbel noise" in evaluation["action"]
    assert os.path.getsize(os.path.join(run_dir, "videos", "evaluation.gif")) > 1000


def test_evaluate_into_head_writes_its_result_without_a_traceback(trained):
    """`--evaluate ... | head -1`: the reader goes after the first line. Before, the next print raised
    BrokenPipeError: a traceback, exit 1, and no evaluation.json."""
    script, run_dir, _ = trained
    result_path = os.path.join(run_dir, "evaluation.json")
    if os.path.exists(result_path):
        os.remove(result_path)
    command = f"{shlex.quote(sys.executable)} {shlex.quote(os.path.join(ROOT, script))} --evaluate "
    command += f"{shlex.quote(os.path.join(run_dir, 'checkpoint.pt'))} --eval-episodes 3 | head -1; exit ${{PIPESTATUS[0]}}"
    result = subprocess.run(["bash", "-c", command], capture_output=True, text=True, env=ENV, timeout=120)
    assert result.returncode == 0 and result.stdout.startswith("evaluating "), result.stderr
    assert "Traceback" not in result.stderr and result.stdout.count("\n") == 1
    with open(result_path) as f:
        assert json.load(f)["episodes"] == 3


@pytest.mark.parametrize("script", SCRIPTS)
def test_same_seed_same_run(script, tmp_path):
    finals = []
    for name in ("a", "b"):
        result = run(script, *SHORT, "--save-model", "--seed", "3", "--exp-name", name, output_dir=tmp_path / name)
        assert result.returncode == 0, result.stderr
        run_dir = only_run_dir(tmp_path / name)
        checkpoint = torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)
        finals.append((summary_of(run_dir)["final_return_per_agent"], checkpoint["actor"], checkpoint["critic"]))
    assert finals[0][0] == finals[1][0]
    for kind in (1, 2):
        for a, b in zip(finals[0][kind], finals[1][kind]):
            assert all(torch.equal(a[k], b[k]) for k in a)


BAD_INPUT = [
    (["--env", "nope"], "unknown --env 'nope'; choose one of: simple, "),
    (["--env", "simple_tag", "--n-agents", "3"], "--n-agents does not apply to --env simple_tag"),
    (["--env", "simple_spread", "--n-good", "2"], "--n-good does not apply to --env simple_spread (it takes: --n-agents)"),
    (["--n-agents", "0"], "--n-agents must be >= 1, got 0"),
    (["--gamma", "1.5"], "--gamma must be in [0, 1], got 1.5"),
    (["--tau", "0"], "--tau must be in (0, 1], got 0.0"),
    (["--learning-rate", "0"], "--learning-rate must be a finite number > 0"),
    (["--learning-rate", "inf"], "--learning-rate must be a finite number > 0"),
    (["--batch-size", "0"], "--batch-size must be >= 1"),
    (["--buffer-size", "0"], "--buffer-size must be >= 1"),
    (["--total-episodes", "0"], "--total-episodes must be >= 1"),
    (["--max-cycles", "0"], "--max-cycles must be >= 1"),
    (["--learning-starts", "2000000"], "--learning-starts must be in [1, --buffer-size=1000000]"),
    (["--train-every", "0"], "--train-every must be >= 1"),
    (["--seed", "-1"], "--seed must be >= 0"),
    # values that passed the checks and failed later with a traceback (issue 31.3)
    (["--seed", "4294967296"], "--seed must be in [0, 4294957295], got 4294967296"),
    (["--batch-size", "100000000"], "--batch-size must be <= --buffer-size=1000000 (a minibatch is drawn from the buffer)"),
    (["--hidden-dim", "200000"], "--hidden-dim 200000 needs 4471.4 GiB for the networks and their Adam state"),
    (["--max-cycles", "100000"], "--max-cycles must be in [1, 10000] (a stop waits for the episode's end)"),
    (["--eval-episodes", "0"], "--eval-episodes must be >= 1"),
    (["--checkpoint-every", "-1"], "--checkpoint-every must be >= 0"),
    (["--cuda"], "--cuda was given but torch finds no CUDA device"),
    (["--evaluate", "missing.pt"], "checkpoint 'missing.pt' does not exist"),
    (["--resume", "missing.pt"], "checkpoint 'missing.pt' does not exist"),
    (["--resume", "a.pt", "--evaluate", "b.pt"], "--resume and --evaluate exclude each other"),
    (["--evaluate", "x.pt", "--save-model"], "--save-model does not apply to --evaluate"),
    (["--evaluate", "x.pt", "--learning-rate", "5"], "--learning-rate does not apply to --evaluate"),
    (["--evaluate", "x.pt", "--gamma", "0.1"], "--gamma does not apply to --evaluate"),
    (
        ["--env", "simple_tag", "--reward", "team"],
        "--reward team applies to the scenarios the original code made "
        "collaborative (simple_spread, simple_reference, simple_speaker_listener), not simple_tag",
    ),
    (["--resume", os.path.join(ROOT, "tests")], "is a directory, not a checkpoint"),
    # --exp-name names one folder inside --output-dir (a budget of one episode, should it not)
    (["--exp-name", "../../../x", "--total-episodes", "1"], "--exp-name must not contain a path separator, got '../../../x'"),
    (["--exp-name", "a/b", "--total-episodes", "1"], "--exp-name must not contain a path separator"),
    (["--exp-name", "..", "--total-episodes", "1"], "--exp-name must not contain '..'"),
    (["--exp-name", "\udcff", "--total-episodes", "1"], "--exp-name is not valid UTF-8"),  # argv's undecodable byte 0xff
    (["--exp-name", "x" * 201, "--total-episodes", "1"], "--exp-name must be 1 to 200 bytes long, got 201"),
    (["--exp-name", "a\tb", "--total-episodes", "1"], "--exp-name must be printable"),
]


def assert_one_line_error(result, message):
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ") and message in lines[0], lines[0]
    assert "Traceback" not in result.stderr + result.stdout


@pytest.mark.parametrize("script", SCRIPTS)
@pytest.mark.parametrize("args, message", BAD_INPUT)
def test_bad_input_is_one_line_and_leaves_nothing(script, args, message, tmp_path):
    if args == ["--cuda"] and torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    out = tmp_path / "runs"
    assert_one_line_error(run_in_process(script, *args, output_dir=out), message)
    assert not out.exists()


@pytest.mark.parametrize("script", SCRIPTS)
@pytest.mark.parametrize(
    "output_dir, message",
    [
        ("", "--output-dir must name a folder (default: runs)"),
        ("runs-\udcff", "--output-dir is not valid UTF-8 ('runs-\\udcff'), which TensorBoard's writer needs"),  # byte 0xff
    ],
)
def test_bad_output_dir_is_one_line_and_leaves_nothing(script, output_dir, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # '' would be the current folder
    assert_one_line_error(run_in_process(script, *SHORT, "--output-dir", output_dir), message)
    assert not os.listdir(tmp_path)


@pytest.mark.parametrize("script", SCRIPTS)
def test_unwritable_output_dir(script, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert_one_line_error(run_in_process(script, *SHORT, output_dir=blocker / "runs"), "cannot create the run directory")


def test_bad_checkpoints(trained, tmp_path):
    script, run_dir, _ = trained
    checkpoint = os.path.join(run_dir, "checkpoint.pt")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(open(checkpoint, "rb").read()[:5000])
    assert_one_line_error(run_in_process(script, "--evaluate", str(truncated)), "is not a readable checkpoint")
    text = tmp_path / "notes.pt"
    text.write_text("hello")
    assert_one_line_error(run_in_process(script, "--evaluate", str(text)), "is not a readable checkpoint")
    tensor = tmp_path / "tensor.pt"
    torch.save(torch.zeros(3), tensor)
    assert_one_line_error(
        run_in_process(script, "--evaluate", str(tensor)), "is not a checkpoint of maddpg.py or maddpg_ps.py"
    )
    assert_one_line_error(
        run_in_process(script, "--evaluate", checkpoint, "--n-agents", "4"),
        "is for simple_spread with max_cycles 25 and agents agent_0 (obs 18)",
    )
    assert_one_line_error(
        run_in_process(script, "--evaluate", checkpoint, "--env", "simple_tag"), "not the requested simple_tag"
    )
    assert_one_line_error(
        run_in_process(script, "--resume", checkpoint, "--gamma", "0.9"),
        "--gamma 0.9 differs from the checkpoint's 0.95; a resumed run keeps its configuration",
    )
    assert_one_line_error(run_in_process(script, "--resume", checkpoint), "has already run 24 episodes")
    other = "maddpg_ps.py" if script == "maddpg.py" else "maddpg.py"
    assert_one_line_error(run_in_process(other, "--resume", checkpoint, "--total-episodes", "30"), f"resume it with {script}")


@pytest.mark.parametrize("script", SCRIPTS)
def test_team_reward_and_agent_id_reach_the_networks(script, tmp_path):
    result = run(
        script, *SHORT, "--total-episodes", "12", "--reward", "team", "--agent-id", "--save-model", output_dir=tmp_path
    )
    assert result.returncode == 0, result.stderr
    run_dir = only_run_dir(tmp_path)
    summary = summary_of(run_dir)
    returns = list(summary["final_return_per_agent"].values())
    assert len(set(returns)) == 1  # the shared reward: every agent's return is the same
    checkpoint = torch.load(os.path.join(run_dir, "checkpoint.pt"), weights_only=True)
    # 18 observations of simple_spread N=3, plus the one-hot of 3; the critic sees all of them
    assert checkpoint["actor"][0]["net.0.weight"].shape[1] == 18 + 3
    assert checkpoint["critic"][0]["net.0.weight"].shape[1] == 3 * 21 + 3 * 5
    evaluation = run(
        script,
        "--env",
        "simple_spread",
        "--reward",
        "team",
        "--agent-id",
        "--evaluate",
        os.path.join(run_dir, "checkpoint.pt"),
        "--eval-episodes",
        "2",
    )
    assert evaluation.returncode == 0, evaluation.stderr


@pytest.mark.parametrize("script", SCRIPTS)
def test_fast_env_backend_trains_exactly_like_pettingzoo(script, tmp_path):
    for backend in ("fast", "pettingzoo"):
        result = run(
            script, *SHORT, "--total-episodes", "12", "--save-model", "--env-backend", backend, output_dir=tmp_path / backend
        )
        assert result.returncode == 0, result.stderr
    fast, slow = (only_run_dir(tmp_path / backend) for backend in ("fast", "pettingzoo"))
    assert summary_of(fast)["final_return_per_agent"] == summary_of(slow)["final_return_per_agent"]
    assert summary_of(fast)["evaluation"] == summary_of(slow)["evaluation"]
    fast_checkpoint, slow_checkpoint = (torch.load(os.path.join(d, "checkpoint.pt"), weights_only=True) for d in (fast, slow))
    for kind in ("actor", "critic"):
        for a, b in zip(fast_checkpoint[kind], slow_checkpoint[kind]):
            assert all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module", params=SCRIPTS)
def small_checkpoint(request, tmp_path_factory):
    """A four-episode run with a non-default learning rate, batch size and checkpoint interval."""
    out = tmp_path_factory.mktemp("small_" + request.param.replace(".py", ""))
    result = run_in_process(
        request.param,
        "--total-episodes",
        "4",
        "--learning-starts",
        "50",
        "--batch-size",
        "16",
        "--train-every",
        "25",
        "--learning-rate",
        "0.005",
        "--checkpoint-every",
        "2",
        "--save-model",
        "--eval-episodes",
        "1",
        output_dir=out,
    )
    assert result.returncode == 0, result.stderr
    return request.param, os.path.join(only_run_dir(out), "checkpoint.pt")


def test_resume_decides_on_the_flags_typed(small_checkpoint, tmp_path):
    """A typed flag that differs from the checkpoint's value is refused, even where it equals the
    default; one that equals the checkpoint's effective value (--n-agents 3 for mpe2's default N) is
    taken, and a typed overridable flag counts even at its default (--checkpoint-every 0)."""
    script, checkpoint = small_checkpoint
    more = ["--total-episodes", "6"]
    assert_one_line_error(
        run_in_process(script, "--resume", checkpoint, *more, "--learning-rate", "0.01"),
        "--learning-rate 0.01 differs from the checkpoint's 0.005",
    )
    assert_one_line_error(
        run_in_process(script, "--resume", checkpoint, *more, "--batch-size", "1024"),
        "--batch-size 1024 differs from the checkpoint's 16",
    )
    assert_one_line_error(
        run_in_process(script, "--resume", checkpoint, *more, "--buffer-size", "5000"),
        "--buffer-size 5000 differs from the checkpoint's 1000000",
    )
    assert_one_line_error(
        run_in_process(script, "--resume", checkpoint, *more, "--env=simple_tag"),
        "--env simple_tag differs from the checkpoint's simple_spread",
    )
    assert_one_line_error(
        run_in_process(script, "--resume", checkpoint, *more, "--n-good", "1"),
        "--n-good does not apply to the checkpoint's --env simple_spread",
    )
    copy = tmp_path / "run"
    shutil.copytree(os.path.dirname(checkpoint), copy)
    resumed = run_in_process(
        script,
        "--resume",
        str(copy / "checkpoint.pt"),
        *more,
        "--env",
        "simple_spread",
        "--n-agents",
        "3",
        "--batch_size",
        "16",
        "--checkpoint-every",
        "0",
    )
    assert resumed.returncode == 0, resumed.stderr
    summary = summary_of(copy)
    assert summary["episodes"] == 6 and summary["args"]["checkpoint_every"] == 0
    assert summary["args"]["batch_size"] == 16 and summary["args"]["learning_rate"] == 0.005


def tensor_records(path):
    """The zip records of a checkpoint's tensors, in their order."""
    with zipfile.ZipFile(path) as archive:
        return sorted(
            (info for info in archive.infolist() if "/data/" in info.filename and info.file_size > 0),
            key=lambda info: int(info.filename.rsplit("/", 1)[1]),
        )


def flip_byte(path, record, destination):
    """A copy of the checkpoint with one byte changed in a tensor's data (the low byte of its first
    number: still a finite, plausible value)."""
    data = bytearray(open(path, "rb").read())
    name_length = int.from_bytes(data[record.header_offset + 26 : record.header_offset + 28], "little")
    extra_length = int.from_bytes(data[record.header_offset + 28 : record.header_offset + 30], "little")
    data[record.header_offset + 30 + name_length + extra_length] ^= 0x01
    destination.write_bytes(bytes(data))


def test_a_checkpoint_with_one_byte_changed_is_refused(small_checkpoint, tmp_path):
    script, checkpoint = small_checkpoint
    records = tensor_records(checkpoint)
    for index in (0, len(records) // 2, len(records) - 1):  # a weight, an optimizer moment, a random state, ...
        corrupt = tmp_path / f"corrupt{index}.pt"
        flip_byte(checkpoint, records[index], corrupt)
        assert_one_line_error(run_in_process(script, "--evaluate", str(corrupt)), f"{str(corrupt)!r} is corrupt")


def test_a_path_over_the_system_limit_is_one_line_and_leaves_nothing(small_checkpoint, tmp_path):
    """The run directory fits the system's path limit (4096), its TensorBoard file does not."""
    script, _ = small_checkpoint
    out = str(tmp_path)
    while len(out) < 4030:
        out = os.path.join(out, "d" * min(200, 4030 - len(out) - 1))
    os.makedirs(out)
    assert_one_line_error(run_in_process(script, *SHORT, output_dir=out), "cannot write the TensorBoard log in")
    assert os.listdir(out) == []


def test_evaluate_takes_the_reward_of_the_checkpoint(tmp_path):
    result = run("maddpg.py", *SHORT, "--total-episodes", "4", "--reward", "team", "--save-model", output_dir=tmp_path)
    assert result.returncode == 0, result.stderr
    checkpoint = os.path.join(only_run_dir(tmp_path), "checkpoint.pt")
    evaluations = []
    for extra in ([], ["--reward", "env"]):
        out = run("maddpg.py", "--evaluate", checkpoint, "--eval-episodes", "2", *extra)
        assert out.returncode == 0, out.stderr
        with open(os.path.join(only_run_dir(tmp_path), "evaluation.json")) as f:
            evaluations.append(json.load(f)["return_per_agent"])
    shared, own = evaluations
    # the shared reward of an episode is 2 * (the sum of mpe2's) - 25 N, below 3 times one agent's own
    assert shared["agent_0"] < 3 * own["agent_0"] < 0


@pytest.mark.parametrize("script", SCRIPTS)
def test_evaluate_takes_the_scenario_of_the_checkpoint(script, tmp_path):
    """`--evaluate runs/RUN/checkpoint.pt`, as the README types it, evaluates a run made with other
    counts and episode length than the defaults; a typed count still must fit the checkpoint."""
    made = run(
        script, *SHORT, "--total-episodes", "4", "--n-agents", "2", "--max-cycles", "10", "--save-model", output_dir=tmp_path
    )
    assert made.returncode == 0, made.stderr
    checkpoint = os.path.join(only_run_dir(tmp_path), "checkpoint.pt")
    out = run(script, "--evaluate", checkpoint, "--eval-episodes", "2")
    assert out.returncode == 0, out.stderr
    with open(os.path.join(only_run_dir(tmp_path), "evaluation.json")) as f:
        evaluation = json.load(f)
    assert sorted(evaluation["return_per_agent"]) == ["agent_0", "agent_1"]
    assert evaluation["episodes"] == 2
    assert_one_line_error(
        run_in_process(script, "--evaluate", checkpoint, "--n-agents", "3"), "is for simple_spread with max_cycles 10"
    )
