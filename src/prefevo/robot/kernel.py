"""One compiled call per control step: the sensors, eq. 1's sum and the controller.

:func:`prefevo.robot.evaluate.evaluate` steps each group of robots in a
:class:`mujoco.batch.Batch`, which runs without the GIL. Between two of its calls
the group's sensors, eq. 1's running sum and the controller ``tanh(W x)`` are
computed here in one numba function, compiled with ``nogil=True`` so that the
evaluate threads do not serialise on the GIL, and with ``cache=True`` so that a
process loads it from disk instead of compiling it (worker processes each load it).

Every value is bit-identical to the numpy formulas of :mod:`prefevo.robot.sensors`
and :mod:`prefevo.robot.controller` (the tests compare the two paths): the same
IEEE operations in the same order, no fastmath, so no reassociation and no fused
multiply-add (LLVM contracts ``a * b + c`` only when allowed to). Two functions
would not be the same in C: numpy computes ``tanh`` and ``arctan2`` with its own
SIMD code, whose results differ from the C library's (that numba's ``math.tanh``
and ``math.atan2`` call) by an ulp in about a quarter (tanh) and one percent
(atan2) of the values on an AVX-512 machine. So the kernel calls numpy's own inner
loops for those two, through the function pointers that the ufuncs hold; they are
read once, checked against the ufuncs on test values, and if anything does not
match (or numba is missing, or ``PREFEVO_NUMBA=0``) :func:`fused_kernel` returns
None and evaluate uses the numpy formulas instead, with the same results.
"""

from __future__ import annotations

import ctypes
import math
import os
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

try:
    import numba
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a dependency; the numpy path remains
    HAVE_NUMBA = False


# The parameters travel in two small arrays rather than as numba globals: a cached
# kernel would keep a global's value from the time it was compiled, even after the
# module that defines it changed.
P_LIGHT_X, P_LIGHT_Y, P_FALLOFF_SQ, P_TURN, P_MOTOR_RANGE, P_TOUCH_THRESHOLD = range(6)
P_TARGET_PHOTO = 6  # s^(r) of eq. 1, five values
P_CORNERS = 11  # the legs' photosensor facings (PHOTO_LEG_FACINGS), four (x, y) pairs
P_CLOCK_SIN, P_CLOCK_COS = 19, 20  # a clock's inputs at this step (RobotParameters.clock)
P_RAY_REACH, P_RAY_HEIGHT = 21, 22  # the rangefinders' range and height (RobotParameters)
P_RAYS = 23  # then each ray's (x, y) direction in the torso frame and its distance to
# the torso's side, three values a ray, then each obstacle's five (sensors.obstacle_slabs)
N_PARAMS = P_RAYS
"""The parameters of a robot without rangefinders (:func:`params_size` with them)."""
I_PHOTO_BODY, I_TORSO, I_TOUCH, I_DIRECTIONAL, I_CLOCKED, I_RAYS, I_BOXES = range(7)
I_PRODUCTS = 7  # the readings' products with the clock (rangefinder_clock_products)
N_IDS = 8
_LOOP_SLOTS = 11  # tanh's and arctan2's function and data pointers, then a call's arguments


@dataclass(frozen=True)
class FusedKernel:
    """The compiled step and the numpy loops it calls (see :func:`fused_kernel`)."""

    step: Any
    """``step(xpos, xmat, sensordata, weights, params, ids, loops, inputs, work, error,
    max_y, ctrl, accumulate)``; see :func:`_control_step`."""
    loops: np.ndarray
    """Pointers to numpy's tanh and arctan2 loops; each group calls ``step`` with its
    own copy, whose last slots the kernel writes."""

    def new_loops(self) -> np.ndarray:
        return self.loops.copy()


def _ufunc_loop(ufunc: np.ufunc, signature: str) -> tuple[int, int] | None:
    """The inner loop numpy runs for ``ufunc`` on float64 (``signature`` like "dd"):
    its function and data pointers, read from the ``PyUFuncObject`` (numpy's public
    ``ufuncobject.h``: after the object header, ``int nin, nout, nargs, identity;
    functions; data; int ntypes, reserved1; name; types``). Every field read is first
    checked against what Python reports, then the loop against the ufunc on test
    values; None if anything differs."""
    if ctypes.sizeof(ctypes.c_void_p) != 8:
        return None
    base = id(ufunc) + object.__basicsize__
    nin, nout, nargs, _identity = (ctypes.c_int * 4).from_address(base)
    functions, data = (ctypes.c_void_p * 2).from_address(base + 16)
    ntypes = ctypes.c_int.from_address(base + 32).value
    name_ptr, types_ptr = (ctypes.c_void_p * 2).from_address(base + 40)
    if (nin, nout, nargs, ntypes) != (ufunc.nin, ufunc.nout, ufunc.nargs, ufunc.ntypes):
        return None
    if not (functions and name_ptr and types_ptr) or ctypes.string_at(name_ptr) != (
        ufunc.__name__.encode()
    ):
        return None
    codes = ctypes.string_at(types_ptr, ntypes * nargs)
    expected = [bytes(np.dtype(c).num for c in t.replace("->", "")) for t in ufunc.types]
    if [codes[k * nargs : (k + 1) * nargs] for k in range(ntypes)] != expected:
        return None
    wanted = bytes(np.dtype(c).num for c in signature)
    if wanted not in expected:
        return None
    k = expected.index(wanted)
    function = ctypes.c_void_p.from_address(functions + 8 * k).value
    loop_data = ctypes.c_void_p.from_address(data + 8 * k).value if data else None
    if not function or not _same_as_ufunc(ufunc, function, loop_data or 0):
        return None
    return function, loop_data or 0


_LOOP = ctypes.CFUNCTYPE(
    None,
    ctypes.POINTER(ctypes.c_void_p),
    ctypes.POINTER(ctypes.c_ssize_t),
    ctypes.POINTER(ctypes.c_ssize_t),
    ctypes.c_void_p,
)


def _same_as_ufunc(ufunc: np.ufunc, function: int, data: int) -> bool:
    """Whether the loop at ``function`` gives the ufunc's float64 values bit for bit,
    on edge cases and random values of every magnitude, at several lengths."""
    rng = np.random.default_rng(0)
    special = np.array([0.0, -0.0, 1.0, -1.0, 1e-300, -5e-324, np.inf, -np.inf, np.nan])
    values = np.concatenate(
        [special, rng.normal(0.0, 4.0, 4000), np.exp(rng.uniform(-40, 6, 4000))]
    )
    columns = [values, rng.permutation(values)][: ufunc.nin]
    for length in (1, 3, 8, 17, len(values)):
        inputs = [np.ascontiguousarray(c[:length]) for c in columns]
        out = np.empty(length)
        args = (ctypes.c_void_p * (ufunc.nin + 1))(
            *[a.ctypes.data for a in inputs], out.ctypes.data
        )
        dims = (ctypes.c_ssize_t * 1)(length)
        steps = (ctypes.c_ssize_t * (ufunc.nin + 1))(*([8] * (ufunc.nin + 1)))
        with np.errstate(all="ignore"):
            _LOOP(function)(args, dims, steps, data or None)
            expected = ufunc(*inputs)
        if out.tobytes() != expected.tobytes():
            return False
    return True


if HAVE_NUMBA:

    @intrinsic
    def _call_loop(typingctx, function, args, dims, steps, data):
        """Call a numpy inner loop ``void (char **args, npy_intp const *dimensions,
        npy_intp const *steps, void *data)`` given by addresses."""
        signature = types.void(types.int64, types.int64, types.int64, types.int64, types.int64)

        def codegen(context, builder, sig, llargs):
            byte_ptr = ir.IntType(8).as_pointer()
            intp_ptr = ir.IntType(64).as_pointer()
            loop_type = ir.FunctionType(
                ir.VoidType(), [byte_ptr.as_pointer(), intp_ptr, intp_ptr, byte_ptr]
            )
            loop = builder.inttoptr(llargs[0], loop_type.as_pointer())
            builder.call(
                loop,
                [
                    builder.inttoptr(llargs[1], byte_ptr.as_pointer()),
                    builder.inttoptr(llargs[2], intp_ptr),
                    builder.inttoptr(llargs[3], intp_ptr),
                    builder.inttoptr(llargs[4], byte_ptr),
                ],
            )
            return context.get_dummy_value()

        return signature, codegen

    @numba.njit(nogil=True, cache=True, inline="always")
    def _unary(loops, function, source, target, length):
        """numpy's loop number ``function`` (0: tanh) on ``length`` contiguous doubles."""
        base = loops.ctypes.data
        loops[4], loops[5] = source, target
        loops[7], loops[8], loops[9] = length, 8, 8
        _call_loop(  # type: ignore[call-arg]  # typingctx is numba's
            loops[function], base + 32, base + 56, base + 64, loops[function + 1]
        )

    @numba.njit(nogil=True, cache=True, inline="always")
    def _binary(loops, function, first, second, target, length):
        """numpy's loop number ``function`` (2: arctan2) on contiguous doubles."""
        base = loops.ctypes.data
        loops[4], loops[5], loops[6] = first, second, target
        loops[7], loops[8], loops[9], loops[10] = length, 8, 8, 8
        _call_loop(  # type: ignore[call-arg]  # typingctx is numba's
            loops[function], base + 32, base + 56, base + 64, loops[function + 1]
        )

    @numba.njit(nogil=True, cache=True, inline="always", error_model="numpy")
    def _slab(origin, direction, low, high):
        """sensors._slab for one ray: where it enters and leaves ``low .. high``."""
        first = (low - origin) / direction
        second = (high - origin) / direction
        if first < second:
            enter, leave = first, second
        else:
            enter, leave = second, first
        if direction == 0.0:  # along the slab: inside it everywhere or nowhere
            inside = low <= origin and origin <= high
            enter = -math.inf if inside else math.inf
            leave = math.inf if inside else -math.inf
        return enter, leave

    _READ = types.Array(types.float64, 3, "C", readonly=True)
    _SIGNATURE = types.void(
        _READ,  # xpos
        _READ,  # xmat
        types.Array(types.float64, 2, "C", readonly=True),  # sensordata
        types.float64[:, :, ::1],  # weights
        types.float64[::1],  # params
        types.int64[::1],  # ids
        types.int64[::1],  # loops
        types.float64[:, ::1],  # inputs
        types.float64[::1],  # work
        types.float64[::1],  # error
        types.float64[::1],  # max_y
        types.float64[:, :],  # ctrl, a view of the batch's state rows
        types.boolean,  # accumulate
    )

    @numba.njit(_SIGNATURE, nogil=True, cache=True, error_model="numpy")
    def _control_step(
        xpos, xmat, sensordata, weights, params, ids, loops, inputs, work, error, max_y, ctrl,
        accumulate,
    ):  # fmt: skip
        """Read every robot's sensors into ``inputs`` ``(n, 10)`` (``(n, 12)`` with a
        clock, whose two values are this step's ``params[P_CLOCK_SIN:]``, and one more
        column a rangefinder, ``ids[I_RAYS]`` of them), add eq. 1's step to
        ``error`` if ``accumulate``, raise ``max_y``, and write the motor targets for
        the next step into ``ctrl``. ``work`` holds ``11 n`` doubles of scratch.

        Each line is the numpy formula it replaces, operation for operation (see
        :mod:`prefevo.robot.sensors` and :func:`prefevo.robot.controller.motor_outputs`).
        """
        n = xpos.shape[0]
        light_x, light_y = params[P_LIGHT_X], params[P_LIGHT_Y]
        falloff_sq, threshold = params[P_FALLOFF_SQ], params[P_TOUCH_THRESHOLD]
        photo0, torso, touch0 = ids[I_PHOTO_BODY], ids[I_TORSO], ids[I_TOUCH]
        directional = ids[I_DIRECTIONAL] != 0
        # work: the weighted sums (n, 4), tanh of them (n, 4), then arctan2's two
        # arguments and its result (n each)
        weighted, action, heading_y, heading_x, heading = 0, 4 * n, 8 * n, 9 * n, 10 * n
        address = work.ctypes.data  # numpy's loops take addresses: 8 bytes a double
        for i in range(n):
            for k in range(4):  # sensors.touch
                inputs[i, k] = 1.0 if sensordata[i, touch0 + k] > threshold else 0.0
            r00, r01 = xmat[i, torso, 0], xmat[i, torso, 1]
            r10, r11 = xmat[i, torso, 3], xmat[i, torso, 4]
            deviation_sum = 0.0
            for k in range(5):
                body_x, body_y = xpos[i, photo0 + k, 0], xpos[i, photo0 + k, 1]
                dx, dy = body_x - light_x, body_y - light_y  # sensors.photo
                value = 1.0 / (1.0 + (dx * dx + dy * dy) / falloff_sq)
                if directional:  # sensors.photo_facings, then sensors.photo_direction
                    if k == 0:
                        facing_x, facing_y = r01, r11
                    else:
                        cx, cy = params[P_CORNERS + 2 * k - 2], params[P_CORNERS + 2 * k - 1]
                        facing_x, facing_y = r00 * cx + r01 * cy, r10 * cx + r11 * cy
                    to_x, to_y = light_x - body_x, light_y - body_y
                    dot = facing_x * to_x + facing_y * to_y
                    distance = math.sqrt(to_x * to_x + to_y * to_y)
                    length = math.sqrt(facing_x * facing_x + facing_y * facing_y) * distance
                    cos = dot / length if length > 0.0 else 0.0
                    if cos < -1.0:  # np.clip: max with -1, then min with 1
                        cos = -1.0
                    if cos > 1.0:
                        cos = 1.0
                    gain = 1.0 if distance == 0.0 else (1.0 + cos) * 0.5
                    value = value * gain
                inputs[i, 4 + k] = value
                deviation = abs(value - params[P_TARGET_PHOTO + k])
                deviation_sum = deviation if k == 0 else deviation_sum + deviation
            if accumulate:  # eq. 1: sensor 1 to 5, then step by step
                error[i] = error[i] + deviation_sum
            y, highest = xpos[i, torso, 1], max_y[i]
            if not (highest != highest or highest > y):  # np.maximum: NaN wins, ties take y
                max_y[i] = y
            work[heading_y + i] = -r01  # sensors.compass's arctan2 arguments
            work[heading_x + i] = r11
            for m in range(4):  # motor_outputs' cumulative sum over inputs 0..8
                total = weights[i, m, 0] * inputs[i, 0]
                for j in range(1, 9):
                    total = total + weights[i, m, j] * inputs[i, j]
                work[weighted + 4 * i + m] = total
        _binary(  # np.arctan2
            loops, 2, address + 8 * heading_y, address + 8 * heading_x, address + 8 * heading, n
        )
        turn = params[P_TURN]
        clocked = ids[I_CLOCKED] != 0
        clock_sin, clock_cos = params[P_CLOCK_SIN], params[P_CLOCK_COS]
        n_rays, n_boxes = ids[I_RAYS], ids[I_BOXES]
        first_ray = 12 if clocked else 10
        reach, height = params[P_RAY_REACH], params[P_RAY_HEIGHT]
        boxes = P_RAYS + 3 * n_rays
        products = ids[I_PRODUCTS] != 0
        for i in range(n):
            value = work[heading + i] / turn  # sensors.compass: in [-0.5, 0.5]
            if value < 0.0:  # np.remainder(value, 1.0)
                value = value + 1.0
            elif value == 0.0:
                value = 0.0  # -0.0 -> 0.0
            value = value * (1.0 if value < 1.0 else 0.0)
            inputs[i, 9] = value
            for m in range(4):  # ... and the compass, input 9, added last
                total = work[weighted + 4 * i + m] + weights[i, m, 9] * value
                work[weighted + 4 * i + m] = total
            if clocked:  # a clock's two inputs, 10 and 11, after the compass
                inputs[i, 10], inputs[i, 11] = clock_sin, clock_cos
                for m in range(4):
                    total = work[weighted + 4 * i + m] + weights[i, m, 10] * clock_sin
                    total = total + weights[i, m, 11] * clock_cos
                    work[weighted + 4 * i + m] = total
            if n_rays > 0:  # sensors.rangefinders, each ray's input after the clock's
                r00, r01 = xmat[i, torso, 0], xmat[i, torso, 1]
                r10, r11 = xmat[i, torso, 3], xmat[i, torso, 4]
                origin_x, origin_y = xpos[i, torso, 0], xpos[i, torso, 1]
                ray_z = xpos[i, torso, 2] + height
                below = ray_z >= 0.0
                for r in range(n_rays):
                    local_x, local_y = params[P_RAYS + 3 * r], params[P_RAYS + 3 * r + 1]
                    world_x = r00 * local_x + r01 * local_y
                    world_y = r10 * local_x + r11 * local_y
                    length = math.sqrt(world_x * world_x + world_y * world_y)
                    has_length = length > 0.0
                    direction_x, direction_y = world_x / length, world_y / length
                    nearest = math.inf
                    for b in range(n_boxes):
                        base = boxes + 5 * b
                        enter_x, leave_x = _slab(
                            origin_x, direction_x, params[base], params[base + 1]
                        )
                        enter_y, leave_y = _slab(
                            origin_y, direction_y, params[base + 2], params[base + 3]
                        )
                        enter = enter_x if enter_x > enter_y else enter_y
                        leave = leave_x if leave_x < leave_y else leave_y
                        below_top = ray_z < params[base + 4] and below
                        seen = leave >= enter and leave >= 0.0 and below_top and has_length
                        hit = enter if enter > 0.0 else 0.0
                        if seen and hit < nearest:
                            nearest = hit
                    gap = nearest - params[P_RAYS + 3 * r + 2]
                    gap = 0.0 if gap < 0.0 else gap
                    value = 1.0 - gap / reach
                    value = 0.0 if value < 0.0 else value
                    inputs[i, first_ray + r] = value
                    for m in range(4):
                        total = work[weighted + 4 * i + m] + weights[i, m, first_ray + r] * value
                        work[weighted + 4 * i + m] = total
                if products:  # readout.rhythm_products, after every ray's input
                    first_product = first_ray + n_rays
                    for r in range(n_rays):
                        value = inputs[i, first_ray + r]
                        column = first_product + 2 * r
                        inputs[i, column] = value * clock_sin
                        inputs[i, column + 1] = value * clock_cos
                    for column in range(first_product, first_product + 2 * n_rays):
                        value = inputs[i, column]
                        for m in range(4):
                            total = work[weighted + 4 * i + m] + weights[i, m, column] * value
                            work[weighted + 4 * i + m] = total
        _unary(loops, 0, address + 8 * weighted, address + 8 * action, 4 * n)  # np.tanh
        motor_range = params[P_MOTOR_RANGE]
        for i in range(n):
            for m in range(4):
                ctrl[i, m] = work[action + 4 * i + m] * motor_range


def params_size(n_rays: int, n_boxes: int) -> int:
    """The parameters of a robot with ``n_rays`` rangefinders among ``n_boxes`` obstacles."""
    return P_RAYS + 3 * n_rays + 5 * n_boxes


def work_size(n: int) -> int:
    """Doubles of scratch the kernel needs for ``n`` robots."""
    return 11 * n


@cache
def fused_kernel() -> FusedKernel | None:
    """The compiled step, or None where it cannot give numpy's bits (see the module)."""
    if not HAVE_NUMBA or os.environ.get("PREFEVO_NUMBA", "1") == "0":
        return None
    tanh = _ufunc_loop(np.tanh, "dd")
    arctan2 = _ufunc_loop(np.arctan2, "ddd")
    if tanh is None or arctan2 is None:
        return None
    loops = np.zeros(_LOOP_SLOTS, dtype=np.int64)
    loops[0:4] = [*tanh, *arctan2]
    return FusedKernel(step=_control_step, loops=loops)
