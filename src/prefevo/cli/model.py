"""``prefevo model``: the robot in its world as an MJCF file for MuJoCo's own tools.

``prefevo model --world v1 --xml world.xml`` writes the model prefevo simulates (the
MJCF of :func:`prefevo.robot.model.build_mjcf`), which ``python -m mujoco.viewer
--mjcf world.xml`` opens. ``--results RESULTS.db --trial ID`` writes the world of a
stored trial with its best robot's motion (smallest dEnd, eq. 7, as ``prefevo show``
picks it) as keyframes: the viewer's Key slider and its "Load key" button then step
through the walk. The keyframes are the simulated state itself (qpos, qvel and the
motor targets of the next step), replayed with :class:`prefevo.robot.episodes.Episodes`,
not a second model of the motion.

Only a ``<visual>`` headlight and the keyframes are added to the simulated MJCF, and,
where the world's robot has rangefinders, MuJoCo's own ``rangefinder`` on each ray (a
site on the torso's side, its z axis along the ray: ``build_mjcf(...,
native_rangefinders=True)``), so that the viewer draws the rays. Those sensors are
the viewer's, not the controller's: the robot reads its rays analytically from the
obstacle boxes, in the horizontal plane, where MuJoCo's sensor, fixed to the torso,
also reads the floor when the torso pitches (docs/measurements/rangefinders.md). The
physics are the same, bit for bit (tests/test_model_cli.py steps the file's model).
Registered by :mod:`prefevo.cli`; nothing heavy is imported until the command runs.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from prefevo.cli.argtypes import add_world_options, chosen_world, non_negative_int, positive_int
from prefevo.errors import UsageError

if TYPE_CHECKING:
    from prefevo.robot.parameters import RobotParameters
    from prefevo.task import Task

MOST_KEYFRAMES = 500
"""About the most keyframes of a replay: one every T // 500 control steps (every second
step at T = 1000, 25 a simulated second, the video's rate), plus the start."""

# The world has no lamp of its own: a brighter headlight shows it in daylight (as the
# video does, prefevo.analysis.explain.show). Visual settings do not touch the physics.
_VISUAL = """  <visual>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.6 0.6 0.6"/>
  </visual>
"""


@dataclass(frozen=True)
class Keyframe:
    """The simulated state after ``step`` control steps: MuJoCo's ``<key>``."""

    step: int
    time: float
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    """The motor targets the controller sets from this state's readings."""


def viewer_mjcf(task: Task, robot: RobotParameters, keyframes: Sequence[Keyframe] = ()) -> str:
    """The simulated MJCF with a headlight, MuJoCo's own rangefinders where the robot
    has rays, and, if given, ``keyframes``.

    Numbers are written with ``repr`` so that MuJoCo reads back the same doubles.
    """
    from prefevo.robot.model import build_mjcf

    xml = build_mjcf(task, robot, native_rangefinders=True)
    end = xml.rindex("</mujoco>")
    keys = ""
    if keyframes:

        def numbers(values: np.ndarray) -> str:
            return " ".join(repr(float(v)) for v in values)

        rows = "\n".join(
            f'    <key name="step {k.step}" time="{k.time!r}" qpos="{numbers(k.qpos)}" '
            f'qvel="{numbers(k.qvel)}" ctrl="{numbers(k.ctrl)}"/>'
            for k in keyframes
        )
        keys = f"  <keyframe>\n{rows}\n  </keyframe>\n"
    return xml[:end] + _VISUAL + keys + xml[end:]


def replay_keyframes(
    genome: np.ndarray, task: Task, robot: RobotParameters, every: int
) -> list[Keyframe]:
    """Run one controller ``(40,)`` through an episode; its state every ``every`` steps.

    The controller's outputs ``tanh(W x)`` command the motors as in
    :func:`prefevo.robot.evaluate.evaluate`, so the motion is the evaluated one.
    """
    from prefevo.robot.controller import N_MOTORS, motor_outputs
    from prefevo.robot.episodes import Episodes

    weights = np.asarray(genome, dtype=np.float64).reshape(1, N_MOTORS, robot.n_inputs)
    episodes = Episodes(task, robot, n=1)
    episodes.reset()
    time = episodes.batch.bind("time")
    motor_range = np.radians(robot.motor_range_deg)
    keys = []
    while True:
        commands = motor_outputs(weights, episodes.inputs)
        step = episodes.steps_done
        if step % every == 0 or episodes.done:
            keys.append(
                Keyframe(
                    step=step,
                    time=float(time[0]),
                    qpos=episodes.qpos[0].copy(),
                    qvel=episodes.qvel[0].copy(),
                    ctrl=commands[0] * motor_range,
                )
            )
        if episodes.done:
            return keys
        episodes.step(commands)


def keyframe_interval(steps: int) -> int:
    """Control steps between two keyframes of a T-step replay (:data:`MOST_KEYFRAMES`)."""
    return max(1, steps // MOST_KEYFRAMES)


def cmd_model(args: argparse.Namespace) -> int:
    from prefevo.store.files import require_output_file

    require_output_file(args.xml)  # before the replay, not after it
    if args.results is None:
        if args.trial is not None or args.generation is not None:
            raise UsageError("--trial and --generation need --results RESULTS.db")
        task, robot, what = _named_world(args)
        xml = viewer_mjcf(task, robot)
    else:
        if args.world is not None or args.world_file is not None or args.task is not None:
            raise UsageError(
                "--results takes the world and task of its trial: leave out --world, "
                "--world-file and --task"
            )
        if args.trial is None:
            raise UsageError("--results needs --trial ID")
        task, robot, genome, what = _best_of_trial(args.results, args.trial, args.generation)
        keys = replay_keyframes(genome, task, robot, keyframe_interval(task.steps))
        xml = viewer_mjcf(task, robot, keys)
        what += f", {len(keys)} keyframes"
    if robot.n_rangefinders:
        what += f", MuJoCo's rangefinder on each of its {robot.n_rangefinders} rays"
    try:
        Path(args.xml).parent.mkdir(parents=True, exist_ok=True)
        Path(args.xml).write_text(xml, encoding="utf-8")
    except OSError as error:
        raise UsageError(f"cannot write {args.xml!r}: {error}") from None
    print(f"wrote {args.xml} ({what}); open it with: python -m mujoco.viewer --mjcf {args.xml}")
    return 0


def _named_world(args: argparse.Namespace) -> tuple[Task, RobotParameters, str]:
    from prefevo.task import load_task

    world = chosen_world(args)
    task = load_task(args.task) if args.task else world.task
    source = f"task {args.task}" if args.task else "its task"
    name = f"{world.name} (on {world.base})" if world.base else world.name
    return task, world.robot, f"world {name}, {source}, T = {task.steps} steps"


def _best_of_trial(
    path: str, trial_id: int, generation: int | None
) -> tuple[Task, RobotParameters, np.ndarray, str]:
    """The trial's task and robot, and its population's genome of smallest dEnd."""
    from prefevo.analysis.explain.show import population_at
    from prefevo.cli.report import open_read_only
    from prefevo.robot.evaluate import evaluate

    with open_read_only(path) as store:
        population = population_at(store, trial_id, generation)
    config = population.config
    behaviors = evaluate(population.genomes, config.task, config.robot)
    best = int(np.argmin(behaviors.d_end))
    what = (
        f"{population.label}, world {config.world}; its best robot: "
        f"genome {int(population.ids[best])}, dEnd {float(behaviors.d_end[best]):.3f}"
    )
    return config.task, config.robot, population.genomes[best], what


def register(commands: Any) -> None:
    """Add ``model`` to the ``prefevo`` subcommands."""
    model = commands.add_parser(
        "model",
        help="write the robot in its world as MJCF, for python -m mujoco.viewer",
        description="Write the MJCF prefevo simulates: a world's robot and task, or a "
        "stored trial's world with its best robot's motion as keyframes.",
    )
    add_world_options(model, default=None)
    model.add_argument("--task", metavar="FILE", help="task TOML file instead of the world's")
    model.add_argument("--results", metavar="RESULTS.db", help="a results database")
    model.add_argument("--trial", type=positive_int, metavar="ID", help="a trial of --results")
    model.add_argument(
        "--generation",
        type=non_negative_int,
        help="the trial's snapshot at this generation (default: its final population)",
    )
    model.add_argument("--xml", metavar="OUT.xml", required=True, help="the MJCF file to write")
    model.set_defaults(handler=cmd_model)
