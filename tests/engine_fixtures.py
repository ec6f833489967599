"""Fixtures that explain themselves: a test that compares bits with a stored result is
marked ``engine_bound``; when it fails under another engine than the one its fixtures
were made with (tests/data/fixture_engine.json), its failure is one sentence naming
both engines and the way to upgrade, instead of a bare digest mismatch. Under the
fixtures' own engine a failure is reported as it is: a real regression."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from prefevo.engine import current_engine, engine_differences, engine_line

FIXTURE_ENGINE_FILE = Path(__file__).parent / "data" / "fixture_engine.json"
FIXTURE_ENGINE: dict[str, str] = json.loads(FIXTURE_ENGINE_FILE.read_text())["engine"]


def engine_failure(fixture_engine: dict[str, str], engine: dict[str, str]) -> str | None:
    """The sentence for an engine-bound failure under ``engine``; None where the engine
    is the fixtures' own (the failure is then a regression and is shown as it is)."""
    changes = engine_differences(fixture_engine, engine)
    if not changes:
        return None
    return (
        f"This test compares bits with fixtures made under {engine_line(fixture_engine)} "
        f"(tests/data/fixture_engine.json), and this run uses another engine "
        f"({'; '.join(changes)}): the bits differ by design, not by a bug here; run "
        "`make test` (it installs the lock), or move the project to the new engine as "
        "docs/upgrading.md says (pin it, re-find the controllers, regenerate the fixtures)."
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "engine_bound: compares bits with fixtures made under one engine"
    )


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):  # type: ignore[no-untyped-def]
    outcome = yield
    report = outcome.get_result()
    if report.when == "call" and report.failed and item.get_closest_marker("engine_bound"):
        sentence = engine_failure(FIXTURE_ENGINE, current_engine())
        if sentence is not None:
            report.longrepr = sentence
