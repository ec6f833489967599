"""The quadruped's physical parameters and body layout, as data.

Light on purpose (pydantic only, no MuJoCo): every trial's configuration holds a
:class:`RobotParameters`, so reading a config or a results database must not load
the simulator. :mod:`prefevo.robot.model` builds the MJCF from these.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    field_validator,
    model_serializer,
    model_validator,
)

#: Leg order used everywhere (touch sensors, photosensors 2-5, motors).
LEG_NAMES = ("front_left", "front_right", "back_right", "back_left")
#: Corner of the torso each leg hangs from, in the torso frame (x right, y forward).
LEG_CORNERS = ((-1.0, 1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0))
#: Where each leg's directional photosensor looks, in the torso frame: inward along the
#: torso's diagonal, across the body (see RobotParameters.photo_directional).
PHOTO_LEG_FACINGS = tuple((-cx, -cy) for cx, cy in LEG_CORNERS)
#: Bodies carrying a photosensor, in sensor order s1..s5 (paper: one in each body).
PHOTO_BODIES = ("torso", *LEG_NAMES)
#: The paper's controller inputs: touch x4, photo x5, compass.
PAPER_INPUTS = 10
#: Inputs a clock adds (RobotParameters.clock_hz): sin and cos of its phase.
CLOCK_INPUTS = 2
MOTORS = 4
#: The most rangefinders a robot may carry (RobotParameters.rangefinder_angles_deg).
MAX_RANGEFINDERS = 16


_Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
_NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class RobotParameters(BaseModel):
    """Physical parameters of the quadruped; the defaults are world v1's calibration.

    Part of every trial's configuration (through its world, see :mod:`prefevo.world`),
    so that a stored result keeps reproducing after a later world changes them.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    torso_half: tuple[_Positive, _Positive, _Positive] = (0.35, 0.35, 0.08)
    """Torso half extents (x, y, z): a 0.7 x 0.7 body."""
    torso_mass: _Positive = 2.0
    leg_length: _Positive = 0.5
    """Hip to foot centre."""
    leg_radius: _Positive = 0.05
    foot_radius: _Positive = 0.07
    leg_mass: _Positive = 0.3
    motor_range_deg: Annotated[float, Field(gt=0, le=90, allow_inf_nan=False)] = 45.0
    """Joint and target range, +/- (paper: 45 deg)."""
    motor_kp: _Positive = 40.0
    """Position servo gain, N m / rad."""
    motor_force: _Positive = 12.0
    """Servo torque limit, N m."""
    motor_timeconst: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 0.0
    """Seconds: a first-order lag between the controller's command and the servo's
    target (MuJoCo's position actuator ``timeconst``, exact filter dynamics), a
    departure from the paper's servos, which follow each command at once. 0 is the
    paper's. With a lag, the binary touch sensors no longer switch the targets from
    one 20 ms step to the next, and the walk's relay-like buzzing (the v1 reference's
    feet switch contact 10-12 times a second) gives way to a smoother gait
    (docs/robustness.md)."""
    joint_damping: _NonNegative = 0.5
    friction: _Positive = 1.0
    """Sliding friction of feet and floor."""
    timestep: Annotated[float, Field(gt=0, le=0.1, allow_inf_nan=False)] = 0.02
    """Physics step, seconds."""
    substeps: Annotated[int, Field(ge=1, le=100)] = 1
    """Physics steps per control step; T = 1000 control steps is 20 s of simulated time."""
    photo_directional: bool = False
    """Photosensors as the paper's text leaves them (False: each reads the light's
    distance alone) or directional (True): each reads the isotropic value times
    ``(1 + cos a) / 2``, ``a`` the angle between its facing and the direction to the
    light. The torso's faces its forward axis; each leg's, at its hip, looks inward
    along the torso's diagonal, across the body (PHOTO_LEG_FACINGS). Directional
    sensors tell the light's bearing relative to the body, which a reactive
    controller can steer by and a user model can place the robot by (with the
    compass). The legs look inward, not outward, because eq. 1 compares every
    reading with the robot's over the light (s^(r)): there a leg looking outward
    faces away from the light and reads 0, so that, with outward legs, a robot far
    from the light would match s^(r) better than one at the barrier (eq. 1 would
    reward fleeing the light); looking inward, every sensor over the light sees it,
    and eq. 1 keeps rewarding nearness (docs/worlds.md)."""
    clock_hz: Annotated[float, Field(ge=0, le=25, allow_inf_nan=False)] = 0.0
    """A clock, a departure from the paper's network: with ``clock_hz > 0`` the
    controller has two more inputs, ``clock_amplitude`` times the sine and the cosine
    of ``2 pi clock_hz t`` (t the simulated time of the step's readings), after the
    compass: 12 inputs, 48 weights. A forcing rhythm that can entrain the gait, so that
    the map from weights to behaviour need not be chaotic (docs/robustness.md). 0 is
    the paper's network of 10 inputs."""
    clock_amplitude: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] = 2.0
    """The clock inputs' amplitude (with clock_hz > 0)."""
    rangefinder_angles_deg: tuple[Annotated[float, Field(allow_inf_nan=False)], ...] = ()
    """Rangefinders, a departure from the paper's robot (which senses touch, the light
    and the compass, and so cannot sense the barrier): one ray a listed angle, in
    degrees counter-clockwise from the torso's forward axis in its horizontal plane
    (-180 .. 180; 25 is ahead and to the left). Each is one more controller input,
    after the compass (and a clock's two), so the genome grows by four weights a ray.
    A ray reads the obstacles only (:func:`prefevo.robot.sensors.rangefinders`): 0
    where none is within :attr:`rangefinder_range` of the torso's side, 1 at contact.
    Empty (the default) is the paper's robot."""
    rangefinder_range: Annotated[float, Field(gt=0, le=50, allow_inf_nan=False)] = 2.5
    """Metres, from the torso's side along the ray, beyond which a rangefinder reads 0."""
    rangefinder_height: Annotated[float, Field(allow_inf_nan=False)] = 0.0
    """Where the rays start above the torso's centre, metres (within its half height):
    an obstacle whose top is below the rays is not seen."""

    rangefinder_clock_products: bool = False
    """A rhythm the rays modulate, a second controller class beyond the paper's: each
    reading's products with the clock's two inputs, two more inputs a ray after the
    rangefinders (``r_k sin``, ``r_k cos`` for ray k in turn), so that a reading can
    change a leg's stride and not only its target. Needs a clock and rays."""

    @field_validator("rangefinder_angles_deg")
    @classmethod
    def _distinct_angles(cls, angles: tuple[float, ...]) -> tuple[float, ...]:
        if len(angles) > MAX_RANGEFINDERS:
            raise ValueError(f"at most {MAX_RANGEFINDERS} rangefinders, got {len(angles)}")
        outside = [a for a in angles if not -180.0 <= a <= 180.0]
        if outside:
            raise ValueError(f"angles must be within -180 .. 180 degrees, got {outside}")
        seen: dict[float, float] = {}
        for angle in angles:
            direction = angle % 360.0  # -180 and 180 are one direction
            if direction in seen:
                raise ValueError(f"two rays at one angle: {seen[direction]!r} and {angle!r}")
            seen[direction] = angle
        return angles

    @model_validator(mode="after")
    def _rays_within_the_torso(self) -> RobotParameters:
        half_height = self.torso_half[2]
        if not -half_height <= self.rangefinder_height <= half_height:
            raise ValueError(
                f"rangefinder_height must be within the torso, -{half_height!r} .. "
                f"{half_height!r} m of its centre, got {self.rangefinder_height!r}"
            )
        if self.rangefinder_clock_products and not (self.has_clock and self.n_rangefinders):
            raise ValueError(
                "rangefinder_clock_products needs a clock (clock_hz > 0) and rangefinders"
            )
        return self

    @model_serializer(mode="wrap")
    def _leave_out_the_paper_default(self, handler: SerializerFunctionWrapHandler) -> Any:
        # every robot stored before the clock (and the motors' lag) existed had none:
        # leaving them out when there is none keeps their stored form (and
        # experiments' identities)
        data = handler(self)
        if isinstance(data, dict) and not self.has_clock:
            data.pop("clock_hz", None)
            data.pop("clock_amplitude", None)
        if isinstance(data, dict) and self.motor_timeconst == 0:
            data.pop("motor_timeconst", None)  # the same for the motors' lag
        if isinstance(data, dict) and not self.rangefinder_angles_deg:
            for key in ("rangefinder_angles_deg", "rangefinder_range", "rangefinder_height"):
                data.pop(key, None)  # and for the rangefinders
        if isinstance(data, dict) and not self.rangefinder_clock_products:
            data.pop("rangefinder_clock_products", None)
        return data

    @property
    def has_clock(self) -> bool:
        """Whether the controller has the clock's two inputs (``clock_hz > 0``)."""
        return self.clock_hz > 0

    @property
    def n_rangefinders(self) -> int:
        """The rays the robot senses obstacles by (0: the paper's robot)."""
        return len(self.rangefinder_angles_deg)

    @property
    def clock_columns(self) -> slice:
        """The clock's inputs among the controller's (empty without one)."""
        return slice(PAPER_INPUTS, PAPER_INPUTS + (CLOCK_INPUTS if self.has_clock else 0))

    @property
    def rangefinder_columns(self) -> slice:
        """The rangefinders' inputs among the controller's: after the compass and a
        clock's two (empty without rays)."""
        start = self.clock_columns.stop
        return slice(start, start + self.n_rangefinders)

    @property
    def product_columns(self) -> slice:
        """The readings' products with the clock (:attr:`rangefinder_clock_products`),
        after the rangefinders (empty without them)."""
        start = self.rangefinder_columns.stop
        return slice(
            start, start + (2 * self.n_rangefinders if self.rangefinder_clock_products else 0)
        )

    @property
    def n_inputs(self) -> int:
        """The controller's inputs: 10, the paper's; 2 more with a clock; one more a
        rangefinder; two more a rangefinder with its products with the clock."""
        return self.product_columns.stop

    @property
    def n_weights(self) -> int:
        """A genome's length: 4 motors times :attr:`n_inputs`."""
        return MOTORS * self.n_inputs

    def clock(self, step: int) -> tuple[float, float]:
        """The clock inputs at control step ``step`` (its readings), (sin, cos) times the
        amplitude; computed once per step in Python's ``math`` for every robot and
        both step loops, so that the two give the same bits."""
        phase = 2.0 * math.pi * self.clock_hz * (step * self.timestep * self.substeps)
        return (
            self.clock_amplitude * math.sin(phase),
            self.clock_amplitude * math.cos(phase),
        )


DEFAULT_ROBOT = RobotParameters()
