"""Every test says which kind it is, with exactly one of two marks, on its module (`pytestmark =
pytest.mark.unit`) or on the test itself (`@pytest.mark.slow`):
  unit  hand values and invariants, no training loop (`pytest -m unit`, about 30 s);
  slow  CLI runs, learning, interruption, the sweep, the assignment kit.
Nothing is inferred: a module with a test that has neither mark, or both, fails to collect, with
the tests named (as a collection error, so that it reads the same with and without xdist)."""

import pytest

KINDS = ("unit", "slow")


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector):
    outcome = yield
    report = outcome.get_result()
    if report.outcome != "passed" or not isinstance(collector, (pytest.Module, pytest.Class)):
        return
    wrong = []
    for item in report.result:
        if isinstance(item, pytest.Item):
            kinds = sorted({mark.name for mark in item.iter_markers() if mark.name in KINDS})
            if len(kinds) != 1:
                wrong.append(f"{item.nodeid} ({' and '.join(kinds) if kinds else 'neither'})")
    if wrong:
        report.outcome = "failed"
        report.longrepr = (
            "each test needs exactly one of the marks unit and slow (pytestmark = pytest.mark.unit in "
            "its module, or @pytest.mark.slow on the test); these have not:\n  " + "\n  ".join(wrong)
        )
        report.result = []
