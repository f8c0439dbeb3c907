"""The grader's own pytest plugin: the verdict of a graded test, which the student's code cannot
give by how the process ends.

`assign.py grade` runs each test in its own pytest process with this plugin (`-p kit_verdict`,
from a private folder outside the copy) and hands it a nonce and a file path through a pipe,
which it reads and closes before any test module (and so the student's code) is imported. At the
end of the session it writes the nonce and each test phase's outcome to that file. The grader
counts a test as passed only if the file holds its nonce and every phase passed; the process's
exit status does not count, so `os._exit(0)` in an answer, which ends the process "successfully"
before pytest reports, is a failed test. (A student's code runs in the same process and can read
the plugin's memory: this stops accidents and the easy forgeries, not a determined student; see
the README's kit section.)"""

from __future__ import annotations

import json
import os
import sys
from typing import Any

_verdict: dict[str, Any] = {}


def pytest_configure(config: Any) -> None:
    fd = int(os.environ.pop("KIT_VERDICT_FD"))
    with os.fdopen(fd) as pipe:
        nonce, path = pipe.read().splitlines()
    here = os.path.dirname(os.path.abspath(__file__))  # the private folder leaves the test's path
    os.environ.pop("PYTHONPATH", None)
    sys.path[:] = [entry for entry in sys.path if os.path.abspath(entry or ".") != here]
    _verdict.update(nonce=nonce, path=path, reports=[])


def pytest_runtest_logreport(report: Any) -> None:
    _verdict["reports"].append([report.nodeid, report.when, report.outcome])


def pytest_sessionfinish(session: Any, exitstatus: int) -> None:
    reports = _verdict["reports"]
    passed = any(when == "call" and outcome == "passed" for _, when, outcome in reports) and all(
        outcome == "passed" for _, _, outcome in reports
    )
    with open(_verdict["path"], "w") as f:
        json.dump({"nonce": _verdict["nonce"], "passed": passed, "exitstatus": int(exitstatus), "reports": reports}, f)
