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
