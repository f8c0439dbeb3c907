"""Markers: `unit` (hand values, no script run; `pytest -m unit`, about 30 s) and `slow` (CLI runs,
learning, interruption, the assignment kit). A test is slow if its module runs the scripts or it
uses a temporary folder (every test that runs a script writes one)."""

import pytest

SLOW_MODULES = {"test_cli", "test_interruption", "test_learning", "test_classroom", "test_speed"}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        slow = (item.module.__name__ in SLOW_MODULES or {"tmp_path", "tmp_path_factory"} & set(item.fixturenames)
                or item.get_closest_marker("slow") is not None)
        item.add_marker(pytest.mark.slow if slow else pytest.mark.unit)
