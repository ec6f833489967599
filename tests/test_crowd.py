"""A crowd of surrogate users answering one trial (TrialConfig.crowd): the setting and
its checks, every member's answer in P and in the store with its member, the quickest
k closing a pair, skips, and the same bits from the same seed, resumed or not."""

from __future__ import annotations

import hashlib
from collections import Counter, defaultdict

import numpy as np
import pytest

from prefevo.config import trial_config
from prefevo.errors import ConfigError
from prefevo.run.driver import run_experiment
from prefevo.run.experiment import experiment_from_dict
from prefevo.run.lockstep import run_trial
from prefevo.run.trial import Trial
from prefevo.store import Store
from prefevo.users.base import ShownPolicy
from prefevo.users.crowd import CrowdMemberTraits, SurrogateCrowd
from prefevo.users.preferences import PreferenceMatrix, scores
from stored_trials import make_stored_trial, small_experiment

#: B-Pref's teachers as the anchor: a noisy one, a myopic one (eq. 8's near goal, the
#: barrier's edge, in a PPL trial judged by eq. 5), one that skips; and two of the paper's.
TEACHERS = [
    {"latency": 20},
    {"latency": 20, "noise": 0.2},
    {"latency": 25, "rule": "edge"},
    {"latency": 30, "skip": 0.5},
    {"latency": 40, "fatigue": 2.0},
]


def crowd_trial(variant="ppl", crowd=TEACHERS, **overrides):
    raw = dict(
        variant=variant,
        seed=5,
        generations=9,
        population=8,
        train_after_round=20,
        query_interval=3,
        task={"steps": 100},
        crowd=crowd,
    )
    raw.update(overrides)
    return trial_config(raw)


def digest(result):
    h = hashlib.sha256()
    for r in result.records:
        h.update(repr(r.as_dict()).encode())
    h.update(result.final_genomes.tobytes())
    h.update(repr(result.preferences).encode())
    return h.hexdigest()


def answers_by_pair(result):
    """(first id, second id) -> the members who answered it, in the order stored."""
    pairs = defaultdict(list)
    for p in result.preferences:
        pairs[(p["first"], p["second"])].append(p["member"])
    return pairs


# --- the setting -------------------------------------------------------------------------


def test_without_a_crowd_the_stored_form_is_as_before():
    dumped = trial_config({}).model_dump(mode="json")
    assert "crowd" not in dumped and "crowd_answers" not in dumped
    stored = crowd_trial().model_dump(mode="json")
    assert len(stored["crowd"]) == 5 and stored["crowd"][2]["rule"] == "edge"
    assert trial_config(stored) == crowd_trial()  # a stored crowd reads back the same


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"crowd_answers": 6}, "crowd_answers = 6 needs a crowd of at least as many members"),
        ({"crowd": [], "crowd_answers": 1}, "needs a crowd of at least as many members"),
        ({"noise": 0.1}, "noise: the one surrogate's; a crowd's members set their own"),
        ({"crowd": [{"skip": 1.0}]}, "crowd.0.skip"),
        ({"crowd": [{"rule": "end"}]}, "crowd.0.rule"),
        ({"crowd": [{"latency": 0}]}, "crowd.0.latency"),
        ({"crowd": [{"noise": 0.1, "patience": 3}]}, "crowd.0.patience"),
        ({"crowd": [{}] * 101}, "crowd"),
    ],
)
def test_a_bad_crowd_is_one_line_per_problem(changes, message):
    with pytest.raises(ConfigError) as caught:
        crowd_trial(**changes)
    assert any(message in line for line in caught.value.problems), caught.value.problems


def test_an_experiments_trial_table_takes_a_crowd_and_the_store_keeps_every_member(tmp_path):
    raw = small_experiment("crowd", variants=["fs", "ppl", "fs-ppl"], user_models=["mlp"])
    trial = {k: v for k, v in raw["trial"].items() if k != "latency"}
    raw["trial"] = {**trial, "crowd": [{"latency": 5}, {"latency": 6, "noise": 0.3}]}
    config = experiment_from_dict(raw)  # fs ignores the crowd, as every user setting
    with Store(tmp_path / "r.db") as store:
        assert run_experiment(config, store, workers=1).done == 3
        rows = {row.variant: row for row in store.trials("crowd")}
        assert store.preferences(rows["fs"].id) == []
        stored = store.preferences(rows["ppl"].id)
        assert stored and all(p["member"] in (0, 1) for p in stored)
        # each pair by both members, in the order they answered
        assert Counter(p["member"] for p in stored) == {0: len(stored) // 2, 1: len(stored) // 2}


def test_a_store_from_before_crowds_reads_as_it_is_and_gets_the_member_on_write(tmp_path):
    import sqlite3

    db = tmp_path / "v4.db"
    with Store(db) as store:
        trial_id = make_stored_trial(store, "ppl", generations=3)
        stored = store.preferences(trial_id)
    old = sqlite3.connect(db)  # as schema version 4 kept it
    old.execute("ALTER TABLE preferences DROP COLUMN member")
    old.execute("UPDATE meta SET value = '4' WHERE key = 'schema_version'")
    old.commit()
    old.close()
    with Store(db, readonly=True) as store:
        assert store.preferences(trial_id) == stored and "member" not in stored[0]
    with Store(db) as store:  # a writer migrates it
        assert store.query("SELECT value FROM meta WHERE key = 'schema_version'")[0][0] == "5"
        assert store.query("SELECT COUNT(*) FROM preferences WHERE member IS NULL")[0][0] == len(
            stored
        )
        assert store.preferences(trial_id) == stored


# --- P ----------------------------------------------------------------------------------


def test_a_crowds_answers_add_up_in_p_and_its_scores_are_means_over_answers():
    matrix = PreferenceMatrix()
    for key in "abc":
        matrix.add(key)
    for member, answer in ((0, 1), (1, 1), (2, -1)):  # a over b, two to one
        matrix.record(0, 1, answer, member=member)
    for member in (0, 1, 2):
        matrix.record(1, 2, 1, member=member)  # b over c, all three
        matrix.record(0, 2, 1, member=member)
    assert matrix.matrix[0, 1] == 1 and matrix.matrix[1, 0] == -1
    assert [p.member for p in matrix.history[:3]] == [0, 1, 2]
    # every pair got three answers: eq. 4 on the sums
    assert matrix.scores() == pytest.approx(scores(matrix.matrix))
    assert PreferenceMatrix.from_state(matrix.state()).history == matrix.history
    # a pair one fewer answered: each policy's mean over its answers, min-max scaled
    matrix.add("d")
    matrix.record(3, 0, 1, member=0)
    means = np.array([(1 + 3 - 1) / 7, (-1 + 3) / 6, -6 / 6, 1 / 1])
    expected = (means - means.min()) / (means.max() - means.min())
    assert matrix.scores() == pytest.approx(expected)


def test_the_quickest_k_close_a_pair_and_a_skip_is_no_answer():
    members = [
        CrowdMemberTraits("edge", latency=30),
        CrowdMemberTraits("edge", latency=10),
        CrowdMemberTraits("edge", latency=20, skip=0.999_999),
    ]
    near = ShownPolicy(1, 1.0, 2.0, 0.0, (0, 0), (0, 0), np.zeros(40))
    far = ShownPolicy(2, 3.0, 1.0, 0.0, (0, 0), (0, 0), np.zeros(40))
    crowd = SurrogateCrowd(members, np.random.SeedSequence(3), needed=2)
    pending = crowd.request(near, far)
    assert pending.poll(0) is None and pending.poll(20) is None  # only member 1 answered
    answers = pending.poll(10)  # 30 iterations: member 0 too; member 2 skipped
    assert [(a.member, a.answer) for a in answers] == [(1, 1), (0, 1)]
    everyone = SurrogateCrowd(members, np.random.SeedSequence(3)).request(near, far)
    assert everyone.poll(29) is None
    assert [a.member for a in everyone.poll(1)] == [1, 0]  # once every member is through


# --- trials ----------------------------------------------------------------------------


def test_every_member_answers_every_pair_and_the_model_trains_on_all():
    result = run_trial(crowd_trial(crowd=TEACHERS[:3]))
    pairs = answers_by_pair(result)
    assert pairs and all(sorted(members) == [0, 1, 2] for members in pairs.values())
    # members 0 and 1 answer at once (20 iterations): in an order drawn for each pair
    assert {tuple(members[:2]) for members in pairs.values()} == {(0, 1), (1, 0)}
    assert result.records[-1].preferences == len(result.preferences) == 3 * len(pairs)


def test_k_answers_close_a_pair_the_quickest_first():
    """Four of five close each pair: the three quickest always, then the skipper (30
    iterations) where it answers, the slow one (40 and more) where it skips."""
    result = run_trial(crowd_trial(crowd_answers=4))
    pairs = answers_by_pair(result)
    assert all(len(members) == 4 for members in pairs.values())
    assert all(set(members[:3]) == {0, 1, 2} for members in pairs.values())
    counts = Counter(m for members in pairs.values() for m in members)
    assert 0 < counts[3] < len(pairs) and counts[3] + counts[4] == len(pairs)


def test_a_skipping_member_answers_fewer_pairs():
    result = run_trial(crowd_trial())
    counts = Counter(p["member"] for p in result.preferences)
    pairs = len(answers_by_pair(result))
    assert counts[0] == counts[1] == counts[2] == counts[4] == pairs
    assert 0 < counts[3] < pairs


def test_fs_ppls_crowd_stops_as_one():
    import prefevo.run.trial as trial_module

    trial = Trial(crowd_trial("fs-ppl", generations=12, crowd=TEACHERS[:2], stop_rule="any"))
    while not trial.done:
        behaviors = trial_module.evaluate(trial.ask(), trial.config.task, trial.config.robot)
        if trial.generation >= 4:
            behaviors.max_y[:] = 3.5  # every robot gets past the barrier from generation 4
        trial.tell(behaviors)
    result = trial.result()
    assert result.user_stopped_at == 4 and not result.records[-1].user_active
    assert {p["member"] for p in result.preferences} == {0, 1}
    assert max(p["generation"] for p in result.preferences) < 4


@pytest.mark.bit_exact
def test_the_same_seed_gives_the_same_crowd_bit_for_bit():
    first, again = run_trial(crowd_trial()), run_trial(crowd_trial())
    assert digest(first) == digest(again)
    assert digest(run_trial(crowd_trial(seed=6))) != digest(first)


@pytest.mark.bit_exact
def test_a_resumed_crowd_trial_is_bit_identical():
    config = crowd_trial(checkpoint_every=3, crowd_answers=3)
    checkpoints = {}
    whole = run_trial(config, on_checkpoint=lambda g, blob: checkpoints.setdefault(g, blob))
    resumed = run_trial(config, resume_from=checkpoints[3])
    assert digest(resumed) == digest(whole)


def test_a_members_answers_come_from_its_own_stream():
    """Member 0 flips the same coins whoever stands beside it: its answers to the
    first pair are the same in a crowd of two and of five."""
    noisy = [{"latency": 20, "noise": 0.5}]
    two = Trial(crowd_trial(crowd=noisy + TEACHERS[:1]))
    five = Trial(crowd_trial(crowd=noisy + TEACHERS[:4]))
    for trial in (two, five):
        trial.step()
    first = [(p.answer, p.member) for p in two.preferences.history if p.member == 0]
    assert first == [(p.answer, p.member) for p in five.preferences.history if p.member == 0]
