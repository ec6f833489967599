"""The compiled control step reproduces the numpy formulas bit for bit."""

import os

import numpy as np
import pytest

from prefevo.robot import sensors
from prefevo.robot.controller import motor_outputs
from prefevo.robot.parameters import PHOTO_LEG_FACINGS

pytest.importorskip("numba")
kernel = pytest.importorskip("prefevo.robot.kernel")
switched_off = os.environ.get("PREFEVO_NUMBA") == "0"
needs_kernel = pytest.mark.skipif(switched_off, reason="PREFEVO_NUMBA=0")


@needs_kernel
def test_the_compiled_step_is_available():
    # numba is a dependency: without the kernel evaluate falls back to numpy (same
    # results, slower), and that should not go unnoticed.
    assert kernel.fused_kernel() is not None


@pytest.mark.parametrize("ufunc, signature", [(np.tanh, "dd"), (np.arctan2, "ddd")])
def test_numpys_own_loops_are_found(ufunc, signature):
    found = kernel._ufunc_loop(ufunc, signature)
    assert found is not None and found[0] != 0


def _fake_state(rng, n, nbody=7):
    """Random sensor inputs: the torso is body 1, the photo bodies 1..5; the compass
    sees its edge cases (-0.0, just right of forward: wraps to 1 - tiny -> 0)."""
    xpos = rng.uniform(-8.0, 8.0, size=(n, nbody, 3))
    xpos[:3, 1:6, :2] = [0.0, 6.0]  # on the light: distance 0
    xmat = rng.uniform(-1.0, 1.0, size=(n, nbody, 9))
    angles = rng.uniform(-np.pi, np.pi, n)
    xmat[:, 1, 1], xmat[:, 1, 4] = -np.sin(angles), np.cos(angles)
    edge = [[1e-18, 1.0], [-0.0, 1.0], [0.0, -1.0], [-0.0, -1.0], [0.0, 1.0], [-1e-300, 1.0]]
    xmat[3 : 3 + len(edge), 1, [1, 4]] = edge
    xmat[10:12, 1, [0, 1, 3, 4]] = 0.0  # a torso on its end: no horizontal facing
    sensordata = rng.choice([0.0, 1e-7, sensors.TOUCH_THRESHOLD, 1e-5, 3.0], size=(n, 6))
    for array in (xpos, xmat, sensordata):
        array.flags.writeable = False  # as the batch's bound outputs
    return xpos, xmat, sensordata


def _numpy_step(xpos, xmat, sensordata, weights, target, directional):
    body_xy = xpos[:, 1:6, :2]
    photo = sensors.photo(body_xy, (0.0, 6.0), 2.0)
    if directional:
        rotation = xmat[:, 1, :6].reshape(-1, 2, 3)[:, :, :2]
        facing = sensors.photo_facings(rotation, np.array(PHOTO_LEG_FACINGS))
        photo = photo * sensors.photo_direction(body_xy, facing, (0.0, 6.0))
    compass = sensors.compass(xmat[:, 1, 1:5:3])
    inputs = np.column_stack([sensors.touch(sensordata[:, 2:6]), photo, compass])
    deviation = np.cumsum(np.abs(photo - target), axis=1)[:, -1]
    return inputs, deviation, motor_outputs(weights, inputs) * np.radians(45.0)


@needs_kernel
@pytest.mark.parametrize("directional", [False, True])
@pytest.mark.bit_exact
def test_one_step_equals_the_numpy_formulas_bit_for_bit(directional):
    rng = np.random.default_rng(9)
    n = 5000
    xpos, xmat, sensordata = _fake_state(rng, n)
    weights = rng.normal(0.0, 3.0, size=(n, 4, 10))
    target = rng.uniform(0.0, 1.0, 5)
    params = np.zeros(kernel.N_PARAMS)
    params[: kernel.P_TARGET_PHOTO] = [0.0, 6.0, 4.0, 2.0 * np.pi, np.radians(45.0), 1e-6]
    params[kernel.P_TARGET_PHOTO : kernel.P_CORNERS] = target
    params[kernel.P_CORNERS : kernel.P_CORNERS + 8] = np.ravel(PHOTO_LEG_FACINGS)
    ids = np.array([1, 1, 2, int(directional), 0, 0, 0, 0], dtype=np.int64)
    fused = kernel.fused_kernel()
    inputs, work = np.empty((n, 10)), np.empty(kernel.work_size(n))
    error, max_y = rng.uniform(0.0, 5.0, n), rng.uniform(-8.0, 8.0, n)
    state = np.zeros((n, 9))  # ctrl is a strided view of the batch's state rows
    ctrl = state[:, 2:6]
    expected_error = error + _numpy_step(xpos, xmat, sensordata, weights, target, directional)[1]
    expected_max_y = np.maximum(max_y, xpos[:, 1, 1])
    fused.step(xpos, xmat, sensordata, weights, params, ids, fused.new_loops(), inputs, work,
               error, max_y, ctrl, True)  # fmt: skip
    expected_inputs, _, expected_ctrl = _numpy_step(
        xpos, xmat, sensordata, weights, target, directional
    )
    assert inputs.tobytes() == expected_inputs.tobytes()
    assert np.ascontiguousarray(ctrl).tobytes() == expected_ctrl.tobytes()
    assert error.tobytes() == expected_error.tobytes()
    assert max_y.tobytes() == expected_max_y.tobytes()
    assert ((inputs[:, 9] >= 0.0) & (inputs[:, 9] < 1.0)).all()
    assert not np.signbit(inputs[:, 9]).any()


@needs_kernel
def test_no_accumulation_at_step_zero():
    rng = np.random.default_rng(2)
    n = 4
    xpos, xmat, sensordata = _fake_state(rng, n * 4)
    xpos, xmat, sensordata = xpos[:n], xmat[:n], sensordata[:n]
    fused = kernel.fused_kernel()
    error = np.zeros(n)
    params = np.zeros(kernel.N_PARAMS)
    params[: kernel.P_TARGET_PHOTO] = [0.0, 6.0, 4.0, 2.0 * np.pi, 1.0, 1e-6]
    ids = np.array([1, 1, 2, 0, 0, 0, 0, 0], dtype=np.int64)
    inputs, work = np.empty((n, 10)), np.empty(kernel.work_size(n))
    fused.step(xpos, xmat, sensordata, np.ones((n, 4, 10)), params, ids, fused.new_loops(),
               inputs, work, error, np.zeros(n), np.zeros((n, 4)), False)  # fmt: skip
    assert (error == 0.0).all()


@needs_kernel
@pytest.mark.parametrize("clocked, products", [(False, False), (True, False), (True, True)])
@pytest.mark.bit_exact
def test_rangefinders_equal_the_numpy_formulas_bit_for_bit(clocked, products):
    rng = np.random.default_rng(11)
    n = 4000
    xpos, xmat, sensordata = _fake_state(rng, n)
    xpos = xpos.copy()
    xpos[:, 1, 2] = rng.choice([0.3, 0.655, 0.99, 1.0, 1.2, -0.1], n)  # below, at, above tops
    xpos[20:40, 1, :] = [1.0, 2.4, 0.655]  # inside the first box: contact
    xpos.flags.writeable = False
    angles = (0.0, 25.0, -25.0, 90.0, 180.0, -135.0)  # the axes give exact zeros
    directions, to_side = sensors.rangefinder_geometry(angles, (0.35, 0.35))
    slabs = sensors.obstacle_slabs(
        [(-2.7, 2.7, 2.3, 2.5, 1.0), (3.0, 4.0, -5.0, 5.0, 0.5), (-8.0, -6.0, -1.0, 1.0, 2.0)]
    )
    reach, height = 2.5, 0.05
    r, b = len(angles), slabs.shape[0]
    columns = 10 + 2 * clocked + r + 2 * r * products
    weights = rng.normal(0.0, 3.0, size=(n, 4, columns))
    target = rng.uniform(0.0, 1.0, 5)
    params = np.zeros(kernel.params_size(r, b))
    params[: kernel.P_TARGET_PHOTO] = [0.0, 6.0, 4.0, 2.0 * np.pi, np.radians(45.0), 1e-6]
    params[kernel.P_TARGET_PHOTO : kernel.P_CORNERS] = target
    params[kernel.P_CORNERS : kernel.P_CORNERS + 8] = np.ravel(PHOTO_LEG_FACINGS)
    params[kernel.P_CLOCK_SIN], params[kernel.P_CLOCK_COS] = 0.7, -1.3
    params[kernel.P_RAY_REACH], params[kernel.P_RAY_HEIGHT] = reach, height
    params[kernel.P_RAYS : kernel.P_RAYS + 3 * r] = np.column_stack([directions, to_side]).ravel()
    params[kernel.P_RAYS + 3 * r :] = slabs.ravel()
    ids = np.array([1, 1, 2, 0, int(clocked), r, b, int(products)], dtype=np.int64)
    fused = kernel.fused_kernel()
    inputs, work = np.empty((n, columns)), np.empty(kernel.work_size(n))
    ctrl = np.zeros((n, 4))
    fused.step(xpos, xmat, sensordata, weights, params, ids, fused.new_loops(), inputs, work,
               np.zeros(n), np.zeros(n), ctrl, True)  # fmt: skip
    paper_inputs, _, _ = _numpy_step(xpos, xmat, sensordata, weights[:, :, :10], target, False)
    rotation = xmat[:, 1, :6].reshape(-1, 2, 3)[:, :, :2]
    ranges = sensors.rangefinders(xpos[:, 1, :], rotation, directions, to_side, slabs, reach,
                                  height)  # fmt: skip
    clock = np.tile([0.7, -1.3], (n, 1))[:, : 2 * clocked]
    rhythm = np.stack([ranges * 0.7, ranges * -1.3], axis=2).reshape(n, -1)[:, : 2 * r * products]
    expected_inputs = np.column_stack([paper_inputs, clock, ranges, rhythm])
    assert inputs.tobytes() == expected_inputs.tobytes()
    expected_ctrl = motor_outputs(weights, expected_inputs) * np.radians(45.0)
    assert ctrl.tobytes() == expected_ctrl.tobytes()
    # the edge cases are there: readings of 0, of 1 (contact) and between
    assert (ranges == 0.0).any() and (ranges[20:40] == 1.0).all()
    assert ((ranges > 0.0) & (ranges < 1.0)).any()
