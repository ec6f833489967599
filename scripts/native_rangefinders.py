"""Would MuJoCo's own rangefinder read the barrier only, on real walks?

The robot's rays are read analytically from the obstacle boxes, in the horizontal
plane (:func:`prefevo.robot.sensors.rangefinders`). MuJoCo has the sensor natively
(``<rangefinder>``: the distance along a site's z axis to the nearest geom surface,
geoms of the site's own body and invisible ones excluded, -1 where nothing is hit,
``cutoff`` clipping the distance), but a ray fixed to the torso pitches and rolls with
it and sees every visible geom: the floor, the robot's own legs and feet, the light's
sphere. This measures how often it does on walks of stored robots.

For each finished trial of a results store (its final robot, as the held-out outcome
picks it), the robot is given rangefinders (``--angles``, ``--range``, ``--height``)
with zero weights on their inputs, so that the walk is the stored controller's, and is
walked on its own ``MjData`` of the model with MuJoCo's sensors
(:func:`prefevo.robot.model.build_mjcf` with ``native_rangefinders``), the controller
driven by the analytic inputs, from the exact start and from the first held-out
starts (``--starts``). At every control step each native reading, made a reading as
the analytic one is (``clip(1 - d / range, 0, 1)``, -1 read as 0), is set beside the
analytic reading, and what the native ray hit within range is found by
``mujoco.mj_ray`` from the site along its z axis with the torso's body excluded, as
the sensor casts it: the floor, a leg or foot, the light, an obstacle (then by how
much the two readings differ) or nothing. Each walk is checked against the engine's
(:func:`prefevo.robot.evaluate.evaluate` from the same start: the same end, bit for
bit), and each classifying ray against the sensor's distance.

    python scripts/native_rangefinders.py results/search-k4/fs.db \\
        --json docs/measurements/rangefinders/native.json

``--time`` also times a physics step of the model with MuJoCo's sensors against the
simulated model's, and the analytic rays of 256 robots at once. What it printed:
docs/measurements/rangefinders.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from prefevo.config import stored_trial_config
from prefevo.robot import sensors
from prefevo.robot.controller import N_MOTORS, motor_outputs
from prefevo.robot.evaluate import evaluate, hip_addresses
from prefevo.robot.model import build_mjcf, build_model
from prefevo.robot.parameters import LEG_NAMES, PHOTO_BODIES, RobotParameters
from prefevo.robot.readout import photo_readings, rotation_xy
from prefevo.run.final_choice import final_robot_index
from prefevo.run.robustness import ROBUST_DEGREES, ROBUST_STARTS, start_angles
from prefevo.store import Store, StoreError
from prefevo.task import Task

SIX_RAYS = (18.0, -18.0, 54.0, -54.0, 90.0, -90.0)
"""Six rays over +-90 degrees, the widest of the short arms (experiments/rays/)."""
CAUSES = ("barrier", "floor", "legs", "light", "nothing")
"""What a native ray hits within range (``barrier``: any obstacle box)."""
AGREE = (1e-9, 0.01, 0.05)
"""Bins of the difference of the two readings where the native ray hits an obstacle."""
ROUNDS = 7
"""Rounds of ``--time``, the best of each kept."""


def final_robots(store: Store, experiment: str | None, count: int) -> list[dict[str, Any]]:
    """The first ``count`` finished trials (by experiment and replicate): each one's
    final robot, task and robot parameters."""
    rows = [row for row in store.trials(experiment) if row.status == "done"]
    rows.sort(key=lambda r: (r.experiment, r.replicate))
    robots = []
    for row in rows[:count]:
        result = store.result(row.id)
        config = stored_trial_config(row.config_json)
        index = final_robot_index(result["summary"], result["final_d_end"])
        robots.append({"trial": row.id, "genome": result["final_genomes"][index], "config": config})
    return robots


def with_rays(robot: RobotParameters, angles: tuple[float, ...], reach: float, height: float):
    """The stored robot with rangefinders (validated as a world file's would be)."""
    fields = robot.model_dump()
    fields.update(rangefinder_angles_deg=angles, rangefinder_range=reach, rangefinder_height=height)
    return RobotParameters(**fields)


def blind_genome(genome: np.ndarray, robot: RobotParameters) -> np.ndarray:
    """A stored genome with zero weights on the rays' inputs (after its own)."""
    weights = np.zeros((N_MOTORS, robot.n_inputs))
    weights[:, : robot.rangefinder_columns.start] = np.asarray(genome).reshape(N_MOTORS, -1)
    return weights.ravel()


class Walker:
    """One robot stepped on its own MjData of the model with MuJoCo's rangefinders,
    its controller reading the analytic inputs (the engine's formulas)."""

    def __init__(self, task: Task, robot: RobotParameters) -> None:
        self.task, self.robot = task, robot
        self.model = mujoco.MjModel.from_xml_string(
            build_mjcf(task, robot, native_rangefinders=True)
        )
        model = self.model
        self.data = mujoco.MjData(model)
        self.torso = model.body("torso").id
        self.bodies = [model.body(name).id for name in PHOTO_BODIES]
        self.touch = [model.sensor(f"{name}_touch").adr[0] for name in LEG_NAMES]
        self.rays = [model.sensor(f"ray_{k}").adr[0] for k in range(robot.n_rangefinders)]
        self.sites = [model.site(f"ray_{k}").id for k in range(robot.n_rangefinders)]
        self.directions, self.to_side = sensors.rangefinder_geometry(
            robot.rangefinder_angles_deg, (robot.torso_half[0], robot.torso_half[1])
        )
        self.slabs = sensors.obstacle_slabs(
            [(*b.x_range, *b.y_range, 2.0 * b.half_size[2]) for b in task.obstacles]
        )
        self.light = np.asarray(task.target, dtype=np.float64)
        self.motor_range = np.radians(robot.motor_range_deg)
        self.geom_cause = self._geom_causes()

    def _geom_causes(self) -> dict[int, str]:
        model, causes = self.model, {}
        legs = {model.body(name).id for name in LEG_NAMES}
        for geom in range(model.ngeom):
            name = model.geom(geom).name
            if name == "floor":
                causes[geom] = "floor"
            elif name == "light":
                causes[geom] = "light"
            elif name.startswith("obstacle_"):
                causes[geom] = "barrier"
            elif model.geom_bodyid[geom] in legs:
                causes[geom] = "legs"
            else:
                causes[geom] = f"geom {name!r}"
        return causes

    def reset(self, hips: np.ndarray) -> None:
        """The start :func:`evaluate` makes with ``hip_angles``."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[hip_addresses(self.model)] = hips
        mujoco.mj_forward(self.model, self.data)

    def inputs(self, step: int) -> np.ndarray:
        """The controller's inputs after ``step`` control steps, the rays read
        analytically, ``(1, n_inputs)``."""
        data, robot = self.data, self.robot
        rotation = rotation_xy(data.xmat[self.torso][None])
        touch = sensors.touch(data.sensordata[self.touch][None])
        photo = photo_readings(
            data.xpos[None, self.bodies, :2].copy(),
            rotation,
            self.light,
            self.task.light_falloff,
            robot.photo_directional,
        )
        heading = sensors.compass(data.xmat[None, self.torso, [1, 4]].copy())
        clock = np.array([robot.clock(step)]) if robot.has_clock else np.empty((1, 0))
        rays = sensors.rangefinders(
            data.xpos[None, self.torso].copy(),
            rotation,
            self.directions,
            self.to_side,
            self.slabs,
            robot.rangefinder_range,
            robot.rangefinder_height,
        )
        return np.concatenate([touch, photo, heading[:, None], clock, rays], axis=1)

    def native(self) -> np.ndarray:
        """MuJoCo's readings made readings as the analytic ones: ``clip(1 - d / range,
        0, 1)``, nothing hit (-1) read as 0."""
        distance = self.data.sensordata[self.rays]
        value = np.clip(1.0 - distance / self.robot.rangefinder_range, 0.0, 1.0)
        return np.where(distance < 0.0, 0.0, value)

    def hit(self, k: int) -> tuple[str, float]:
        """What ray ``k`` hits within range, cast as the sensor casts it, and how far."""
        data, site = self.data, self.sites[k]
        along = data.site_xmat[site].reshape(3, 3)[:, 2].copy()
        geom = np.array([-1], dtype=np.int32)
        distance = mujoco.mj_ray(
            self.model, data, data.site_xpos[site].copy(), along, None, True, self.torso, geom
        )
        if distance < 0.0 or distance >= self.robot.rangefinder_range:
            return "nothing", distance
        return self.geom_cause[int(geom[0])], distance


def walk(
    walker: Walker,
    genome: np.ndarray,
    hips: np.ndarray,
    counts: Counter[tuple[str, ...]],
    readings: dict[str, list[float]],
) -> tuple[np.ndarray, set[str]]:
    """Walk one robot ``task.steps`` control steps from ``hips``, counting each
    ray-step in ``counts`` by what the native ray hits and whether the analytic one
    reads the barrier, and keeping in ``readings`` the native readings of what is not
    an obstacle; the torso's end (x, y) and what the walk's rays met."""
    robot, data = walker.robot, walker.data
    weights = genome.reshape(1, N_MOTORS, robot.n_inputs)
    walker.reset(hips)
    inputs = walker.inputs(0)
    met: set[str] = set()
    for step in range(1, walker.task.steps + 1):
        data.ctrl[:] = motor_outputs(weights, inputs)[0] * walker.motor_range
        mujoco.mj_step(walker.model, data)
        inputs = walker.inputs(step)
        analytic, native = inputs[0, robot.rangefinder_columns], walker.native()
        for k in range(robot.n_rangefinders):
            cause, distance = walker.hit(k)
            if cause != "nothing" and abs(distance - data.sensordata[walker.rays[k]]) > 1e-9:
                counts[("ray cast unlike the sensor",)] += 1
            sees = "analytic reads the barrier" if analytic[k] > 0.0 else "analytic reads 0"
            counts[(cause, sees)] += 1
            if cause in ("floor", "legs", "light"):  # the phantom obstacle's reading
                readings.setdefault(cause, []).append(float(native[k]))
                tilt = math.degrees(math.acos(min(1.0, data.xmat[walker.torso, 8])))
                readings.setdefault(cause + " tilt", []).append(tilt)
            if cause == "barrier":
                gap = abs(native[k] - analytic[k])
                counts[("barrier", next((f"{b:g}" for b in AGREE if gap <= b), "more"))] += 1
            met.add(cause)
    return data.xpos[walker.torso, :2].copy(), met


def measure(
    robots: list[tuple[np.ndarray, Task, RobotParameters]], hips: np.ndarray
) -> dict[str, Any]:
    """Every robot (a genome with zero ray weights, its task and robot) from every
    start of ``hips``: the ray-steps by what the native ray hits."""
    counts: Counter[tuple[str, ...]] = Counter()
    readings: dict[str, list[float]] = {}
    walks_meeting: Counter[str] = Counter()
    same = walks = ray_steps = 0
    for genome, task, robot in robots:
        walker = Walker(task, robot)
        ends = []
        for start in hips:
            end, met = walk(walker, genome, start, counts, readings)
            ends.append(end)
            walks_meeting.update(met)
            walks += 1
            ray_steps += task.steps * robot.n_rangefinders
        engine = evaluate(
            np.repeat(genome[None], len(hips), axis=0), task, robot, threads=1, hip_angles=hips
        )
        same += sum(
            a.tobytes() == b.tobytes() for a, b in zip(ends, engine.position_end, strict=True)
        )
    causes = sorted({key[0] for key in counts if len(key) == 2 and key[1].startswith("analytic")})
    by_cause = {
        cause: {
            "ray_steps": counts[(cause, "analytic reads the barrier")]
            + counts[(cause, "analytic reads 0")],
            "where_the_analytic_ray_reads_the_barrier": counts[
                (cause, "analytic reads the barrier")
            ],
        }
        for cause in sorted(set(CAUSES) | set(causes), key=_order)
    }
    return {
        "walks": walks,
        "walks_as_the_engine": same,
        "ray_steps": ray_steps,
        "by_what_the_native_ray_hits": by_cause,
        "barrier_readings_differ_by_at_most": {
            f"{b:g}": counts[("barrier", f"{b:g}")] for b in AGREE
        }
        | {"more": counts[("barrier", "more")]},
        "not_the_barrier": sum(by_cause[c]["ray_steps"] for c in ("floor", "legs", "light")),
        "native_reading_there": {
            cause: {
                "median": float(np.median(readings[cause])),
                "max": float(np.max(readings[cause])),
                "torso_tilt_deg_median": float(np.median(readings[cause + " tilt"])),
            }
            for cause in sorted((c for c in readings if " " not in c), key=_order)
        },
        "ray_cast_unlike_the_sensor": counts[("ray cast unlike the sensor",)],
        "walks_meeting": {c: walks_meeting[c] for c in sorted(walks_meeting, key=_order)},
    }


def _order(cause: str) -> tuple[int, str]:
    return (CAUSES.index(cause) if cause in CAUSES else len(CAUSES), cause)


def print_table(title: str, result: dict[str, Any]) -> None:
    total = result["ray_steps"]
    print(
        f"{title}: {result['walks']} walks, {total} ray-steps; walks as the engine's, "
        f"bit for bit: {result['walks_as_the_engine']} of {result['walks']}"
    )
    print(f"  {'the native ray hits':24s} {'ray-steps':>10s} {'share':>9s}  analytic reads barrier")
    for cause, row in result["by_what_the_native_ray_hits"].items():
        n, seen = row["ray_steps"], row["where_the_analytic_ray_reads_the_barrier"]
        print(f"  {cause:24s} {n:10d} {n / total:9.5f}  {seen:10d}")
    other = result["not_the_barrier"]
    print(f"  {'not the barrier':24s} {other:10d} {other / total:9.5f}  (floor, legs, light)")
    bins = ", ".join(
        f"<= {b}: {n}" if b != "more" else f"more: {n}"
        for b, n in result["barrier_readings_differ_by_at_most"].items()
    )
    print(f"  where it hits the barrier, the two readings differ by {bins}")
    for cause, value in result["native_reading_there"].items():
        print(
            f"  where it hits the {cause}, the native ray reads a median "
            f"{value['median']:.3f}, at most {value['max']:.3f}; the torso tilted a "
            f"median {value['torso_tilt_deg_median']:.1f} degrees from upright"
        )
    print(
        "  walks meeting each: "
        + ", ".join(f"{c} {n}" for c, n in result["walks_meeting"].items())
        + f"; ray cast unlike the sensor: {result['ray_cast_unlike_the_sensor']}"
    )


def timing(task: Task, robot: RobotParameters, genome: np.ndarray, steps: int) -> dict[str, float]:
    """Microseconds: a physics step of the simulated model and of the model with
    MuJoCo's rangefinders, under the same motor targets; the analytic rays of one
    robot, computed for 256 at once."""
    controls = np.random.default_rng(1).uniform(-0.7, 0.7, size=(steps, N_MOTORS))
    models = {
        "step_simulated_us": build_model(task, robot),
        "step_native_us": mujoco.MjModel.from_xml_string(build_mjcf(task, robot, True)),
    }
    datas = {label: mujoco.MjData(model) for label, model in models.items()}
    out = {label: float("inf") for label in models}
    for _ in range(ROUNDS):  # the two side by side in each round, the best round each
        for label, model in models.items():
            data = datas[label]
            mujoco.mj_resetData(model, data)
            began = time.perf_counter()
            for ctrl in controls:
                data.ctrl[:] = ctrl
                mujoco.mj_step(model, data)
            out[label] = min(out[label], (time.perf_counter() - began) / steps * 1e6)
    n = 256
    rng = np.random.default_rng(2)
    torso = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(0, 2, n), np.full(n, 0.655)])
    angle = rng.uniform(-np.pi, np.pi, n)
    rotation = np.stack(
        [np.column_stack([np.cos(angle), -np.sin(angle)]),
         np.column_stack([np.sin(angle), np.cos(angle)])], axis=1,
    )  # fmt: skip
    directions, to_side = sensors.rangefinder_geometry(
        robot.rangefinder_angles_deg, (robot.torso_half[0], robot.torso_half[1])
    )
    slabs = sensors.obstacle_slabs(
        [(*b.x_range, *b.y_range, 2.0 * b.half_size[2]) for b in task.obstacles]
    )
    best = float("inf")
    for _ in range(ROUNDS):
        began = time.perf_counter()
        for _ in range(100):
            sensors.rangefinders(
                torso, rotation, directions, to_side, slabs, robot.rangefinder_range, 0.0
            )
        best = min(best, time.perf_counter() - began)
    out["analytic_numpy_per_robot_us"] = best / 100 / n * 1e6
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("database", help="a results store (compact or full)")
    parser.add_argument("--experiment", help="its experiment (default: every one)")
    parser.add_argument("--robots", type=int, default=20, help="trials' final robots")
    parser.add_argument(
        "--genome", nargs="+", default=[], metavar="FILE.npy",
        help="also these controllers, on the world of the store's first trial",
    )  # fmt: skip
    parser.add_argument(
        "--starts", type=int, default=5,
        help="walks a robot: the exact start, then the first held-out starts",
    )  # fmt: skip
    parser.add_argument("--steps", type=int, help="control steps a walk (default: T)")
    parser.add_argument("--angles", type=float, nargs="+", default=list(SIX_RAYS))
    parser.add_argument("--range", type=float, default=4.0, dest="reach")
    parser.add_argument("--height", type=float, default=0.0)
    parser.add_argument("--json", metavar="FILE", help="write the counts here")
    parser.add_argument("--time", action="store_true", help="time the two ways too")
    args = parser.parse_args(argv)
    if args.robots < 1 or not 1 <= args.starts <= ROBUST_STARTS + 1:
        parser.error(f"--robots >= 1 and --starts within 1 .. {ROBUST_STARTS + 1}")
    if args.steps is not None and args.steps < 2:
        parser.error("--steps must be at least 2")
    try:
        with Store(args.database, readonly=True) as store:
            stored = final_robots(store, args.experiment, args.robots)
        extra = [np.load(path) for path in args.genome]
        if not stored:
            raise ValueError(f"no finished trial in {args.database}")
        robot = with_rays(stored[0]["config"].robot, tuple(args.angles), args.reach, args.height)
    except (StoreError, OSError, ValueError) as error:
        print(f"native_rangefinders: {error}", file=sys.stderr)
        return 2

    def prepared(genome: np.ndarray, config: Any) -> tuple[np.ndarray, Task, RobotParameters]:
        task = config.task
        if args.steps is not None:
            task = task.model_copy(update={"steps": args.steps})
        rays = with_rays(config.robot, tuple(args.angles), args.reach, args.height)
        return blind_genome(genome, rays), task, rays

    hips = np.vstack([np.zeros((1, N_MOTORS)), start_angles(ROBUST_STARTS, ROBUST_DEGREES)])
    hips = hips[: args.starts]
    first = stored[0]["config"]
    bad = [p for p, g in zip(args.genome, extra, strict=True) if g.size != first.robot.n_weights]
    if bad:
        print(f"native_rangefinders: {bad[0]} is not a genome of {first.robot.n_weights}"
              " weights", file=sys.stderr)  # fmt: skip
        return 2
    steps = first.task.steps if args.steps is None else args.steps
    print(
        f"{robot.n_rangefinders} rays at {', '.join(f'{a:g}' for a in args.angles)} degrees, "
        f"range {args.reach:g} m, height {args.height:g} m; {args.starts} starts a robot "
        f"(the exact start, then the held-out starts), {steps} steps a walk"
    )
    result: dict[str, Any] = {
        "store": args.database,
        "experiment": args.experiment,
        "angles_deg": list(args.angles),
        "range_m": args.reach,
        "height_m": args.height,
        "starts": args.starts,
        "steps": steps,
        "groups": {},
    }
    groups = {
        f"final robots of {len(stored)} trials": (
            [int(entry["trial"]) for entry in stored],
            [prepared(entry["genome"], entry["config"]) for entry in stored],
        )
    }
    for path, genome in zip(args.genome, extra, strict=True):
        groups[Path(path).name] = ([], [prepared(genome.ravel(), first)])
    for title, (trials, robots) in groups.items():
        measured = measure(robots, hips)
        print_table(title, measured)
        result["groups"][title] = ({"trials": trials} if trials else {}) | measured
    if args.time:
        genome, task, rays = groups[next(iter(groups))][1][0]
        spent = timing(task, rays, genome, min(steps, 1000))
        print(
            f"a physics step: simulated model {spent['step_simulated_us']:.1f} us, with "
            f"MuJoCo's rangefinders {spent['step_native_us']:.1f} us; the analytic rays "
            f"(numpy, 256 robots at once) {spent['analytic_numpy_per_robot_us']:.2f} us "
            "a robot"
        )
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
