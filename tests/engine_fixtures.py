"""Fixtures keyed by the engine that decides their bits.

A test that compares bits or a walk with something stored is marked ``engine_bound``
(``engine_bound(learning=True)`` where the bits come through a trained user model, so
that the BLAS kernel decides them too: prefevo.engine). It runs under the engines its
fixtures were checked under (tests/data/fixture_engine.json, ``checked``) and is skipped
elsewhere with one sentence that names the fixtures' engines, the running one and how a
maintainer adds it (``make record-engine``, tests/engines.py). Under a checked engine a
failure is a real regression and is reported as it is. Digests are kept per engine
(:func:`expected_digest`): a digest test with none for the running engine is skipped
the same way.

What can be checked without a stored digest (a run twice gives the same bits, a
resumed trial equals the uninterrupted one, the compiled step equals the numpy loop)
is marked ``bit_exact`` and runs on every engine.

Under ``PREFEVO_RECORD_ENGINE`` (``make record-engine``) nothing is skipped, and a digest
test with no digest for the running engine records the one it computes into that file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from prefevo.engine import current_engine, deciding_for, engine_differences, engine_line

DATA = Path(__file__).parent / "data"
FIXTURE_ENGINE_FILE = DATA / "fixture_engine.json"
LEGACY_TRIALS_FILE = DATA / "legacy_v1_trials.json"
_FIXTURES = json.loads(FIXTURE_ENGINE_FILE.read_text())
FIXTURE_ENGINE: dict[str, str] = _FIXTURES["engine"]
"""The engine that made the shipped controllers and the committed results."""
CHECKED_ENGINES: list[dict[str, str]] = _FIXTURES["checked"]
"""The engines under which every engine-bound test has been run and passed."""
RECORD_ENV = "PREFEVO_RECORD_ENGINE"


def engine_key(engine: Mapping[str, str | None], learning: bool) -> dict[str, str | None]:
    """The entries of ``engine`` that decide a result that learns (or does not)."""
    return {key: engine.get(key) for key in deciding_for(learning)}


def matching(
    fixtures: list[dict[str, Any]], engine: Mapping[str, str | None], learning: bool
) -> dict[str, Any] | None:
    """The first fixture (``{"engine": ..., ...}``) made under ``engine``'s deciding entries."""
    key = engine_key(engine, learning)
    for fixture in fixtures:
        if engine_key(fixture["engine"], learning) == key:
            return fixture
    return None


def no_fixture_sentence(
    fixture_engines: list[Mapping[str, str | None]],
    engine: Mapping[str, str | None],
    learning: bool,
) -> str:
    """The one sentence of a skip: the fixtures' engines, the running one, the way on."""
    others = sorted(
        {"; ".join(engine_differences(e, engine, learning=learning)) for e in fixture_engines}
    )
    return (
        f"no fixture for this engine ({engine_line(engine, deciding_for(learning))}): the "
        f"{len(fixture_engines)} fixture engines differ from it in "
        f"{' | '.join(others) or 'nothing recorded'}; a maintainer adds this one with "
        "`make record-engine` after checking its results (docs/upgrading.md)"
    )


def recording() -> Path | None:
    path = os.environ.get(RECORD_ENV)
    return Path(path) if path else None


def expected_digest(name: str, digests: list[dict[str, Any]], actual: str, learning: bool) -> str:
    """The digest stored for the running engine; the test is skipped where there is
    none, except under ``make record-engine``, which records ``actual`` for it."""
    engine = current_engine()
    fixture = matching(digests, engine, learning)
    if fixture is not None:
        return str(fixture["sha256"])
    path = recording()
    if path is None:
        pytest.skip(no_fixture_sentence([d["engine"] for d in digests], engine, learning))
    recorded = json.loads(path.read_text()) if path.exists() else {}
    recorded[name] = {"engine": engine_key(engine, learning), "sha256": actual}
    path.write_text(json.dumps(recorded, indent=2, sort_keys=True))
    return actual


def add_engine(engine: Mapping[str, str], digests: Mapping[str, dict[str, Any]]) -> str:
    """Write ``engine`` into the checked engines and ``digests`` (named by the stored
    legacy trials' variants) into their files; what was added, in words."""
    fixtures = json.loads(FIXTURE_ENGINE_FILE.read_text())
    key = engine_key(engine, learning=True)
    added = []
    if matching(fixtures["checked"], key, learning=True) is None:
        fixtures["checked"].append({"engine": key})
        FIXTURE_ENGINE_FILE.write_text(json.dumps(fixtures, indent=2) + "\n")
        added.append("the engine")
    legacy = json.loads(LEGACY_TRIALS_FILE.read_text())
    for stored in legacy:
        name = legacy_name(stored)
        if name in digests:
            stored["digests"].append(digests[name])
            added.append(f"the {name} digest")
    LEGACY_TRIALS_FILE.write_text(json.dumps(legacy, indent=2) + "\n")
    return ", ".join(added) or "nothing new"


def legacy_name(stored: Mapping[str, Any]) -> str:
    return f"legacy-v1-{json.loads(stored['config_json'])['variant']}"


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "engine_bound(learning=False): compares bits or a walk with fixtures made under "
        "the checked engines; skipped with a sentence under another one",
    )
    config.addinivalue_line(
        "markers", "bit_exact: checks bits without a stored digest; runs on every engine"
    )


def pytest_runtest_setup(item: pytest.Item) -> None:
    marker = item.get_closest_marker("engine_bound")
    if marker is None or recording() is not None:
        return
    learning = bool(marker.kwargs.get("learning", False))
    engine = current_engine()
    checked = [fixture["engine"] for fixture in CHECKED_ENGINES]
    if matching(CHECKED_ENGINES, engine, learning) is None:
        pytest.skip(no_fixture_sentence(checked, engine, learning))
