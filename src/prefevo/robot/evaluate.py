"""Evaluate many controllers at once on MuJoCo's batched simulator.

:func:`evaluate` runs every genome of an ``(n, 40)`` array for T control steps,
one :class:`mujoco.batch.Batch` per thread: MuJoCo steps the simulations without
the GIL, and between two of its calls one compiled call
(:mod:`prefevo.robot.kernel`, also without the GIL) reads the sensors, adds the
step to eq. 1's sum and sets the motor targets, so that Python stays out of the
inner loop. Where that kernel is not available the same formulas run as numpy
expressions vectorised over robots, with the same results bit for bit. A
simulation's result does not depend on the batch size, its other members or the
thread count, and equals that of a plain loop over one ``MjData`` per robot bit
for bit.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, NamedTuple

import mujoco
import mujoco.batch
import numpy as np

from prefevo.robot import sensors
from prefevo.robot.behaviors import Behaviors, concatenate
from prefevo.robot.controller import N_MOTORS, motor_outputs, validate_genomes
from prefevo.robot.measures import (
    add_photo_error,
    distance,
    end_state_photo,
    fitness_from_photo_error,
)
from prefevo.robot.model import build_model
from prefevo.robot.parameters import (
    DEFAULT_ROBOT,
    LEG_NAMES,
    RobotParameters,
)
from prefevo.robot.readout import (
    FEATURE_COLUMNS,
    LEG_FACINGS,
    PHOTO_COLUMNS,
    InputRow,
    Readout,
    rhythm_products,
)
from prefevo.task import PLACEMENT_COLUMN, Task

if TYPE_CHECKING:
    from prefevo.robot.kernel import FusedKernel

#: Number of user-model features per read-out: five photosensors and the compass.
N_FEATURES = sensors.N_PHOTO + 1


def default_threads() -> int:
    """Threads for the batch: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


_WINDOW = 100
"""Steps of readings kept for eq. 1's sum, which is folded in once per window."""


def evaluate(
    genomes: object,
    task: Task,
    robot: RobotParameters = DEFAULT_ROBOT,
    *,
    threads: int | None = None,
    pose_every: int | None = None,
    hip_angles: np.ndarray | None = None,
) -> Behaviors:
    """Simulate each genome for ``task.steps`` control steps; see :class:`Behaviors`.

    Args:
        genomes: ``(n, 40)`` weights (a single ``(40,)`` genome is accepted too).
        task: the world and T.
        robot: physical parameters (the calibrated defaults unless studying them).
        threads: simulation threads; default, the cores available.
        pose_every: record body poses every this many control steps, for replay.
        hip_angles: ``(n, 4)`` start angles of the hips in radians, one row per genome
            (a perturbed start: :mod:`prefevo.run.robustness`), one run each, or
            ``(n, 5)``: start rows whose fifth column moves the obstacles along x for
            that run (a world that places them, :attr:`Task.placement_x_m`); None starts
            every robot from the rest pose, as the paper does, or, in a task with noise
            in evaluation (``task.noisy``), from each of the task's start angles
            (:meth:`Task.start_angles`), its behaviour the mean of those runs
            (:meth:`Behaviors.mean_over`). The same start as
            :meth:`prefevo.robot.episodes.Episodes.reset`'s.

    Each control step reads the sensors (touch, photo, compass), sets the motor
    targets ``tanh(W x) * 45 deg`` and advances the physics by ``robot.substeps``
    steps. Readings after step t are s^(t) of eq. 1; they are MuJoCo's derived
    quantities of the last physics substep.

    With several threads the robots are split into one group per thread, each
    simulated in its own :class:`mujoco.batch.Batch` by its own Python thread.
    MuJoCo releases the GIL while it steps, and so does the compiled step between
    its calls, so the groups' threads run side by side.
    """
    weights = validate_genomes(genomes, robot.n_weights).reshape(-1, N_MOTORS, robot.n_inputs)
    if threads is None:
        threads = default_threads()
    if not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads must be a positive integer, got {threads!r}")
    if pose_every is not None and (not isinstance(pose_every, int) or pose_every < 1):
        raise ValueError(f"pose_every must be a positive integer or None, got {pose_every!r}")
    starts = None
    if hip_angles is not None:
        starts = np.asarray(hip_angles, dtype=np.float64)
        columns = (N_MOTORS, N_MOTORS + 1)
        if (
            starts.ndim != 2
            or starts.shape[0] != weights.shape[0]
            or starts.shape[1] not in columns
            or not np.isfinite(starts).all()
        ):
            raise ValueError(
                f"hip_angles must be finite, shape ({weights.shape[0]}, {N_MOTORS}) or "
                f"({weights.shape[0]}, {N_MOTORS + 1}) with each run's obstacle shift, "
                f"got shape {starts.shape}"
            )
    runs = 1
    if starts is None and task.noisy:  # noise in evaluation: the task's own starts
        angles = task.start_angles()
        runs = angles.shape[0]
        weights = np.repeat(weights, runs, axis=0)
        starts = np.tile(angles, (weights.shape[0] // runs, 1))
    kernel = _kernel()  # loaded (or compiled) once, before the threads start

    def simulate(rows: np.ndarray | slice, hips: np.ndarray | None, world: Task) -> Behaviors:
        return _simulate_threads(weights[rows], hips, world, robot, threads, pose_every, kernel)

    if starts is not None and starts.shape[1] > PLACEMENT_COLUMN:
        behaviors = _by_placement(starts, task, simulate)
    else:
        behaviors = simulate(slice(None), starts, task)
    return behaviors if runs == 1 else behaviors.mean_over(runs)


def _by_placement(
    starts: np.ndarray,
    task: Task,
    simulate: Callable[[np.ndarray, np.ndarray, Task], Behaviors],
) -> Behaviors:
    """Runs whose starts place the obstacles (a fifth column, Task.placement_x_m): the
    runs of each placement together in the world it makes (Task.placed), their
    behaviours back in the order of the rows. A run's result does not depend on the
    others simulated with it, so grouping changes no bit."""
    shifts, placement_of_row = np.unique(starts[:, PLACEMENT_COLUMN], return_inverse=True)
    parts, order = [], []
    for index, shift in enumerate(shifts):
        rows = np.flatnonzero(placement_of_row == index)
        hips = np.ascontiguousarray(starts[rows, :PLACEMENT_COLUMN])
        parts.append(simulate(rows, hips, task.placed(float(shift))))
        order.append(rows)
    behaviors = parts[0] if len(parts) == 1 else concatenate(parts)
    return behaviors.take(np.argsort(np.concatenate(order), kind="stable"))


def _simulate_threads(
    weights: np.ndarray,
    starts: np.ndarray | None,
    task: Task,
    robot: RobotParameters,
    threads: int,
    pose_every: int | None,
    kernel: FusedKernel | None,
) -> Behaviors:
    """The robots split into one group per thread, each group in its own batch."""
    target_photo = end_state_photo(task, robot)

    def simulate(group: tuple[np.ndarray, np.ndarray | None]) -> Behaviors:
        group_weights, group_starts = group
        return _simulate(
            group_weights, task, robot, pose_every, kernel, target_photo, hips=group_starts
        )

    count = min(threads, weights.shape[0])
    split_starts = [None] * count if starts is None else np.array_split(starts, count)
    groups = [
        (g, h) for g, h in zip(np.array_split(weights, count), split_starts, strict=True) if len(g)
    ]
    if len(groups) == 1:
        return simulate(groups[0])
    with ThreadPoolExecutor(max_workers=len(groups)) as pool:
        return concatenate(list(pool.map(simulate, groups)))


def _recorded_controls(
    genomes: object, task: Task, robot: RobotParameters = DEFAULT_ROBOT
) -> tuple[Behaviors, np.ndarray]:
    """The robots' behaviours and the motor targets they were given at each control
    step, ``(n, T, nu)``, for replaying their motion open-loop (the benchmark's
    ceiling). One group on this thread: the motion does not depend on grouping."""
    weights = validate_genomes(genomes, robot.n_weights).reshape(-1, N_MOTORS, robot.n_inputs)
    controls = np.empty((weights.shape[0], task.steps, build_model(task, robot).nu))
    target_photo = end_state_photo(task, robot)
    behaviors = _simulate(weights, task, robot, None, _kernel(), target_photo, controls)
    return behaviors, controls


def hip_addresses(model: mujoco.MjModel) -> np.ndarray:
    """Where the four hips' angles are in ``qpos``, in leg order."""
    return np.array([model.joint(f"{name}_hip").qposadr[0] for name in LEG_NAMES], dtype=np.intp)


def _kernel() -> FusedKernel | None:
    """The compiled control step, or None for the numpy formulas (same results)."""
    from prefevo.robot.kernel import fused_kernel  # imports numba: only when simulating

    return fused_kernel()


class _Run(NamedTuple):
    """What a simulation loop hands back to :func:`_simulate`."""

    photo_error: np.ndarray
    max_y: np.ndarray
    position_half: np.ndarray
    sensors_half: np.ndarray
    sensors_end: np.ndarray
    poses: list[np.ndarray]


def _simulate(
    weights: np.ndarray,
    task: Task,
    robot: RobotParameters,
    pose_every: int | None,
    kernel: FusedKernel | None,
    target_photo: np.ndarray,
    record_ctrl: np.ndarray | None = None,
    hips: np.ndarray | None = None,
) -> Behaviors:
    """One batch of robots, ``weights`` ``(n, 4, 10)``, on one thread.

    ``target_photo`` is s^(r) of eq. 1 (:func:`end_state_photo`). ``record_ctrl``
    ``(n, T, nu)``, if given, receives the motor targets of every step (the
    benchmark replays them open-loop). ``hips`` ``(n, 4)``: the hips' start angles
    (None: the rest pose).
    """
    n = weights.shape[0]
    model = build_model(task, robot)
    batch = mujoco.batch.Batch(model, nsim=n, nthread=1)
    # bind before any call: outputs fill on calls
    readout = Readout(model, batch, task, robot, poses=pose_every is not None)
    ctrl = batch.bind("ctrl")
    if hips is None:
        batch.reset()  # runs mj_forward: the readings at t = 0
    else:  # what Episodes.reset does with hip angles
        qpos = batch.bind("qpos")
        batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        qpos[:, hip_addresses(model)] = hips
        batch.forward()
    loop = _kernel_loop if kernel is not None else _numpy_loop
    run = loop(
        weights, task, robot, pose_every, kernel, batch, readout, ctrl, target_photo, record_ctrl
    )
    position_end = readout.torso_xy.copy()
    fitness = fitness_from_photo_error(run.photo_error, task.fitness_count)
    return Behaviors(
        fitness=fitness,
        position_half=run.position_half,
        position_end=position_end,
        d_edge=distance(run.position_half, task.edge_point),  # eq. 6
        d_end=distance(position_end, task.target),  # eq. 7
        max_y=run.max_y,
        sensors_half=run.sensors_half,
        sensors_end=run.sensors_end,
        poses=None if pose_every is None else np.stack(run.poses, axis=1),
        pose_every=pose_every,
    )


def _kernel_loop(
    weights: np.ndarray,
    task: Task,
    robot: RobotParameters,
    pose_every: int | None,
    kernel: FusedKernel | None,
    batch: mujoco.batch.Batch,
    readout: Readout,
    ctrl: np.ndarray,
    target_photo: np.ndarray,
    record_ctrl: np.ndarray | None,
) -> _Run:
    """The step loop with one compiled call between two physics calls."""
    from prefevo.robot import kernel as k

    assert kernel is not None
    n = weights.shape[0]
    n_rays, n_boxes = readout.n_rays, readout.obstacle_slabs.shape[0]
    params = np.zeros(k.params_size(n_rays, n_boxes))
    params[k.P_LIGHT_X], params[k.P_LIGHT_Y] = readout.light
    params[k.P_FALLOFF_SQ] = readout.light_falloff * readout.light_falloff
    params[k.P_TURN] = 2.0 * np.pi
    params[k.P_MOTOR_RANGE] = np.radians(robot.motor_range_deg)
    params[k.P_TOUCH_THRESHOLD] = sensors.TOUCH_THRESHOLD
    params[k.P_TARGET_PHOTO : k.P_TARGET_PHOTO + sensors.N_PHOTO] = target_photo
    params[k.P_CORNERS : k.P_CORNERS + 8] = LEG_FACINGS.ravel()
    ids = np.zeros(k.N_IDS, dtype=np.int64)
    ids[k.I_PHOTO_BODY] = readout.photo_bodies.start
    ids[k.I_TORSO] = readout.torso
    ids[k.I_TOUCH] = readout.touch_sensors.start
    ids[k.I_DIRECTIONAL] = robot.photo_directional
    ids[k.I_CLOCKED] = robot.has_clock
    ids[k.I_RAYS], ids[k.I_BOXES] = n_rays, n_boxes
    ids[k.I_PRODUCTS] = robot.rangefinder_clock_products
    if n_rays:
        params[k.P_RAY_REACH], params[k.P_RAY_HEIGHT] = readout.ray_reach, readout.ray_height
        rays = np.column_stack([readout.ray_directions, readout.ray_to_side])
        params[k.P_RAYS : k.P_RAYS + 3 * n_rays] = rays.ravel()
        params[k.P_RAYS + 3 * n_rays :] = readout.obstacle_slabs.ravel()
    loops = kernel.new_loops()
    weights = np.ascontiguousarray(weights)
    inputs = np.empty((n, robot.n_inputs))
    work = np.empty(k.work_size(n))
    clocked = robot.has_clock
    if clocked:
        params[k.P_CLOCK_SIN], params[k.P_CLOCK_COS] = robot.clock(0)
    photo_error = np.zeros(n)
    max_y = readout.torso_y.copy()
    xpos, xmat, sensordata = readout.xpos, readout.xmat, readout.sensordata
    step_fn = kernel.step
    # t = 0: the reset state's readings (not in eq. 1) and the first motor targets
    step_fn(xpos, xmat, sensordata, weights, params, ids, loops, inputs, work, photo_error,
            max_y, ctrl, False)  # fmt: skip
    poses = [] if pose_every is None else [readout.pose()]
    position_half = sensors_half = None
    steps, half, substeps = task.steps, task.half_step, robot.substeps
    first_summed = task.fitness_start + 1  # eq. 1's sum runs over t = first_summed..T
    for step in range(1, steps + 1):
        if record_ctrl is not None:
            record_ctrl[:, step - 1] = ctrl
        batch.step(nstep=substeps)
        if clocked:
            params[k.P_CLOCK_SIN], params[k.P_CLOCK_COS] = robot.clock(step)
        step_fn(xpos, xmat, sensordata, weights, params, ids, loops, inputs, work, photo_error,
                max_y, ctrl, step >= first_summed)  # fmt: skip
        if step == half:
            position_half = readout.torso_xy.copy()
            sensors_half = inputs[:, FEATURE_COLUMNS].copy()
        if pose_every is not None and step % pose_every == 0:
            poses.append(readout.pose())
    assert position_half is not None and sensors_half is not None  # steps >= 2
    return _Run(photo_error, max_y, position_half, sensors_half,
                inputs[:, FEATURE_COLUMNS].copy(), poses)  # fmt: skip


def _numpy_loop(
    weights: np.ndarray,
    task: Task,
    robot: RobotParameters,
    pose_every: int | None,
    kernel: FusedKernel | None,
    batch: mujoco.batch.Batch,
    readout: Readout,
    ctrl: np.ndarray,
    target_photo: np.ndarray,
    record_ctrl: np.ndarray | None,
) -> _Run:
    """The step loop in numpy: the formulas the kernel reproduces bit for bit."""
    n = weights.shape[0]
    motor_range = np.radians(robot.motor_range_deg)
    # The sensors write straight into rows of controller inputs, one row per step
    # for the last _WINDOW steps, and every buffer exists before the loop: a step
    # then allocates nothing, and eq. 1's sum is folded in once per window.
    history = np.empty((_WINDOW, n, robot.n_inputs))
    rows = [InputRow.of(history[k], robot) for k in range(_WINDOW)]
    action = np.empty((n, N_MOTORS))
    products = np.empty((n, N_MOTORS, robot.n_inputs))
    clocked = robot.has_clock
    steps, half = task.steps, task.half_step
    photo_error = np.zeros(n)
    unsummed = 1  # first row not yet in photo_error; row 0 holds t = 0, not in eq. 1
    first_summed = task.fitness_start + 1  # eq. 1's sum runs over t = first_summed..T
    row = rows[0]
    readout.read_into(row)
    if clocked:
        row.inputs[:, robot.clock_columns] = robot.clock(0)
        rhythm_products(row, robot, robot.clock(0))
    max_y = readout.torso_y.copy()
    poses = [] if pose_every is None else [readout.pose()]
    position_half = sensors_half = None
    for step in range(1, steps + 1):
        motor_outputs(weights, row.inputs, out=action, scratch=products)  # last step's readings
        np.multiply(action, motor_range, out=ctrl)
        if record_ctrl is not None:
            record_ctrl[:, step - 1] = ctrl
        batch.step(nstep=robot.substeps)
        slot = step % _WINDOW
        row = rows[slot]
        readout.read_into(row)
        if clocked:
            row.inputs[:, robot.clock_columns] = robot.clock(step)
            rhythm_products(row, robot, robot.clock(step))
        np.maximum(max_y, readout.torso_y, out=max_y)
        if step == first_summed - 1:
            unsummed = slot + 1  # the steps so far are not in eq. 1 (Task.fitness_steps)
        if (slot == _WINDOW - 1 or step == steps) and step >= first_summed:
            window = history[unsummed : slot + 1, :, PHOTO_COLUMNS]
            photo_error = add_photo_error(photo_error, window, target_photo)
        if slot == _WINDOW - 1:
            unsummed = 0
        if step == half:
            position_half = readout.torso_xy.copy()
            sensors_half = np.column_stack([row.photo, row.compass])
        if pose_every is not None and step % pose_every == 0:
            poses.append(readout.pose())
    assert position_half is not None and sensors_half is not None  # steps >= 2
    return _Run(photo_error, max_y, position_half, sensors_half,
                np.column_stack([row.photo, row.compass]), poses)  # fmt: skip
