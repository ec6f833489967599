import numpy as np
import pytest

from prefevo.robot import sensors
from prefevo.robot.evaluate import end_state_photo, sense_at


@pytest.mark.parametrize("heading, expected", [(0, 0.0), (90, 0.25), (180, 0.5), (270, 0.75)])
def test_compass_of_hand_placed_robots(task, heading, expected):
    readings = sense_at(task, [[0.0, 0.0, 0.0, heading]])
    assert readings.compass[0] == pytest.approx(expected, abs=1e-12)


def test_compass_matches_paper_convention():
    # forward (+y) -> 0, backward -> 0.5, facing right (+x) -> 0.75, left -> 0.25
    forward = np.array([[0.0, 1.0], [0.0, -1.0], [1.0, 0.0], [-1.0, 0.0]])
    np.testing.assert_allclose(sensors.compass(forward), [0.0, 0.5, 0.75, 0.25])


def test_compass_is_half_open():
    just_right_of_forward = np.array([[1e-18, 1.0]])
    value = sensors.compass(just_right_of_forward)
    assert 0.0 <= value[0] < 1.0


def test_touch_on_and_off_the_ground(task):
    standing = sense_at(task, [[0.0, 0.0, 0.0, 0.0]], settle_steps=50)
    lifted = sense_at(task, [[0.0, 0.0, 0.5, 0.0]])
    np.testing.assert_array_equal(standing.touch, [[1.0, 1.0, 1.0, 1.0]])
    np.testing.assert_array_equal(lifted.touch, [[0.0, 0.0, 0.0, 0.0]])


def test_photosensors_brighter_when_nearer(task):
    far, mid, near = sense_at(task, [[0, 0, 0, 0], [0, 3, 0, 0], [0, 5.5, 0, 0]]).photo
    assert (far < mid).all() and (mid < near).all()
    assert ((far >= 0.0) & (near <= 1.0)).all()


def test_photosensor_law_hand_computed():
    bodies = np.array([[[0.0, 6.0], [0.0, 4.0], [3.0, 2.0]]])  # d = 0, 2, 5
    values = sensors.photo(bodies, (0.0, 6.0), falloff=2.0)
    np.testing.assert_allclose(values, [[1.0, 0.5, 1.0 / (1.0 + 25.0 / 4.0)]])


def test_front_legs_brighter_when_facing_the_light(task):
    photo = sense_at(task, [[0.0, 0.0, 0.0, 0.0]]).photo[0]
    front = photo[1:3]  # front_left, front_right
    back = photo[3:5]
    assert (front > back).all()


def test_end_state_robot_is_brightest(task):
    s_r = end_state_photo(task)
    assert s_r[0] == pytest.approx(1.0)
    assert (s_r[1:] > 0.9).all() and (s_r <= 1.0).all()


def _plain_compass(forward: np.ndarray) -> np.ndarray:
    """The compass as first written: wrap with masks, then turn -0.0 into 0.0."""
    value = np.arctan2(-forward[:, 0], forward[:, 1]) / (2.0 * np.pi)
    value = np.where(value < 0.0, value + 1.0, value)
    return np.where(value >= 1.0, 0.0, value) + 0.0


def _plain_photo(xy: np.ndarray, light: tuple[float, float], falloff: float) -> np.ndarray:
    dx = xy[..., 0] - light[0]
    dy = xy[..., 1] - light[1]
    return 1.0 / (1.0 + (dx * dx + dy * dy) / (falloff * falloff))


def test_sensors_with_buffers_are_the_plain_formulas_bit_for_bit():
    # The simulation loop calls the sensors with out= and scratch= buffers and
    # fewer numpy calls; stored results stay reproducible only if the values are
    # exactly those of the plain formulas, edge cases of the compass included.
    rng = np.random.default_rng(5)
    angles = np.concatenate(
        [rng.uniform(-np.pi, np.pi, 5000), [0.0, np.pi, -np.pi, 1e-17, -1e-17, -5e-324]]
    )
    forward = np.column_stack([-np.sin(angles), np.cos(angles)])
    forward = np.vstack([forward, [[1e-18, 1.0], [-0.0, 1.0], [0.0, -1.0], [-0.0, -1.0]]])
    expected = _plain_compass(forward)
    out, scratch = np.empty(len(forward)), np.empty(len(forward))
    for value in (sensors.compass(forward), sensors.compass(forward, out=out, scratch=scratch)):
        assert value.tobytes() == expected.tobytes()
        assert ((value >= 0.0) & (value < 1.0)).all() and not np.signbit(value).any()

    xy = rng.uniform(-8.0, 8.0, size=(64, 5, 2))
    expected = _plain_photo(xy, (0.0, 6.0), 2.0)
    out, scratch = np.empty((64, 5)), np.empty((64, 5, 2))
    plain_call = sensors.photo(xy, (0.0, 6.0), 2.0)
    buffered = sensors.photo(xy, np.array([0.0, 6.0]), 2.0, out=out, scratch=scratch)
    assert plain_call.tobytes() == expected.tobytes() == buffered.tobytes()
