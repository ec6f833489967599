import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from prefevo.users.preferences import (
    PreferenceMatrix,
    QuerySchedule,
    pairs_for_new_policy,
    scores,
)


def test_eq4_hand_computed():
    # A > B, B > C, A > C: row sums 2, 0, -2 -> c = 1, 0.5, 0
    p = np.array([[0, 1, 1], [-1, 0, 1], [-1, -1, 0]])
    np.testing.assert_allclose(scores(p), [1.0, 0.5, 0.0])


def test_eq4_intransitive_and_cant_tell():
    # A > B, B > C, C > A (a cycle), D unknown to all: every row sum 0 except none
    p = np.array([[0, 1, -1, 0], [-1, 0, 1, 0], [1, -1, 0, 0], [0, 0, 0, 0]])
    np.testing.assert_allclose(scores(p), [0.5, 0.5, 0.5, 0.5])  # equal row sums


def test_eq4_two_policies():
    np.testing.assert_allclose(scores(np.array([[0, -1], [1, 0]])), [0.0, 1.0])


@given(st.lists(st.sampled_from([-1, 0, 1]), min_size=1, max_size=45), st.integers(2, 10))
def test_eq4_properties(answers, n):
    matrix = PreferenceMatrix()
    for key in range(n):
        matrix.add(key)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    for (i, j), answer in zip(pairs, answers, strict=False):
        matrix.record(i, j, answer)
    p = matrix.matrix
    np.testing.assert_array_equal(p, -p.T)  # antisymmetric, zero diagonal
    c = matrix.scores()
    assert ((c >= 0) & (c <= 1)).all()
    rowsum = p.sum(axis=1)
    if len(answers) < len(pairs):  # not a full tournament: each policy's mean answer
        asked = np.zeros((n, n), dtype=bool)
        for i, j in pairs[: len(answers)]:
            asked[i, j] = asked[j, i] = True
        counts = asked.sum(axis=1)
        rowsum = np.divide(rowsum, counts, out=np.zeros(n), where=counts > 0)
    if rowsum.max() > rowsum.min():
        assert c[np.argmax(rowsum)] == 1.0 and c[np.argmin(rowsum)] == 0.0
    order = np.argsort(rowsum, kind="stable")
    assert (np.diff(c[order]) >= 0).all()  # scores follow row sums


def test_matrix_grows_by_a_row_and_column():
    matrix = PreferenceMatrix()
    assert matrix.add("a") == 0 and matrix.add("b") == 1
    matrix.record(0, 1, +1)
    assert matrix.add("c") == 2
    assert matrix.matrix.shape == (3, 3)
    np.testing.assert_array_equal(matrix.matrix[2], [0, 0, 0])
    with pytest.raises(ValueError, match="already been shown"):
        matrix.add("a")
    with pytest.raises(ValueError, match="answer"):
        matrix.record(0, 2, 2)
    with pytest.raises(ValueError, match="distinct"):
        matrix.record(1, 1, 1)


def test_state_round_trip():
    matrix = PreferenceMatrix()
    for key in (10, 20, 30):
        matrix.add(key)
    matrix.record(0, 1, 1, generation=0)
    matrix.record(0, 2, -1, generation=10)
    again = PreferenceMatrix.from_state(matrix.state())
    np.testing.assert_array_equal(again.matrix, matrix.matrix)
    assert again.keys == [10, 20, 30] and again.history == matrix.history


def test_mth_new_policy_meets_all_m_before_it():
    assert pairs_for_new_policy(1) == [(0, 1)]
    assert pairs_for_new_policy(4) == [(0, 4), (1, 4), (2, 4), (3, 4)]


def test_schedule():
    schedule = QuerySchedule(interval=10)
    assert [g for g in range(35) if schedule.due(g)] == [0, 10, 20, 30]
    with pytest.raises(ValueError):
        QuerySchedule(interval=0)


def test_eq4_generalised_to_an_incomplete_matrix():
    """Each policy's mean answer over the pairs it was asked, min-max scaled: on a
    full tournament eq. 4 as written (its bits), and the same scores in value."""
    rng = np.random.default_rng(3)
    n = 7
    full = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            full[i, j] = rng.choice([-1, 0, 1])
            full[j, i] = -full[i, j]
    asked = ~np.eye(n, dtype=bool)
    assert scores(full, asked).tobytes() == scores(full).tobytes()
    counts = asked.sum(axis=1)
    mean = full.sum(axis=1) / counts
    np.testing.assert_allclose(scores(full, asked), (mean - mean.min()) / np.ptp(mean))
    # three policies, 0 beat 1 and 1 beat 2; 0 and 2 never met: 0 > 1 > 2 by their means
    # (+1, 0, -1), where eq. 4 as written would give the same order by luck of the sums
    p = np.array([[0, 1, 0], [-1, 0, 1], [0, -1, 0]], dtype=float)
    met = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=bool)
    np.testing.assert_array_equal(scores(p, met), [1.0, 0.5, 0.0])
    # a policy 0 that beat the one it met, against 1 that beat one of two it met:
    # eq. 4's sums tie them (1 and 1), their means do not (1 and 0.5)
    p = np.array([[0, 1, 0, 0], [-1, 0, 1, 1], [0, -1, 0, 0], [0, -1, 0, 0]], dtype=float)
    met = p != 0
    c = scores(p, met)
    assert c[0] == 1.0 and 0 < c[1] < 1


def test_a_new_policy_meets_k_of_the_shown_ones():
    rng = np.random.default_rng(1)
    assert pairs_for_new_policy(3) == [(0, 3), (1, 3), (2, 3)]
    assert pairs_for_new_policy(3, 5, rng) == [(0, 3), (1, 3), (2, 3)]  # no more than k
    drawn = pairs_for_new_policy(9, 2, rng)
    assert len(drawn) == 2 and all(new == 9 and 0 <= e < 9 for e, new in drawn)
    assert drawn[0][0] < drawn[1][0]
    with pytest.raises(ValueError, match="query rng"):
        pairs_for_new_policy(9, 2)


def test_a_matrix_pickled_before_the_asked_pairs_were_kept_still_scores():
    import pickle

    matrix = PreferenceMatrix()
    for key in "abc":
        matrix.add(key)
    matrix.record(0, 1, +1)
    matrix.record(0, 2, -1)
    matrix.record(1, 2, +1)
    old = matrix.__dict__.copy()
    del old["_answered"]  # what a checkpoint of an earlier version holds
    revived = PreferenceMatrix.__new__(PreferenceMatrix)
    revived.__setstate__(old)
    assert revived.scores().tobytes() == matrix.scores().tobytes()
    assert pickle.loads(pickle.dumps(matrix)).scores().tobytes() == matrix.scores().tobytes()
