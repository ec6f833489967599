"""The lock (lock/requirements.txt, made by `make lock`) and pyproject.toml agree: every
dependency of the core and of every extra is locked, at a version inside its range,
with hashes; and the pins of lock/pins.txt are what the lock holds."""

import os
import re
import tomllib
from pathlib import Path

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).parents[1]
LOCK = ROOT / "lock" / "requirements.txt"
PINS = ROOT / "lock" / "pins.txt"


def locked() -> dict[str, list[tuple[Version, str | None, int]]]:
    """Name -> (version, marker, hashes) of each entry of the lock (a name may be
    locked twice, for two Python versions)."""
    entries: dict[str, list[tuple[Version, str | None, int]]] = {}
    text = LOCK.read_text()
    for block in re.split(r"\n(?=[A-Za-z0-9])", text):
        head = block.split("\\", 1)[0].strip()
        if not head or head.startswith("#"):
            continue
        requirement = Requirement(head)
        (spec,) = requirement.specifier
        assert spec.operator == "==", head
        marker = str(requirement.marker) if requirement.marker else None
        entry = (Version(spec.version), marker, block.count("--hash=sha256:"))
        entries.setdefault(canonicalize_name(requirement.name), []).append(entry)
    return entries


def declared() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    requirements = [Requirement(r) for r in project["dependencies"]]
    for extra in project["optional-dependencies"].values():
        requirements += [Requirement(r) for r in extra]
    build = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]["requires"]
    return requirements + [Requirement(r) for r in build]


def test_every_dependency_is_locked_inside_its_range_with_hashes():
    lock = locked()
    environment = default_environment()
    for requirement in declared():
        name = canonicalize_name(requirement.name)
        assert name in lock, f"{requirement} is not in the lock: run make lock"
        for version, marker, hashes in lock[name]:
            assert hashes > 0, f"{name}=={version} is locked without a hash"
            if marker is None or Requirement(f"x; {marker}").marker.evaluate(environment):
                assert requirement.specifier.contains(version, prereleases=True), (
                    f"the lock has {name}=={version}, outside pyproject.toml's "
                    f"{requirement}: run make lock"
                )


def test_every_locked_file_has_a_hash():
    for name, entries in locked().items():
        for version, _, hashes in entries:
            assert hashes > 0, f"{name}=={version}"


def test_the_pins_are_what_the_lock_holds():
    lock = locked()
    pins = [
        Requirement(line)
        for line in PINS.read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    assert any(canonicalize_name(p.name) == "mujoco" for p in pins)
    for pin in pins:
        versions = {str(v) for v, _, _ in lock[canonicalize_name(pin.name)]}
        assert versions == {str(next(iter(pin.specifier)).version)}, pin


@pytest.mark.skipif(
    bool(os.environ.get("PREFEVO_UNLOCKED")),
    reason="make test-latest runs the newest versions on purpose, not the lock",
)
def test_this_environment_runs_the_locked_engine():
    """What make test installed is the lock (a stale .venv would test other bits). Not
    engine-bound: a stale environment must fail here, not be skipped."""
    import mujoco

    (version, _, _), *_ = locked()["mujoco"]
    assert Version(mujoco.__version__) == version
