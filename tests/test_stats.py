"""Statistics behind Fig. 3 and the report, against hand-computed values.

``fill_store`` and ``HAND`` build a small results store with chosen curves and
statuses; test_plots.py and test_report.py import them from here.
"""

import dataclasses
import math

import numpy as np
import pytest
import scipy.stats

from prefevo.analysis import stats
from prefevo.config import trial_config
from prefevo.store import Store, StoreError
from prefevo.trial import GenerationRecord, TrialResult

# (variant, user model, curve of best dEnd per generation, or a status with no result)
HAND = [
    ("fs", None, [5.0, 4.0, 3.0]),
    ("fs", None, [6.0, 5.0, 1.0]),
    ("fs", None, "pending"),
    ("ppl", "mlp", [4.0, 4.0, 2.0]),
    ("ppl", "mlp", [7.0, 6.0, 6.0]),
    ("ppl", "mlp", "running"),
    ("fs-ppl", "mlp", [3.0, 0.5]),  # ended early: holds 0.5 in the mean curve
    ("fs-ppl", "mlp", [5.0, 2.0, 0.25]),
    ("fs-ppl", "mlp", "failed"),
    ("ppl", "linear", [5.0, 5.0, 5.0]),
]


def _records(variant, curve):
    """Generation records with the given best dEnd; other float fields are 0.5."""
    out = []
    for g, v in enumerate(curve):
        values = {
            "generation": g,
            "best_d_end": float(v),
            "best_model_score": None if variant == "fs" else 0.1 * g,
            "preferences": g,
            "user_active": variant != "fs",
            "evaluations": 10 * (g + 1),
            "best_d_end_genome_id": g,
        }
        names = [f.name for f in dataclasses.fields(GenerationRecord)]
        out.append(GenerationRecord(**{n: values.get(n, 0.5) for n in names}))
    return out


def fake_result(variant, user_model, curve, seed):
    """A TrialResult whose final population's best dEnd is the curve's last value."""
    config = trial_config(
        {"variant": variant, "user_model": user_model or "mlp", "seed": seed, "generations": 9}
    )
    prefs = [] if variant == "fs" else [{"first": 0, "second": 1, "answer": 1, "generation": 0}]
    last = float(curve[-1])
    return TrialResult(
        config=config,
        records=_records(variant, curve),
        preferences=prefs,
        user_stopped_at=None,
        final_genomes=np.zeros((3, 40)),
        final_ages=np.zeros(3, dtype=np.int64),
        final_qualities=np.zeros(3),
        final_ids=np.arange(3),
        final_d_end=np.array([last + 1.0, last, last + 2.0]),
        user_model=None,
        cpu_seconds=1.5,
        wall_seconds=2.5,
    )


def fill_store(path, name="hand", spec=HAND):
    """A store with one experiment whose trials have the given curves or statuses."""
    store = Store(path)
    store.ensure_experiment(name, {"name": name, "note": "hand-made"})
    store.add_trials(
        name,
        [
            {
                "grid_index": i,
                "variant": v,
                "user_model": m,
                "replicate": i,
                "seed": 100 + i,
                "config_json": "{}",
            }
            for i, (v, m, _) in enumerate(spec)
        ],
    )
    for row, (variant, user_model, what) in zip(store.trials(name), spec, strict=True):
        if what == "pending":
            continue
        store.mark_running(row.id)
        if what == "running":
            records = [r.as_dict() for r in _records(variant, [9.0])]
            store.save_chunk(row.id, records, [], (1, b"checkpoint"))
        elif what == "failed":
            store.fail(row.id, "RuntimeError: simulated | failure\nsecond line")
        else:
            store.finish(row.id, fake_result(variant, user_model, what, 100 + row.grid_index))
    return store


@pytest.fixture(scope="module")
def hand(tmp_path_factory):
    path = tmp_path_factory.mktemp("stats") / "hand.db"
    fill_store(path).close()
    store = Store(path, readonly=True)
    yield store
    store.close()


def test_orders_mirror_the_package():
    from prefevo.users.model import CONDITIONS
    from prefevo.variants import VARIANTS

    assert stats.VARIANT_ORDER == VARIANTS
    assert stats.CONDITION_ORDER == CONDITIONS


def test_summarize_by_hand():
    s = stats.summarize([1.0, 2.0, 3.0, 4.0])
    assert s.n == 4
    assert s.mean == pytest.approx(2.5)
    # sample sd sqrt(5/3), over sqrt(4)
    assert s.sem == pytest.approx(math.sqrt(5 / 3) / 2)
    assert s.median == pytest.approx(2.5)
    assert s.minimum == 1.0
    one = stats.summarize([7.0])
    assert one.mean == 7.0 and math.isnan(one.sem)
    assert stats.summarize([]).n == 0


def test_curve_band_holds_early_ends():
    band = stats.curve_band([np.array([1.0, 2.0, 3.0]), np.array([3.0, 4.0])])
    np.testing.assert_allclose(band.mean, [2.0, 3.0, 3.5])
    # columns (1, 3), (2, 4), (3, 4): sd sqrt(2), sqrt(2), sqrt(0.5); over sqrt(2)
    np.testing.assert_allclose(band.sem, [1.0, 1.0, 0.5])
    np.testing.assert_array_equal(band.generations, [0, 1, 2])
    assert (band.n, band.held) == (2, 1)
    single = stats.curve_band([np.array([2.0, 1.0])])
    assert single.n == 1 and np.isnan(single.sem).all()
    assert stats.curve_band([]).n == 0


def test_cliffs_delta_by_hand_and_as_rank_biserial():
    a, b = [1.0, 2.0, 3.0], [2.0, 4.0]
    # pairs: 1<2, 1<4, 2=2, 2<4, 3>2, 3<4 -> (1 - 4) / 6
    assert stats.cliffs_delta(a, b) == pytest.approx(-0.5)
    u = scipy.stats.mannwhitneyu(a, b, alternative="two-sided").statistic
    assert stats.cliffs_delta(a, b) == pytest.approx(2 * u / (3 * 2) - 1)
    assert stats.cliffs_delta(b, a) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="at least one"):
        stats.cliffs_delta([], [1.0])


def test_compare_matches_scipy_and_the_exact_p_by_hand():
    c = stats.compare("A", [1.0, 2.0], "B", [3.0, 4.0])
    # complete separation of 2 vs 2: two of the C(4, 2) = 6 orderings are as extreme
    assert c.p == pytest.approx(2 / 6)
    assert c.u == 0.0
    assert c.delta == -1.0
    assert c.small and "smallest p these sizes allow is 0.333" in c.note
    rng = np.random.default_rng(3)
    x, y = rng.normal(0, 1, 30), rng.normal(1, 1, 25)
    big = stats.compare("x", x, "y", y)
    reference = scipy.stats.mannwhitneyu(x, y, alternative="two-sided")
    assert big.p == pytest.approx(reference.pvalue)
    assert big.u == pytest.approx(reference.statistic)
    assert not big.small and big.note == ""


def test_smallest_p_and_magnitudes():
    assert stats.smallest_p(2, 2) == pytest.approx(1 / 3)
    assert stats.smallest_p(1, 1) == 1.0
    assert stats.smallest_p(10, 10) == pytest.approx(2 / math.comb(20, 10))
    assert [stats.delta_magnitude(d) for d in (0.1, -0.2, 0.4, -0.9)] == [
        "negligible",
        "small",
        "medium",
        "large",
    ]


def test_load_groups_fs_into_every_condition(hand):
    data = stats.load(hand)
    assert data.name == "hand"
    assert data.conditions == ["mlp", "linear"]
    assert data.variants == ["fs", "ppl", "fs-ppl"]
    assert data.counts() == {"pending": 1, "running": 1, "done": 7, "failed": 1}
    fs_mlp = data.cell("fs", "mlp")
    assert fs_mlp is data.cell("fs", "linear")
    np.testing.assert_allclose(sorted(fs_mlp.finals), [1.0, 3.0])
    assert [c.label for c in data.cells_of("mlp")] == ["FS", "PPL", "FS-PPL"]
    assert [c.label for c in data.cells_of("linear")] == ["FS", "PPL"]
    # only done trials have curves; the running PPL trial's generation is not among them
    assert len(data.cell("ppl", "mlp").curves) == 2
    assert data.cell("ppl", "mlp").counts()["running"] == 1


def test_condition_table_by_hand(hand):
    data = stats.load(hand)
    table = stats.condition_table(data, "mlp")
    rows = {r.label: r for r in table.rows}
    assert rows["FS"].final.mean == pytest.approx(2.0)  # (3 + 1) / 2
    assert rows["FS"].final.sem == pytest.approx(1.0)  # sd sqrt(2), over sqrt(2)
    assert rows["PPL"].final.mean == pytest.approx(4.0)
    assert rows["PPL"].final.sem == pytest.approx(2.0)
    assert rows["FS-PPL"].final.mean == pytest.approx(0.375)
    assert rows["FS-PPL"].final.sem == pytest.approx(0.125)
    assert [rows[k].reached for k in ("FS", "PPL", "FS-PPL")] == [0, 0, 2]
    assert [rows[k].unfinished for k in ("FS", "PPL", "FS-PPL")] == [1, 1, 1]
    pairs = {(c.first, c.second): c for c in table.comparisons}
    assert set(pairs) == {("FS", "PPL"), ("FS", "FS-PPL"), ("PPL", "FS-PPL")}
    assert pairs[("FS", "PPL")].delta == pytest.approx(-0.5)  # 3>2, 3<6, 1<2, 1<6
    assert pairs[("FS", "FS-PPL")].delta == 1.0
    assert pairs[("FS", "FS-PPL")].p == pytest.approx(1 / 3)
    looser = stats.condition_table(data, "mlp", reached_below=2.5)
    assert [r.reached for r in looser.rows] == [1, 1, 2]


def test_experiment_errors(tmp_path):
    store = Store(tmp_path / "r.db")
    with pytest.raises(StoreError, match="holds no experiments"):
        stats.load(store)
    fill_store(tmp_path / "r.db", "one")
    fill_store(tmp_path / "r.db", "waiting", [("fs", None, "pending"), ("ppl", "mlp", "running")])
    with pytest.raises(StoreError, match="several experiments .*one, waiting.*--experiment"):
        stats.load(store)
    with pytest.raises(StoreError, match="no experiment 'nope'.*it has: one, waiting"):
        stats.load(store, "nope")
    with pytest.raises(StoreError, match=r"no finished trials yet \(1 running, 1 pending"):
        stats.load(store, "waiting")
    assert stats.load(store, "waiting", require_done=False).finished == 0


def test_fs_only_experiment_has_one_condition(tmp_path):
    store = fill_store(tmp_path / "r.db", "fsonly", [("fs", None, [2.0, 1.0])])
    data = stats.load(store)
    assert data.conditions == [None]
    table = stats.condition_table(data, None)
    assert [r.label for r in table.rows] == ["FS"] and table.comparisons == []
