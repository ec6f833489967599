"""The results store: what it records about the code that made a result."""

import subprocess
from pathlib import Path

import prefevo
from prefevo.store import Store
from stored_trials import make_stored_trial

ROOT = Path(prefevo.__file__).resolve().parents[2]


def test_a_stored_trial_names_the_commit_that_made_it(tmp_path):
    version = prefevo.code_version()
    assert version.startswith(prefevo.__version__)
    if (ROOT / ".git").exists():  # a checkout: the version names its commit
        head = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short=12", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        assert f"+g{head}" in version
    with Store(tmp_path / "r.db") as store:
        trial_id = make_stored_trial(store, "fs", generations=1, population=4, steps=20)
        assert store.environment_of(trial_id)["prefevo_version"] == version
