"""scripts/simulated_study.py on a tiny study of the committed study's conditions (world
v1, three generations of eight robots of 100 steps): seven simulated participants take
part through ``prefevo study``, each answers every pair it is shown by what the page
shows, and the compact store it writes is a study whose report lists them all."""

from __future__ import annotations

import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "experiments" / "studies" / "simulated.toml"


def tiny_study(path: Path) -> Path:
    """The committed study file with its trials made tiny."""
    text = COMMITTED.read_text(encoding="utf-8")
    text = text.replace('world = "v2"', 'world = "v1"').replace(
        "generations = 60", "generations = 3"
    )
    text = text.replace("query_interval = 5", "query_interval = 2\npopulation = 8")
    text += "\n[trial]\ntrain_after_round = 20\ntrain_burst = 5\n\n[trial.task]\nsteps = 100\n"
    path.write_text(text, encoding="utf-8")
    return path


def test_seven_simulated_participants_make_a_compact_study(tmp_path):
    from prefevo.analysis.study.results import load_study
    from prefevo.store import Store

    out, full = tmp_path / "simulated.db", tmp_path / "full.db"
    done = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "simulated_study.py"),
            str(tiny_study(tmp_path / "tiny.toml")),
            "--out",
            str(out),
            "--full",
            str(full),
            "--report",
            str(tmp_path / "report"),
            "--workers",
            "0",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "7 participants took part" in done.stdout
    with Store(out, readonly=True) as store:
        assert store.compact_of is not None
        study = load_study(store)
    assert len(study.participants) == 7
    assert [c.name for c in study.study.conditions] == ["ppl-mlp", "fs-ppl-mlp", "crowd-fs-ppl-mlp"]
    assert all(p.state == "done" and p.answers > 0 for p in study.participants)
    crowd = [p for p in study.participants if p.participant.condition == "crowd-fs-ppl-mlp"]
    assert len(crowd) == 3 and all(len(p.crowd) == 2 for p in crowd)  # every pair by all three
    # from the full store the rule's agreement is known: an edge-watcher in FS-PPL agrees
    # with eq. 8 wherever they preferred, as the replay's poses give them dEdge
    with Store(full, readonly=True) as store:
        whole = load_study(store)
    (watcher,) = [
        p for p in whole.participants if p.participant.platform_id == "SIM00"
    ]  # the first arrival: FS-PPL alone, by the study's seed, watching the edge
    assert watcher.participant.condition == "fs-ppl-mlp"
    rule = watcher.rule_agreement
    assert rule.judged > 0 and rule.agree == rule.judged
    report = (tmp_path / "report" / "report.md").read_text(encoding="utf-8")
    assert "SIM06" in report and "Agreement within crowds" in report
    with sqlite3.connect(out) as db:  # no secret of a token went into the compact store
        keys = {
            k for (k,) in db.execute("SELECT key FROM web_meta UNION SELECT key FROM web_members")
        }
    assert "web_secret" not in keys and "salt" not in keys
