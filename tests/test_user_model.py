import numpy as np
import pytest

from prefevo.robot.evaluate import Behaviors
from prefevo.users.model import UserModel, UserModelConfig, features


def fake_behaviors(n, rng):
    return Behaviors(
        fitness=rng.random(n),
        position_half=rng.random((n, 2)),
        position_end=rng.random((n, 2)),
        d_edge=rng.random(n),
        d_end=rng.random(n),
        max_y=rng.random(n),
        sensors_half=rng.random((n, 6)),
        sensors_end=rng.random((n, 6)),
    )


def test_feature_layouts(rng):
    b = fake_behaviors(4, rng)
    half = features(b, "half", "mlp")
    both = features(b, "half_and_end", "mlp")
    assert half.shape == (4, 6) and both.shape == (4, 12)  # FS-PPL: 6, PPL: 12 inputs
    np.testing.assert_array_equal(both[:, :6], b.sensors_half)
    np.testing.assert_array_equal(both[:, 6:], b.sensors_end)


def test_no_compass_replaces_compass_by_one(rng):
    b = fake_behaviors(3, rng)
    x = features(b, "half_and_end", "no-compass")
    np.testing.assert_array_equal(x[:, [5, 11]], np.ones((3, 2)))
    np.testing.assert_array_equal(x[:, :5], b.sensors_half[:, :5])


@pytest.mark.parametrize("condition, n_layers", [("mlp", 3), ("linear", 2), ("no-compass", 3)])
def test_architectures(rng, condition, n_layers):
    model = UserModel(UserModelConfig(condition=condition, standardize=False), seed=0)
    x = rng.random((6, 6))
    model.train(x, rng.random(6), iterations=5)
    assert model.network.n_layers_ == n_layers
    if condition != "linear":
        assert model.network.coefs_[0].shape == (6, 3)  # 6 inputs, 3 hidden


def test_training_reduces_error_and_is_seeded(rng):
    x = rng.random((8, 6))
    y = x[:, 0]
    errors = []
    for _ in range(2):
        model = UserModel(UserModelConfig(learning_rate=0.05, standardize=False), seed=3)
        before = np.mean((model.predict(x) - y) ** 2)
        model.train(x, y, iterations=2000)
        errors.append(np.mean((model.predict(x) - y) ** 2))
        assert errors[-1] < before / 2
    assert errors[0] == errors[1]


def test_untrained_model_has_no_opinion(rng):
    model = UserModel(UserModelConfig(), seed=0)
    np.testing.assert_array_equal(model.predict(rng.random((3, 6))), [0.5, 0.5, 0.5])


def test_bad_model_config():
    with pytest.raises(ValueError):
        UserModelConfig(condition="deep")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        UserModelConfig(hidden=0)


def test_standardising_lets_the_model_read_small_differences(rng):
    """Like leg photosensors: a common level plus differences of a few hundredths."""
    level = rng.uniform(0.1, 0.3, size=(40, 1))
    x = level + rng.normal(0.0, 0.01, size=(40, 6))
    y = (x[:, 1] > x[:, 4]).astype(float)  # which of two legs is brighter
    errors = {}
    for standardize in (False, True):
        model = UserModel(UserModelConfig(standardize=standardize), seed=0)
        model.fit_scaling(x)
        model.train(x, y, iterations=1500)
        errors[standardize] = float(np.mean((model.predict(x) - y) ** 2))
    assert errors[True] < errors[False] / 2


def test_standardising_model_needs_its_scaling(rng):
    model = UserModel(UserModelConfig(), seed=0)
    with pytest.raises(RuntimeError, match="fit_scaling"):
        model.train(rng.random((3, 6)), rng.random(3), iterations=1)
