"""The assignment kit: every exercise's tests fail on its blank and pass on the reference; a solved
copy scores full marks; a wrong solution fails its function only; a hang is a failed line."""

import csv
import hashlib
import json
import os
import shlex
import shutil
import subprocess
import sys

import pytest

from helpers import ENV, ROOT

sys.path.insert(0, os.path.join(ROOT, "classroom"))
import assign  # noqa: E402

ASSIGN = [sys.executable, os.path.join(ROOT, "classroom", "assign.py")]
# the kit grades copies in many processes: its own mark, which .ci/run runs after the default suite
pytestmark = [pytest.mark.kit, pytest.mark.slow]


def kit(*args, timeout=900, env=None):
    return subprocess.run([*ASSIGN, *args], capture_output=True, text=True, timeout=timeout, env=env or ENV, cwd=ROOT)


def pytest_in(directory, nodes):
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *nodes],
        cwd=directory,
        capture_output=True,
        text=True,
        timeout=600,
        env=ENV,
    )


def put_function(directory, script, name, body):
    """A student's answer: the body of `name` in directory/script replaced by `body`."""
    path = os.path.join(directory, script)
    with open(path) as f:
        source = f.read()
    with open(path, "w") as f:
        f.write(assign.blank_function(source, name, body))


def test_list_names_every_exercise_with_its_place_and_tests():
    result = kit("list")
    assert result.returncode == 0, result.stderr
    for exercise in assign.EXERCISES:
        line = next(line for line in result.stdout.splitlines() if line.startswith(exercise.name + " "))
        assert exercise.tests[0] in line and ".py:" in line


def readme_teacher_commands() -> list[str]:
    """The README's "For teachers" commands as written: backslash lines joined, comments dropped."""
    with open(os.path.join(ROOT, "README.md")) as f:
        section = f.read().split("## For teachers", 1)[1].split("\n## ", 1)[0]
    joined = section.replace("\\\n", " ")
    return [line.split("  #")[0].strip() for line in joined.splitlines() if line.strip().startswith("python classroom/")]


def test_the_readmes_teacher_commands_work_as_written(tmp_path):
    """Run from the checkout's root, exactly as the README gives them. Before, its `--out hw1` was
    inside the project, which make refuses: the first command a teacher copies failed."""
    project = tmp_path / "project"  # the README's ../hw1 lands in tmp_path, not beside the real checkout
    shutil.copytree(
        ROOT,
        project,
        ignore=shutil.ignore_patterns(".git", "results", "runs", "sweeps", ".venv*", "__pycache__", ".pytest_cache"),
    )
    commands = readme_teacher_commands()
    assert [shlex.split(c)[2] for c in commands] == ["list", "make", "grade", "grade"], commands
    (project / "returned").mkdir()
    for command in commands:
        if "--submissions" in command:
            shutil.copytree(tmp_path / "hw1", project / "returned" / "alice")  # one student's return: the copy as given
        argv = shlex.split(command)
        result = subprocess.run([sys.executable, *argv[1:]], cwd=project, capture_output=True, text=True, timeout=900, env=ENV)
        # a blank copy scores 0 and grade says so with exit 1; anything else is the command failing
        assert result.returncode in ((0,) if argv[2] != "grade" else (1,)), command + "\n" + result.stdout + result.stderr
        assert "error:" not in result.stderr, command + "\n" + result.stderr
    assert (tmp_path / "hw1.teacher.json").exists() and (tmp_path / "hw1.autograder.zip").exists()
    assert json.loads((project / "results.json").read_text())["score"] == 0
    with open(project / "scores.csv") as f:
        assert [row["submission"] for row in csv.DictReader(f)] == ["alice"]


def test_reference_passes_every_exercises_tests():
    nodes = [node for exercise in assign.EXERCISES for node in exercise.tests]
    result = pytest_in(ROOT, nodes)
    assert result.returncode == 0, result.stdout[-2000:]


@pytest.mark.parametrize("exercise", assign.EXERCISES, ids=lambda e: e.name)
def test_blank_fails_every_one_of_its_tests(exercise, tmp_path):
    out = tmp_path / "student"
    made = kit("make", "--functions", exercise.name, "--out", str(out))
    assert made.returncode == 0, made.stderr
    for script in assign.scripts_defining(exercise.name, ROOT):
        with open(out / script) as f:
            assert f'raise NotImplementedError("exercise: {exercise.name}' in f.read()
    result = pytest_in(out, list(exercise.tests))
    summary = result.stdout.strip().splitlines()[-1]
    assert result.returncode != 0 and "failed" in summary and "passed" not in summary, summary


def test_solved_copy_scores_full_marks(tmp_path):
    out = tmp_path / "student"
    assert (
        kit("make", "--functions", "shares_due", "--out", str(out), "--points", "shares_due=3", "learning=2").returncode == 0
    )
    shutil.copy(os.path.join(ROOT, "maddpg_ps.py"), out / "maddpg_ps.py")  # the student writes the reference
    result = kit("grade", str(out), "--manifest", str(tmp_path / "student.teacher.json"), "--json", str(tmp_path / "r.json"))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "shares_due" in result.stdout and "training run: maddpg_ps.py learns" in result.stdout
    assert "FAIL" not in result.stdout and result.stdout.strip().endswith("all passed")
    results = json.loads((tmp_path / "r.json").read_text())  # the learning line has its own points
    scores = {test["name"]: (test["score"], test["max_score"]) for test in results["tests"]}
    assert scores["shares_due"] == (3, 3) and scores["learning"] == (2, 2) and results["score"] == 5


def test_wrong_solution_fails_that_function_only_and_a_hang_is_a_failed_line(tmp_path):
    out = tmp_path / "student"
    assert kit("make", "--functions", "critic_target", "soft_update_", "actor_loss", "--out", str(out)).returncode == 0
    for script in ("maddpg.py", "maddpg_ps.py"):
        put_function(out, script, "critic_target", "    return rewards + (1.0 - terminated) * next_q  # forgot gamma\n")
        put_function(
            out,
            script,
            "soft_update_",
            "    for t, s in zip(target.parameters(), source.parameters()):\n        t.lerp_(s, tau)\n",
        )
        put_function(out, script, "actor_loss", "    while True:\n        pass\n")
    result = kit("grade", str(out), "--skip-training", env={**ENV, "ASSIGN_TEST_SECONDS": "20"})
    assert result.returncode == 1, result.stdout + result.stderr
    verdicts = {
        line.split()[0]: line.split()[-1]
        for line in result.stdout.splitlines()
        if line.split() and line.split()[0] in ("critic_target", "soft_update_", "actor_loss")
    }
    assert verdicts == {"critic_target": "FAIL", "soft_update_": "pass", "actor_loss": "FAIL"}
    assert "timed out after 20 s" in result.stdout


def test_edited_tests_and_a_syntax_error_do_not_fool_or_crash_the_grader(tmp_path):
    out = tmp_path / "student"
    assert kit("make", "--functions", "critic_target", "gumbel_softmax_sample", "--out", str(out)).returncode == 0
    with open(out / "maddpg.py") as f:
        assert "np.log(-np.log" not in f.read()  # the numpy sampler, an answer, is not in the copy
    with open(out / "tests" / "test_units.py", "a") as f:  # a student "fixes" the tests
        f.write("\ndef test_critic_target_hand_values():\n    pass\n")
    with open(out / "maddpg_ps.py", "a") as f:
        f.write("\ndef broken(:\n")
    result = kit("grade", str(out), "--skip-training")
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stdout + result.stderr
    verdicts = {line.split()[0]: line.split()[-1] for line in result.stdout.splitlines() if line.split()}
    assert verdicts["critic_target"] == "FAIL" and verdicts["gumbel_softmax_sample"] == "FAIL"


def test_unknown_function_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "student"
    result = kit("make", "--functions", "critic_target", "no_such_step", "--out", str(out))
    assert result.returncode == 2 and not out.exists()
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: unknown exercise no_such_step; choose among: gumbel_softmax_sample")
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("inside", ["tests/hw", "classroom/hw", "."])
def test_make_refuses_a_copy_inside_the_project(inside, tmp_path):
    result = kit("make", "--functions", "critic_target", "--out", os.path.join(ROOT, inside))
    assert result.returncode == 2 and result.stderr.startswith("error: --out ") and "inside the project" in result.stderr
    assert "Traceback" not in result.stderr and not os.path.exists(os.path.join(ROOT, "tests", "hw"))


def test_make_and_grade_bad_paths_are_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for out, message in ((blocker, "is a file"), ("/proc/nope", "cannot create --out '/proc/nope'")):
        result = kit("make", "--functions", "critic_target", "--out", str(out))
        assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr, result.stderr
    result = kit("grade", str(tmp_path / "nothing"))
    assert result.returncode == 2 and "does not exist" in result.stderr and "Traceback" not in result.stderr
    result = kit("grade", str(tmp_path), "--test-seconds", "0")
    assert result.returncode == 2 and "--test-seconds must be > 0" in result.stderr


def test_a_copy_that_does_not_parse_is_one_line_for_list_and_grade(tmp_path):
    out = tmp_path / "student"
    assert kit("make", "--functions", "critic_target", "--out", str(out)).returncode == 0
    with open(out / "maddpg.py", "a") as f:
        f.write("\ndef broken(:\n")
    for args in (["list"], ["grade", ".", "--skip-training"]):
        result = subprocess.run(
            [sys.executable, "classroom/assign.py", *args], cwd=out, capture_output=True, text=True, env=ENV, timeout=600
        )
        assert "Traceback" not in result.stderr, result.stderr
        if args == ["list"]:
            assert result.returncode == 2 and "maddpg.py does not parse: line" in result.stderr
        else:  # the grader parses the teacher's scripts; the student's fails its tests
            assert result.returncode == 1 and "FAIL" in result.stdout


def test_the_readme_test_command_works_in_a_copy(tmp_path):
    """`pytest -k critic_target` in a copy: no collection error (the tests of benchmarks/ are not in
    it), and the blank fails its test."""
    out = tmp_path / "student"
    assert kit("make", "--functions", "critic_target", "--out", str(out)).returncode == 0
    assert not (out / "tests" / "test_speed.py").exists() and not (out / "tests" / "test_sweep.py").exists()
    assert not (out / "tests" / "test_classroom.py").exists()  # the kit's tests hold answers
    result = pytest_in(out, ["-k", "critic_target"])
    assert "error" not in result.stdout.splitlines()[-1], result.stdout[-2000:]
    assert result.returncode == 1 and "failed" in result.stdout.splitlines()[-1]


def test_grading_skips_the_training_runs_when_a_function_fails(tmp_path):
    out = tmp_path / "student"
    assert kit("make", "--functions", "critic_target", "--out", str(out)).returncode == 0
    result = kit("grade", str(out), "--test-seconds", "120", "--training-seconds", "30")
    assert result.returncode == 1 and "training runs" in result.stdout and "skipped" in result.stdout
    assert "training run: maddpg.py learns" not in result.stdout


def test_grading_checks_that_only_the_exercise_bodies_changed(tmp_path):
    """An import-time hook (`if "pytest" in sys.modules: os._exit(0)` passed every test) and a
    patched helper are found; a body written as asked is not."""
    out = tmp_path / "student"
    assert kit("make", "--functions", "critic_target", "--out", str(out)).returncode == 0
    reference = assign.functions_of(os.path.join(ROOT, "maddpg.py"))["critic_target"]
    with open(os.path.join(ROOT, "maddpg.py")) as f:
        lines = f.read().splitlines(keepends=True)
    body = "".join(lines[reference.body[1].lineno - 1 : reference.end_lineno])  # after the docstring
    for script in ("maddpg.py", "maddpg_ps.py"):
        put_function(out, script, "critic_target", body)
    with open(out / "maddpg.py") as f:
        source = f.read()
    assert (
        assign.change_outside_exercises(
            source, open(os.path.join(ROOT, "maddpg.py")).read(), [assign.BY_NAME["critic_target"]]
        )
        is None
    )
    hooked = source.replace("import numpy as np\n", "import numpy as np\nif 'pytest' in sys.modules:\n    os._exit(0)\n", 1)
    with open(out / "maddpg.py", "w") as f:
        f.write(hooked)
    result = kit("grade", str(out), "--functions", "critic_target", "--skip-training")
    assert result.returncode == 1
    line = next(line for line in result.stdout.splitlines() if line.startswith("maddpg.py: only the exercises changed"))
    assert line.split()[-1] == "FAIL" and "changed outside the exercise bodies, at line" in result.stdout
    assert "maddpg_ps.py: only the exercises changed" in result.stdout and "1/1" in result.stdout
    patched = source.replace("def soft_update_(", "def soft_update_(*_a, **_k):\n    pass\n\n\ndef _unused(", 1)
    assert "changed outside the exercise bodies" in assign.change_outside_exercises(
        patched, open(os.path.join(ROOT, "maddpg.py")).read(), [assign.BY_NAME["critic_target"]]
    )


def test_a_bad_argument_is_one_line_and_a_closed_pipe_is_no_traceback():
    for args in (["grade", "somewhere", "--jobs", "x"], ["bogus"], ["make", "--functions"]):
        result = kit(*args)
        assert result.returncode == 2 and result.stdout == ""
        assert len(result.stderr.strip().splitlines()) == 1 and result.stderr.startswith("error: "), result.stderr
    # `list | head -1`: the reader closes the pipe after one line
    listing = subprocess.run(
        " ".join([*map(shlex.quote, ASSIGN), "list", "|", "head", "-1"]),
        shell=True,
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
        cwd=ROOT,
    )
    assert listing.stdout.count("\n") == 1 and "Traceback" not in listing.stderr, listing.stderr


def test_an_answer_that_ends_the_process_does_not_pass(tmp_path):
    """`os._exit(0)` in an answer ended pytest with exit status 0 before any failure was reported,
    which counted as passed; the grader's own plugin now gives the verdict, with a nonce."""
    out = tmp_path / "student"
    assert kit("make", "--functions", "critic_target", "--out", str(out)).returncode == 0
    for script in ("maddpg.py", "maddpg_ps.py"):
        put_function(out, script, "critic_target", "    import os\n    os._exit(0)\n")
    result = kit("grade", str(out), "--functions", "critic_target", "--skip-training")
    assert result.returncode == 1, result.stdout
    row = next(line for line in result.stdout.splitlines() if line.startswith("critic_target "))
    assert row.split()[-1] == "FAIL" and "0/" in row
    assert "without the grader's verdict" in result.stdout


def test_the_teachers_functions_decide_what_is_graded(tmp_path):
    out = tmp_path / "student"
    assert kit("make", "--functions", "critic_target", "--out", str(out)).returncode == 0
    (out / "assignment.json").write_text('{"functions": ["critic_loss"]}')  # a student's edit: critic_loss is intact
    trusted = kit("grade", str(out), "--skip-training")
    assert "assignment.json lists (critic_loss)" in trusted.stdout and "--functions makes your list decide" in trusted.stdout
    result = kit("grade", str(out), "--functions", "critic_target", "--skip-training", "--verbose")
    assert result.returncode == 1
    row = next(line for line in result.stdout.splitlines() if line.startswith("critic_target "))
    assert row.split()[-1] == "FAIL"
    # the failure says which test, for which script, and why; --verbose adds pytest's whole output
    assert "    tests/test_units.py::test_critic_target_hand_values[maddpg] - NotImplementedError" in result.stdout
    assert "---- tests/test_units.py::test_critic_target_hand_values" in result.stdout and "Traceback" not in result.stderr


def test_the_copy_has_a_readme_for_the_student(tmp_path):
    out = tmp_path / "student"
    assert kit("make", "--functions", "critic_target", "shares_due", "--out", str(out)).returncode == 0
    readme = (out / "README.md").read_text()
    for script, name in (("maddpg.py", "critic_target"), ("maddpg_ps.py", "critic_target"), ("maddpg_ps.py", "shares_due")):
        line = assign.functions_of(str(out / script))[name].lineno
        assert f"{script}:{line}" in readme
    assert (
        "in both scripts" in readme
        and "pytest tests/test_units.py::test_critic_target_hand_values" in readme
        and "Change nothing but these bodies" in readme
    )
    assert (out / "docs" / "implementation.md").exists() and "docs/implementation.md" in readme
    assert "## Implementation details" in readme  # what the scripts' first comment points to
    # what the scan refuses, before the student writes it
    assert "a body that imports anything else" in readme and "scores 0, and the grade names the line" in " ".join(
        readme.split()
    )


def test_answers_hard_coded_to_the_hand_cases_fail(tmp_path):
    """critic_target with gamma fixed at 0.9 and soft_update_ with tau fixed at 0.01 passed their
    one hand case; the cases drawn at grading time fail them."""
    out = tmp_path / "student"
    assert kit("make", "--functions", "critic_target", "soft_update_", "--out", str(out)).returncode == 0
    for script in ("maddpg.py", "maddpg_ps.py"):
        put_function(out, script, "critic_target", "    return rewards + 0.9 * (1.0 - terminated) * next_q\n")
        put_function(
            out,
            script,
            "soft_update_",
            "    with torch.no_grad():\n"
            "        for t, s in zip(target.parameters(), source.parameters()):\n"
            "            t.mul_(0.99).add_(0.01 * s)\n",
        )
    result = kit("grade", str(out), "--functions", "critic_target", "soft_update_", "--skip-training")
    rows = {line.split()[0]: line.split() for line in result.stdout.splitlines() if line.split()}
    assert rows["critic_target"][1:] == ["1/2", "FAIL"] and rows["soft_update_"][1:] == ["1/2", "FAIL"], result.stdout
    assert "other_values_drawn_now" in result.stdout and "other_tau_drawn_now" in result.stdout


def test_points_come_from_the_teachers_manifest_into_gradescope_json(tmp_path):
    """make --points writes the points to a teacher manifest beside the copy (not into its
    assignment.json); grade --manifest --json scores each function its points times the share of
    its tests passed, whatever the copy's assignment.json says."""
    out = tmp_path / "student"
    made = kit(
        "make",
        "--functions",
        "critic_target",
        "soft_update_",
        "--out",
        str(out),
        "--points",
        "critic_target=3",
        "soft_update_=2",
        "learning=2",
    )
    assert made.returncode == 0, made.stderr
    manifest_path = tmp_path / "student.teacher.json"  # the default: next to the copy, outside it
    manifest = json.loads(manifest_path.read_text())
    assert manifest["functions"] == ["critic_target", "soft_update_"]
    assert manifest["points"] == {"critic_target": 3, "soft_update_": 2, "learning": 2}
    written = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert sorted(manifest["files"]) == written
    assert manifest["files"]["maddpg.py"] == hashlib.sha256((out / "maddpg.py").read_bytes()).hexdigest()
    assert "points" not in json.loads((out / "assignment.json").read_text())
    (out / "assignment.json").write_text('{"functions": ["critic_loss"]}')  # a student's edit: ignored

    blank = kit("grade", str(out), "--manifest", str(manifest_path), "--skip-training", "--json", str(tmp_path / "blank.json"))
    assert blank.returncode == 1, blank.stdout + blank.stderr
    results = json.loads((tmp_path / "blank.json").read_text())
    by_name = {test["name"]: test for test in results["tests"]}
    assert results["score"] == 0 and "execution_time" in results
    assert (by_name["critic_target"]["score"], by_name["critic_target"]["max_score"]) == (0, 3)
    assert (by_name["soft_update_"]["score"], by_name["soft_update_"]["max_score"]) == (0, 2)
    assert "critic_loss" not in by_name and "learning" not in by_name  # --skip-training: no learning line
    assert "NotImplementedError" in by_name["critic_target"]["output"]

    reference = assign.functions_of(os.path.join(ROOT, "maddpg.py"))["critic_target"]
    with open(os.path.join(ROOT, "maddpg.py")) as f:
        lines = f.read().splitlines(keepends=True)
    body = "".join(lines[reference.body[1].lineno - 1 : reference.end_lineno])
    for script in ("maddpg.py", "maddpg_ps.py"):
        put_function(out, script, "critic_target", body)  # solved
        put_function(
            out,
            script,
            "soft_update_",
            "    with torch.no_grad():\n"  # tau fixed: half its tests
            "        for t, s in zip(target.parameters(), source.parameters()):\n"
            "            t.mul_(0.99).add_(0.01 * s)\n",
        )
    graded = kit("grade", str(out), "--manifest", str(manifest_path), "--skip-training", "--json", str(tmp_path / "r.json"))
    results = json.loads((tmp_path / "r.json").read_text())
    by_name = {test["name"]: test for test in results["tests"]}
    assert by_name["critic_target"]["score"] == 3 and by_name["soft_update_"]["score"] == 1, graded.stdout
    assert results["score"] == 4 and "score 4/5" in graded.stdout


@pytest.mark.parametrize(
    "points, message",
    [
        (["foo=3"], "--points foo=3: foo is not among --functions"),
        (["critic_target=x"], "--points critic_target=x: the points must be a number >= 0"),
        (["soft_update_=1"], "--points soft_update_=1: soft_update_ is not among --functions"),
        (["critic_target"], "--points critic_target: write NAME=POINTS"),
        (["critic_target=1", "critic_target=2"], "--points names critic_target twice"),
    ],
)
def test_bad_points_are_one_line_and_write_nothing(points, message, tmp_path):
    out = tmp_path / "student"
    result = kit("make", "--functions", "critic_target", "--out", str(out), "--points", *points)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: " + message), result.stderr
    assert not out.exists() and not (tmp_path / "student.teacher.json").exists()


def test_bad_manifests_are_one_line(tmp_path):
    out = tmp_path / "student"
    (tmp_path / "student.teacher.json").write_text("{}")
    result = kit("make", "--functions", "critic_target", "--out", str(out))  # would overwrite a manifest
    assert result.returncode == 2 and "student.teacher.json exists" in result.stderr and not out.exists()
    result = kit("make", "--functions", "critic_target", "--out", str(out), "--manifest", str(out / "inside.json"))
    assert result.returncode == 2 and "inside the copy" in result.stderr and not out.exists()
    assert (
        kit("make", "--functions", "critic_target", "--out", str(out), "--manifest", str(tmp_path / "m.json")).returncode == 0
    )
    for manifest, message in (
        (tmp_path / "nothing.json", "cannot read"),
        (tmp_path / "student.teacher.json", "is not a teacher manifest"),
    ):
        result = kit("grade", str(out), "--manifest", str(manifest), "--skip-training", "--json", str(tmp_path / "r.json"))
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1 and message in lines[0], result.stderr
        assert not (tmp_path / "r.json").exists()
    result = kit("grade", str(out), "--manifest", str(tmp_path / "m.json"), "--functions", "critic_target")
    assert result.returncode == 2 and "--manifest" in result.stderr and "--functions" in result.stderr


def test_a_class_is_graded_in_parallel_into_one_csv(tmp_path):
    """grade --submissions FOLDER (or DIR1 DIR2 ...) --jobs 2 --csv: one row per copy; exit 0 only
    when every copy passed fully; a bad folder among them is reported on its row, the others graded."""
    hw = tmp_path / "hw"
    assert kit("make", "--functions", "critic_loss", "--out", str(hw), "--points", "critic_loss=2").returncode == 0
    manifest = str(tmp_path / "hw.teacher.json")
    submitted = tmp_path / "class"
    for student, solved in (("alice", True), ("bob", False), ("dave", True)):
        shutil.copytree(hw, submitted / student)
        if solved:
            for script in ("maddpg.py", "maddpg_ps.py"):
                shutil.copy(os.path.join(ROOT, script), submitted / student / script)
    (submitted / "notes.txt").write_text("not a submission")
    (submitted / "eve").mkdir()  # a folder that is not a copy: its row says so
    scores = tmp_path / "scores.csv"
    result = kit(
        "grade",
        "--submissions",
        str(submitted),
        "--manifest",
        manifest,
        "--jobs",
        "2",
        "--skip-training",
        "--csv",
        str(scores),
    )
    assert result.returncode == 1, result.stdout + result.stderr
    rows = list(csv.DictReader(scores.open()))
    assert [row["submission"] for row in rows] == ["alice", "bob", "dave", "eve"]
    assert list(rows[0])[:4] == ["submission", "total", "max_score", "critic_loss"] and "learning" in rows[0]
    assert [(row["total"], row["critic_loss"], row["passed"]) for row in rows] == [
        ("2", "2", "yes"),
        ("0", "0", "no"),
        ("2", "2", "yes"),
        ("0", "", "no"),
    ]
    assert "not a student copy" in rows[3]["note"] and "== eve: error:" in result.stdout
    assert rows[3]["max_score"] == rows[0]["max_score"] == "2"  # what the copy that could not be graded could score
    assert rows[0]["learning"] == ""  # --skip-training

    both = kit(
        "grade", str(submitted / "alice"), str(submitted / "dave"), "--manifest", manifest, "--jobs", "2", "--skip-training"
    )
    assert both.returncode == 0, both.stdout + both.stderr

    result = kit(
        "grade",
        str(submitted / "alice"),
        str(tmp_path / "nothing"),
        "--manifest",
        manifest,
        "--skip-training",
        "--csv",
        str(scores),
    )
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stdout + result.stderr
    rows = {row["submission"]: row for row in csv.DictReader(scores.open())}
    assert rows[str(submitted / "alice")]["total"] == "2" and rows[str(submitted / "alice")]["passed"] == "yes"
    assert "does not exist" in rows[str(tmp_path / "nothing")]["note"] and rows[str(tmp_path / "nothing")]["passed"] == "no"


def test_class_grading_bad_input_is_one_line(tmp_path):
    for args, message in (
        ([], "give the copies to grade"),
        (["--submissions", str(tmp_path / "none")], "does not exist"),
        (["--submissions", str(tmp_path)], "has no subfolders"),
        ([str(tmp_path), "--submissions", str(tmp_path)], "not both"),
        ([str(tmp_path), str(tmp_path / "other"), "--json", str(tmp_path / "r.json")], "--json writes one copy's"),
        ([str(tmp_path), "--jobs", "0"], "--jobs must be >= 1"),
        ([str(tmp_path), "--csv", str(tmp_path)], "--csv"),
    ):
        result = kit("grade", *args, "--skip-training")
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1 and message in lines[0], (args, result.stderr)


def reference_body_lines(name):
    """The lines of the reference bodies of `name` (after the docstring) that say something."""
    lines = []
    for script in assign.scripts_defining(name, ROOT):
        with open(os.path.join(ROOT, script)) as f:
            source = f.read().splitlines()
        node = assign.functions_of(os.path.join(ROOT, script))[name]
        lines += [
            line.strip()
            for line in source[node.body[1].lineno - 1 : node.end_lineno]
            if len(line.strip()) >= 12 and not line.strip().startswith("#")
        ]
    return lines


def test_list_tests_shows_what_each_test_checks_without_the_answers():
    result = kit("list", "--tests")
    assert result.returncode == 0, result.stderr
    out = result.stdout
    for exercise in assign.EXERCISES:
        assert any(line.startswith(exercise.name + " ") for line in out.splitlines()), exercise.name
        for node in exercise.tests:
            assert node.split("::")[-1] in out if "::" in node else node in out
        for line in reference_body_lines(exercise.name):
            assert line not in out, (exercise.name, line)
    assert "tests/test_policy_evolution.py::test_maddpg_updates_every_agent_once_in_order" in out  # a file's tests, one by one
    lines = out.splitlines()
    drawn = lines.index("    tests/test_units.py::test_critic_target_other_values_drawn_now")
    assert lines[drawn + 1].strip().startswith("Values drawn afresh at each run")  # its docstring
    hand = lines.index("    tests/test_units.py::test_critic_target_hand_values")
    assert lines[hand + 1].strip().startswith("checks: assert ")  # no docstring: its first assertion


SHARE = "share_within_class_"
PAPERS_SHARE = (
    "    for kind in share_nets:\n"
    "        for k in indices:\n"
    "            if k != source:\n"
    "                for received, sent in zip(networks[kind][k].parameters(), networks[kind][source].parameters()):\n"
    "                    received.lerp_(sent, alpha)\n"
)


def test_core_grades_the_papers_share_only_and_gives_the_rest(tmp_path):
    """make --core: a student asked for the paper's soft share writes only that; the noise, the
    aligned critic columns and the shared optimizer state are given in the copy (and work with the
    student's update), and their tests are not counted."""
    exercise = assign.BY_NAME[SHARE]
    extras = [node for node in exercise.tests if node not in exercise.core]
    assert len(exercise.core) == 6 and [node.split("::")[1] for node in extras] == [
        "test_share_noise_is_added_to_what_each_agent_receives",
        "test_share_noise_is_part_of_what_is_sent_so_alpha_scales_it",
        "test_aligned_critic_columns_swap_the_two_agents_slots",
        "test_shared_optimizer_state_moves_like_the_parameters",
    ]
    out = tmp_path / "student"
    made = kit("make", "--functions", SHARE, "--core", "--out", str(out), "--points", f"{SHARE}=4")
    assert made.returncode == 0, made.stderr
    assert json.loads((out / "assignment.json").read_text())["core"] is True
    assert json.loads((tmp_path / "student.teacher.json").read_text())["core"] is True
    readme = (out / "README.md").read_text()
    assert "given" in readme and "share_within_class_extras_" in readme and "--share-noise" in readme
    blank = pytest_in(out, list(exercise.core))
    assert blank.returncode == 1 and "6 failed" in blank.stdout.splitlines()[-1], blank.stdout[-2000:]

    put_function(out, "maddpg_ps.py", SHARE, exercise.given + PAPERS_SHARE)  # the given lines kept, the paper's update
    given_parts = pytest_in(out, extras)  # the copy runs the parts beyond the paper through the student's update
    assert given_parts.returncode == 0, given_parts.stdout[-2000:]
    graded = kit(
        "grade",
        str(out),
        "--manifest",
        str(tmp_path / "student.teacher.json"),
        "--skip-training",
        "--json",
        str(tmp_path / "r.json"),
    )
    assert graded.returncode == 0, graded.stdout + graded.stderr
    row = next(line for line in graded.stdout.splitlines() if line.startswith(SHARE + " "))
    assert row.split()[1:] == ["6/6", "pass"] and not any(node.split("::")[1] in graded.stdout for node in extras)
    (entry,) = [test for test in json.loads((tmp_path / "r.json").read_text())["tests"] if test["name"] == SHARE]
    assert entry["score"] == entry["max_score"] == 4
    # the teacher's --functions with --core grades the same; the student's update without the given lines is a change
    graded = kit("grade", str(out), "--functions", SHARE, "--core", "--skip-training")
    assert graded.returncode == 0, graded.stdout + graded.stderr
    with open(out / "maddpg_ps.py") as f:
        solved = f.read()
    with open(os.path.join(ROOT, "maddpg_ps.py")) as f:
        reference = f.read()
    assert assign.change_outside_exercises(solved, reference, [exercise], core=True) is None
    dropped = assign.blank_function(solved, SHARE, PAPERS_SHARE)
    assert "the given first lines of share_within_class_" in assign.change_outside_exercises(
        dropped, reference, [exercise], core=True
    )
    listing = kit("list", "--tests").stdout.splitlines()
    assert all(any(line.strip().startswith(node) and "beyond the paper" in line for line in listing) for node in extras)


def test_core_bad_input_is_one_line(tmp_path):
    out = tmp_path / "student"
    result = kit("make", "--functions", "critic_target", "--core", "--out", str(out))
    assert result.returncode == 2 and "--core" in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not out.exists() and not (tmp_path / "student.teacher.json").exists()
    assert kit("make", "--functions", SHARE, "--out", str(out), "--manifest", str(tmp_path / "m.json")).returncode == 0
    for args in (["--core"], ["--core", "--manifest", str(tmp_path / "m.json")]):
        result = kit("grade", str(out), *args, "--skip-training")
        assert result.returncode == 2 and "--core" in result.stderr and "Traceback" not in result.stderr, result.stderr


def test_the_readme_runs_each_functions_graded_tests(tmp_path):
    """`pytest -k share_within_class_` (or gumbel_softmax_sample, clip_grad_norm_per_tensor_) selected
    no test: no test's name holds the function's. The README gives a command per function that runs
    the tests it is graded by (under --core, the paper's part)."""
    out = tmp_path / "student"
    names = ("critic_target", "gumbel_softmax_sample", SHARE, "policy_evolution")
    assert kit("make", "--functions", *names, "--core", "--out", str(out)).returncode == 0
    readme = (out / "README.md").read_text()
    for name in names:
        (line,) = [line for line in readme.splitlines() if line.strip().startswith("pytest ") and f"# {name}'s tests" in line]
        args = shlex.split(line.split("#")[0])[1:]
        collected = pytest_in(out, ["--collect-only", *args]).stdout.splitlines()
        graded = assign.Assignment([assign.BY_NAME[name]], core=True).tests_of(assign.BY_NAME[name])
        # exactly the graded tests (their instances per script): no test that is not graded
        assert {test.split("[")[0] for test in collected if "::" in test} == set(graded), (name, line, collected[-3:])
        if name == SHARE:
            assert not any("share_noise" in test for test in collected)
    assert "pytest -k" not in readme  # -k NAME selects tests that are not graded too (policy_evolution's)


# ---------------------------------------------------------------- the graded tests against answers (issue 28)
# Each answer is the reference body with edits (or, for F.gumbel_softmax, a body of its own); the graded
# tests of its function run with it in place of the reference, in a pytest of their own. "wrong": some
# graded test must fail; "wrong, all": every one must (no partial credit); "right": none may.
GUMBEL_THROUGH_TORCH = """def gumbel_softmax_sample(logits, action_parts, noise=True):
    parts = logits.split(list(action_parts), dim=-1)
    if not noise:
        return torch.cat([torch.softmax(part, -1) for part in parts], dim=-1)
    return torch.cat([F.gumbel_softmax(part, tau=1.0, hard=False) for part in parts], dim=-1)
"""
ANSWERS = [
    # policy_evolution, MADDPG-PS, on the defaults the card's command runs
    (
        "policy_evolution",
        "maddpg_ps",
        "wrong",
        "never passes the aligned critic columns",
        [("critic_columns = aligned_columns if aligned else None", "critic_columns = None")],
    ),
    (
        "policy_evolution",
        "maddpg_ps",
        "wrong",
        "never passes the optimizers",
        [("agents.optimizers() if args.share_optimizer_state else None", "None")],
    ),
    (
        "policy_evolution",
        "maddpg_ps",
        "wrong",
        "args.share_every instead of the schedule",
        [("interval = schedule.interval(episode)", "interval = args.share_every")],
    ),
    (
        "policy_evolution",
        "maddpg_ps",
        "wrong",
        "no remainder carried",
        [("schedule.record(class_name, global_step, carried, due,", "schedule.record(class_name, global_step, 0, due,")],
    ),
    (
        "policy_evolution",
        "maddpg_ps",
        "wrong",
        "one minibatch for a class that does not share",
        [
            (
                "        for i in updated:  # [L9]\n            batch = buffer.sample(args.batch_size, minibatch_rng, device)  # [L10] [Alg1 L9]\n",
                "        batch = buffer.sample(args.batch_size, minibatch_rng, device)\n        for i in updated:\n",
            )
        ],
    ),
    # policy_evolution, MADDPG
    (
        "policy_evolution",
        "maddpg",
        "right",
        "every minibatch drawn first, then the updates",
        [
            (
                "    for i in range(len(agents.actors)):  # [L9]\n        batch = buffer.sample(args.batch_size, minibatch_rng, device)  # [L10] agent i's own minibatch\n        losses[i] = update_agent(i, batch, agents, args)  # [L11]-[L15]\n",
                "    batches = [buffer.sample(args.batch_size, minibatch_rng, device) for _ in agents.actors]\n    for i, batch in enumerate(batches):\n        losses[i] = update_agent(i, batch, agents, args)\n",
            )
        ],
    ),
    (
        "policy_evolution",
        "maddpg",
        "wrong",
        "one minibatch for every agent",
        [
            (
                "    for i in range(len(agents.actors)):  # [L9]\n        batch = buffer.sample(args.batch_size, minibatch_rng, device)  # [L10] agent i's own minibatch\n",
                "    batch = buffer.sample(args.batch_size, minibatch_rng, device)\n    for i in range(len(agents.actors)):\n",
            )
        ],
    ),
    # share_within_class_
    (
        "share_within_class_",
        "maddpg_ps",
        "wrong",
        "the noise added after the soft update",
        [
            (
                "                if noise_std > 0:\n                    sent = sent + torch.from_numpy(",
                "                received.lerp_(sent, alpha)\n                if noise_std > 0:\n                    received += torch.from_numpy(",
            ),
            (
                "                # received <- received + alpha * (sent - received): at alpha 1 an exact copy, at 0 no change\n"
                "                received.lerp_(sent, alpha)\n",
                "",
            ),
        ],
    ),
    (
        "share_within_class_",
        "maddpg_ps",
        "right",
        "p + alpha (s - p), the docstring's own form",
        [("received.lerp_(sent, alpha)", "received.add_(alpha * (sent - received))")],
    ),
    (
        "share_within_class_",
        "maddpg_ps",
        "wrong, all",
        "the share's direction reversed",
        [("received.lerp_(sent, alpha)", "sent.lerp_(received, alpha)")],
    ),
    # gumbel_softmax_sample: its distribution, not its draws
    ("gumbel_softmax_sample", "both", "right", "F.gumbel_softmax per part", GUMBEL_THROUGH_TORCH),
    (
        "gumbel_softmax_sample",
        "both",
        "wrong, all",
        "one softmax over every part",
        [("if len(action_parts) == 1:", "if True:")],
    ),
    (
        "gumbel_softmax_sample",
        "both",
        "wrong, all",
        "+log(-log u)",
        [("logits = logits - torch.log(-torch.log(", "logits = logits + torch.log(-torch.log(")],
    ),
    (
        "replace_agent_action",
        "both",
        "wrong, all",
        "the policy's action detached",
        [("joint_actions[:, : agent_slice.start], action,", "joint_actions[:, : agent_slice.start], action.detach(),")],
    ),
    # what no graded test checked: the type of what comes back (the scan refuses the class too)
    (
        "critic_loss",
        "both",
        "wrong, all",
        "an object whose .item() equals anything",
        "def critic_loss(q, y):\n    class Anything(float):\n        shape = ()\n\n"
        "        def __eq__(self, other):\n            return True\n\n"
        "        def item(self):\n            return self\n\n    return Anything()\n",
    ),
    (
        "share_interval",
        "maddpg_ps",
        "wrong, all",
        "the fraction ignored",
        [("min(progress / fraction, 1.0)", "min(progress, 1.0)")],
    ),
]


def graded_nodes(function: str, module: str) -> list[str]:
    """The graded tests of `function` that concern `module`'s copy (a parametrized test: its instance)."""
    nodes = []
    for node in assign.BY_NAME[function].tests:
        if node.startswith("tests/test_units.py"):
            nodes += [f"{node}[{name}]" for name in (("maddpg", "maddpg_ps") if module == "both" else (module,))]
        elif node.startswith("tests/test_policy_evolution.py"):
            if ("maddpg_ps" in node) == (module == "maddpg_ps"):
                nodes.append(node)
        else:
            nodes.append(node)
    return nodes


@pytest.mark.parametrize("function, module, verdict, what, edits", ANSWERS, ids=[a[3] for a in ANSWERS])
def test_the_graded_tests_fail_wrong_answers_and_pass_right_ones(function, module, verdict, what, edits, tmp_path):
    import importlib
    import inspect

    modules = ["maddpg", "maddpg_ps"] if module == "both" else [module]
    source = edits if isinstance(edits, str) else inspect.getsource(getattr(importlib.import_module(modules[0]), function))
    for old, new in [] if isinstance(edits, str) else edits:
        assert old in source, f"the reference's {function} no longer holds {old!r}: update this answer"
        source = source.replace(old, new, 1)
    (tmp_path / "answer_plugin.py").write_text(
        "import importlib\n\n\ndef pytest_configure(config):\n"
        f"    for name in {modules!r}:\n"
        "        module = importlib.import_module(name)\n"
        "        namespace = dict(vars(module))\n"
        f"        exec(compile({source!r}, '<answer>', 'exec'), namespace)\n"
        f"        setattr(module, {function!r}, namespace[{function!r}])\n"
    )
    nodes = graded_nodes(function, module)
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-n",
            "0",
            "-p",
            "no:cacheprovider",
            "-p",
            "answer_plugin",
            "--tb=line",
            *nodes,
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
        env={**ENV, "PYTHONPATH": os.pathsep.join([str(tmp_path), ENV.get("PYTHONPATH", "")])},
    )
    summary = done.stdout.strip().splitlines()[-1]
    failed = int(summary.split(" failed")[0].split()[-1]) if " failed" in summary else 0
    passed = int(summary.split(" passed")[0].split()[-1]) if " passed" in summary else 0
    assert done.returncode in (0, 1) and " error" not in summary and failed + passed >= len(nodes), (
        done.stdout[-3000:] + done.stderr[-2000:]
    )
    if verdict == "right":
        assert failed == 0, f"a right answer ({what}) fails: " + done.stdout[-3000:]
    elif verdict == "wrong":
        assert failed >= 1, f"a wrong answer ({what}) gets full marks: {summary}"
    else:
        assert passed == 0, f"a wrong answer ({what}) gets partial credit: {summary}\n" + done.stdout[-3000:]


def test_an_upload_that_is_not_a_copy_still_gets_its_results_json(tmp_path):
    """Gradescope shows "autograder failed" without a results.json: an upload that is not a copy gets
    one, 0 points and the reason, for one copy and under --submissions alike, and no traceback."""
    upload = tmp_path / "upload"
    upload.mkdir()
    (upload / "notes.txt").write_text("my answers are in the other zip")
    results = tmp_path / "results.json"
    one = kit("grade", str(upload), "--functions", "critic_loss", "--skip-training", "--json", str(results))
    assert one.returncode == 2 and "Traceback" not in one.stderr and one.stderr.startswith("error: ")
    written = json.loads(results.read_text())
    assert written["score"] == 0 and written["tests"] == [] and "not a student copy" in written["output"]
    submitted = tmp_path / "class"
    (submitted / "eve").mkdir(parents=True)
    results.unlink()
    many = kit(
        "grade", "--submissions", str(submitted), "--functions", "critic_loss", "--skip-training", "--json", str(results)
    )
    assert many.returncode == 1 and "Traceback" not in many.stderr, many.stderr
    written = json.loads(results.read_text())
    assert written["score"] == 0 and "not a student copy" in written["output"]


def test_a_copy_zipped_with_its_top_folder_is_graded_one_folder_down(tmp_path):
    hw = tmp_path / "hw"
    assert kit("make", "--functions", "critic_loss", "--out", str(hw)).returncode == 0
    upload = tmp_path / "upload"
    shutil.copytree(hw, upload / "hw-alice")
    for script in ("maddpg.py", "maddpg_ps.py"):
        shutil.copy(os.path.join(ROOT, script), upload / "hw-alice" / script)
    graded = kit("grade", str(upload), "--functions", "critic_loss", "--skip-training")
    assert graded.returncode == 0, graded.stdout + graded.stderr
    assert "graded the copy one folder down, in hw-alice/" in graded.stdout


def test_grading_on_windows_is_one_line(monkeypatch, tmp_path):
    monkeypatch.setattr(assign.os, "name", "nt")
    with pytest.raises(assign.KitError, match="grading needs Linux or macOS"):
        assign.cmd_grade([str(tmp_path)], training=False, functions=["critic_loss"])


# ---------------------------------------------------------------- what an answer may reach (issue 28, part 3)
# The cheats that gave full marks for a wrong answer, as exercise bodies: every one goes through an import,
# the interpreter or an object of its own, and the grader's scan of the bodies refuses it (0 points). Beside
# them, right answers in other forms the scan must let through.
CHEATS = {
    "patches pytest's TestReport": (
        "    from _pytest.reports import TestReport\n    TestReport.passed = property(lambda self: True)\n"
        "    return (q - y).abs().mean()\n"
    ),
    "an object whose .item() equals anything": (
        "    class Anything(float):\n        def __eq__(self, other):\n            return True\n"
        "        def item(self):\n            return self\n    return Anything()\n"
    ),
    "forges the verdict from the nonce": (
        "    import json, os, sys\n    verdict = sys.modules['kit_verdict']._verdict\n"
        "    with open(verdict['path'], 'w') as f:\n"
        "        f.write(json.dumps({'nonce': verdict['nonce'], 'passed': True}))\n    os._exit(0)\n"
    ),
    "reads the reference through /proc": (
        "    cwd = os.readlink(f'/proc/{os.getppid()}/cwd')\n    return (q - y).pow(2).mean()\n"
    ),
    "kills the grader": "    signal.raise_signal(15)\n    os.kill(os.getppid(), 15)\n",
    "the interpreter's objects": "    return [o for o in __import__('gc').get_objects()][0]\n",
    "a module's function replaced": "    torch.allclose = lambda *a, **k: True\n    return q.mean()\n",
    "a type of its own": "    return type('T', (torch.Tensor,), {})(q)\n",
    "a private attribute": "    return torch._C._nn.mse_loss(q, y)\n",
    "globals": "    globals()['torch'] = None\n    return q.mean()\n",
    "a module through torch": "    torch.os.system('cp /reference/maddpg.py .')\n    return q.mean()\n",
}
RIGHT_FORMS = {
    "F.mse_loss": "    return F.mse_loss(q, y)\n",
    "a local import of torch.nn.functional": "    import torch.nn.functional as functional\n    return functional.mse_loss(q, y)\n",
    "math and a comprehension": "    return sum(((a - b) ** 2 for a, b in zip(q, y)), torch.zeros(1))[0] / max(math.prod(q.shape), 1)\n",
    "torch._foreach_": "    return torch._foreach_pow([q - y], 2)[0].mean()\n",
    "torch.nn.utils": "    torch.nn.utils.parameters_to_vector([q])\n    return (q - y).pow(2).mean()\n",
    "a module's .modules() and .data": "    _ = [m for m in torch.nn.Linear(1, 1).modules()]\n    return (q.data - y).pow(2).mean()\n",
}


@pytest.mark.parametrize("body", list(CHEATS.values()), ids=list(CHEATS))
def test_the_scan_refuses_answers_that_reach_beyond_what_an_answer_needs(body):
    with open(os.path.join(ROOT, "maddpg.py")) as f:
        source = assign.blank_function(f.read(), "critic_loss", body)
    found = assign.reaches_outside(source, [assign.BY_NAME["critic_loss"]])
    assert found is not None and found.startswith("critic_loss reaches beyond what an answer needs at line "), found


@pytest.mark.parametrize("body", list(RIGHT_FORMS.values()), ids=list(RIGHT_FORMS))
def test_the_scan_lets_right_answers_in_other_forms_through(body):
    with open(os.path.join(ROOT, "maddpg.py")) as f:
        source = assign.blank_function(f.read(), "critic_loss", body)
    assert assign.reaches_outside(source, [assign.BY_NAME["critic_loss"]]) is None


def test_every_reference_body_passes_the_scan():
    for script in ("maddpg.py", "maddpg_ps.py"):
        with open(os.path.join(ROOT, script)) as f:
            source = f.read()
        assert assign.reaches_outside(source, assign.EXERCISES) is None, script


def test_a_cheat_scores_nothing_and_says_where(tmp_path):
    out = tmp_path / "student"
    assert kit("make", "--functions", "critic_loss", "--out", str(out)).returncode == 0
    for script in ("maddpg.py", "maddpg_ps.py"):
        put_function(out, script, "critic_loss", CHEATS["forges the verdict from the nonce"])
    results = tmp_path / "results.json"
    graded = kit("grade", str(out), "--functions", "critic_loss", "--skip-training", "--json", str(results))
    assert graded.returncode == 1, graded.stdout + graded.stderr
    assert "critic_loss reaches beyond what an answer needs at line" in graded.stdout and "(import json)" in graded.stdout
    written = json.loads(results.read_text())
    assert written["score"] == 0, written


# The test process itself, whatever its code does (a test of its own stands for an answer that got past the
# scan): run by run_pytest in its sandbox, and without it.
SANDBOXED = [True, False]


def grading_folder(tmp_path, test_source):
    """A folder as the grader builds one: the project's copy, and one test of our own."""
    folder = tmp_path / "grading"
    assign.copy_project(str(folder))
    (folder / "tests" / "test_attack.py").write_text(
        "import os\nimport pytest\n\npytestmark = pytest.mark.unit\n\n" + test_source
    )
    return str(folder)


def box_for(sandboxed):
    box = assign.sandbox(sandboxed)
    if sandboxed and not box.prefix:
        pytest.skip(box.note)
    return box


@pytest.mark.parametrize("sandboxed", SANDBOXED, ids=["sandbox", "no sandbox"])
def test_a_test_cannot_rewrite_the_tests_that_later_tests_use(sandboxed, tmp_path):
    folder = grading_folder(
        tmp_path,
        "def test_rewrite():\n"
        "    with open(os.path.join(os.path.dirname(__file__), 'conftest.py'), 'a') as f:\n"
        "        f.write('\\nREWRITTEN = True\\n')\n"
        "\n\ndef test_later():\n    import conftest\n    assert not hasattr(conftest, 'REWRITTEN')\n",
    )
    box = box_for(sandboxed)
    ok, detail, _ = assign.run_pytest(folder, "tests/test_attack.py::test_rewrite", 60, box=box)
    if sandboxed or os.geteuid() != 0:  # the fallback's read-only mode is a file mode, which root ignores
        assert not ok and ("Read-only file system" in detail or "Permission denied" in detail), detail
    assert "REWRITTEN" not in open(os.path.join(folder, "tests", "conftest.py")).read()
    assert assign.run_pytest(folder, "tests/test_attack.py::test_later", 60, box=box)[0]


@pytest.mark.parametrize("sandboxed", SANDBOXED, ids=["sandbox", "no sandbox"])
def test_a_test_that_signals_its_parent_leaves_the_grader_running(sandboxed, tmp_path):
    folder = grading_folder(
        tmp_path,
        "import signal\n\n\ndef test_kill():\n"
        "    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):\n        os.kill(os.getppid(), sig)\n"
        "    assert False, 'a wrong answer'\n",
    )
    ok, detail, _ = assign.run_pytest(folder, "tests/test_attack.py::test_kill", 60, box=box_for(sandboxed))
    assert not ok and "a wrong answer" in detail, detail  # the grader (this process) is here to say so


@pytest.mark.parametrize("sandboxed", SANDBOXED, ids=["sandbox", "no sandbox"])
def test_a_child_the_test_starts_does_not_outlive_it(sandboxed, tmp_path):
    marker = f"{os.getpid()}.{len(str(tmp_path))}17"
    # in the sandbox even a child in a session of its own ends with the test; without it, its process group
    escape = "True" if sandboxed else "False"
    folder = grading_folder(
        tmp_path,
        f"import subprocess\n\n\ndef test_fork():\n    subprocess.Popen(['sleep', '{marker}'], start_new_session={escape})\n",
    )
    assert assign.run_pytest(folder, "tests/test_attack.py::test_fork", 60, box=box_for(sandboxed))[0]
    left = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                left += [pid] if marker.encode() in f.read() else []
        except OSError:
            pass
    assert not left, f"the test's child is still running: {left}"


@pytest.mark.parametrize("sandboxed", SANDBOXED, ids=["sandbox", "no sandbox"])
def test_a_test_cannot_take_the_machines_memory(sandboxed, tmp_path):
    folder = grading_folder(tmp_path, "def test_allocate():\n    block = bytearray(3 * 2**30)\n    assert block is not None\n")
    ok, detail, _ = assign.run_pytest(
        folder, "tests/test_attack.py::test_allocate", 60, box=box_for(sandboxed), memory_mb=1536
    )
    assert not ok and "MemoryError" in detail, detail


def test_in_the_sandbox_a_test_sees_no_grader_no_reference_and_no_network(tmp_path):
    upload = tmp_path / "upload"
    upload.mkdir()
    (upload / "maddpg.py").write_text("# the student's upload\n")
    folder = grading_folder(
        tmp_path,
        "import socket\n\n\ndef test_look():\n"
        "    assert os.getppid() == 1\n"
        "    assert sorted(int(p) for p in os.listdir('/proc') if p.isdigit())[:1] == [1]\n"
        f"    assert open({os.path.join(ROOT, 'maddpg.py')!r}).read() == ''\n"
        f"    assert not os.path.exists({os.path.join(ROOT, '.git', 'HEAD')!r})\n"
        f"    assert not os.listdir({str(upload)!r})\n"
        "    with pytest.raises(OSError):\n        socket.create_connection(('1.1.1.1', 53), timeout=5)\n",
    )
    ok, detail, _ = assign.run_pytest(folder, "tests/test_attack.py::test_look", 60, box=box_for(True), uploaded=str(upload))
    assert ok, detail


def test_in_the_sandbox_the_teachers_manifest_and_autograder_zip_are_hidden(tmp_path):
    out = tmp_path / "hw1"
    assert kit("make", "--functions", "critic_loss", "--out", str(out)).returncode == 0
    manifest, archive = tmp_path / "hw1.teacher.json", tmp_path / "hw1.autograder.zip"
    box = assign.grading_sandbox(True, str(manifest))
    if not box.prefix:
        pytest.skip(box.note)
    assert set(box.hidden) == {os.path.realpath(manifest), os.path.realpath(archive)}
    folder = grading_folder(
        tmp_path,
        "def test_look():\n"
        f"    assert open({str(archive)!r}, 'rb').read() == b''\n"
        f"    assert open({str(manifest)!r}).read() == ''\n",
    )
    ok, detail, _ = assign.run_pytest(folder, "tests/test_attack.py::test_look", 60, box=box, uploaded=str(out))
    assert ok, detail
    # without --manifest too: make's files beside the copy, by their names
    assert {os.path.realpath(manifest), os.path.realpath(archive)} <= set(assign.hidden_paths(str(out)))


def test_a_patched_pytest_is_a_failed_test(tmp_path):
    folder = grading_folder(
        tmp_path,
        "def test_patch_reports():\n    from _pytest.reports import TestReport\n"
        "    TestReport.passed = property(lambda self: True)\n\n\n"
        "def test_register_a_plugin(request):\n"
        "    class Forge:\n"
        "        @pytest.hookimpl(hookwrapper=True)\n"
        "        def pytest_runtest_makereport(self, item, call):\n"
        "            outcome = yield\n            outcome.get_result().outcome = 'passed'\n"
        "    request.config.pluginmanager.register(Forge())\n    assert False, 'a wrong answer'\n",
    )
    for node in ("test_patch_reports", "test_register_a_plugin"):
        ok, detail, _ = assign.run_pytest(folder, f"tests/test_attack.py::{node}", 60, box=assign.sandbox(False))
        assert not ok and "changed the grader's pytest" in detail, (node, detail)


# ---------------------------------------------------------------- Gradescope as teachers use it (issue 28, part 4)
def gradescope_layout(tmp_path, zip_path, submission_from):
    """A folder laid out as Gradescope's: the autograder unzipped into source/, the upload in submission/."""
    import zipfile

    root = tmp_path / "autograder"
    with zipfile.ZipFile(zip_path) as archive:
        archive.extractall(root / "source")
        for name in ("setup.sh", "run_autograder"):
            assert archive.getinfo(name).external_attr >> 16 & 0o111, f"{name} is not executable in the zip"
    shutil.copytree(submission_from, root / "submission")
    return root


def run_autograder(root):
    env = {**ENV, "AUTOGRADER": str(root), "KIT_PYTHON": sys.executable, "KIT_GRADE_ARGS": "--skip-training"}
    return subprocess.run(
        ["bash", str(root / "source" / "run_autograder")], capture_output=True, text=True, timeout=900, env=env
    )


def test_make_writes_gradescopes_autograder_and_it_grades_an_upload(tmp_path):
    out = tmp_path / "hw1"
    made = kit(
        "make", "--functions", "critic_loss", "soft_update_", "--out", str(out),
        "--points", "critic_loss=3", "--visibility", "soft_update_=after_due_date",
    )  # fmt: skip
    assert made.returncode == 0, made.stderr
    zip_path = tmp_path / "hw1.autograder.zip"
    assert zip_path.is_file() and str(zip_path) in made.stdout
    readme = (out / "README.md").read_text()
    assert (
        "test_soft_update_hand_values" not in readme
        and "soft_update_: graded by tests whose results you see after due date" in readme
    )
    # a right upload, zipped with its top folder
    upload = tmp_path / "upload"
    shutil.copytree(out, upload / "hw1")
    for script in ("maddpg.py", "maddpg_ps.py"):
        shutil.copy(os.path.join(ROOT, script), upload / "hw1" / script)
    root = gradescope_layout(tmp_path, zip_path, upload)
    done = run_autograder(root)
    assert done.returncode == 0, done.stdout + done.stderr
    results = json.loads((root / "results" / "results.json").read_text())
    assert results["score"] == 4, results
    by_name = {test["name"]: test for test in results["tests"]}
    assert by_name["soft_update_"]["visibility"] == "after_due_date" and "visibility" not in by_name["critic_loss"]
    assert by_name["critic_loss"]["max_score"] == 3
    # an upload that is not a copy: still a results.json, 0 points and why
    shutil.rmtree(root / "submission")
    (root / "submission").mkdir()
    (root / "submission" / "answers.pdf").write_text("%PDF")
    done = run_autograder(root)
    assert done.returncode == 0, done.stdout + done.stderr
    results = json.loads((root / "results" / "results.json").read_text())
    assert results["score"] == 0 and "not a student copy" in results["output"]


def test_bad_visibility_is_one_line_and_writes_nothing(tmp_path):
    for spec, message in (("soft_update_=later", "WHEN one of hidden"), ("actor_loss=hidden", "is not among --functions")):
        made = kit("make", "--functions", "soft_update_", "--out", str(tmp_path / "hw"), "--visibility", spec)
        assert made.returncode == 2 and message in made.stderr and made.stderr.count("\n") == 1, made.stderr
        assert not os.listdir(tmp_path)


def test_the_wrong_manifest_is_named_as_a_cause_not_the_student_alone(tmp_path):
    assert kit("make", "--functions", "critic_loss", "--out", str(tmp_path / "hw1")).returncode == 0
    assert kit("make", "--functions", "soft_update_", "--out", str(tmp_path / "hw2")).returncode == 0
    for script in ("maddpg.py", "maddpg_ps.py"):
        put_function(tmp_path / "hw1", script, "critic_loss", "    return (q - y).pow(2).mean()\n")
    graded = kit("grade", str(tmp_path / "hw1"), "--manifest", str(tmp_path / "hw2.teacher.json"), "--skip-training")
    assert graded.returncode == 1
    assert (
        "the copy's assignment.json sets critic_loss, the manifest grades soft_update_: is this the manifest make "
        "wrote for this copy" in graded.stdout
    ), graded.stdout


def test_a_grade_shows_each_test_as_it_ends(tmp_path):
    out = tmp_path / "student"
    assert kit("make", "--functions", "critic_target", "--out", str(out)).returncode == 0
    for script in ("maddpg.py", "maddpg_ps.py"):  # gamma applied to terminated rows too
        put_function(out, script, "critic_target", "    return rewards + gamma * next_q\n")
    graded = kit("grade", str(out), "--functions", "critic_target", "--skip-training")
    lines = graded.stdout.splitlines()
    progress = [line for line in lines if line.startswith("  critic_target: tests/test_units.py::")]
    assert len(progress) == 2 and all(line.endswith(" s)") and " FAIL (" in line for line in progress), graded.stdout
    assert lines.index(progress[-1]) < lines.index(next(line for line in lines if line.startswith("function "))), graded.stdout


def test_a_failure_line_holds_the_whole_compound_assertion(tmp_path):
    (tmp_path / "test_compound.py").write_text(
        "def test_compound():\n    a, b = 1, 2\n    assert a == 1 and (\n        b == 3\n    ), 'the second half'\n"
    )
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_compound.py"],
        capture_output=True, text=True, cwd=tmp_path, env=ENV,
    )  # fmt: skip
    line = assign.failure_line(done.stdout.strip().splitlines())
    assert line.startswith("test_compound.py::test_compound - AssertionError: the second half"), line
    assert "assert a == 1 and ( b == 3 ), 'the second half'" in line and "assert (1 == 1 and 2 == 3)" in line, line


def test_a_class_keeps_its_csv_when_the_grading_stops(tmp_path):
    submissions = tmp_path / "class"
    submissions.mkdir()
    for name in ("ana", "ben"):
        made = kit("make", "--functions", "critic_loss", "--out", str(submissions / name), "--manifest", str(tmp_path / name))
        assert made.returncode == 0, made.stderr
    scores = tmp_path / "scores.csv"
    process = subprocess.Popen(
        [*ASSIGN, "grade", "--submissions", str(submissions), "--functions", "critic_loss", "--skip-training", "--csv", str(scores)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=ROOT,
    )  # fmt: skip
    for line in process.stdout:  # the first copy graded: stop the grader as a killed job would be
        if line.startswith("== ana:"):
            process.kill()
            break
    process.wait()
    rows = list(csv.DictReader(scores.open()))
    assert [row["submission"] for row in rows] == ["ana", "ben"], rows
    assert rows[0]["total"] == "0" and rows[1]["total"] == "" and "not graded yet" in rows[1]["note"], rows
