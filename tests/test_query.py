"""Query strategies (section 2.2.2): which population member is shown next."""

import numpy as np
import pytest

from prefevo.run.trial import Trial
from prefevo.users.query import HighestPredictedScore, QueryByCommittee, RandomUnseen
from test_trial import small  # the same small trial


class Fixed:
    """A stand-in user model that predicts given scores."""

    def __init__(self, scores):
        self.scores = np.asarray(scores, dtype=float)

    def predict(self, features):
        return self.scores


def test_highest_score_skips_the_shown():
    unseen = np.array([True, False, True, True])
    assert HighestPredictedScore.pick(np.array([0.5, 0.9, 0.1, 0.7]), unseen) == 3


def test_committee_shows_where_its_models_disagree_most():
    members = [Fixed([0.5, 0.0, 0.5, 0.4]), Fixed([0.5, 1.0, 0.6, 0.9])]
    committee = QueryByCommittee(Fixed([0.5, 0.5, 0.5, 0.5]), members)
    features = np.zeros((4, 6))
    assert committee.choose(features, np.ones(4, dtype=bool)) == 1
    assert committee.choose(features, np.array([True, False, True, True])) == 3


def test_random_draws_each_unseen_member_and_no_shown_one():
    unseen = np.array([True, False, True, True, False])
    strategy = RandomUnseen(np.random.default_rng(0))
    drawn = [strategy.choose(np.zeros((5, 6)), unseen) for _ in range(200)]
    assert set(drawn) == {0, 2, 3}
    again = RandomUnseen(np.random.default_rng(0))
    assert [again.choose(np.zeros((5, 6)), unseen) for _ in range(200)] == drawn


@pytest.mark.parametrize("strategy", [HighestPredictedScore(Fixed([1.0])), RandomUnseen(None)])
def test_a_population_shown_entirely_is_refused(strategy):
    with pytest.raises(ValueError, match="shown already"):
        strategy.choose(np.zeros((1, 6)), np.zeros(1, dtype=bool))


def run(strategy):
    trial = Trial(small(query_strategy=strategy, generations=13, query_interval=2))
    while not trial.done:
        trial.step()
    return trial


def test_random_queries_differ_from_the_papers_and_reproduce():
    paper, drawn, again = run("highest-score"), run("random"), run("random")
    assert drawn.shown.ids == again.shown.ids
    assert drawn.result().final_genomes.tobytes() == again.result().final_genomes.tobytes()
    # the first pair is drawn at random by both (section 2.2); the rest are chosen
    assert paper.shown.ids[:2] == drawn.shown.ids[:2]
    assert len(drawn.shown.ids) == len(paper.shown.ids) == 8
    assert paper.shown.ids[2:] != drawn.shown.ids[2:]


def test_committee_trial_reproduces():
    a, b = run("committee"), run("committee")
    assert len(a.shown.ids) == 8
    assert a.shown.ids == b.shown.ids
    assert a.result().final_genomes.tobytes() == b.result().final_genomes.tobytes()
