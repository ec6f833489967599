"""Statistics behind Fig. 3 and the report, against hand-computed values.

``fill_store`` and ``HAND`` build a small results store with chosen curves and
statuses; ``HAND_ORACLE`` adds trials of the oracle user model. test_plots.py and
test_report.py import them from here.
"""

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.stats

from prefevo.analysis.report import experiment_data, stats
from prefevo.config import trial_config
from prefevo.run.trial_result import TrialResult
from prefevo.store import Store, StoreError
from prefevo.store.records import GenerationRecord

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
# HAND and oracle trials: PPL (oracle) finals (1.5, 0.5), FS-PPL (oracle) (0.2, 0.1, 0.3)
ORACLE_TRIALS = [
    ("ppl", "oracle", [3.0, 1.5]),
    ("ppl", "oracle", [2.0, 0.5]),
    ("fs-ppl", "oracle", [2.0, 0.2]),
    ("fs-ppl", "oracle", [1.0, 0.1]),
    ("fs-ppl", "oracle", [0.6, 0.3]),
    ("fs-ppl", "oracle", "pending"),
]
HAND_ORACLE = HAND + ORACLE_TRIALS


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


@pytest.fixture(scope="module")
def hand_oracle(tmp_path_factory):
    path = tmp_path_factory.mktemp("stats-oracle") / "oracle.db"
    fill_store(path, "orc", HAND_ORACLE).close()
    store = Store(path, readonly=True)
    yield store
    store.close()


def test_orders_mirror_the_package():
    from prefevo.users.model import CONDITIONS, ORACLE, PAPER_CONDITIONS
    from prefevo.variants import VARIANTS
    from prefevo.vocabulary import PERSON_USER

    assert experiment_data.VARIANT_ORDER == VARIANTS
    # every condition, the learned ones first and the oracle last (CONDITIONS itself
    # keeps the order the grids' seeds are drawn in)
    assert set(experiment_data.CONDITION_ORDER) == set(CONDITIONS)
    assert experiment_data.CONDITION_ORDER[: len(PAPER_CONDITIONS)] == PAPER_CONDITIONS
    assert experiment_data.PAPER_CONDITION_ORDER == PAPER_CONDITIONS
    assert experiment_data.ORACLE == ORACLE == experiment_data.CONDITION_ORDER[-1]
    # every condition has a title, and so does a person's trial (prefevo serve)
    assert set(experiment_data.CONDITION_TITLES) == {*CONDITIONS, PERSON_USER, None}


def test_reading_a_database_imports_neither_scikit_learn_nor_mujoco(hand):
    code = (
        "import sys\n"
        "from prefevo.store import Store\n"
        "from prefevo.analysis.report import experiment_data\n"
        f"with Store({str(hand.path)!r}, readonly=True) as store:\n"
        "    experiment_data.condition_table(experiment_data.load(store), 'mlp')\n"
        "print(sorted(m for m in ('sklearn', 'mujoco') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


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
    data = experiment_data.load(hand)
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
    data = experiment_data.load(hand)
    table = experiment_data.condition_table(data, "mlp")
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
    looser = experiment_data.condition_table(data, "mlp", reached_below=2.5)
    assert [r.reached for r in looser.rows] == [1, 1, 2]


def test_experiment_errors(tmp_path):
    store = Store(tmp_path / "r.db")
    with pytest.raises(StoreError, match="holds no experiments"):
        experiment_data.load(store)
    fill_store(tmp_path / "r.db", "one")
    fill_store(tmp_path / "r.db", "waiting", [("fs", None, "pending"), ("ppl", "mlp", "running")])
    with pytest.raises(StoreError, match="several experiments .*one, waiting.*--experiment"):
        experiment_data.load(store)
    with pytest.raises(StoreError, match="no experiment 'nope'.*it has: one, waiting"):
        experiment_data.load(store, "nope")
    with pytest.raises(StoreError, match=r"no finished trials yet \(1 running, 1 pending"):
        experiment_data.load(store, "waiting")
    assert experiment_data.load(store, "waiting", require_done=False).finished == 0


def test_fs_only_experiment_has_one_condition(tmp_path):
    store = fill_store(tmp_path / "r.db", "fsonly", [("fs", None, [2.0, 1.0])])
    data = experiment_data.load(store)
    assert data.conditions == [None]
    table = experiment_data.condition_table(data, None)
    assert [r.label for r in table.rows] == ["FS"] and table.comparisons == []


def test_oracle_cells_follow_their_variant_in_every_condition(hand_oracle):
    data = experiment_data.load(hand_oracle)
    assert data.conditions == ["mlp", "linear"]  # the oracle is no figure of its own
    assert data.user_models == ["mlp", "linear", "oracle"] and data.has_oracle
    assert [c.label for c in data.cells_of("mlp")] == [
        "FS",
        "PPL",
        "PPL (oracle)",
        "FS-PPL",
        "FS-PPL (oracle)",
    ]
    assert [c.key for c in data.cells_of("linear")] == ["fs", "ppl", "ppl-oracle", "fs-ppl-oracle"]
    # the same oracle trials in every condition, as FS
    assert data.cells_of("mlp")[2] is data.cells_of("linear")[2]
    assert [(c.variant, c.condition) for c in data.all_cells()] == [
        ("fs", None),
        ("ppl", "mlp"),
        ("ppl", "linear"),
        ("ppl", "oracle"),
        ("fs-ppl", "mlp"),
        ("fs-ppl", "oracle"),
    ]
    np.testing.assert_allclose(sorted(data.cell("fs-ppl", "oracle").finals), [0.1, 0.2, 0.3])


def test_condition_table_with_the_oracle_by_hand(hand_oracle):
    data = experiment_data.load(hand_oracle)
    table = experiment_data.condition_table(data, "mlp")
    rows = {r.key: r for r in table.rows}
    assert [r.label for r in table.rows][2] == "PPL (oracle)"
    assert rows["ppl-oracle"].final.mean == pytest.approx(1.0)  # (1.5 + 0.5) / 2
    assert rows["ppl-oracle"].final.sem == pytest.approx(0.5)
    assert rows["fs-ppl-oracle"].final.mean == pytest.approx(0.2)  # (0.2 + 0.1 + 0.3) / 3
    assert rows["fs-ppl-oracle"].final.sem == pytest.approx(0.1 / math.sqrt(3))
    assert [rows[k].reached for k in ("ppl-oracle", "fs-ppl-oracle")] == [1, 3]
    assert [rows[k].unfinished for k in ("ppl-oracle", "fs-ppl-oracle")] == [0, 1]
    # the paper's three pairs, then the learning gap and the premise
    pairs = [(c.first_key, c.second_key) for c in table.comparisons]
    assert pairs == [
        ("fs", "ppl"),
        ("fs", "fs-ppl"),
        ("ppl", "fs-ppl"),
        ("fs-ppl", "fs-ppl-oracle"),
        ("fs-ppl-oracle", "fs"),
    ]
    gap, premise = table.comparisons[3:]
    assert (gap.first, gap.second) == ("FS-PPL", "FS-PPL (oracle)")
    # (0.5, 0.25) vs (0.2, 0.1, 0.3): 0.5 above all three, 0.25 above two, below one
    assert gap.delta == pytest.approx(4 / 6)
    assert gap.mean_difference == pytest.approx(0.375 - 0.2)
    reference = scipy.stats.mannwhitneyu([0.5, 0.25], [0.2, 0.1, 0.3], alternative="two-sided")
    assert gap.p == pytest.approx(reference.pvalue)
    assert premise.delta == -1.0 and premise.p == pytest.approx(2 / math.comb(5, 2))
    assert premise.mean_difference == pytest.approx(0.2 - 2.0)
    # linear has no FS-PPL of its own: no learning gap, but the premise
    linear = experiment_data.condition_table(data, "linear")
    assert [(c.first, c.second) for c in linear.comparisons] == [
        ("FS", "PPL"),
        ("FS-PPL (oracle)", "FS"),
    ]


def test_a_store_without_the_oracle_has_no_oracle_cells(hand):
    data = experiment_data.load(hand)
    assert not data.has_oracle and "oracle" not in data.user_models
    for condition in data.conditions:
        table = experiment_data.condition_table(data, condition)
        assert not any("oracle" in r.key or "oracle" in r.label for r in table.rows)
        assert not any("oracle" in c.first_key + c.second_key for c in table.comparisons)


def test_an_oracle_only_experiment_is_its_own_condition(tmp_path):
    spec = [
        ("fs", None, [2.0, 1.0]),
        ("ppl", "oracle", [2.0, 0.5]),
        ("fs-ppl", "oracle", [1.0, 0.25]),
    ]
    store = fill_store(tmp_path / "r.db", "bound", spec)
    data = experiment_data.load(store)
    assert data.conditions == ["oracle"]
    table = experiment_data.condition_table(data, "oracle")
    assert [r.label for r in table.rows] == ["FS", "PPL (oracle)", "FS-PPL (oracle)"]
    assert [(c.first_key, c.second_key) for c in table.comparisons] == [
        ("fs", "ppl-oracle"),
        ("fs", "fs-ppl-oracle"),
        ("ppl-oracle", "fs-ppl-oracle"),
    ]
    store.close()
