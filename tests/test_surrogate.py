import numpy as np
import pytest

from prefevo.users.base import ShownPolicy
from prefevo.users.surrogate import (
    SurrogateConfig,
    SurrogateUser,
    fs_ppl_preference,
    ppl_preference,
)


def policy(key, d_edge, d_end, max_y=0.0):
    return ShownPolicy(key, d_edge, d_end, max_y, (0.0, 0.0), (0.0, 0.0), np.zeros(40))


def answer_now(user, a, b):
    pending = user.request(a, b)
    trained = 0
    while (answer := pending.poll(trained)) is None:
        trained = 1
    return answer


def test_eq5_ppl_surrogate_hand_computed():
    # (1 + 5) / 2 = 3 beats (4 + 3) / 2 = 3.5, though its dEnd is worse
    a, b = policy(0, 1.0, 5.0), policy(1, 4.0, 3.0)
    assert ppl_preference(a, b) == 1 and ppl_preference(b, a) == -1


def test_eq8_fs_ppl_surrogate_hand_computed():
    # only dEdge counts: a is nearer the edge though much further from the target
    a, b = policy(0, 1.0, 9.0), policy(1, 2.0, 0.1)
    assert fs_ppl_preference(a, b) == 1 and fs_ppl_preference(b, a) == -1


def test_identical_behaviour_cant_tell():
    assert ppl_preference(policy(0, 1.0, 2.0), policy(1, 1.0, 2.0)) == 0


def test_fs_ppl_surrogate_stops_for_good_after_y_above_3():
    user = SurrogateUser("edge", SurrogateConfig(latency=1), np.random.default_rng(0), 3.0)
    a, b = policy(0, 1.0, 2.0), policy(1, 2.0, 1.0)
    assert answer_now(user, a, b) == 1
    user.observe(np.array([2.9, 2.99]))
    assert user.active
    user.observe(np.array([1.0, 3.01]))
    assert not user.active
    user.observe(np.array([0.0]))  # robots falling back behind the barrier change nothing
    assert not user.active
    with pytest.raises(RuntimeError, match="stopped"):
        user.request(a, b)


def test_ppl_surrogate_never_stops():
    user = SurrogateUser("edge_and_end", SurrogateConfig(), np.random.default_rng(0))
    user.observe(np.array([100.0]))
    assert user.active


def test_latency_and_fatigue_in_training_iterations():
    user = SurrogateUser(
        "edge", SurrogateConfig(latency=30, fatigue=10.0), np.random.default_rng(0)
    )
    a, b = policy(0, 1.0, 2.0), policy(1, 2.0, 1.0)
    for answers_given in range(3):
        pending = user.request(a, b)
        waited = 0
        while pending.poll(waited and 1) is None:
            waited += 1
        assert waited == 30 + 10 * answers_given


def test_noise_flips_about_the_given_share():
    user = SurrogateUser("edge", SurrogateConfig(noise=0.3, latency=1), np.random.default_rng(1))
    a, b = policy(0, 1.0, 2.0), policy(1, 2.0, 1.0)
    answers = np.array([answer_now(user, a, b) for _ in range(2000)])
    assert 0.26 < (answers == -1).mean() < 0.34


def test_bad_surrogate_config():
    for kwargs in ({"noise": 1.5}, {"latency": 0}, {"fatigue": -1.0}):
        with pytest.raises(ValueError):
            SurrogateConfig(**kwargs)
