"""The assignment kit: set the algorithm's steps as exercises, and grade a student's copy.

    python classroom/assign.py list                                   # the functions that can be set
    python classroom/assign.py make --functions critic_target share_within_class_ --out DIR
    python classroom/assign.py grade DIR                              # tests of the set functions, then learning

`make` writes a copy of the project into DIR in which each chosen function keeps its signature and
docstring (with its equation) and its body is `raise NotImplementedError("exercise: ...")`, in
maddpg.py and maddpg_ps.py alike, so that the sibling file does not hold the answer. DIR/assignment.json
records what was set. `grade` runs the project's own hand-value tests of each set function against
DIR's two scripts (in a fresh folder: edits to DIR's tests do not count), each test in its own
process with a time limit, then one short training run per script that must still learn
(tests/test_learning.py), and prints a score table; it exits 0 only when all pass.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = ("maddpg.py", "maddpg_ps.py")
# what a student copy holds: the project without its results, benchmarks and history
COPIED = ("maddpg.py", "maddpg_ps.py", "mpe_utils.py", "requirements.txt", "pytest.ini", "tests", "classroom",
          "docs/implementation.md")  # the departures (Dn) and choices (In) that the scripts' comments name
# tests of what a copy does not hold (benchmarks/): left out, so that any pytest command works in a copy
NOT_COPIED_TESTS = ("test_peers.py", "test_speed.py", "test_sweep.py", "test_sweep_ray.py", "test_sweep_faults.py",
                    "test_numerics.py",
                    "test_classroom.py")  # the kit's own tests hold answers (a soft update, a near critic_target)
# per test, and per training run: a solution that hangs fails its line and the grader goes on
# (grade --test-seconds, --training-seconds; ASSIGN_TEST_SECONDS still sets the first's default)
TEST_SECONDS = float(os.environ.get("ASSIGN_TEST_SECONDS", "120"))
LEARNING_SECONDS = 600.0


@dataclass(frozen=True)
class Exercise:
    name: str
    implements: str  # the equation or algorithm line
    tests: tuple[str, ...]  # pytest node ids, relative to the project root
    # functions that would give the answer away (a fused twin on the hot path, a numpy copy of the
    # same step): in a student copy their bodies are replaced by these, which call the exercise
    twins: tuple[tuple[str, str], ...] = ()


ACT_NUMPY_THROUGH_THE_EXERCISE = """    hidden = obs[:, None, :]
    for depth, (weight, bias) in enumerate(weights):
        hidden = hidden @ weight + bias
        if depth < len(weights) - 1:
            hidden = np.maximum(hidden, 0.0)
    # the student copy acts through the exercise (the reference's numpy sampler is not in it)
    logits = torch.from_numpy(np.ascontiguousarray(hidden[:, 0, :], dtype=np.float32))
    return gumbel_softmax_sample(logits, action_parts, noise=rng is not None).numpy()
"""


EXERCISES = [
    Exercise("gumbel_softmax_sample", "MADDPG [L5]: a = softmax(logits - log(-log u)), per action part",
             ("tests/test_units.py::test_gumbel_softmax_matches_the_formula_and_sums_to_one_per_part",
              "tests/test_units.py::test_gumbel_softmax_gradient_flows_to_logits"),
             twins=(("act_numpy", ACT_NUMPY_THROUGH_THE_EXERCISE),)),
    Exercise("critic_target", "MADDPG [L11], Eq. (6): y = r_i + gamma * Q'_i(x', a')",
             ("tests/test_units.py::test_critic_target_hand_values",
              "tests/test_units.py::test_critic_target_other_values_drawn_now")),
    Exercise("critic_loss", "MADDPG [L12], Eq. (5): mean((Q_i(x, a) - y)^2)",
             ("tests/test_units.py::test_critic_loss_is_mean_squared_error_without_half",)),
    Exercise("actor_loss", "MADDPG [L13], Eq. (4): -mean(Q_i(x, a_1..mu_i(o_i)..a_N)) + c * mean(logits^2)",
             ("tests/test_units.py::test_actor_loss_hand_values",)),
    Exercise("replace_agent_action", "MADDPG [L13]: agent i's action from its policy, the others' from D",
             ("tests/test_units.py::test_replace_agent_action_changes_only_agent_i_and_carries_its_gradient",)),
    Exercise("clip_grad_norm_per_tensor_", "openai/maddpg: tf.clip_by_norm on every gradient tensor",
             ("tests/test_units.py::test_clip_is_per_tensor_like_tf_clip_by_norm",
              "tests/test_units.py::test_clip_scales_each_tensor_to_its_own_norm")),
    Exercise("soft_update_", "MADDPG [L15]: theta' <- tau theta + (1 - tau) theta'",
             ("tests/test_units.py::test_soft_update_hand_values", "tests/test_units.py::test_soft_update_other_tau_drawn_now")),
    Exercise("policy_evolution", "MADDPG [L9]-[L15]; MADDPG-PS [Alg1 L7]-[Alg1 L16]: draw, update, share",
             ("tests/test_policy_evolution.py",)),
    Exercise("shares_due", "MADDPG-PS [Alg1 L12]: shares due, the remainder carried (I3, I4)",
             ("tests/test_ps.py::test_shares_due_counts_intervals_and_carries_the_remainder",
              "tests/test_ps.py::test_any_interval_is_kept_on_average")),
    Exercise("share_interval", "MADDPG-PS [Alg1 L12]: the interval's schedule (I4)",
             ("tests/test_ps.py::test_share_interval_schedule",
              "tests/test_ps.py::test_linear_schedule_ramps_from_one_share_per_evolution_to_two")),
    Exercise("share_within_class_", "MADDPG-PS [Alg1 L13]-[Alg1 L15]: theta_k <- a theta_i + (1 - a) theta_k",
             ("tests/test_ps.py::test_alpha_one_copies_within_the_class_only",
              "tests/test_ps.py::test_alpha_zero_changes_nothing",
              "tests/test_ps.py::test_soft_sharing_hand_values",
              "tests/test_ps.py::test_share_nets_actor_leaves_the_critics_alone",
              "tests/test_ps.py::test_share_noise_is_added_to_what_each_agent_receives",
              "tests/test_ps.py::test_two_soft_shares_leave_a_squared_gap",
              "tests/test_ps.py::test_aligned_critic_columns_swap_the_two_agents_slots",
              "tests/test_ps.py::test_shared_optimizer_state_moves_like_the_parameters",
              "tests/test_ps.py::test_repeated_shares_move_each_listed_network_geometrically")),
]
BY_NAME = {exercise.name: exercise for exercise in EXERCISES}


class KitError(ValueError):
    """Bad input: one line, exit status 2."""


def functions_of(path: str) -> dict[str, ast.FunctionDef]:
    try:
        with open(path) as f:
            tree = ast.parse(f.read())
    except SyntaxError as error:  # a student's copy that does not parse: one line, not a traceback
        raise KitError(f"{path} does not parse: line {error.lineno}: {error.msg}") from None
    except OSError as error:
        raise KitError(f"cannot read {path}: {error.strerror}") from None
    return {node.name: node for node in tree.body if isinstance(node, ast.FunctionDef)}


def scripts_defining(name: str, root: str = ROOT) -> list[str]:
    return [script for script in SCRIPTS if name in functions_of(os.path.join(root, script))]


def blank_function(source: str, name: str, body: str) -> str:
    """`source` with the body of top-level function `name` replaced by `body` (indented lines), its
    decorators, signature and docstring kept."""
    node = functions_of_source(source)[name]
    lines = source.splitlines(keepends=True)
    first_body = node.body[0]
    keep_until = first_body.end_lineno if isinstance(first_body, ast.Expr) and isinstance(
        getattr(first_body, "value", None), ast.Constant) and isinstance(first_body.value.value, str) else node.body[0].lineno - 1
    return "".join(lines[:keep_until]) + body + "".join(lines[node.end_lineno:])


def functions_of_source(source: str) -> dict[str, ast.FunctionDef]:
    return {node.name: node for node in ast.parse(source).body if isinstance(node, ast.FunctionDef)}


def check_names(names: list[str]) -> list[Exercise]:
    unknown = [name for name in names if name not in BY_NAME]
    if unknown or not names:
        raise KitError(f"unknown exercise {' '.join(unknown) or '(none given)'}; choose among: {', '.join(BY_NAME)}")
    return [BY_NAME[name] for name in dict.fromkeys(names)]


def cmd_list() -> None:
    print(f"{'function':30s} {'where':36s} {'implements':80s} tests")
    for exercise in EXERCISES:
        where = []
        for script in scripts_defining(exercise.name):
            where.append(f"{script}:{functions_of(os.path.join(ROOT, script))[exercise.name].lineno}")
        print(f"{exercise.name:30s} {', '.join(where):36s} {exercise.implements:80s} {' '.join(exercise.tests)}")


def check_out(out: str) -> None:
    """--out must be a new or empty folder outside the project (a copy inside it would copy itself)."""
    real, root = os.path.realpath(out), os.path.realpath(ROOT)
    if real == root or real.startswith(root + os.sep):
        raise KitError(f"--out {out!r} is inside the project ({root}); name a folder outside it")
    if os.path.exists(out) and not os.path.isdir(out):
        raise KitError(f"--out {out!r} is a file; name a new folder")
    if os.path.isdir(out) and os.listdir(out):
        raise KitError(f"--out {out!r} exists and is not empty; name a new folder")
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as error:
        raise KitError(f"cannot create --out {out!r}: {error.strerror}") from None


def copy_project(into: str, scripts_from: str = ROOT) -> None:
    """What a copy holds (COPIED, without the tests of what it does not hold); the two scripts from
    `scripts_from`."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", *NOT_COPIED_TESTS)
    for item in COPIED:
        source = os.path.join(scripts_from if item in SCRIPTS else ROOT, item)
        if os.path.isdir(source):
            shutil.copytree(source, os.path.join(into, item), ignore=ignore)
        elif os.path.exists(source):
            os.makedirs(os.path.dirname(os.path.join(into, item)), exist_ok=True)
            shutil.copy2(source, os.path.join(into, item))


def student_source(source: str, exercises: list[Exercise]) -> str:
    """A script as a student copy holds it: each set function's body raises NotImplementedError,
    and its twins (which would give the answer away) call the exercise."""
    for exercise in exercises:
        defined = functions_of_source(source)
        if exercise.name not in defined:
            continue
        indent = " " * (defined[exercise.name].body[0].col_offset)
        source = blank_function(source, exercise.name,
                                f'{indent}raise NotImplementedError("exercise: {exercise.name} ({exercise.implements})")\n')
        for twin, body in exercise.twins:
            if twin in functions_of_source(source):
                source = blank_function(source, twin, body)
    return source


def without_bodies(source: str, names: set[str]) -> ast.Module:
    """The module with the bodies of the top-level functions `names` replaced by `pass`."""
    tree = ast.parse(source)
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name in names:
            node.body = [ast.Pass()]
    return tree


def change_outside_exercises(student: str, reference: str, exercises: list[Exercise]) -> str | None:
    """What a student changed in a script besides the bodies of the set functions (None: nothing):
    an import-time hook, a patched helper, a changed test double would all be found here. Compared
    with the script as `make` wrote it, from the teacher's copy of the project."""
    names = {exercise.name for exercise in exercises}
    try:
        mine = without_bodies(student, names)
    except SyntaxError as error:
        return f"does not parse (line {error.lineno}: {error.msg})"
    theirs = without_bodies(student_source(reference, exercises), names)
    if ast.dump(mine) == ast.dump(theirs):
        return None
    for ours, given in zip(theirs.body, mine.body):
        if ast.dump(ours) != ast.dump(given):
            what = getattr(given, "name", type(given).__name__)
            return f"changed outside the exercise bodies, at line {given.lineno} ({what})"
    return "changed outside the exercise bodies (top-level statements added or removed)"


def student_readme(exercises: list[Exercise], out: str) -> str:
    """The copy's README: what to write and where, how to test it, how it is graded."""
    rows = []
    for exercise in exercises:
        where = [f"{script}:{functions_of(os.path.join(out, script))[exercise.name].lineno}"
                 for script in scripts_defining(exercise.name, out)]
        rows.append(f"| `{exercise.name}` | {', '.join(where)} | {exercise.implements} |")
    both = [e.name for e in exercises if len(scripts_defining(e.name, out)) == 2]
    first = exercises[0].name
    return f"""# Your assignment

Write the body of each function below. Each keeps its signature and its docstring, which gives the
equation; the body now raises `NotImplementedError`.

| function | where | implements |
| --- | --- | --- |
{chr(10).join(rows)}

{"Write " + ", ".join(f"`{n}`" for n in both) + " in both scripts: each script holds its whole algorithm, so that a reader opens one file and sees all of it, and each script's tests and training run use its own copy." if both else ""}

Change nothing but these bodies: grading compares the rest of both scripts with the copy you were
given, and a change elsewhere fails.

## Testing your work

    pip install -r requirements.txt
    pytest -k {first}             # the hand-value tests of one function, in both scripts
    pytest tests/test_units.py    # every step's tests

A failing test names its script in brackets (`[maddpg]`, `[maddpg_ps]`) and shows the assertion.

## Grading

Your teacher runs `python classroom/assign.py grade` on your folder with the project's own tests
(edits to the tests here do not count): each test in its own process with a time limit (120 s by
default), then, if every function passes, one short training run per script that must learn
simple_spread better than random actions (one to two minutes each on a laptop).

## Implementation details

The comments name departures from the original code (D1-D7) and choices where the paper is open
(I1-I8): they are explained in [docs/implementation.md](docs/implementation.md).
"""


def cmd_make(names: list[str], out: str) -> None:
    exercises = check_names(names)
    check_out(out)
    copy_project(out)
    for script in SCRIPTS:
        path = os.path.join(out, script)
        with open(path) as f:
            source = student_source(f.read(), exercises)
        with open(path, "w") as f:
            f.write(source)
    with open(os.path.join(out, "README.md"), "w") as f:
        f.write(student_readme(exercises, out))
    with open(os.path.join(out, "assignment.json"), "w") as f:
        json.dump({"functions": [exercise.name for exercise in exercises]}, f, indent=2)
    print(f"wrote a student copy to {out}: {', '.join(e.name for e in exercises)} to write; "
          f"grade it with: python classroom/assign.py grade {out}")


VERBOSE = False  # grade --verbose: a failing test's whole pytest output


def run_pytest(directory: str, node: str, timeout: float) -> tuple[bool, str]:
    """One pytest node id against `directory`'s code, in its own process: whether it passed, and
    what failed and why."""
    command = [sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "no:cacheprovider", node]
    # COLUMNS: pytest cuts its summary lines (the failure's reason) to the terminal's width
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONDONTWRITEBYTECODE": "1", "COLUMNS": "400"}
    try:
        result = subprocess.run(command, cwd=directory, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return False, f"timed out after {timeout:.0f} s"
    lines = result.stdout.strip().splitlines() or ["no output"]
    if result.returncode == 0:
        return True, lines[-1]
    if VERBOSE:
        print(f"---- {node}\n{result.stdout}{result.stderr}---- end of {node}", flush=True)
    # which test failed, for which script (its parameter), and why: pytest's short summary (-ra),
    # else the first error line, else its last line
    failed = [line[len("FAILED "):] for line in lines if line.startswith(("FAILED ", "ERROR "))]
    errors = [line[2:].strip() for line in lines if line.startswith("E ")]
    return False, "; ".join(failed) if failed else errors[0] if errors else lines[-1]


def cmd_grade(directory: str, training: bool, test_seconds: float = TEST_SECONDS,
              training_seconds: float = LEARNING_SECONDS, functions: list[str] | None = None) -> int:
    """Grade a copy. `functions` (the teacher's --functions) decides what is graded; without it the
    copy's assignment.json does, which a student can edit: the line before the table says so."""
    if not os.path.isdir(directory):
        raise KitError(f"{directory!r} does not exist or is not a folder; give the student copy's folder")
    if functions:
        exercises = check_names(functions)
    else:
        path = os.path.join(directory, "assignment.json")
        if not os.path.isfile(path):
            raise KitError(f"{directory!r} has no assignment.json; make one with: python classroom/assign.py make, "
                           "or name the functions with --functions")
        try:
            with open(path) as f:
                exercises = check_names(json.load(f)["functions"])
        except (ValueError, KeyError, TypeError):
            raise KitError(f"{path} is not an assignment (a JSON object with a list of functions)") from None
        print(f"grading the functions that {path} lists ({', '.join(e.name for e in exercises)}); "
              "--functions makes your list decide", flush=True)
    changes = {}
    for script in SCRIPTS:
        try:
            with open(os.path.join(directory, script)) as f:
                student = f.read()
        except OSError as error:
            changes[script] = f"cannot be read: {error.strerror}"
            continue
        with open(os.path.join(ROOT, script)) as f:
            change = change_outside_exercises(student, f.read(), exercises)
        if change is not None:
            changes[script] = change
    with tempfile.TemporaryDirectory() as grading:
        copy_project(grading, scripts_from=directory)  # the project's own tests: edits to the copy's do not count
        return grade_in(grading, exercises, training, test_seconds, training_seconds, changes)


def grade_in(directory: str, exercises: list[Exercise], training: bool, test_seconds: float = TEST_SECONDS,
             training_seconds: float = LEARNING_SECONDS, changes: dict[str, str] | None = None) -> int:
    rows, all_passed = [], True
    for script in SCRIPTS:  # a script changed outside the exercises fails, whatever its tests say
        change = (changes or {}).get(script)
        rows.append((f"{script}: only the exercises changed", "0/1" if change else "1/1", "FAIL" if change else "pass",
                     [change] if change else []))
        all_passed &= change is None
    for exercise in exercises:
        results = [run_pytest(directory, node, test_seconds) for node in exercise.tests]
        passed = sum(ok for ok, _ in results)
        failures = [detail if "::" in detail else f"{node.split('::')[-1]}: {detail}"
                    for node, (ok, detail) in zip(exercise.tests, results) if not ok]
        rows.append((exercise.name, f"{passed}/{len(results)}", "pass" if passed == len(results) else "FAIL", failures))
        all_passed &= passed == len(results)
    if training and not all_passed:  # a run of a function that fails its tests would only cost minutes
        rows.append(("training runs", "-", "skipped", ["a function above fails its tests: the training runs would "
                                                      "only use it"]))
    elif training:
        scripts = sorted({script for exercise in exercises for script in scripts_defining(exercise.name)})
        for script in scripts:
            ok, detail = run_pytest(directory, f"tests/test_learning.py::test_trained_policy_beats_random[{script}]",
                                    training_seconds)
            rows.append((f"training run: {script} learns", "1/1" if ok else "0/1", "pass" if ok else "FAIL",
                         [] if ok else [detail]))
            all_passed &= ok
    print(f"{'function':40s} {'tests':7s} verdict")
    for name, score, verdict, failures in rows:
        print(f"{name:40s} {score:7s} {verdict}")
        for failure in failures:
            print(f"    {failure}")
    print("all passed" if all_passed else "not all passed")
    return 0 if all_passed else 1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="action", required=True)
    sub.add_parser("list", help="the functions that can be set as exercises")
    make = sub.add_parser("make", help="write a student copy with the chosen functions blanked")
    make.add_argument("--functions", nargs="+", required=True, help="names from `list`")
    make.add_argument("--out", required=True, help="a new folder for the student copy")
    grade = sub.add_parser("grade", help="grade a student copy")
    grade.add_argument("directory")
    grade.add_argument("--skip-training", action="store_true", help="only the functions' tests, not the training run")
    grade.add_argument("--verbose", action="store_true", help="print each failing test's whole pytest output")
    grade.add_argument("--functions", nargs="+", default=None,
                       help="the functions to grade (the teacher's record); without it, the copy's assignment.json")
    grade.add_argument("--test-seconds", type=float, default=TEST_SECONDS,
                       help=f"time limit of each test, in its own process (default {TEST_SECONDS:.0f}; "
                            "ASSIGN_TEST_SECONDS sets the default)")
    grade.add_argument("--training-seconds", type=float, default=LEARNING_SECONDS,
                       help=f"time limit of each training run (default {LEARNING_SECONDS:.0f}); the training runs are "
                            "skipped when a function fails its tests")
    args = parser.parse_args()
    try:
        if args.action == "list":
            cmd_list()
        elif args.action == "make":
            cmd_make(args.functions, args.out)
        else:
            global VERBOSE
            VERBOSE = args.verbose
            for flag, value in (("--test-seconds", args.test_seconds), ("--training-seconds", args.training_seconds)):
                if not value > 0:
                    raise KitError(f"{flag} must be > 0, got {value}")
            sys.exit(cmd_grade(args.directory, not args.skip_training, args.test_seconds, args.training_seconds,
                               args.functions))
    except KitError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
