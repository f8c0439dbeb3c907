"""The assignment kit: set the algorithm's steps as exercises, and grade a student's copy.

    python classroom/assign.py list                                   # the functions that can be set
    python classroom/assign.py list --tests                           # the tests that grade each, what each checks
    python classroom/assign.py make --functions critic_target soft_update_ --out DIR --points critic_target=3 learning=2
                                                                      # also writes DIR.teacher.json, the teacher's
    python classroom/assign.py grade DIR --manifest DIR.teacher.json  # tests of the set functions, then learning
    python classroom/assign.py grade DIR --manifest DIR.teacher.json --json results.json   # Gradescope's format
    python classroom/assign.py grade --submissions FOLDER --manifest DIR.teacher.json --jobs 2 --csv scores.csv
                                                                      # a class: each subfolder one copy, a row each

`make` writes a copy of the project into DIR in which each chosen function keeps its signature and
docstring (with its equation) and its body is `raise NotImplementedError("exercise: ...")`, in
maddpg.py and maddpg_ps.py alike, so that the sibling file does not hold the answer. DIR/assignment.json
records what was set; the teacher manifest (DIR.teacher.json next to DIR, or --manifest PATH) records
it for the teacher, with each part's points (1 unless --points) and the sha256 of every file make
wrote. `grade` runs the project's own hand-value tests of each set function against DIR's two
scripts (in a fresh folder: edits to DIR's tests do not count), each test in its own process with
a time limit, then one short training run per script that must still learn (tests/test_learning.py),
and prints a score table; it exits 0 only when all pass (for a class: in every copy; a bad folder
is its own row). A function scores its points times the share of its tests passed; learning, its
points times the share of training runs that learn; nothing scores when a script changed outside
the exercise bodies. `make --core` sets only the paper's part of share_within_class_ (its soft
update): noise, aligned critic columns and shared optimizer state are given in the copy (a helper
that calls the student's update back), and their tests are not graded."""

from __future__ import annotations

import argparse
import ast
import csv
import hashlib
import io
import json
import math
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Callable, NoReturn

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = ("maddpg.py", "maddpg_ps.py")
# what a student copy holds: the project without its results, benchmarks and history
COPIED = (
    "maddpg.py",
    "maddpg_ps.py",
    "mpe_utils.py",
    "requirements.txt",
    "pytest.ini",
    "tests",
    "classroom",
    "docs/implementation.md",
)  # the departures (Dn) and choices (In) that the scripts' comments name
# tests of what a copy does not hold (benchmarks/): left out, so that any pytest command works in a copy
NOT_COPIED_TESTS = (
    "test_peers.py",
    "test_speed.py",
    "test_sweep.py",
    "test_sweep_ray.py",
    "test_sweep_faults.py",
    "test_numerics.py",
    "test_classroom.py",
)  # the kit's own tests hold answers (a soft update, a near critic_target)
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
    # make --core: the tests of the paper's part alone (the others test what the copy then gives), what
    # the student writes, the lines the body starts with (they hand the parts beyond the paper to
    # `helper`, which calls the exercise back for the paper's part) and what they give, for the README
    core: tuple[str, ...] = ()
    core_implements: str = ""
    given: str = ""
    helper: str = ""
    given_parts: str = ""


ACT_NUMPY_THROUGH_THE_EXERCISE = """    hidden = obs[:, None, :]
    for depth, (weight, bias) in enumerate(weights):
        hidden = hidden @ weight + bias
        if depth < len(weights) - 1:
            hidden = np.maximum(hidden, 0.0)
    # the student copy acts through the exercise (the reference's numpy sampler is not in it)
    logits = torch.from_numpy(np.ascontiguousarray(hidden[:, 0, :], dtype=np.float32))
    return gumbel_softmax_sample(logits, action_parts, noise=rng is not None).numpy()
"""


# make --core share_within_class_: the student writes the paper's update; noise, aligned critic columns
# and shared optimizer state (beyond the paper) are given, in a helper that builds what the sender
# transmits to each receiver and lets the student's update move the receiver toward it
SHARE_GIVEN = """    if noise_std > 0 or critic_columns is not None or optimizers is not None:  # given (make --core): keep this if
        return share_within_class_extras_(networks, indices, source, share_nets, alpha, noise_std, rng, critic_columns,
                                          optimizers)
"""
SHARE_EXTRAS = """@torch.no_grad()
def share_within_class_extras_(networks: dict[str, list[nn.Module]], indices: list[int], source: int,
                               share_nets: tuple[str, ...], alpha: float, noise_std: float, rng: np.random.Generator,
                               critic_columns: Optional[Callable[[int, int], torch.Tensor]],
                               optimizers: Optional[dict[str, list[torch.optim.Optimizer]]]) -> None:
    \"\"\"Given (make --core): the parts of a share beyond the paper, around your update. For each
    network in share_nets and each receiver k: the receiver's Adam moments move like its parameters
    (--share-optimizer-state, I6: share_adam_moments_), and what the sender transmits is built as a
    network of its own, a shared critic's first-layer columns reordered for k's slot (--critic-slots
    aligned, I8), then noise eps ~ N(0, noise_std^2) added (--share-noise). share_within_class_, the
    paper's update alone, then moves k toward it.\"\"\"
    import copy

    for kind in share_nets:
        for k in indices:
            if k == source:
                continue
            receiving, sending = list(networks[kind][k].parameters()), list(networks[kind][source].parameters())
            columns = critic_columns(source, k) if critic_columns is not None and kind.endswith("critic") else None
            if optimizers is not None and kind in optimizers:
                share_adam_moments_(optimizers[kind][k], receiving, optimizers[kind][source], sending, alpha, columns)
            sent = copy.deepcopy(networks[kind][source])
            for position, parameter in enumerate(sent.parameters()):
                if position == 0 and columns is not None:
                    parameter.copy_(parameter[:, columns])  # the first Linear's weight
                if noise_std > 0:
                    noise = rng.standard_normal(parameter.shape, dtype=np.float32) * noise_std
                    parameter.add_(torch.from_numpy(noise).to(parameter.device))
            share_within_class_({kind: [networks[kind][k], sent]}, [0, 1], 1, (kind,), alpha, 0.0, rng)  # yours
"""


EXERCISES = [
    Exercise(
        "gumbel_softmax_sample",
        "MADDPG [L5]: a = softmax(logits - log(-log u)), per action part",
        # the distribution and the gradient, not the draws: F.gumbel_softmax per part is right too (the
        # reference's own stream, which the fingerprint pins, is test_gumbel_softmax_matches_the_formula_...)
        (
            "tests/test_units.py::test_gumbel_softmax_has_the_distribution_of_the_formula_per_part",
            "tests/test_units.py::test_gumbel_softmax_gradient_is_the_softmax_jacobian_per_part",
        ),
        twins=(("act_numpy", ACT_NUMPY_THROUGH_THE_EXERCISE),),
    ),
    Exercise(
        "critic_target",
        "MADDPG [L11], Eq. (6): y = r_i + gamma * Q'_i(x', a')",
        (
            "tests/test_units.py::test_critic_target_hand_values",
            "tests/test_units.py::test_critic_target_other_values_drawn_now",
        ),
    ),
    Exercise(
        "critic_loss",
        "MADDPG [L12], Eq. (5): mean((Q_i(x, a) - y)^2)",
        (
            "tests/test_units.py::test_critic_loss_is_mean_squared_error_without_half",
            "tests/test_units.py::test_critic_loss_other_values_drawn_now",
        ),
    ),
    Exercise(
        "actor_loss",
        "MADDPG [L13], Eq. (4): -mean(Q_i(x, a_1..mu_i(o_i)..a_N)) + c * mean(logits^2)",
        ("tests/test_units.py::test_actor_loss_hand_values", "tests/test_units.py::test_actor_loss_other_values_drawn_now"),
    ),
    Exercise(
        "replace_agent_action",
        "MADDPG [L13]: agent i's action from its policy, the others' from D",
        (
            "tests/test_units.py::test_replace_agent_action_changes_only_agent_i_and_carries_its_gradient",
            "tests/test_units.py::test_replace_agent_action_other_layouts_drawn_now",
        ),
    ),
    Exercise(
        "clip_grad_norm_per_tensor_",
        "openai/maddpg: tf.clip_by_norm on every gradient tensor",
        (
            "tests/test_units.py::test_clip_is_per_tensor_like_tf_clip_by_norm",
            "tests/test_units.py::test_clip_scales_each_tensor_to_its_own_norm",
        ),
    ),
    Exercise(
        "soft_update_",
        "MADDPG [L15]: theta' <- tau theta + (1 - tau) theta'",
        ("tests/test_units.py::test_soft_update_hand_values", "tests/test_units.py::test_soft_update_other_tau_drawn_now"),
    ),
    Exercise(
        "policy_evolution",
        "MADDPG [L9]-[L15]; MADDPG-PS [Alg1 L7]-[Alg1 L16]: draw, update, share",
        # each script's half its own line, and the default path the card's command runs (issue 28)
        (
            "tests/test_policy_evolution.py::test_maddpg_updates_every_agent_once_in_order",
            "tests/test_policy_evolution.py::test_maddpg_ps_draws_one_agent_updates_it_and_shares_it",
            "tests/test_policy_evolution.py::test_maddpg_ps_on_its_defaults_draws_updates_and_shares_what_the_card_runs",
            "tests/test_policy_evolution.py::test_maddpg_ps_auto_critic_slots_share_as_the_reward_decides",
        ),
    ),
    Exercise(
        "shares_due",
        "MADDPG-PS [Alg1 L12]: shares due, the remainder carried (I3, I4)",
        (
            "tests/test_ps.py::test_shares_due_counts_intervals_and_carries_the_remainder",
            "tests/test_ps.py::test_any_interval_is_kept_on_average",
        ),
    ),
    Exercise(
        "share_interval",
        "MADDPG-PS [Alg1 L12]: the interval's schedule (I4)",
        (
            "tests/test_ps.py::test_share_interval_schedule",
            "tests/test_ps.py::test_linear_schedule_ramps_from_one_share_per_evolution_to_two",
        ),
    ),
    Exercise(
        "share_within_class_",
        "MADDPG-PS [Alg1 L13]-[Alg1 L15]: theta_k <- a theta_i + (1 - a) theta_k",
        (
            "tests/test_ps.py::test_alpha_one_copies_within_the_class_only",
            "tests/test_ps.py::test_alpha_zero_changes_nothing",
            "tests/test_ps.py::test_soft_sharing_hand_values",
            "tests/test_ps.py::test_share_nets_actor_leaves_the_critics_alone",
            "tests/test_ps.py::test_share_noise_is_added_to_what_each_agent_receives",
            "tests/test_ps.py::test_share_noise_is_part_of_what_is_sent_so_alpha_scales_it",
            "tests/test_ps.py::test_two_soft_shares_leave_a_squared_gap",
            "tests/test_ps.py::test_aligned_critic_columns_swap_the_two_agents_slots",
            "tests/test_ps.py::test_shared_optimizer_state_moves_like_the_parameters",
            "tests/test_ps.py::test_repeated_shares_move_each_listed_network_geometrically",
        ),
        core=(
            "tests/test_ps.py::test_alpha_one_copies_within_the_class_only",
            "tests/test_ps.py::test_alpha_zero_changes_nothing",
            "tests/test_ps.py::test_soft_sharing_hand_values",
            "tests/test_ps.py::test_share_nets_actor_leaves_the_critics_alone",
            "tests/test_ps.py::test_two_soft_shares_leave_a_squared_gap",
            "tests/test_ps.py::test_repeated_shares_move_each_listed_network_geometrically",
        ),
        core_implements="MADDPG-PS [Alg1 L13]-[Alg1 L15], the paper's update alone: theta_k <- a theta_i + "
        "(1 - a) theta_k for each network in share_nets",
        given=SHARE_GIVEN,
        helper=SHARE_EXTRAS,
        given_parts="the share noise (--share-noise), the aligned critic columns (--critic-slots aligned) and "
        "the shared optimizer state (--share-optimizer-state)",
    ),
]
BY_NAME = {exercise.name: exercise for exercise in EXERCISES}


class KitError(ValueError):
    """Bad input: one line, exit status 2."""


LEARNING = "learning"  # the training runs' line in the score, with points of its own (make --points learning=2)


@dataclass
class Assignment:
    """What is graded and how much each part counts: the teacher's record (make's manifest), or,
    without one, the teacher's --functions or the copy's assignment.json at 1 point a part."""

    exercises: list[Exercise]
    points: dict[str, float] = field(default_factory=dict)  # function name, or LEARNING: its points (default 1)
    core: bool = False  # make --core: the paper's part of each function that has one, the rest given
    visibility: dict[str, str] = field(default_factory=dict)  # make --visibility: Gradescope's, per part

    def points_of(self, name: str) -> float:
        return self.points.get(name, 1.0)

    def tests_of(self, exercise: Exercise) -> tuple[str, ...]:
        return exercise.core if self.core and exercise.core else exercise.tests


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
    keep_until = (
        first_body.end_lineno
        if isinstance(first_body, ast.Expr)
        and isinstance(getattr(first_body, "value", None), ast.Constant)
        and isinstance(first_body.value.value, str)
        else node.body[0].lineno - 1
    )
    return "".join(lines[:keep_until]) + body + "".join(lines[node.end_lineno :])


def functions_of_source(source: str) -> dict[str, ast.FunctionDef]:
    return {node.name: node for node in ast.parse(source).body if isinstance(node, ast.FunctionDef)}


def check_names(names: list[str]) -> list[Exercise]:
    unknown = [name for name in names if name not in BY_NAME]
    if unknown or not names:
        raise KitError(f"unknown exercise {' '.join(unknown) or '(none given)'}; choose among: {', '.join(BY_NAME)}")
    return [BY_NAME[name] for name in dict.fromkeys(names)]


def check_core(exercises: list[Exercise], core: bool) -> bool:
    if core and not any(exercise.core for exercise in exercises):
        having = ", ".join(e.name for e in EXERCISES if e.core)
        raise KitError(f"--core sets the paper's part of a function that has one ({having}); none is among --functions")
    return core


def cmd_list(tests: bool = False) -> None:
    if tests:
        return list_tests()
    print(f"{'function':30s} {'where':36s} {'implements':80s} tests")
    for exercise in EXERCISES:
        print(
            f"{exercise.name:30s} {', '.join(places_of(exercise.name)):36s} {exercise.implements:80s} "
            f"{' '.join(exercise.tests)}"
        )


def places_of(name: str, root: str = ROOT) -> list[str]:
    return [f"{script}:{functions_of(os.path.join(root, script))[name].lineno}" for script in scripts_defining(name, root)]


def reference_lines(name: str) -> list[str]:
    """The lines of the reference bodies of `name` (after the docstring) that say something: what
    list --tests must never print."""
    lines = []
    for script in scripts_defining(name):
        with open(os.path.join(ROOT, script)) as f:
            source = f.read().splitlines()
        node = functions_of(os.path.join(ROOT, script))[name]
        first = node.body[1] if len(node.body) > 1 and ast.get_docstring(node) is not None else node.body[0]
        lines += [
            line.strip()
            for line in source[first.lineno - 1 : node.end_lineno]
            if len(line.strip()) >= 12 and not line.strip().startswith("#")
        ]
    return lines


def tests_of_node(node: str) -> list[tuple[str, str]]:
    """(node id, what it checks) of each test that a pytest node id names (a file: each of its
    tests): the first paragraph of its docstring, else its first assertion."""
    path, _, name = node.partition("::")
    try:
        with open(os.path.join(ROOT, path)) as f:
            source = f.read()
    except OSError as error:
        raise KitError(f"cannot read {path}: {error.strerror}") from None
    found = []
    for function in ast.parse(source).body:
        if (
            not isinstance(function, ast.FunctionDef)
            or not function.name.startswith("test_")
            or name not in ("", function.name)
        ):
            continue
        docstring = ast.get_docstring(function)
        if docstring:
            what = " ".join(docstring.split("\n\n")[0].split())
        else:
            check = next((n for n in ast.walk(function) if isinstance(n, ast.Assert)), None)
            what = f"checks: {ast.get_source_segment(source, check).splitlines()[0]}" if check else ""
        found.append((f"{path}::{function.name}", what))
    return found


def list_tests() -> None:
    """list --tests: for each function, the tests that grade it and what each checks; never a line
    of a reference body (a test's description that quotes one is left out)."""
    answers = [line for exercise in EXERCISES for line in reference_lines(exercise.name)]
    for exercise in EXERCISES:
        print(f"{exercise.name}  {', '.join(places_of(exercise.name))}  {exercise.implements}")
        for node in exercise.tests:
            beyond = (
                "  (beyond the paper: not graded under make --core)" if exercise.core and node not in exercise.core else ""
            )
            for test, what in tests_of_node(node):
                if any(answer in what for answer in answers):
                    what = "(what it checks would quote the answer; see the test)"
                print(f"    {test}{beyond}\n        {what}")


def check_out(out: str, create: bool = True) -> None:
    """--out must be a new or empty folder outside the project (a copy inside it would copy itself)."""
    real, root = os.path.realpath(out), os.path.realpath(ROOT)
    if real == root or real.startswith(root + os.sep):
        raise KitError(f"--out {out!r} is inside the project ({root}); name a folder outside it")
    if os.path.exists(out) and not os.path.isdir(out):
        raise KitError(f"--out {out!r} is a file; name a new folder")
    if os.path.isdir(out) and os.listdir(out):
        raise KitError(f"--out {out!r} exists and is not empty; name a new folder")
    if not create:
        return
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


def student_source(source: str, exercises: list[Exercise], core: bool = False) -> str:
    """A script as a student copy holds it: each set function's body raises NotImplementedError,
    and its twins (which would give the answer away) call the exercise. With `core`, a function
    that has a paper's part starts with the given lines, and its helper follows it."""
    for exercise in exercises:
        defined = functions_of_source(source)
        if exercise.name not in defined:
            continue
        cored = core and bool(exercise.core)
        indent = " " * (defined[exercise.name].body[0].col_offset)
        implements = exercise.core_implements if cored else exercise.implements
        body = f'{indent}raise NotImplementedError("exercise: {exercise.name} ({implements})")\n'
        source = blank_function(source, exercise.name, (exercise.given if cored else "") + body)
        if cored:
            lines = source.splitlines(keepends=True)
            end = functions_of_source(source)[exercise.name].end_lineno
            source = "".join(lines[:end]) + "\n\n" + exercise.helper + "".join(lines[end:])
        for twin, body in exercise.twins:
            if twin in functions_of_source(source):
                source = blank_function(source, twin, body)
    return source


def without_bodies(source: str, names: set[str], given: set[str] = frozenset()) -> ast.Module:
    """The module with the bodies of the top-level functions `names` replaced by `pass`; those in
    `given` (make --core) keep the statement after their docstring, the given lines."""
    tree = ast.parse(source)
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name in names:
            kept = node.body[1:] if ast.get_docstring(node) is not None else node.body
            node.body = [*(kept[:1] if node.name in given else []), ast.Pass()]
    return tree


def change_outside_exercises(student: str, reference: str, exercises: list[Exercise], core: bool = False) -> str | None:
    """What a student changed in a script besides the bodies of the set functions (None: nothing):
    an import-time hook, a patched helper, a changed test double, the given lines of a make --core
    exercise would all be found here. Compared with the script as `make` wrote it, from the
    teacher's copy of the project."""
    names = {exercise.name for exercise in exercises}
    given = {exercise.name for exercise in exercises if core and exercise.core}
    try:
        mine = without_bodies(student, names, given)
    except SyntaxError as error:
        return f"does not parse (line {error.lineno}: {error.msg})"
    theirs = without_bodies(student_source(reference, exercises, core), names, given)
    if ast.dump(mine) == ast.dump(theirs):
        return None
    for ours, yours in zip(theirs.body, mine.body):
        if ast.dump(ours) != ast.dump(yours):
            what = getattr(yours, "name", type(yours).__name__)
            if (
                what in given
                and what == getattr(ours, "name", None)
                and ast.dump(ours.body[-1]) == ast.dump(yours.body[-1])
                and ast.dump(ours.args) == ast.dump(yours.args)
            ):
                return f"the given first lines of {what} (make --core) changed, at line {yours.lineno}; keep them"
            return f"changed outside the exercise bodies, at line {yours.lineno} ({what})"
    return "changed outside the exercise bodies (top-level statements added or removed)"


# What an answer's body may reach: torch, numpy and math, its arguments and the script's own functions
# and classes. Not the interpreter or the machine (imports of anything else, the script's other modules,
# os/sys/gc and their like as attributes, eval/exec/open/getattr, dunder and private attributes): every
# way found to forge a pass from inside the test process goes through one of them (docs/teaching.md).
ANSWER_MODULES = {"torch", "np", "numpy", "nn", "F", "math", "functools", "itertools", "time"}
IMPORTABLE = {"math", "numpy", "torch", "torch.nn", "torch.nn.functional", "torch.distributions", "itertools", "functools"}
REACHING_NAMES = {
    "__import__", "eval", "exec", "compile", "open", "globals", "locals", "vars", "getattr", "setattr", "delattr",
    "breakpoint", "input", "exit", "quit", "help", "memoryview", "__builtins__", "__loader__", "__spec__", "type",
}  # fmt: skip
REACHING_ATTRIBUTES = {
    "os", "sys", "gc", "builtins", "importlib", "inspect", "subprocess", "signal", "ctypes", "resource", "shutil",
    "socket", "pathlib", "threading", "multiprocessing", "pickle", "marshal", "types", "runpy", "mmap", "atexit",
    "faulthandler", "traceback", "tempfile", "glob", "io", "testing", "cpp_extension", "ops", "library", "hub", "jit", "load",
    "save", "fromfile", "tofile", "lib", "ctypeslib", "f2py", "distributed", "package", "compiler",
}  # fmt: skip


def reaches_outside(source: str, exercises: list[Exercise]) -> str | None:
    """Where an exercise body in `source` reaches beyond what an answer needs (ANSWER_MODULES, its
    arguments, the script's own functions), as one line naming the function, the line and what; None
    when none does."""
    tree = ast.parse(source)
    modules = set()  # the script's top-level names bound to modules, beyond the answer's
    for node in tree.body:
        if isinstance(node, ast.Import):
            modules |= {(alias.asname or alias.name).split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom):  # `from mpe_utils import ConfigError`: a module's part
            modules |= {alias.asname or alias.name for alias in node.names}
    modules -= ANSWER_MODULES
    names = {exercise.name for exercise in exercises}
    for function in tree.body:
        if not (isinstance(function, ast.FunctionDef) and function.name in names):
            continue
        body = function.body[1:] if ast.get_docstring(function) is not None else function.body
        for node in (inner for statement in body for inner in ast.walk(statement)):
            what = None
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                imported = [node.module or ""] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
                outside = [name for name in imported if name not in IMPORTABLE]
                what = f"import {outside[0]}" if outside else None
            elif isinstance(node, (ast.Global, ast.Nonlocal)):
                what = f"{type(node).__name__.lower()} {', '.join(node.names)}"
            elif isinstance(node, ast.ClassDef):  # an object of its own could answer any comparison
                what = f"class {node.name}"
            elif isinstance(node, ast.Name) and (node.id in REACHING_NAMES or node.id in modules):
                what = node.id
            elif isinstance(node, ast.Attribute) and (
                node.attr in REACHING_ATTRIBUTES or (node.attr.startswith("_") and not node.attr.startswith("_foreach_"))
            ):
                what = f".{node.attr}"
            elif isinstance(node, (ast.Assign, ast.AugAssign, ast.AnnAssign, ast.Delete)):
                targets = node.targets if isinstance(node, (ast.Assign, ast.Delete)) else [node.target]
                for target in (inner for t in targets for inner in ast.walk(t)):
                    if isinstance(target, ast.Attribute):
                        root = target.value
                        while isinstance(root, (ast.Attribute, ast.Subscript)):
                            root = root.value
                        if isinstance(root, ast.Name) and (root.id in ANSWER_MODULES or root.id in modules):
                            what = f"an assignment to {ast.unparse(target)}"
            if what is not None:
                return (
                    f"{function.name} reaches beyond what an answer needs at line {node.lineno} ({what}): an answer uses "
                    "torch, numpy, math, its arguments and the script's own functions"
                )
    return None


def student_readme(exercises: list[Exercise], out: str, core: bool = False, visibility: dict | None = None) -> str:
    """The copy's README: what to write and where, how to test it, how it is graded."""
    rows, given = [], []
    for exercise in exercises:
        cored = core and bool(exercise.core)
        rows.append(
            f"| `{exercise.name}` | {', '.join(places_of(exercise.name, out))} | "
            f"{exercise.core_implements if cored else exercise.implements} |"
        )
        if cored:
            helper = functions_of_source(exercise.helper).popitem()[0]
            graded = ", ".join(f"`{node.split('::')[-1]}`" for node in exercise.core)
            given.append(
                f"`{exercise.name}`: write the paper's update only. The parts beyond the paper, "
                f"{exercise.given_parts}, are given: the `if` that starts the body hands them to "
                f"`{helper}` (just below it), which calls your function back for the update itself. "
                f"Keep that `if`. Graded by the tests of the paper's part: {graded}."
            )
    both = [e.name for e in exercises if len(scripts_defining(e.name, out)) == 2]
    commands = []
    for exercise in exercises:  # the graded tests by name: `-k NAME` would also select tests that are not graded
        tests = Assignment(exercises, core=core).tests_of(exercise)
        command = " ".join(tests)
        both_scripts = ", in both scripts" if len(scripts_defining(exercise.name, out)) == 2 else ""
        when = (visibility or {}).get(exercise.name, "visible")
        if when != "visible":  # Gradescope shows its result later: its tests are not named here
            commands.append(f"    # {exercise.name}: graded by tests whose results you see {when.replace('_', ' ')}")
            continue
        commands.append(f"    pytest {command}    # {exercise.name}'s tests, as graded{both_scripts}")
    return f"""# Your assignment

Write the body of each function below. Each keeps its signature and its docstring, which gives the
equation; the body now raises `NotImplementedError`.

| function | where | implements |
| --- | --- | --- |
{chr(10).join(rows)}

{"Write " + ", ".join(f"`{n}`" for n in both) + " in both scripts: each script holds its whole algorithm, so that a reader opens one file and sees all of it, and each script's tests and training run use its own copy." if both else ""}

{chr(10).join(given)}

Change nothing but these bodies: grading compares the rest of both scripts with the copy you were
given, and a change elsewhere fails. In a body, use torch, numpy (`np`), `math`, the arguments and
the script's own functions and classes: a body that imports anything else, reaches the interpreter
or the machine (`os`, `sys`, `gc`, `open`, `eval`, `exec`, `getattr`, `globals`, `type`), uses a
private or `__dunder__` attribute (torch's `_foreach_` functions are fine) or defines a class of
its own scores 0, and the grade names the line.

## Testing your work

    pip install -r requirements.txt
{chr(10).join(commands)}
    pytest tests/test_units.py tests/test_ps.py tests/test_policy_evolution.py    # every step's tests, graded or not

A failing test shows its assertion; a test that runs on both scripts also names the script in
brackets (`[maddpg]`, `[maddpg_ps]`), and a test of one script says which in its name
(`test_maddpg_ps_...`) or its file (`tests/test_ps.py`: maddpg_ps.py).

## Grading

Your teacher runs `python classroom/assign.py grade` on your folder with the project's own tests
(edits to the tests here do not count): each test in its own process with a time limit (120 s by
default), then, if every function passes, one short training run per script that must learn
simple_spread better than random actions (one to two minutes each on a laptop).

## Implementation details

The comments name departures from the original code (D1-D7) and choices where the paper is open
(I1-I8): they are explained in [docs/implementation.md](docs/implementation.md).
"""


def parse_points(specs: list[str], exercises: list[Exercise]) -> dict[str, float]:
    """make --points NAME=POINTS ...: every set function and the learning line, 1 point unless given."""
    names = [exercise.name for exercise in exercises]
    points = {name: 1.0 for name in [*names, LEARNING]}
    seen = set()
    for spec in specs:
        name, equals, value = spec.partition("=")
        if not equals:
            raise KitError(f"--points {spec}: write NAME=POINTS, NAME a function of --functions or {LEARNING}")
        if name not in points:
            raise KitError(f"--points {spec}: {name} is not among --functions ({' '.join(names)}) nor {LEARNING}")
        if name in seen:
            raise KitError(f"--points names {name} twice")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not (math.isfinite(number) and number >= 0):
            raise KitError(f"--points {spec}: the points must be a number >= 0")
        seen.add(name)
        points[name] = number
    return {name: int(value) if value == int(value) else value for name, value in points.items()}


VISIBILITIES = ("hidden", "after_due_date", "after_published", "visible")  # Gradescope's, per test


def parse_visibility(specs: list[str], exercises: list[Exercise]) -> dict[str, str]:
    """make --visibility NAME=WHEN ...: when the student sees a part's result on Gradescope (its
    default, `visible`, unless given)."""
    names = [exercise.name for exercise in exercises]
    visibility = {}
    for spec in specs:
        name, equals, when = spec.partition("=")
        if not equals or when not in VISIBILITIES:
            raise KitError(f"--visibility {spec}: write NAME=WHEN, WHEN one of {', '.join(VISIBILITIES)}")
        if name not in [*names, LEARNING]:
            raise KitError(f"--visibility {spec}: {name} is not among --functions ({' '.join(names)}) nor {LEARNING}")
        if name in visibility:
            raise KitError(f"--visibility names {name} twice")
        visibility[name] = when
    return visibility


def manifest_path_for(out: str, manifest: str | None) -> str:
    """Where make writes the teacher manifest: --manifest, else DIR.teacher.json next to DIR; never
    inside the copy (students get the copy) or the project, never over a file."""
    path = manifest or os.path.normpath(out) + ".teacher.json"
    real = os.path.realpath(path)
    for folder, what in ((out, "the copy"), (ROOT, "the project")):
        if real.startswith(os.path.realpath(folder) + os.sep):
            raise KitError(f"--manifest {path!r} is inside {what}; the manifest is the teacher's: name a path outside it")
    if os.path.exists(path):
        raise KitError(f"the manifest {path} exists; remove it or name another with --manifest")
    if not os.path.isdir(os.path.dirname(os.path.abspath(path))):
        raise KitError(f"--manifest {path!r}: its folder does not exist")
    return path


def sha256_of(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def files_of(directory: str) -> dict[str, str]:
    """Every file under `directory`, by its path relative to it: its sha256."""
    found = {}
    for folder, _, names in os.walk(directory):
        for name in names:
            path = os.path.join(folder, name)
            found[os.path.relpath(path, directory).replace(os.sep, "/")] = sha256_of(path)
    return dict(sorted(found.items()))


def write_atomically(path: str, text: str) -> None:
    """The whole file or none of it: written beside `path`, then renamed onto it."""
    temporary = f"{path}.{os.getpid()}.tmp"
    try:
        with open(temporary, "w", newline="") as f:
            f.write(text)
        os.replace(temporary, path)
    except OSError as error:
        if os.path.exists(temporary):
            os.remove(temporary)
        raise KitError(f"cannot write {path}: {error.strerror}") from None


def write_json_atomically(path: str, value: object) -> None:
    write_atomically(path, json.dumps(value, indent=2) + "\n")


def cmd_make(
    names: list[str],
    out: str,
    points_specs: list[str] | None = None,
    manifest: str | None = None,
    core: bool = False,
    visibility_specs: list[str] | None = None,
) -> None:
    exercises = check_names(names)
    core = check_core(exercises, core)
    points = parse_points(points_specs or [], exercises)
    visibility = parse_visibility(visibility_specs or [], exercises)
    check_out(out, create=False)
    manifest = manifest_path_for(out, manifest)
    autograder = autograder_path_for(manifest)
    check_out(out)
    try:
        copy_project(out)
        for script in SCRIPTS:
            path = os.path.join(out, script)
            with open(path) as f:
                source = student_source(f.read(), exercises, core)
            with open(path, "w") as f:
                f.write(source)
        with open(os.path.join(out, "README.md"), "w") as f:
            f.write(student_readme(exercises, out, core, visibility))
        with open(os.path.join(out, "assignment.json"), "w") as f:
            json.dump({"functions": [exercise.name for exercise in exercises], "core": core}, f, indent=2)
        # the teacher's record: what was set, what each part counts, and what make wrote
        record = {
            "copy": os.path.abspath(out),
            "functions": [e.name for e in exercises],
            "core": core,
            "points": points,
            **({"visibility": visibility} if visibility else {}),
            "scoring": SCORING,
            "files": files_of(out),
        }
        write_json_atomically(manifest, record)
        write_autograder(autograder, record)
    except (OSError, KitError) as error:  # nothing half-written: the folder was new or empty
        shutil.rmtree(out, ignore_errors=True)
        for path in (manifest, autograder):
            if os.path.exists(path):
                os.remove(path)
        raise KitError(f"cannot write the copy to {out}: {getattr(error, 'strerror', None) or error}") from None
    written = [f"{e.name} (the paper's part; the rest given)" if core and e.core else e.name for e in exercises]
    print(
        f"wrote a student copy to {out}: {', '.join(written)} to write; "
        f"the teacher manifest (functions, points, the files' sha256; keep it from the students) to {manifest}; "
        f"Gradescope's autograder (upload it as the assignment's autograder; it holds the reference) to {autograder}; "
        f"grade it with: python classroom/assign.py grade {out} --manifest {manifest}"
    )


def autograder_zip_of(manifest: str) -> str:
    """Gradescope's autograder zip, beside the manifest: hw1.teacher.json -> hw1.autograder.zip."""
    stem = manifest[: -len(".teacher.json")] if manifest.endswith(".teacher.json") else os.path.splitext(manifest)[0]
    return stem + ".autograder.zip"


def autograder_path_for(manifest: str) -> str:
    path = autograder_zip_of(manifest)
    if os.path.exists(path):
        raise KitError(f"the autograder {path} exists; remove it or name another manifest with --manifest")
    return path


SETUP_SH = """#!/usr/bin/env bash
# Gradescope runs this once, as root, when it builds the autograder's image (its Ubuntu base image):
# Python, util-linux's unshare (each graded test runs in namespaces of its own), the kit's pins.
set -euo pipefail
cd "$(dirname "$0")"
apt-get update -qq
apt-get install -y -qq python3 python3-venv python3-pip util-linux > /dev/null
python3 -m venv /autograder/kit-venv
# the CPU build of torch (else pip takes a CUDA build of several GB)
/autograder/kit-venv/bin/pip install -q torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
/autograder/kit-venv/bin/pip install -q -r requirements.txt
"""
RUN_AUTOGRADER = """#!/usr/bin/env bash
# Gradescope runs this for each submission: the upload is in $AUTOGRADER/submission (a copy, or a
# folder holding one), the grade goes to $AUTOGRADER/results/results.json. A run on your machine:
#   AUTOGRADER=/tmp/ag KIT_PYTHON=python KIT_GRADE_ARGS=--skip-training bash run_autograder
AUTOGRADER="${AUTOGRADER:-/autograder}"
PYTHON="${KIT_PYTHON:-$AUTOGRADER/kit-venv/bin/python}"
cd "$AUTOGRADER/source" || exit 1
mkdir -p "$AUTOGRADER/results"
# KIT_GRADE_ARGS: more of grade's flags (--skip-training, --test-seconds 300, --memory-mb 6000)
# shellcheck disable=SC2086
"$PYTHON" classroom/assign.py grade "$AUTOGRADER/submission" --manifest teacher.json \\
    --json "$AUTOGRADER/results/results.json" ${KIT_GRADE_ARGS:-}
status=$?
# 0 (all passed) and 1 (not all) are grades; 2 (not a copy) still wrote results.json with the reason
[ -f "$AUTOGRADER/results/results.json" ] && exit 0
exit "$status"
"""


def write_autograder(path: str, record: dict) -> None:
    """Gradescope's autograder zip: setup.sh and run_autograder at its top (Gradescope's format), the
    kit with the reference scripts and their tests, and the manifest as teacher.json."""
    import zipfile

    with tempfile.TemporaryDirectory(prefix="kit-autograder-") as staging:
        copy_project(staging)  # the kit (classroom/) comes with it
        with open(os.path.join(staging, "teacher.json"), "w") as f:
            json.dump(record, f, indent=2)
        partial = path + ".partial"
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
            for name, text in (("setup.sh", SETUP_SH), ("run_autograder", RUN_AUTOGRADER)):
                info = zipfile.ZipInfo(name)
                info.external_attr = 0o100755 << 16  # executable, as Gradescope runs them
                info.compress_type = zipfile.ZIP_DEFLATED
                archive.writestr(info, text)
            for folder, _, files in sorted(os.walk(staging)):
                for name in sorted(files):
                    full = os.path.join(folder, name)
                    archive.write(full, os.path.relpath(full, staging))
        os.replace(partial, path)


SCORING = (
    "a function scores its points times the share of its tests passed (2 of 3 tests: 2/3 of its points); "
    "learning, its points times the share of the training runs that learn; nothing, if a script changed "
    "outside the exercise bodies"
)


KIT_FILES = ("kit_verdict.py", "kit_launch.py")  # the grader's pytest plugin and the test's launcher
KIT_FOLDER = os.path.dirname(os.path.abspath(__file__))
MEMORY_MB = 4096  # grade --memory-mb: each test's address space (a training run needs about 1.5 GB)


@dataclass(frozen=True)
class Sandbox:
    """How each graded test is started: `prefix` before the launcher (unshare's namespaces), or none,
    and why not (a note the grade prints once)."""

    prefix: tuple[str, ...]
    note: str = ""
    hidden: tuple[str, ...] = ()  # beyond hidden_paths: the teacher's manifest and autograder zip


def sandbox_probe(prefix: list[str]) -> str:
    """'' when `prefix` starts the launcher in namespaces where a read-only folder cannot be written, a
    hidden one is empty and no other process is seen; else what went wrong."""
    with tempfile.TemporaryDirectory(prefix="kit-probe-") as probe:
        shown, hidden = os.path.join(probe, "shown"), os.path.join(probe, "hidden")
        os.makedirs(shown), os.makedirs(hidden)
        open(os.path.join(hidden, "reference"), "w").close()
        check = (
            "import os, sys\n"
            f"try:\n    open({os.path.join(shown, 'x')!r}, 'w')\n    sys.exit('a read-only folder was written')\n"
            "except OSError:\n    pass\n"
            f"assert not os.listdir({hidden!r}), 'a hidden folder shows its files'\n"
            "assert os.getppid() == 1, 'the launcher is not the first process of its namespace'\n"
            "assert sorted(int(p) for p in os.listdir('/proc') if p.isdigit()) == [1, os.getpid()], 'other processes seen'\n"
        )
        launcher = [sys.executable, os.path.join(KIT_FOLDER, "kit_launch.py"), "0", "--read-only", shown, "--hide", hidden]
        try:
            done = subprocess.run(
                [*prefix, *launcher, "--", sys.executable, "-c", check],
                capture_output=True,
                text=True,
                timeout=60,
                env={**os.environ, "KIT_VERDICT_FD": "-1"},
            )
        except (OSError, subprocess.TimeoutExpired) as error:
            return str(error)
        return "" if done.returncode == 0 else (done.stderr.strip().splitlines() or [f"exit status {done.returncode}"])[-1]


_SANDBOX: dict[bool, Sandbox] = {}


def sandbox(wanted: bool = True) -> Sandbox:
    """The namespaces each test runs in (Linux, with util-linux's unshare: as root, or as a user in a
    user namespace of their own), probed once; without them (macOS, a container that forbids them,
    grade --no-sandbox) the launcher alone, and a note that says what that leaves open."""
    if wanted not in _SANDBOX:
        if not wanted:
            reason = "grade --no-sandbox"
        elif not sys.platform.startswith("linux") or shutil.which("unshare") is None:
            reason = "it needs Linux's unshare (util-linux)"
        else:
            prefix = ["unshare", "--pid", "--fork", "--mount-proc", "--net"]
            if os.geteuid() != 0:
                prefix[1:1] = ["--user", "--map-root-user"]
            reason = sandbox_probe(prefix)
            if not reason:
                _SANDBOX[wanted] = Sandbox(tuple(prefix))
                return _SANDBOX[wanted]
            reason = f"unshare failed here: {reason}"
        _SANDBOX[wanted] = Sandbox(
            (),
            f"note: the tests run without a sandbox ({reason}): each still gets a fresh copy of the tests, its own "
            "process group and a memory cap, but an answer could signal the grader, write its test folder and read "
            'the reference on this machine; see docs/teaching.md, "What the kit protects against"',
        )
    return _SANDBOX[wanted]


def grading_sandbox(wanted: bool, manifest: str | None) -> Sandbox:
    """The sandbox of a grade, which also hides the teacher's manifest and the autograder zip beside
    it (it holds the reference): both often lie next to the copies."""
    box = sandbox(wanted)
    if not (manifest and box.prefix):
        return box
    teacher_files = [path for path in (manifest, autograder_zip_of(manifest)) if os.path.isfile(path)]
    return Sandbox(box.prefix, box.note, tuple(os.path.realpath(path) for path in teacher_files))


def hidden_paths(uploaded: str | None) -> list[str]:
    """What a test must not read: each entry of the grader's checkout (the reference bodies, its git
    history, the kit's own tests) except one that holds the interpreter (a venv inside the checkout),
    and the folder the copy was uploaded to (a class's other copies beside it)."""
    keep = {os.path.realpath(path) for path in (sys.prefix, sys.base_prefix, os.path.dirname(sys.executable))}
    hidden = []
    for name in sorted(os.listdir(ROOT)):
        path = os.path.realpath(os.path.join(ROOT, name))
        if not any(kept == path or kept.startswith(path + os.sep) for kept in keep):
            hidden.append(path)
    if uploaded is not None:
        hidden.append(os.path.realpath(uploaded))
        # make's files beside a copy it wrote (DIR.teacher.json, DIR.autograder.zip: the reference), by name
        stem = os.path.realpath(uploaded).rstrip(os.sep)
        hidden += [stem + suffix for suffix in (".teacher.json", ".autograder.zip") if os.path.isfile(stem + suffix)]
    return hidden


def set_writable(folder: str, writable: bool) -> None:
    """The fallback's read-only (no sandbox): no write bit on the test's copy (root ignores it)."""
    for path, _, files in os.walk(folder):
        os.chmod(path, 0o755 if writable else 0o555)
        for name in files:
            os.chmod(os.path.join(path, name), 0o644 if writable else 0o444)


def run_pytest(
    directory: str,
    node: str,
    timeout: float,
    verbose: bool = False,
    box: Sandbox = Sandbox(()),
    memory_mb: float = MEMORY_MB,
    uploaded: str | None = None,
) -> tuple[bool, str, str]:
    """One pytest node id against `directory`'s code, in its own process: whether it passed, what
    failed and why, and (verbose) its whole output. Passed means that the grader's plugin
    (kit_verdict.py) wrote this call's nonce with every test phase passed, not the exit status.

    Each test gets a fresh copy of `directory` (a test that rewrites a conftest changes only its
    own), read-only, and the launcher (kit_launch.py) in `box`'s namespaces, with a memory cap, in a
    process group of its own that is killed when the test ends."""
    nonce = secrets.token_hex(16)
    with tempfile.TemporaryDirectory(prefix="kit-test-") as fresh:
        copy, private, out, home = (os.path.join(fresh, name) for name in ("copy", "kit", "out", "home"))
        shutil.copytree(directory, copy)
        os.makedirs(private), os.makedirs(out), os.makedirs(home)
        for name in KIT_FILES:
            shutil.copy(os.path.join(KIT_FOLDER, name), private)
        verdict_path = os.path.join(out, "verdict.json")
        read_end, write_end = os.pipe()
        os.write(write_end, f"{nonce}\n{verdict_path}\n".encode())
        os.close(write_end)
        pytest_command = [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-n",
            "0",
            "-p",
            "no:cacheprovider",
            "-p",
            "kit_verdict",
            f"--basetemp={os.path.join(home, 'pytest')}",
            node,
        ]
        hides = [item for path in [*hidden_paths(uploaded), *box.hidden] for item in ("--hide", path)] if box.prefix else []
        command = [
            *box.prefix,
            sys.executable,
            os.path.join(private, "kit_launch.py"),
            str(int(memory_mb * 2**20)),
            "--read-only",
            copy,
            "--read-only",
            private,
            *hides,
            "--",
            *pytest_command,
        ]
        if not box.prefix:
            set_writable(copy, False), set_writable(private, False)
        # COLUMNS: pytest cuts its summary lines (the failure's reason) to the terminal's width; the
        # shell's working folders would name the project's
        env = {
            **{k: v for k, v in os.environ.items() if k not in ("PWD", "OLDPWD", "PYTHONPATH", "TMPDIR", "HOME")},
            "OMP_NUM_THREADS": "1",
            "PYTHONDONTWRITEBYTECODE": "1",
            "COLUMNS": "400",
            "PYTHONPATH": private,
            "KIT_VERDICT_FD": str(read_end),
            "HOME": home,
            "TMPDIR": home,
            "MPLCONFIGDIR": os.path.join(home, "matplotlib"),
        }
        with open(os.path.join(out, "stdout"), "w+") as stdout, open(os.path.join(out, "stderr"), "w+") as stderr:
            timed_out = False
            try:
                process = subprocess.Popen(
                    command,
                    cwd=copy,
                    stdout=stdout,
                    stderr=stderr,
                    text=True,
                    env=env,
                    pass_fds=(read_end,),
                    start_new_session=True,
                )
            finally:
                os.close(read_end)
            try:
                returncode = process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                timed_out = True
            finally:  # the test, and everything it started in its group, ends here
                try:
                    os.killpg(process.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
                process.wait()
            stdout.seek(0), stderr.seek(0)
            output, errors = stdout.read(), stderr.read()
        if not box.prefix:
            set_writable(copy, True), set_writable(private, True)
        if timed_out:
            return False, f"timed out after {timeout:.0f} s", ""
        try:
            with open(verdict_path) as f:
                verdict = json.load(f)
        except (OSError, ValueError):
            verdict = {}
    lines = output.strip().splitlines() or ["no output"]
    if verdict.get("nonce") == nonce and verdict.get("tampered"):
        return False, f"the code under test changed the grader's pytest ({', '.join(verdict['tampered'])})", ""
    if verdict.get("nonce") == nonce and verdict.get("passed"):
        return True, lines[-1], ""
    if verdict.get("nonce") != nonce:  # the process ended before pytest's report: an exit inside the code, a crash
        lines.append(
            f"the test process ended (exit status {returncode}) without the grader's verdict: "
            f"the code under test ended it before the test could pass"
        )
    whole = f"---- {node}\n{output}{errors}---- end of {node}\n" if verbose else ""
    return False, failure_line(lines), whole


def failure_line(lines: list[str]) -> str:
    """Which test failed, for which script (its parameter), and why, in one line: pytest's short
    summary (-ra), then what its traceback adds, the whole failing statement (an assertion over
    several lines) and each `E` line; else the first error line, else the last line."""
    failed = [line[len("FAILED ") :] for line in lines if line.startswith(("FAILED ", "ERROR "))]
    explained = [line[2:].strip() for line in lines if line.startswith("E ")]
    statement = []
    for k, line in enumerate(lines):  # the first `>` line of the traceback and its continuation lines
        if line.startswith(">"):
            statement = [line[1:].strip()]
            for more in lines[k + 1 :]:
                if more.startswith(("E ", ">")) or not more.strip() or not more.startswith(" "):
                    break
                statement.append(more.strip())
            break
    head = "; ".join(failed) if failed else explained[0] if explained else lines[-1]
    extra = [" ".join(statement)] if len(statement) > 1 else []
    extra += [line for line in dict.fromkeys(explained) if line and line not in head]
    whole = head + "".join(f" | {part}" for part in extra)
    return whole if len(whole) <= 1200 else whole[:1197] + "..."


@dataclass
class Row:
    """One line of the score table: a check, a function's tests, or a training run."""

    name: str
    tests: str  # "2/3", or "-"
    verdict: str  # pass, FAIL, skipped
    failures: list[str]


@dataclass
class Scored:
    """One entry of the results (Gradescope's "tests"): a function, the learning line, or a check
    worth no points (only the exercise bodies changed)."""

    name: str
    score: float
    max_score: float
    output: str
    passed: bool
    kind: str = "function"  # or "check" (no points), LEARNING
    visibility: str = ""  # Gradescope's (make --visibility); '' leaves Gradescope's default

    def as_json(self) -> dict:
        entry = {
            "name": self.name,
            "score": self.score,
            "max_score": self.max_score,
            "status": "passed" if self.passed else "failed",
            "output": self.output,
        }
        return {**entry, "visibility": self.visibility} if self.visibility else entry


@dataclass
class Graded:
    """A copy's grade: the table, the score, and what was printed."""

    rows: list[Row]
    scored: list[Scored]
    all_passed: bool
    log: str
    seconds: float

    @property
    def score(self) -> float:
        return rounded(sum(item.score for item in self.scored))

    @property
    def max_score(self) -> float:
        return rounded(sum(item.max_score for item in self.scored))

    def results_json(self) -> dict:
        """Gradescope's autograder results (results.json)."""
        return {
            "score": self.score,
            "execution_time": round(self.seconds, 1),
            "tests": [item.as_json() for item in self.scored],
        }


def rounded(value: float) -> float:
    value = round(value, 4)
    return int(value) if value == int(value) else value


def assignment_of(directory: str, teacher: Assignment | None) -> tuple[Assignment, str]:
    """What to grade in a copy: the teacher's record, else the copy's assignment.json (which a
    student can edit: the note says so)."""
    if not os.path.isdir(directory):
        raise KitError(f"{directory!r} does not exist or is not a folder; give the student copy's folder")
    if teacher is not None:
        return teacher, ""
    path = os.path.join(directory, "assignment.json")
    if not os.path.isfile(path):
        raise KitError(
            f"{directory!r} has no assignment.json; make one with: python classroom/assign.py make, "
            "or name the functions with --manifest or --functions"
        )
    try:
        with open(path) as f:
            recorded = json.load(f)
        exercises = check_names(recorded["functions"])
        core = recorded.get("core", False)
        if not isinstance(core, bool):
            raise TypeError
    except (ValueError, KeyError, TypeError, AttributeError):
        raise KitError(f"{path} is not an assignment (a JSON object with a list of functions)") from None
    return Assignment(exercises, core=core), (
        f"grading the functions that {path} lists ({', '.join(e.name for e in exercises)}); "
        "--manifest or --functions makes your list decide"
    )


def load_manifest(path: str) -> tuple[Assignment, dict[str, str]]:
    """The teacher manifest that make wrote: the assignment, and the sha256 of each file of the copy."""
    try:
        with open(path) as f:
            manifest = json.load(f)
    except OSError as error:
        raise KitError(f"cannot read the manifest {path}: {error.strerror}") from None
    except ValueError:
        manifest = None
    try:
        exercises = check_names(list(manifest["functions"]))
        points = {str(name): rounded(float(value)) for name, value in manifest["points"].items()}
        files = {str(name): str(digest) for name, digest in manifest["files"].items()}
        core = manifest.get("core", False)
        visibility = {str(name): str(value) for name, value in manifest.get("visibility", {}).items()}
        if not isinstance(core, bool):
            raise TypeError
        if not set(points) <= {e.name for e in exercises} | {LEARNING} or not all(
            math.isfinite(value) and value >= 0 for value in points.values()
        ):
            raise ValueError
        if not set(visibility.values()) <= set(VISIBILITIES):
            raise ValueError
    except (KeyError, TypeError, ValueError, AttributeError):
        raise KitError(f"{path} is not a teacher manifest (make writes one: functions, points, files)") from None
    return Assignment(exercises, points, core, visibility), files


def changed_since_make(directory: str, files: dict[str, str]) -> list[str]:
    """The files of the copy that differ from what make wrote (besides the two scripts, which the
    student writes): for the teacher's eye, not the score; the grader uses its own."""
    changed = []
    for name, digest in files.items():
        path = os.path.join(directory, name)
        if name in SCRIPTS:
            continue
        if not os.path.isfile(path):
            changed.append(f"{name} (missing)")
        elif sha256_of(path) != digest:
            changed.append(name)
    return changed


def project_changed(teacher: Assignment, files: dict[str, str]) -> None:
    """The check that only the exercise bodies changed compares a copy with the scripts as make
    would write them today: a note if that is not what make wrote for this manifest."""
    for script in SCRIPTS:
        with open(os.path.join(ROOT, script)) as f:
            today = hashlib.sha256(student_source(f.read(), teacher.exercises, teacher.core).encode()).hexdigest()
        if script in files and files[script] != today:
            print(
                f"note: the project's {script} has changed since make wrote this manifest's copy; the check that "
                "only the exercise bodies changed compares with today's",
                flush=True,
            )


def copy_folder(directory: str) -> tuple[str, str]:
    """The folder that holds the copy's scripts: `directory`, or its one subfolder that does (an upload
    zipped with a top folder), with a note saying so; else a KitError naming what is missing."""

    def holds(folder: str) -> bool:
        return any(os.path.isfile(os.path.join(folder, script)) for script in SCRIPTS)

    if holds(directory) or not os.path.isdir(directory):  # a folder that is not there: assignment_of says so
        return directory, ""
    inside = [
        os.path.join(directory, name) for name in sorted(os.listdir(directory)) if os.path.isdir(os.path.join(directory, name))
    ]
    holding = [folder for folder in inside if holds(folder)]
    if len(holding) == 1:
        return holding[0], f"graded the copy one folder down, in {os.path.basename(holding[0])}/"
    raise KitError(
        f"{directory!r} holds neither {' nor '.join(SCRIPTS)}"
        + (f", nor does one of its folders ({len(holding)} do)" if holding else ", nor does a folder inside it")
        + ": not a student copy"
    )


def other_assignment(directory: str, teacher: Assignment) -> str:
    """'' when the copy's assignment.json sets what the manifest grades; else a line saying that it
    sets other functions, so that a change outside the bodies is not blamed on the student alone."""
    try:
        with open(os.path.join(directory, "assignment.json")) as f:
            recorded = json.load(f)
        functions, core = list(recorded["functions"]), bool(recorded.get("core", False))
    except (OSError, ValueError, KeyError, TypeError):
        return ""
    graded = [exercise.name for exercise in teacher.exercises]
    if sorted(functions) == sorted(graded) and core == teacher.core:
        return ""
    return (
        f"the copy's assignment.json sets {', '.join(functions)}{' (--core)' if core else ''}, the manifest grades "
        f"{', '.join(graded)}{' (--core)' if teacher.core else ''}: is this the manifest make wrote for this copy "
        "(or did the student edit assignment.json)?"
    )


def failed_results_json(reason: str) -> dict:
    """Gradescope's results.json for an upload that could not be graded: 0 points, the reason shown."""
    return {"score": 0, "output": f"not graded: {reason}", "tests": []}


def grade_copy(
    directory: str,
    teacher: Assignment | None,
    training: bool,
    test_seconds: float = TEST_SECONDS,
    training_seconds: float = LEARNING_SECONDS,
    files: dict[str, str] | None = None,
    verbose: bool = False,
    box: Sandbox = Sandbox(()),
    memory_mb: float = MEMORY_MB,
    uploaded: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> Graded:
    """Grade one copy. `teacher` (the manifest, or --functions) decides what is graded; without it
    the copy's assignment.json does, which a student can edit: the line before the table says so."""
    started = time.monotonic()
    uploaded = uploaded or directory  # hidden from the tests (with a class's other copies, under --submissions)
    directory, found = copy_folder(directory)
    assignment, note = assignment_of(directory, teacher)
    note = "; ".join(part for part in (found, note) if part)
    exercises = assignment.exercises
    log = [note] if note else []
    if files is not None:
        changed = changed_since_make(directory, files)
        if changed:
            log.append(f"changed since make (not graded: the grader uses its own copy): {', '.join(changed)}")
    changes = {}
    hint = other_assignment(directory, teacher) if files is not None else ""
    for script in SCRIPTS:
        try:
            with open(os.path.join(directory, script)) as f:
                student = f.read()
        except OSError as error:
            changes[script] = f"cannot be read: {error.strerror}"
            continue
        with open(os.path.join(ROOT, script)) as f:
            change = change_outside_exercises(student, f.read(), exercises, assignment.core)
        if change is None:  # the bodies themselves: nothing beyond what an answer needs
            change = reaches_outside(student, exercises)
        elif hint:
            change = f"{change}; {hint}"
        if change is not None:
            changes[script] = change
    with tempfile.TemporaryDirectory() as grading:
        copy_project(grading, scripts_from=directory)  # the project's own tests: edits to the copy's do not count
        graded = grade_in(
            grading, assignment, training, test_seconds, training_seconds, changes, verbose, box, memory_mb, uploaded, progress
        )
    graded.log = "\n".join([*log, graded.log])
    graded.seconds = time.monotonic() - started
    return graded


def grade_in(
    directory: str,
    assignment: Assignment,
    training: bool,
    test_seconds: float = TEST_SECONDS,
    training_seconds: float = LEARNING_SECONDS,
    changes: dict[str, str] | None = None,
    verbose: bool = False,
    box: Sandbox = Sandbox(()),
    memory_mb: float = MEMORY_MB,
    uploaded: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> Graded:
    rows, scored, log, all_passed = [], [], [], True
    changes = changes or {}
    for script in SCRIPTS:  # a script changed outside the exercises fails, whatever its tests say
        change = changes.get(script)
        rows.append(
            Row(
                f"{script}: only the exercises changed",
                "0/1" if change else "1/1",
                "FAIL" if change else "pass",
                [change] if change else [],
            )
        )
        scored.append(Scored(f"{script}: only the exercises changed", 0, 0, change or "pass", change is None, "check"))
        all_passed &= change is None
    # a hook outside the bodies can make any test pass: then no test's result is worth points
    untrusted = f"0 points: {', '.join(changes)} changed outside the exercise bodies" if changes else ""
    for exercise in assignment.exercises:
        tests = assignment.tests_of(exercise)  # make --core: the paper's part only
        results = []
        for node in tests:
            began = time.monotonic()
            results.append(run_pytest(directory, node, test_seconds, verbose, box, memory_mb, uploaded))
            if progress is not None:  # a grade takes minutes: each test as it ends
                progress(f"{exercise.name}: {node} {'pass' if results[-1][0] else 'FAIL'} ({time.monotonic() - began:.0f} s)")
        log.extend(whole for _, _, whole in results if whole)
        passed = sum(ok for ok, _, _ in results)
        failures = [
            detail if "::" in detail else f"{node.split('::')[-1]}: {detail}"
            for node, (ok, detail, _) in zip(tests, results)
            if not ok
        ]
        rows.append(Row(exercise.name, f"{passed}/{len(results)}", "pass" if passed == len(results) else "FAIL", failures))
        points = assignment.points_of(exercise.name)
        output = "\n".join([f"{passed}/{len(results)} tests passed", *failures, *([untrusted] if untrusted else [])])
        scored.append(
            Scored(
                exercise.name,
                0 if untrusted else rounded(points * passed / len(results)),
                points,
                output,
                passed == len(results),
                visibility=assignment.visibility.get(exercise.name, ""),
            )
        )
        all_passed &= passed == len(results)
    if training and not all_passed:  # a run of a function that fails its tests would only cost minutes
        reason = "a function above fails its tests: the training runs would only use it"
        rows.append(Row("training runs", "-", "skipped", [reason]))
        scored.append(
            Scored(
                LEARNING,
                0,
                assignment.points_of(LEARNING),
                f"skipped: {reason}",
                False,
                LEARNING,
                assignment.visibility.get(LEARNING, ""),
            )
        )
    elif training:
        scripts = sorted({script for exercise in assignment.exercises for script in scripts_defining(exercise.name)})
        learned = []
        for script in scripts:
            if progress is not None:
                progress(f"training run: {script} (up to {training_seconds:.0f} s)")
            began = time.monotonic()
            ok, detail, whole = run_pytest(
                directory,
                f"tests/test_learning.py::test_trained_policy_beats_random[{script}]",
                training_seconds,
                verbose,
                box,
                memory_mb,
                uploaded,
            )
            if progress is not None:
                progress(f"training run: {script} {'learns' if ok else 'FAIL'} ({time.monotonic() - began:.0f} s)")
            log.extend([whole] if whole else [])
            rows.append(
                Row(f"training run: {script} learns", "1/1" if ok else "0/1", "pass" if ok else "FAIL", [] if ok else [detail])
            )
            learned.append(f"{script} learns" if ok else f"{script} does not learn: {detail}")
            all_passed &= ok
        points = assignment.points_of(LEARNING)
        passed = sum(line.endswith(" learns") for line in learned)
        scored.append(
            Scored(
                LEARNING,
                0 if untrusted else rounded(points * passed / len(scripts)),
                points,
                "\n".join(learned),
                passed == len(scripts),
                LEARNING,
                assignment.visibility.get(LEARNING, ""),
            )
        )
    log.append(f"{'function':40s} {'tests':7s} verdict")
    for row in rows:
        log.append(f"{row.name:40s} {row.tests:7s} {row.verdict}")
        log.extend(f"    {failure}" for failure in row.failures)
    graded = Graded(rows, scored, all_passed, "", 0.0)
    parts = ", ".join(f"{item.name} {item.score:g}/{item.max_score:g}" for item in scored if item.max_score)
    log.append(f"score {graded.score:g}/{graded.max_score:g} ({parts})")
    log.append("all passed" if all_passed else "not all passed")
    graded.log = "\n".join(log)
    return graded


def check_output(flag: str, path: str | None) -> None:
    """--json, --csv: checked before the minutes of grading, written whole after."""
    if path is None:
        return
    if os.path.isdir(path):
        raise KitError(f"{flag} {path!r} is a folder; name a file")
    if not os.path.isdir(os.path.dirname(os.path.abspath(path))):
        raise KitError(f"{flag} {path!r}: its folder does not exist")


def copies_of(directories: list[str], submissions: str | None) -> list[tuple[str, str]]:
    """(name, folder) of each copy to grade: the folders given, or each subfolder of --submissions."""
    if submissions and directories:
        raise KitError("give the copies' folders or --submissions FOLDER, not both")
    if submissions:
        if not os.path.isdir(submissions):
            raise KitError(f"--submissions {submissions!r} does not exist or is not a folder")
        names = sorted(
            name
            for name in os.listdir(submissions)
            if os.path.isdir(os.path.join(submissions, name)) and not name.startswith(".")
        )
        if not names:
            raise KitError(f"--submissions {submissions!r} has no subfolders; it holds one folder per submission")
        return [(name, os.path.join(submissions, name)) for name in names]
    if not directories:
        raise KitError("give the copies to grade: DIR [DIR ...], or --submissions FOLDER")
    return [(directory, directory) for directory in dict.fromkeys(directories)]


NOT_YET = "not graded yet (the grading stopped before this copy)"


def scores_csv(graded: list[tuple[str, Graded | None, str]]) -> str:
    """One row per copy: its total, each function's score and learning's (empty: not graded),
    whether it passed fully, and what stopped it."""
    functions = list(
        dict.fromkeys(item.name for _, result, _ in graded if result for item in result.scored if item.kind == "function")
    )
    text = io.StringIO()
    writer = csv.writer(text)
    writer.writerow(["submission", "total", "max_score", *functions, LEARNING, "passed", "note"])
    # a copy that could not be graded scores 0 of what the others could score
    maximum = next((result.max_score for _, result, _ in graded if result is not None), "")
    for name, result, error in graded:
        if result is None:
            writer.writerow([name, "" if error == NOT_YET else 0, maximum, *[""] * len(functions), "", "no", error])
            continue
        by_name = {item.name: item.score for item in result.scored}
        notes = [f"{item.name}: {item.output}" for item in result.scored if item.kind == "check" and not item.passed]
        writer.writerow(
            [
                name,
                result.score,
                result.max_score,
                *[by_name.get(f, "") for f in functions],
                by_name.get(LEARNING, ""),
                "yes" if result.all_passed else "no",
                "; ".join(notes),
            ]
        )
    return text.getvalue()


def cmd_grade(
    directories: list[str],
    training: bool,
    test_seconds: float = TEST_SECONDS,
    training_seconds: float = LEARNING_SECONDS,
    functions: list[str] | None = None,
    manifest: str | None = None,
    json_path: str | None = None,
    verbose: bool = False,
    submissions: str | None = None,
    jobs: int = 1,
    csv_path: str | None = None,
    core: bool = False,
    sandboxed: bool = True,
    memory_mb: float = MEMORY_MB,
) -> int:
    """Grade one copy (bad input: exit 2) or a class (a bad copy is its own row, the others go on);
    exit 0 only when every copy passed fully."""
    if manifest and functions:
        raise KitError("--manifest and --functions both say what is graded; give one")
    if core and not functions:
        raise KitError(
            "--core goes with --functions (the manifest, or the copy's assignment.json, says whether the "
            "copy was made with make --core)"
        )
    if jobs < 1:
        raise KitError(f"--jobs must be >= 1, got {jobs}")
    if os.name != "posix":  # each test gets its verdict's nonce through an inherited pipe (pass_fds)
        raise KitError("grading needs Linux or macOS (a test's verdict comes back through a pipe Windows cannot hand on)")
    copies = copies_of(directories, submissions)
    if json_path and len(copies) > 1:
        raise KitError(
            f"--json writes one copy's results (Gradescope grades one at a time); {len(copies)} copies given: use --csv"
        )
    check_output("--json", json_path)
    check_output("--csv", csv_path)
    teacher, files = (
        load_manifest(manifest)
        if manifest
        else (Assignment(check_names(functions), core=check_core(check_names(functions), core)) if functions else None, None)
    )
    if files is not None:
        project_changed(teacher, files)

    def say(line: str) -> None:
        print(f"  {line}", flush=True)

    box = grading_sandbox(sandboxed, manifest)
    if box.note:
        print(box.note, flush=True)
    if len(copies) == 1 and not submissions:  # one copy: its bad input is the command's, one line and exit 2
        try:
            result = grade_copy(
                copies[0][1], teacher, training, test_seconds, training_seconds, files, verbose, box, memory_mb, None, say
            )
        except KitError as error:  # Gradescope still gets its results.json: 0 points, and why
            if json_path:
                write_atomically(json_path, json.dumps(failed_results_json(str(error)), indent=2) + "\n")
            raise
        graded = [(copies[0][0], result, "")]
        print(graded[0][1].log, flush=True)
    else:
        print(f"grading {len(copies)} copies, {min(jobs, len(copies))} at a time", flush=True)

        def grade_one(name: str, folder: str) -> tuple[Graded | None, str]:
            try:
                graded = grade_copy(
                    folder,
                    teacher,
                    training,
                    test_seconds,
                    training_seconds,
                    files,
                    verbose,
                    box,
                    memory_mb,
                    submissions,
                    lambda line: say(f"[{name}] {line}"),
                )
                return graded, ""
            except KitError as error:
                return None, str(error)

        done = {}
        with ThreadPoolExecutor(max_workers=jobs) as pool:  # each copy's tests are processes: threads suffice
            futures = {pool.submit(grade_one, name, folder): name for name, folder in copies}
            for future in as_completed(futures):
                name = futures[future]
                done[name] = future.result()
                result, error = done[name]
                verdict = (
                    f"error: {error}"
                    if result is None
                    else (
                        f"{result.score:g}/{result.max_score:g}, " + ("all passed" if result.all_passed else "not all passed")
                    )
                )
                if csv_path:  # as copies finish: a grading that is stopped keeps the rows it has
                    write_atomically(
                        csv_path, scores_csv([(n, *done[n]) if n in done else (n, None, NOT_YET) for n, _ in copies])
                    )
                print(f"== {name}: {verdict}" + (f"\n{result.log}" if result else ""), flush=True)
        graded = [(name, *done[name]) for name, _ in copies]
        passed = sum(result is not None and result.all_passed for _, result, _ in graded)
        print(f"{passed} of {len(copies)} copies passed fully")
    if json_path:
        ((_, result, error),) = graded
        results = result.results_json() if result is not None else failed_results_json(error)
        write_atomically(json_path, json.dumps(results, indent=2) + "\n")
    if csv_path:
        write_atomically(csv_path, scores_csv(graded))
    return 0 if all(result is not None and result.all_passed for _, result, _ in graded) else 1


class OneLineParser(argparse.ArgumentParser):
    """argparse, with a bad argument as one `error:` line (and the command's --help to see), exit 2."""

    def error(self, message: str) -> NoReturn:
        print(f"error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="action", required=True, parser_class=OneLineParser)
    listing = sub.add_parser("list", help="the functions that can be set as exercises")
    listing.add_argument(
        "--tests",
        action="store_true",
        help="for each function, the tests that grade it and what each checks (its docstring, else "
        "its first assertion; never the reference body)",
    )
    make = sub.add_parser("make", help="write a student copy with the chosen functions blanked")
    make.add_argument("--functions", nargs="+", required=True, help="names from `list`")
    make.add_argument("--out", required=True, help="a new folder for the student copy")
    make.add_argument(
        "--points",
        nargs="+",
        default=None,
        metavar="NAME=POINTS",
        help=f"what each function (and {LEARNING}, the training runs) counts; 1 unless given",
    )
    make.add_argument(
        "--visibility",
        nargs="+",
        default=None,
        metavar="NAME=WHEN",
        help=f"when the student sees a part's result on Gradescope ({', '.join(VISIBILITIES)}; default visible); "
        "the copy's README does not name the tests of a part that is not visible",
    )
    make.add_argument(
        "--core",
        action="store_true",
        help="set only the paper's part of a function that goes beyond it (share_within_class_: the "
        "soft update; its noise, aligned critic columns and optimizer state are given in the copy, "
        "and their tests not graded)",
    )
    make.add_argument(
        "--manifest",
        default=None,
        metavar="PATH",
        help="where to write the teacher manifest (default DIR.teacher.json, next to DIR); it holds "
        "the functions, the points and the sha256 of every file make wrote",
    )
    grade = sub.add_parser("grade", help="grade a student copy, or a class's")
    grade.add_argument("directories", nargs="*", metavar="DIR", help="the copies to grade (several: a class)")
    grade.add_argument(
        "--submissions",
        default=None,
        metavar="FOLDER",
        help="grade each subfolder of FOLDER, one submission each (instead of DIR ...)",
    )
    grade.add_argument("--jobs", type=int, default=1, metavar="N", help="grade N copies at a time (default 1)")
    grade.add_argument(
        "--csv",
        default=None,
        metavar="PATH",
        help="write one row per copy: submission, total, max_score, each function's score, learning, passed, note",
    )
    grade.add_argument("--skip-training", action="store_true", help="only the functions' tests, not the training run")
    grade.add_argument("--verbose", action="store_true", help="print each failing test's whole pytest output")
    grade.add_argument(
        "--manifest",
        default=None,
        metavar="PATH",
        help="the teacher manifest make wrote (DIR.teacher.json): the functions, their points, --core",
    )
    grade.add_argument(
        "--functions",
        nargs="+",
        default=None,
        help="the functions to grade, 1 point each (without --manifest); without either, the copy's assignment.json",
    )
    grade.add_argument("--core", action="store_true", help="with --functions: the copies were made with make --core")
    grade.add_argument(
        "--json",
        default=None,
        metavar="PATH",
        help="write one copy's results in Gradescope's format (results.json): the score, and per "
        "function and the learning line its score, max_score and output; a function scores its "
        "points times the share of its tests passed",
    )
    grade.add_argument(
        "--test-seconds",
        type=float,
        default=TEST_SECONDS,
        help=f"time limit of each test, in its own process (default {TEST_SECONDS:.0f}; ASSIGN_TEST_SECONDS sets the default)",
    )
    grade.add_argument(
        "--training-seconds",
        type=float,
        default=LEARNING_SECONDS,
        help=f"time limit of each training run (default {LEARNING_SECONDS:.0f}); the training runs are "
        "skipped when a function fails its tests",
    )
    grade.add_argument(
        "--no-sandbox",
        action="store_true",
        help="run the tests without Linux's namespaces (unshare), with the launcher's memory cap and process group only",
    )
    grade.add_argument(
        "--memory-mb",
        type=float,
        default=MEMORY_MB,
        help=f"each test's address space, in MiB (default {MEMORY_MB}); an answer that needs more gets a MemoryError",
    )
    args = parser.parse_args()
    try:
        if args.action == "list":
            cmd_list(args.tests)
        elif args.action == "make":
            cmd_make(args.functions, args.out, args.points, args.manifest, args.core, args.visibility)
        else:
            for flag, value in (
                ("--test-seconds", args.test_seconds),
                ("--training-seconds", args.training_seconds),
                ("--memory-mb", args.memory_mb),
            ):
                if not value > 0:
                    raise KitError(f"{flag} must be > 0, got {value}")
            sys.exit(
                cmd_grade(
                    args.directories,
                    not args.skip_training,
                    args.test_seconds,
                    args.training_seconds,
                    args.functions,
                    args.manifest,
                    args.json,
                    args.verbose,
                    args.submissions,
                    args.jobs,
                    args.csv,
                    args.core,
                    not args.no_sandbox,
                    args.memory_mb,
                )
            )
    except KitError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    except BrokenPipeError:  # `list | head`: the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(0)


if __name__ == "__main__":
    main()
