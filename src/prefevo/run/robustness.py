"""Does a controller's behaviour belong to it? The instrument, and the robust count.

A walk decided by floating-point noise is not a behaviour: a robot that reaches the
light from the paper's exact start but not from a start a fraction of a degree off
has found a lucky bit pattern, not a way to the light. This module measures that
(``prefevo robustness``) and counts "reached the light" robustly (``prefevo report``,
``prefevo calibrate``).

For each controller, against its own unperturbed run:

* **weight perturbation**: the weights times ``1 + e N(0, 1)``, for e in
  :data:`WEIGHT_SCALES`; the spread is the median distance between the perturbed
  runs' end positions and the unperturbed one, in metres and as a share of the
  unperturbed walk's displacement (start to end);
* **start perturbation**: the four hips turned at the start by angles uniform in
  +/- d degrees, for d in :data:`START_DEGREES` (the Gymnasium env's
  ``reset_noise_deg``); the same spread, and the share of those starts that end
  within :data:`REACHED_WITHIN` of the light (dEnd, eq. 7) and within it of the
  barrier's edge at T/2 (dEdge, eq. 6): the two things the paper's user and fitness
  care about;
* **placement alone**: in a world that places its obstacles anew at each start
  (``Task.placement_x_m``), every perturbed start also moves them, so that the spread
  and shares at d degrees are the hips' and the placements' together; the same starts'
  placements with the hips exact (:func:`start_degrees`' 0) measure the placements'
  part alone, beside them;
* **clearance**: how close the torso's centre comes to an obstacle (the barrier) in
  the walks from the :data:`ROBUST_DEGREES` starts, the median of their closest
  approaches (horizontal, to the box's side; at v1's and v2's torso half-width,
  0.35 m, the torso touches it): a walk that scrapes past the barrier's end leaves to each start the
  question whether a leg catches it;
* **divergence**: the first control step at which two runs 1e-9 apart (weights)
  are :data:`DIVERGENCE_METRES` apart (the torso's x, y), or None if never.

The perturbed starts are the same for every controller (one fixed seed,
:data:`ROBUSTNESS_SEED`), so that controllers are compared on common draws, and a
measurement is reproducible bit for bit.

**Reached robustly**: a controller reaches the light robustly when it ends within
:data:`REACHED_WITHIN` of it from at least :data:`ROBUST_SHARE` of
:data:`ROBUST_STARTS` starts at :data:`ROBUST_DEGREES` of hip noise; a trial reached
it robustly when its final best robot (the final population's least dEnd) does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from prefevo.robot.parameters import RobotParameters
    from prefevo.task import Task

WEIGHT_SCALES = (1e-9, 1e-6, 1e-3)
"""Relative weight perturbations measured."""
START_DEGREES = (0.1, 0.5, 2.0)
"""Hip-angle start perturbations measured, degrees (uniform in +/- this)."""
PLACEMENT_ALONE = 0.0
"""The "degrees" of the starts that move a placing world's obstacles and not the hips."""
WEIGHT_DRAWS = 8
"""Perturbed runs per weight scale."""
ROBUST_STARTS = 20
"""Perturbed starts per start perturbation, and for the robust count."""
ROBUST_DEGREES = 0.5
ROBUST_SHARE = 0.8
REACHED_WITHIN = 1.0
"""Metres: "at the light" (dEnd) and "at the edge" (dEdge)."""
CLEARANCE_POSE_EVERY = 5
"""Control steps between the poses from which the closest approach is measured."""
MEASURE_CHUNK = 8
"""Controllers simulated together by :func:`measure`."""
DIVERGENCE_METRES = 0.01
DIVERGENCE_SCALE = 1e-9
ROBUSTNESS_SEED = 23
"""The seed of every perturbation here (the same draws for every controller)."""


def start_angles(count: int, degrees: float, seed: int = ROBUSTNESS_SEED) -> np.ndarray:
    """``(count, 4)`` hip start angles in radians, uniform in +/- ``degrees``; the
    same for every caller with the same arguments."""
    sequence = np.random.SeedSequence(seed, spawn_key=(0, int(round(degrees * 1e6))))
    bound = np.radians(degrees)
    return np.random.default_rng(sequence).uniform(-bound, bound, size=(count, 4))


HELD_OUT_PLACEMENTS = 2
"""The spawn key, under a held-out seed, of the starts' obstacle placements in a world
that places its obstacles (Task.placement_x_m); 0 and 1 are the hip angles' and the
weight factors'."""


def held_out_starts(
    task: Task, count: int, degrees: float, seed: int = ROBUSTNESS_SEED
) -> np.ndarray:
    """The start rows of :func:`start_angles`, with each run's obstacle placement where
    ``task`` places its obstacles (drawn from the same seed, a stream of its own: the
    same placements at every ``degrees``); ``(count, 4)`` or ``(count, 5)``."""
    placements = np.random.SeedSequence(seed, spawn_key=(HELD_OUT_PLACEMENTS,))
    return task.with_placements(start_angles(count, degrees, seed), placements)


def start_degrees(task: Task) -> tuple[float, ...]:
    """The start perturbations :func:`measure` runs on ``task``, degrees: those of
    :data:`START_DEGREES`, and first :data:`PLACEMENT_ALONE` where the task places its
    obstacles anew at each start (the held-out starts' placements, the hips exact), so
    that the placements' part of the spread is told from the hips'."""
    if task.places_obstacles:
        return (PLACEMENT_ALONE, *START_DEGREES)
    return START_DEGREES


def weight_factors(
    count: int, scale: float, n_weights: int, seed: int = ROBUSTNESS_SEED
) -> np.ndarray:
    """``(count, n_weights)`` factors ``1 + scale N(0, 1)``, the same for every caller."""
    sequence = np.random.SeedSequence(seed, spawn_key=(1, int(round(-np.log10(scale) * 1e3))))
    return 1.0 + scale * np.random.default_rng(sequence).standard_normal((count, n_weights))


def held_out_d_ends(
    genomes: np.ndarray,
    task: Task,
    robot: RobotParameters,
    *,
    starts: int = ROBUST_STARTS,
    degrees: float = ROBUST_DEGREES,
    threads: int | None = None,
    seed: int = ROBUSTNESS_SEED,
) -> np.ndarray:
    """``(n, starts)``: each genome's dEnd (eq. 7) from each of the ``starts`` perturbed
    starts (:func:`held_out_starts`): the held-out starts, drawn from a seed no search
    uses, so that no selection ever looked at them (another ``seed``: another set of
    such starts, as prefevo.run.final_choice's validation starts)."""
    from prefevo.robot.evaluate import evaluate

    genomes = np.atleast_2d(np.asarray(genomes, dtype=np.float64))
    angles = held_out_starts(task, starts, degrees, seed)
    repeated = np.repeat(genomes, starts, axis=0)
    hips = np.tile(angles, (genomes.shape[0], 1))
    behaviors = evaluate(repeated, task, robot, threads=threads, hip_angles=hips)
    return np.asarray(behaviors.d_end).reshape(genomes.shape[0], starts)


def robust_shares(
    genomes: np.ndarray,
    task: Task,
    robot: RobotParameters,
    *,
    starts: int = ROBUST_STARTS,
    degrees: float = ROBUST_DEGREES,
    threads: int | None = None,
) -> np.ndarray:
    """For each genome of ``(n, 40)``: the share of ``starts`` perturbed starts
    (:func:`start_angles`) from which it ends within :data:`REACHED_WITHIN` of the
    light, ``(n,)``."""
    d_ends = held_out_d_ends(genomes, task, robot, starts=starts, degrees=degrees, threads=threads)
    return np.asarray((d_ends < REACHED_WITHIN).mean(axis=1))


def reached_robustly(share: float) -> bool:
    return bool(share >= ROBUST_SHARE)


@dataclass(frozen=True)
class ControllerRobustness:
    """What :func:`measure` found for one controller (see the module)."""

    label: str
    d_end: float
    d_edge: float
    displacement: float
    """Metres from the start to the unperturbed run's end."""
    weight_spread: dict[str, float]
    """Scale (as text, "1e-09") -> median end-position distance, metres."""
    start_spread: dict[str, float]
    """Degrees (as text, "0.5") -> median end-position distance, metres; in a world
    that places its obstacles, "0" too: the placements alone (:func:`start_degrees`)."""
    light_share: dict[str, float]
    """Degrees -> share of perturbed starts ending within 1 m of the light."""
    edge_share: dict[str, float]
    """Degrees -> share of perturbed starts within 1 m of the edge at T/2."""
    divergence_step: int | None
    """First step two runs 1e-9 apart are 1 cm apart; None if never."""
    contact_switches_per_s: float = 0.0
    """The gait's contact rate: how often a foot's touch sensor switches (on or off) per
    simulated second in the unperturbed run, the median over the four feet."""
    barrier_clearance: float | None = None
    """Metres: the median over the :data:`ROBUST_DEGREES` starts of the torso centre's
    closest approach to an obstacle; None in a task without one."""

    @property
    def robust(self) -> bool:
        return reached_robustly(self.light_share[_key(ROBUST_DEGREES)])

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "reached_robustly": self.robust}


def _key(value: float) -> str:
    return f"{value:g}"


def measure(
    genomes: np.ndarray,
    labels: Sequence[str],
    task: Task,
    robot: RobotParameters,
    *,
    draws: int = WEIGHT_DRAWS,
    starts: int = ROBUST_STARTS,
    threads: int | None = None,
) -> list[ControllerRobustness]:
    """The instrument on each genome of ``(n, 40)``; see the module. The genomes are
    measured :data:`MEASURE_CHUNK` at a time (each robot's run does not depend on its
    batch), so that the poses kept for the clearance stay small for a store's robots."""
    genomes = np.atleast_2d(np.asarray(genomes, dtype=np.float64))
    if len(labels) != genomes.shape[0]:
        raise ValueError(f"{len(labels)} labels for {genomes.shape[0]} controllers")
    out: list[ControllerRobustness] = []
    for first in range(0, genomes.shape[0], MEASURE_CHUNK):
        chunk = slice(first, first + MEASURE_CHUNK)
        out += _measure_chunk(
            genomes[chunk], labels[chunk], task, robot, draws=draws, starts=starts, threads=threads
        )
    return out


def _measure_chunk(
    genomes: np.ndarray,
    labels: Sequence[str],
    task: Task,
    robot: RobotParameters,
    *,
    draws: int,
    starts: int,
    threads: int | None,
) -> list[ControllerRobustness]:
    from prefevo.robot.evaluate import evaluate

    n, n_weights = genomes.shape
    rows: list[np.ndarray] = []  # every run of every controller, one batch
    hips: list[np.ndarray] = []
    factors = {scale: weight_factors(draws, scale, n_weights) for scale in WEIGHT_SCALES}
    angles = {degrees: held_out_starts(task, starts, degrees) for degrees in start_degrees(task)}
    columns = angles[START_DEGREES[0]].shape[1]  # a fifth: the obstacles' placement
    rest = np.zeros((1, columns))  # the task's own start, its obstacles where it puts them
    for genome in genomes:
        rows.append(genome[None])
        hips.append(rest)
        for scale in WEIGHT_SCALES:
            rows.append(genome[None] * factors[scale])
            hips.append(np.zeros((draws, columns)))
        for degrees in angles:
            rows.append(np.repeat(genome[None], starts, axis=0))
            hips.append(angles[degrees])
    per_controller = 1 + draws * len(WEIGHT_SCALES) + starts * len(angles)
    starts_of_runs = np.concatenate(hips)
    behaviors = evaluate(
        np.concatenate(rows),
        task,
        robot,
        threads=threads,
        hip_angles=starts_of_runs,
        pose_every=CLEARANCE_POSE_EVERY if task.obstacles else None,
    )
    shifts = starts_of_runs[:, 4] if columns > 4 else None
    clearances = (
        None
        if behaviors.poses is None
        else closest_approach(behaviors.poses, task.obstacles, shifts)
    )
    divergence = divergence_steps(genomes, task, robot, threads=threads)
    contacts = contact_rates(genomes, task, robot)
    start_xy = np.asarray(task.start, dtype=np.float64)
    out = []
    for i in range(n):
        first = i * per_controller
        ends = behaviors.position_end[first : first + per_controller]
        base_end = ends[0]
        moved = float(np.linalg.norm(base_end - start_xy))
        cursor = 1
        weight_spread = {}
        for scale in WEIGHT_SCALES:
            part = ends[cursor : cursor + draws]
            weight_spread[_key(scale)] = float(np.median(np.linalg.norm(part - base_end, axis=1)))
            cursor += draws
        start_spread, light_share, edge_share = {}, {}, {}
        clearance = None
        for degrees in angles:
            chosen = slice(first + cursor, first + cursor + starts)
            part = ends[cursor : cursor + starts]
            start_spread[_key(degrees)] = float(np.median(np.linalg.norm(part - base_end, axis=1)))
            light_share[_key(degrees)] = float(np.mean(behaviors.d_end[chosen] < REACHED_WITHIN))
            edge_share[_key(degrees)] = float(np.mean(behaviors.d_edge[chosen] < REACHED_WITHIN))
            if clearances is not None and degrees == ROBUST_DEGREES:
                clearance = float(np.median(clearances[chosen]))
            cursor += starts
        out.append(
            ControllerRobustness(
                label=labels[i],
                d_end=float(behaviors.d_end[first]),
                d_edge=float(behaviors.d_edge[first]),
                displacement=moved,
                weight_spread=weight_spread,
                start_spread=start_spread,
                light_share=light_share,
                edge_share=edge_share,
                divergence_step=divergence[i],
                contact_switches_per_s=contacts[i],
                barrier_clearance=clearance,
            )
        )
    return out


def closest_approach(
    poses: np.ndarray, obstacles: Sequence[Any], shifts: np.ndarray | None = None
) -> np.ndarray:
    """``(n,)``: for each run of ``poses`` ``(n, frames, 5, 7)``, the least horizontal
    distance from the torso's centre to any of the boxes ``obstacles`` (0 inside one);
    ``shifts`` ``(n,)``: each run's obstacles moved along x by this (a world that
    places them, Task.placement_x_m)."""
    xy = poses[:, :, 0, :2].copy()
    if shifts is not None:  # the torso relative to its run's obstacles
        xy[..., 0] -= np.asarray(shifts, dtype=np.float64)[:, None]
    nearest = np.full(xy.shape[:2], np.inf)
    for box in obstacles:
        outside = np.maximum(np.abs(xy - np.asarray(box.center)) - np.asarray(box.half_size[:2]), 0)
        nearest = np.minimum(nearest, np.hypot(outside[..., 0], outside[..., 1]))
    return np.asarray(nearest.min(axis=1))


def contact_rates(genomes: np.ndarray, task: Task, robot: RobotParameters) -> list[float]:
    """For each genome, from the rest pose: touch-sensor switches per simulated second,
    the median over the feet. A walk whose feet switch contact at the control rate
    (a relay's buzz, not a gait's rhythm) is where the chaos comes from."""
    from prefevo.robot.controller import N_MOTORS
    from prefevo.robot.episodes import Episodes

    n = genomes.shape[0]
    weights = genomes.reshape(n, N_MOTORS, robot.n_inputs)
    episodes = Episodes(task, robot, n=n)
    inputs = episodes.reset()
    touch = inputs[:, :N_MOTORS].copy()
    switches = np.zeros((n, N_MOTORS))
    while not episodes.done:
        inputs = episodes.step(np.tanh(np.einsum("nmi,ni->nm", weights, inputs)))
        inputs = episodes.inputs
        switches += inputs[:, :N_MOTORS] != touch
        touch = inputs[:, :N_MOTORS].copy()
    seconds = task.steps * robot.timestep * robot.substeps
    return [float(v) for v in np.median(switches, axis=1) / seconds]


def divergence_steps(
    genomes: np.ndarray, task: Task, robot: RobotParameters, *, threads: int | None = None
) -> list[int | None]:
    """For each genome: the first control step at which its run and a run with weights
    :data:`DIVERGENCE_SCALE` apart are :data:`DIVERGENCE_METRES` apart; None if never."""
    from prefevo.robot.evaluate import evaluate

    n, n_weights = genomes.shape
    nudged = genomes * weight_factors(1, DIVERGENCE_SCALE, n_weights)
    both = np.concatenate([genomes, nudged])
    behaviors = evaluate(  # from the rest pose: one run each, also in a noisy task
        both, task, robot, threads=threads, pose_every=1, hip_angles=np.zeros((len(both), 4))
    )
    assert behaviors.poses is not None
    torso = behaviors.poses[:, :, 0, :2]  # (2n, T + 1, 2): the torso's x, y each step
    apart = np.linalg.norm(torso[:n] - torso[n:], axis=2) > DIVERGENCE_METRES
    steps: list[int | None] = []
    for row in apart:
        hits = np.flatnonzero(row)
        steps.append(int(hits[0]) if hits.size else None)
    return steps


def summary(results: Sequence[ControllerRobustness]) -> dict[str, Any]:
    """Medians over controllers of each spread and share, and how many reach the
    light robustly."""
    if not results:
        return {"controllers": 0}

    def median(values: list[float]) -> float:
        return float(np.median(values))

    out: dict[str, Any] = {"controllers": len(results)}
    for field in ("weight_spread", "start_spread", "light_share", "edge_share"):
        keys = getattr(results[0], field).keys()
        out[field] = {k: median([getattr(r, field)[k] for r in results]) for k in keys}
    out["spread_share"] = {
        k: median([r.start_spread[k] / r.displacement for r in results if r.displacement > 0])
        if any(r.displacement > 0 for r in results)
        else None
        for k in results[0].start_spread
    }
    out["contact_switches_per_s"] = median([r.contact_switches_per_s for r in results])
    clearances = [r.barrier_clearance for r in results if r.barrier_clearance is not None]
    out["barrier_clearance"] = median(clearances) if clearances else None
    steps = [r.divergence_step for r in results]
    out["diverged"] = sum(s is not None for s in steps)
    out["reached_robustly"] = sum(r.robust for r in results)
    return out
