import numpy as np
import pytest

from prefevo.robot import sensors
from prefevo.robot.measures import end_state_photo
from prefevo.robot.model import DEFAULT_ROBOT, LEG_CORNERS, LEG_NAMES, RobotParameters
from prefevo.robot.readout import sense_at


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


@pytest.mark.bit_exact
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


# --- directional photosensors (RobotParameters.photo_directional) ---------------------

DIRECTIONAL = RobotParameters(photo_directional=True)


def test_direction_gain_hand_computed():
    body = np.zeros((1, 5, 2))
    facing = np.tile([1.0, 0.0], (1, 5, 1))
    light = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 3.0], [-2.0, 0.0], [0.0, 0.0]])
    gain = np.array([sensors.photo_direction(body[:, k : k + 1], facing[:, :1], light[k])[0, 0]
                     for k in range(5)])  # fmt: skip
    # facing the light, 45 degrees off, side on, facing away, on the light itself
    np.testing.assert_allclose(gain, [1.0, (1 + np.sqrt(0.5)) / 2, 0.5, 0.0, 1.0], atol=1e-15)
    # a facing with no horizontal part (the torso on its end) counts as side on
    assert sensors.photo_direction(body, np.zeros((1, 5, 2)), (3.0, 4.0))[0, 0] == 0.5


def test_facings_of_a_turned_torso():
    identity = np.eye(2)[None]
    facing = sensors.photo_facings(identity, np.array(LEG_CORNERS))
    np.testing.assert_array_equal(facing[0], [[0.0, 1.0], *LEG_CORNERS])
    quarter = np.array([[[0.0, -1.0], [1.0, 0.0]]])  # 90 degrees counter-clockwise
    facing = sensors.photo_facings(quarter, np.array(LEG_CORNERS))
    # forward turns to -x (left); the corner (x, y) to (-y, x)
    np.testing.assert_array_equal(facing[0], [[-1.0, 0.0], *[(-y, x) for x, y in LEG_CORNERS]])


@pytest.mark.parametrize("heading, gain", [(0, 1.0), (90, 0.5), (180, 0.0), (270, 0.5)])
def test_directional_torso_facing_the_light_or_away(task, heading, gain):
    placement = [[0.0, 0.0, 0.0, heading]]  # the light is straight ahead at heading 0
    isotropic = sense_at(task, placement).photo[0]
    directional = sense_at(task, placement, DIRECTIONAL).photo[0]
    assert directional[0] == pytest.approx(gain * isotropic[0], abs=1e-12)
    assert (directional <= isotropic + 1e-15).all()


def test_directional_leg_looking_at_the_light(task):
    # torso at (-4, 2) facing +y: the light (0, 6) lies exactly along the diagonal
    # (1, 1) through the back-left hip (-4.35, 1.65), which looks inward along it
    placement = [[-4.0, 2.0, 0.0, 0.0]]
    isotropic = sense_at(task, placement).photo[0]
    directional = sense_at(task, placement, DIRECTIONAL).photo[0]
    back_left = 1 + LEG_NAMES.index("back_left")
    assert directional[back_left] == pytest.approx(isotropic[back_left], rel=1e-12)
    # front left: its hip at (-4.35, 2.35) looks inward along (1, -1); the light is
    # at (4.35, 3.65) from it
    front_left = 1 + LEG_NAMES.index("front_left")
    cos = (4.35 - 3.65) / (np.sqrt(2) * np.hypot(4.35, 3.65))
    assert directional[front_left] == pytest.approx(isotropic[front_left] * (1 + cos) / 2)
    # front right: its hip (-3.65, 2.35) sees the light along (1, 1) and looks along (-1, -1)
    front_right = 1 + LEG_NAMES.index("front_right")
    assert directional[front_right] == pytest.approx(0.0, abs=1e-12)
    assert isotropic[front_right] > 0.05


def test_directional_end_state(task):
    # over the target the torso's sensor is on the light (gain 1) and every leg looks
    # inward at it (gain 1): s^(r) is the isotropic one, so eq. 1 still rewards nearness
    s_r = end_state_photo(task, DIRECTIONAL)
    assert s_r[0] == 1.0
    np.testing.assert_allclose(s_r, end_state_photo(task), rtol=1e-12)
    assert end_state_photo(task).tobytes() == end_state_photo(task, DEFAULT_ROBOT).tobytes()


def test_directional_fitness_does_not_reward_fleeing_the_light(task):
    # a robot standing still far from the light scores worse on eq. 1 than one near it
    from prefevo.robot.evaluate import evaluate

    near, far = (
        task.model_copy(update={"start": (0.0, 4.5)}),
        task.model_copy(update={"start": (0.0, -6.0)}),
    )
    still = np.zeros((1, 40))
    assert (
        evaluate(still, near, DIRECTIONAL).fitness[0] > evaluate(still, far, DIRECTIONAL).fitness[0]
    )


def test_direction_gain_with_buffers_is_the_plain_call_bit_for_bit():
    rng = np.random.default_rng(6)
    body = rng.uniform(-8.0, 8.0, size=(64, 5, 2))
    body[0, 0] = [0.0, 6.0]  # on the light
    rotation = rng.uniform(-1.0, 1.0, size=(64, 2, 2))
    rotation[1] = 0.0
    corners = np.array(LEG_CORNERS)
    facing = sensors.photo_facings(rotation, corners)
    buffered_facing = sensors.photo_facings(
        rotation, corners, out=np.empty((64, 5, 2)), scratch=np.empty((64, 4, 2))
    )
    assert facing.tobytes() == buffered_facing.tobytes()
    plain = sensors.photo_direction(body, facing, (0.0, 6.0))
    buffered = sensors.photo_direction(
        body, facing, np.array([0.0, 6.0]), out=np.empty((64, 5)), scratch=np.empty((64, 5, 7))
    )
    assert plain.tobytes() == buffered.tobytes()
    assert ((plain >= 0.0) & (plain <= 1.0)).all() and plain[0, 0] == 1.0
