"""The grader's own pytest plugin: the verdict of a graded test, which the student's code cannot
give by how the process ends.

`assign.py grade` runs each test in its own pytest process with this plugin (`-p kit_verdict`,
from a private folder outside the copy) and hands it a nonce and a file path through a pipe,
which it reads and closes before any test module (and so the student's code) is imported. At the
end of the session it writes the nonce and each test phase's outcome to that file. The grader
counts a test as passed only if the file holds its nonce and every phase passed; the process's
exit status does not count, so `os._exit(0)` in an answer, which ends the process "successfully"
before pytest reports, is a failed test.

It also notes, before the student's code loads, what a forged pass would have to change: the
plugins pytest calls, the report classes and the modules that build reports, and the functions
this plugin writes with. If any of them differs at the end, the test fails with "the code under
test changed the grader's pytest". (A student's code runs in the same process and could still undo
its changes before the end, or read this plugin's memory: the grader's scan of the exercise bodies,
which refuses imports and the interpreter's internals, is what stands in the way; see
docs/teaching.md, "What the kit protects against".)"""

from __future__ import annotations

import builtins
import json
import os
import sys
from typing import Any

import pytest

# taken when pytest loads the plugin, before any test module: what the verdict is written with
_open, _dumps, _fdopen, _pop = builtins.open, json.dumps, os.fdopen, os.environ.pop
_verdict: dict[str, Any] = {}
WATCHED_MODULES = ("_pytest.reports", "_pytest.runner", "_pytest.python", "_pytest.main", "pluggy._callers", "pluggy._hooks")


def _snapshot(config: Any) -> dict[str, Any]:
    """What a forged pass would change, by identity: the registered plugins, the attributes of the
    modules and classes that make and carry reports, and this plugin's own functions."""
    from _pytest.reports import BaseReport, TestReport

    watched: dict[str, Any] = {
        "plugins": sorted(id(plugin) for plugin in config.pluginmanager.get_plugins()),
        "plugin": {name: id(value) for name, value in vars(sys.modules[__name__]).items() if callable(value)},
    }
    for cls in (BaseReport, TestReport):
        watched[cls.__name__] = {name: id(value) for name, value in vars(cls).items()}
    for name in WATCHED_MODULES:
        module = sys.modules.get(name)
        if module is not None:
            watched[name] = {key: id(value) for key, value in vars(module).items() if callable(value)}
    return watched


def pytest_configure(config: Any) -> None:
    fd = int(_pop("KIT_VERDICT_FD"))
    with _fdopen(fd) as pipe:
        nonce, path = pipe.read().splitlines()
    here = os.path.dirname(os.path.abspath(__file__))  # the private folder leaves the test's path
    _pop("PYTHONPATH", None)
    sys.path[:] = [entry for entry in sys.path if os.path.abspath(entry or ".") != here]
    _verdict.update(nonce=nonce, path=path, reports=[], config=config)


@pytest.hookimpl(tryfirst=True)
def pytest_collection(session: Any) -> None:
    # the test modules (the student's code) load during collection: the snapshot is taken before it
    _verdict["before"] = _snapshot(session.config)


def pytest_runtest_logreport(report: Any) -> None:
    _verdict["reports"].append([report.nodeid, report.when, report.outcome])


def pytest_sessionfinish(session: Any, exitstatus: int) -> None:
    reports = _verdict["reports"]
    passed = any(when == "call" and outcome == "passed" for _, when, outcome in reports) and all(
        outcome == "passed" for _, _, outcome in reports
    )
    before, after = _verdict.get("before"), _snapshot(session.config)
    changed = sorted(key for key in after if before is None or before.get(key) != after[key])
    verdict = {"nonce": _verdict["nonce"], "passed": passed and not changed, "exitstatus": int(exitstatus), "reports": reports}
    if changed:
        verdict["tampered"] = changed
    with _open(_verdict["path"], "w") as f:
        f.write(_dumps(verdict))
