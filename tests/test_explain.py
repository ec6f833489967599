"""Symbolic regression of user models (section 4.1, Table 1, Fig. 4)."""

import contextlib
import json
import math
import sqlite3

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from prefevo.analysis.explain import output as explain_output
from prefevo.analysis.explain import procedure as explain
from prefevo.analysis.explain import regression
from prefevo.analysis.explain.expressions import (
    display_number,
    evaluate_expression,
    round_constants,
    simplify,
    size,
    to_string,
)
from prefevo.analysis.explain.procedure import HALF_AND_END_NAMES, HALF_NAMES
from prefevo.analysis.explain.regression import (
    FrontModel,
    RegressionConfig,
    pareto_front,
    symbolic_regression,
)
from prefevo.analysis.explain.stored import read_trial
from prefevo.cli import main
from prefevo.config import trial_config
from prefevo.run.driver import register_single_trial
from prefevo.store import Store, StoreError
from stored_trials import make_stored_trial

pytest.importorskip("pyoperon")

SMALL = RegressionConfig(generations=10, population_size=200, progress_every=5, seed=3)


def sensors(n=200, seed=0):
    """Inputs in the ranges of our sensors: photosensors in (0, 1), compass in [0, 1)."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0.05, 0.6, (n, 5)), rng.uniform(0.0, 1.0, n)])


def columns(x):
    return {name: x[:, i] for i, name in enumerate(HALF_NAMES)}


def assert_non_dominated(front):
    for a in front:
        for b in front:
            if a is not b:
                assert not (a.size <= b.size and a.r2 >= b.r2 and (a.size, a.r2) != (b.size, b.r2))
    assert [m.size for m in front] == sorted({m.size for m in front})  # one model per size
    assert all(a.r2 < b.r2 for a, b in zip(front, front[1:], strict=False))


# --- the engine on formulas of Table 1's form -------------------------------------------


def test_recovers_the_size_3_model_of_table_1():
    x = sensors()
    y = 0.83 - x[:, 4]  # Table 1, size 3: o = 0.83 - s5
    result = symbolic_regression(x, y, HALF_NAMES, SMALL)
    good = [m for m in result.front if m.r2 > 0.99]
    assert good, explain_output.format_table(result.front)
    best = good[0]
    assert best.size == 3
    assert best.expression == "0.83 - s5"
    prediction = np.broadcast_to(eval(best.exact, columns(x)), y.shape)
    np.testing.assert_allclose(prediction, y, atol=1e-5)
    assert_non_dominated(result.front)


def test_recovers_a_quotient_of_table_1():
    x = sensors(seed=1)
    y = 0.0733 / (0.194 + x[:, 5])  # Table 1, size 6 form: o = 0.0733 / (0.194 + s6)
    config = RegressionConfig(generations=20, population_size=300, progress_every=5, seed=4)
    result = symbolic_regression(x, y, HALF_NAMES, config)
    good = [m for m in result.front if m.r2 > 0.999]
    assert good, explain_output.format_table(result.front)
    assert good[0].size == 5
    assert good[0].expression == "0.0733/(0.194 + s6)"
    np.testing.assert_allclose(eval(good[0].exact, columns(x)), y, rtol=1e-4)


def test_front_is_non_dominated_and_starts_with_the_constant():
    x = sensors(seed=2)
    rng = np.random.default_rng(5)
    y = 0.01 / (0.09 + x[:, 1] + 0.46 * x[:, 5] ** 2 - 0.3 * x[:, 0]) + rng.normal(0, 0.01, 200)
    result = symbolic_regression(x, y, HALF_NAMES, SMALL)
    assert_non_dominated(result.front)
    assert result.front[0].size == 1 and abs(result.front[0].r2) < 1e-12  # o = mean(o)
    assert len(result.front) >= 3
    for model in result.front:  # the reported r^2 is that of the printed (exact) model
        value = np.broadcast_to(eval(model.exact, columns(x)), y.shape)
        assert regression.r_squared(y, value) == pytest.approx(model.r2, abs=1e-9)
    # progress (Fig. 4a) starts at the constant model and never gets worse
    best = [p.best_r2 for p in result.progress]
    assert result.progress[0].generation == 0 and best[0] == pytest.approx(0.0, abs=1e-12)
    assert best == sorted(best)
    assert result.progress[-1].generation == SMALL.generations == result.generations
    assert best[-1] == max(m.r2 for m in result.front)


def test_same_seed_same_front():
    x = sensors(seed=4)
    y = x[:, 2] * x[:, 5] - x[:, 4]
    config = RegressionConfig(generations=6, population_size=150, progress_every=3, seed=9)
    first = symbolic_regression(x, y, HALF_NAMES, config)
    second = symbolic_regression(x, y, HALF_NAMES, config)
    assert first.front == second.front
    assert first.deterministic
    assert [p.best_r2 for p in first.progress] == [p.best_r2 for p in second.progress]


def test_seconds_caps_the_search_and_is_flagged_nondeterministic():
    x = sensors(seed=6)
    y = x[:, 0] / (x[:, 1] + 0.3)
    config = RegressionConfig(generations=10_000, population_size=100, progress_every=5, seconds=1)
    result = symbolic_regression(x, y, HALF_NAMES, config)
    assert not result.deterministic
    assert result.generations < 10_000
    assert result.seconds < 10


def test_refuses_a_constant_output():
    x = sensors()
    with pytest.raises(ValueError, match="nothing to explain"):
        symbolic_regression(x, np.full(200, 0.5), HALF_NAMES, SMALL)


def test_refuses_mismatched_names():
    x = sensors()
    with pytest.raises(ValueError, match="names"):
        symbolic_regression(x, x[:, 0], HALF_NAMES[:5], SMALL)


def test_config_is_validated():
    with pytest.raises(ValueError, match="generations"):
        RegressionConfig(generations=0)
    with pytest.raises(ValueError, match="seconds"):
        RegressionConfig(seconds=-1.0)


# --- expressions ---------------------------------------------------------------------------


def c(v):
    return ("c", v)


def v(name):
    return ("v", name)


@pytest.mark.parametrize(
    ("tree", "text", "expected_size"),
    [
        (("+", c(0.83), ("*", c(-1.0), v("s5"))), "0.83 - s5", 3),
        (("+", ("*", c(-0.2), v("s6")), c(0.249)), "0.249 - 0.2*s6", 5),
        (("/", c(0.221), ("+", c(0.585), ("*", c(3.01), v("s6")))), "0.0734/(0.194 + s6)", 5),
        (("/", c(-0.0733), ("-", c(-0.194), v("s6"))), "0.0733/(0.194 + s6)", 5),
        (("*", ("*", c(-21.5), v("s3")), ("*", c(-2.18), v("s3"))), "46.9*s3*s3", 5),
        (("-", c(0.991), ("+", v("s4"), ("*", c(0.308), v("s6")))), "0.991 - s4 - 0.308*s6", 7),
        (("*", c(1.0), ("+", c(0.0), v("s1"))), "s1", 1),
        (("-", v("s2"), ("neg", v("s1"))), "s2 + s1", 3),
    ],
)
def test_simplify_and_print(tree, text, expected_size):
    shown = simplify(round_constants(simplify(tree)))
    assert to_string(shown, display_number) == text
    assert size(shown) == expected_size


def expressions():
    leaves = st.one_of(
        # float32-like constants, as operon's: no subnormals whose inverse overflows
        st.floats(-5, 5, allow_nan=False)
        .filter(lambda x: x == 0 or abs(x) > 1e-6)
        .map(lambda x: ("c", x)),
        st.sampled_from(HALF_NAMES).map(lambda n: ("v", n)),
    )
    return st.recursive(
        leaves,
        lambda sub: st.one_of(
            st.tuples(st.sampled_from("+-*/"), sub, sub),
            sub.map(lambda e: ("neg", e)),
        ),
        max_leaves=12,
    )


@settings(max_examples=200, deadline=None)
@given(expressions())
def test_simplify_and_printing_keep_the_value(tree):
    x = sensors(n=20, seed=7)
    with np.errstate(all="ignore"):
        before = evaluate_expression(tree, x, HALF_NAMES)
        after = simplify(tree)
        value = evaluate_expression(after, x, HALF_NAMES)
    try:
        with np.errstate(all="ignore"):
            text_value = eval(to_string(after), columns(x))
    except ZeroDivisionError:  # Python floats, unlike numpy's, refuse "0.0/0.0"
        assume(False)
    printed = np.broadcast_to(np.asarray(text_value, dtype=float), before.shape)
    ok = np.isfinite(before) & (np.abs(before) < 1e6)
    np.testing.assert_allclose(value[ok], before[ok], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(printed[ok], before[ok], rtol=1e-6, atol=1e-6)
    assert size(after) <= size(tree) + 1  # a rewrite never makes a model much longer


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(1, 30), st.floats(-1, 1, allow_nan=False)), min_size=1, max_size=30
    )
)
def test_pareto_front_property(points):
    models = [FrontModel(s, r, "", "") for s, r in points]
    front = pareto_front(models)
    assert_non_dominated(front)
    for m in models:  # everything left out is beaten (or equalled) by a kept model
        assert any(k.size <= m.size and k.r2 >= m.r2 for k in front)


# --- a stored trial ------------------------------------------------------------------------


def _make_trial(store, variant):
    return make_stored_trial(store, variant, generations=6, population=8, steps=100)


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    path = tmp_path_factory.mktemp("explain") / "r.db"
    with Store(path) as store:
        ids = {v: _make_trial(store, v) for v in ("fs", "ppl", "fs-ppl")}
        # a trial that never finished: registered, one chunk stored
        config = trial_config(dict(variant="fs-ppl", seed=11, generations=6, task={"steps": 100}))
        running = register_single_trial(store, config)
        store.mark_running(running)
    return path, ids, running


def test_explain_an_fs_ppl_trial(stored):
    path, ids, _ = stored
    with Store(path, readonly=True) as store:
        result = explain.explain_trial(store, ids["fs-ppl"], policies=12, config=SMALL)
        model = explain.load_user_model(store, ids["fs-ppl"])
    assert result.names == HALF_NAMES
    assert result.inputs.shape == (12, 6)
    np.testing.assert_array_equal(result.outputs, model.predict(result.inputs))
    assert result.generation_range == (4, 6)  # the later half of a 6-generation trial
    assert_non_dominated(result.regression.front)
    table = explain_output.format_table(result.regression.front)
    assert table.splitlines()[0].split() == ["size", "r^2", "user", "model"]
    assert "o = " in table


def test_explain_a_ppl_trial_uses_twelve_inputs(stored):
    path, ids, _ = stored
    with Store(path, readonly=True) as store:
        result = explain.explain_trial(store, ids["ppl"], policies=10, config=SMALL)
    assert result.names == HALF_AND_END_NAMES
    assert result.inputs.shape == (10, 12)


def test_explain_re_runs_the_policies_on_the_trials_own_robot(stored, tmp_path):
    """The same trial stored as one of a longer-legged robot: the same policies, other sensors."""
    path, ids, _ = stored
    longer_legs = tmp_path / "longer-legs.db"
    with (
        contextlib.closing(sqlite3.connect(path)) as source,
        contextlib.closing(sqlite3.connect(longer_legs)) as target,
    ):
        source.backup(target)
        (config_json,) = target.execute(
            "SELECT config_json FROM trials WHERE id = ?", (ids["fs-ppl"],)
        ).fetchone()
        config = json.loads(config_json)
        config["robot"]["leg_length"] = 0.6  # world v1's is 0.5
        target.execute(
            "UPDATE trials SET config_json = ? WHERE id = ?", (json.dumps(config), ids["fs-ppl"])
        )
        target.commit()
    with Store(path, readonly=True) as store:
        on_v1 = explain.explain_trial(store, ids["fs-ppl"], policies=12, config=SMALL)
    with Store(longer_legs, readonly=True) as store:
        assert read_trial(store, ids["fs-ppl"]).config.robot.leg_length == 0.6
        on_own = explain.explain_trial(store, ids["fs-ppl"], policies=12, config=SMALL)
    assert on_own.generation_range == on_v1.generation_range
    assert on_own.inputs.shape == on_v1.inputs.shape
    assert not np.array_equal(on_own.inputs, on_v1.inputs)


def test_sampling_takes_later_generations_first(stored):
    path, ids, _ = stored
    with Store(path, readonly=True) as store:
        snapshots = {s["generation"]: s for s in store.snapshots(ids["fs-ppl"])}
        trial = read_trial(store, ids["fs-ppl"])
        few, few_range = explain.sample_policies(trial, 5, np.random.default_rng(0))
        many, many_range = explain.sample_policies(trial, 1000, np.random.default_rng(0))
    later = np.vstack([s["genomes"] for g, s in snapshots.items() if g >= 4])
    assert few_range == (4, 6)
    assert all((later == g).all(axis=1).any() for g in few)
    assert len({g.tobytes() for g in few}) == 5
    everything = {g.tobytes() for s in snapshots.values() for g in s["genomes"]}
    assert many_range == (2, 6)
    assert {g.tobytes() for g in many} == everything


def test_explain_refuses_fs_unknown_and_unfinished_trials(stored):
    path, ids, running = stored
    with Store(path, readonly=True) as store:
        with pytest.raises(StoreError, match="no user model"):
            explain.explain_trial(store, ids["fs"], config=SMALL)
        with pytest.raises(StoreError, match="no trial 999"):
            explain.explain_trial(store, 999, config=SMALL)
        with pytest.raises(StoreError, match="not finished"):
            explain.explain_trial(store, running, config=SMALL)


def test_explain_command(stored, tmp_path, capsys):
    path, ids, _ = stored
    out = tmp_path / "ex"
    argv = ["explain", str(path), "--trial", str(ids["fs-ppl"]), "--policies", "12"]
    argv += ["--generations", "4", "--population", "100", "--out", str(out), "--json"]
    assert main(argv) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["front"][0]["size"] == 1
    for name in ("front_csv", "data_csv", "progress_csv", "front_png", "progress_png"):
        assert (out / f"trial-{ids['fs-ppl']}-{name.replace('_', '.')}").stat().st_size > 0
    header = (out / f"trial-{ids['fs-ppl']}-front.csv").read_text().splitlines()[0]
    assert header == "size,r2,expression,exact"
    data = (out / f"trial-{ids['fs-ppl']}-data.csv").read_text().splitlines()
    assert data[0] == "s1,s2,s3,s4,s5,s6,o" and len(data) == 13


def test_explain_figures_have_the_expected_size(stored, tmp_path):
    from PIL import Image

    front = [FrontModel(1, 0.0, "0.1", "0.1"), FrontModel(3, 0.5, "0.8 - s5", "0.8 - s5")]
    progress = [regression.ProgressPoint(0, 0.0, 0.0, 1), regression.ProgressPoint(5, 1.0, 0.5, 2)]
    for saved in (
        explain_output.save_front_figure(front, tmp_path / "front.png"),
        explain_output.save_progress_figure(progress, tmp_path / "progress.png"),
    ):
        with Image.open(saved) as image:
            assert image.format == "PNG"
            assert image.size == explain_output.FIGURE_PIXELS
            assert np.asarray(image.convert("L")).std() > 1  # not a blank page


def test_explain_command_errors_are_one_line(stored, capsys):
    path, ids, _ = stored
    assert main(["explain", str(path), "--trial", str(ids["fs"])]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fs trial" in err[0]
    assert main(["explain", str(path) + ".missing", "--trial", "1"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_r_squared_of_non_finite_prediction_is_minus_infinity():
    y = np.array([0.0, 1.0, 2.0])
    assert regression.r_squared(y, np.array([0.0, np.inf, 2.0])) == -math.inf
    assert regression.r_squared(y, y) == 1.0
