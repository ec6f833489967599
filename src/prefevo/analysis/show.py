"""Pictures of what a trial's robots did: a top-down figure like the paper's Fig. 1, a video.

:func:`save_paths_figure` re-simulates a stored population (the final one, or a
snapshot) and draws, seen from above, the barrier, the target light, the start, the
edge point of eq. 6 and the torso paths of the best policies (smallest dEnd, eq. 7),
with the robot's position at T/2 and at T marked. The best robot's body is drawn
at both instants with its back-left leg (photosensor s5) darkened, as the paper
circles that leg in Fig. 1b when it reads Table 1 (section 4.1).

:func:`save_video` renders the best policy with MuJoCo's offscreen renderer. MuJoCo
picks its OpenGL backend when it is first imported (``MUJOCO_GL``), which has
happened long before a command runs, so the frames are rendered in a fresh Python
process started with ``MUJOCO_GL=egl`` (or ``osmesa``); the parent only simulates.

Simulations are deterministic, so a figure of the final population shows exactly
the paths the trial's stored ``final_d_end`` came from.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from prefevo.errors import UsageError

if TYPE_CHECKING:  # imported where used: the render process (python -m) starts light
    from prefevo.config import TrialConfig
    from prefevo.robot.evaluate import Behaviors
    from prefevo.store import Store

#: Size of the paths figure in inches (the legend sits right of the map) and its resolution.
FIGURE_INCHES = (11.0, 8.0)
FIGURE_DPI = 100
PATHS_FIGURE_PIXELS = (int(FIGURE_INCHES[0] * FIGURE_DPI), int(FIGURE_INCHES[1] * FIGURE_DPI))
"""(width, height) in pixels of every figure :func:`save_paths_figure` writes."""

#: Bodies in a pose array (``Behaviors.poses``): torso, then the legs in
#: prefevo.robot.model.LEG_NAMES order (front_left, front_right, back_right, back_left).
_BACK_LEFT = 4
GL_BACKENDS = ("egl", "osmesa")
"""MuJoCo offscreen backends tried in order (Linux): EGL, then OSMesa."""
GL_PACKAGES = {"egl": "libegl1", "osmesa": "libosmesa6"}
"""The Debian/Ubuntu package that provides each backend's library."""


# --- loading a population ----------------------------------------------------------------


@dataclass(frozen=True)
class Population:
    """A stored population of one trial, ready to re-simulate."""

    trial_id: int
    variant: str
    user_model: str | None
    config: TrialConfig
    generation: int
    """Generations completed when this population existed."""
    genomes: np.ndarray
    """``(n, 40)``."""
    ids: np.ndarray
    """``(n,)`` genome ids (unique within the trial)."""
    final: bool
    """Whether this is the trial's final population."""

    @property
    def label(self) -> str:
        kind = self.variant.upper()
        if self.user_model is not None and self.variant != "fs":
            kind += f" ({self.user_model})"
        when = "final population" if self.final else "population"
        return f"trial {self.trial_id}: {kind}, {when} at generation {self.generation}"


def trial_config(store: Store, trial_id: int) -> TrialConfig:
    """The stored trial's config (its task, T, variant); StoreError for unknown ids."""
    from prefevo.config import stored_trial_config

    row = store.trial(trial_id)
    return stored_trial_config(row.config_json)


def population_at(store: Store, trial_id: int, generation: int | None = None) -> Population:
    """The trial's final population (``generation`` None) or its snapshot at ``generation``.

    The final population needs a finished trial; a snapshot can come from a trial
    still running. Raises StoreError naming the generations that are stored.
    """
    from prefevo.config import stored_trial_config
    from prefevo.store import StoreError

    row = store.trial(trial_id)
    config = stored_trial_config(row.config_json)
    if generation is None:
        if row.status != "done":
            raise StoreError(
                f"trial {trial_id} is {row.status}, not finished: it has no final population "
                "(pass a generation of one of its snapshots)"
            )
        result = store.result(trial_id)
        return Population(
            trial_id=trial_id,
            variant=row.variant,
            user_model=row.user_model,
            config=config,
            generation=row.generations_done,
            genomes=result["final_genomes"],
            ids=result["final_ids"],
            final=True,
        )
    snapshots = store.snapshots(trial_id)
    for snapshot in snapshots:
        if snapshot["generation"] == generation:
            return Population(
                trial_id=trial_id,
                variant=row.variant,
                user_model=row.user_model,
                config=config,
                generation=generation,
                genomes=snapshot["genomes"],
                ids=snapshot["ids"],
                final=row.status == "done" and generation == row.generations_done,
            )
    stored = ", ".join(str(s["generation"]) for s in snapshots) or "none"
    raise StoreError(
        f"trial {trial_id} has no population snapshot at generation {generation} "
        f"(stored generations: {stored})"
    )


def pose_interval(task_steps: int, at_most: int = 10) -> int:
    """Record poses every k steps, k <= ``at_most`` dividing T/2 (so T/2 and T are frames)."""
    return math.gcd(task_steps // 2, at_most)


def simulate_population(
    population: Population, threads: int | None = None, at_most: int = 10
) -> Behaviors:
    """Re-run every genome of ``population`` on its trial's task, recording poses.

    Poses are kept every :func:`pose_interval` (``at_most``) control steps.
    """
    from prefevo.robot.evaluate import evaluate

    task = population.config.task
    every = pose_interval(task.steps, at_most)
    return evaluate(population.genomes, task, threads=threads, pose_every=every)


# --- the top-down figure (Fig. 1) ----------------------------------------------------------


def _require_matplotlib() -> Any:
    try:
        import matplotlib
    except ImportError:
        raise UsageError("figures need matplotlib: pip install 'prefevo[plot]'") from None
    return matplotlib


def _body_outline(frame: np.ndarray) -> np.ndarray:
    """The torso as the polygon through its four leg hips, ``(5, 7) -> (4, 2)``."""
    return frame[1:, :2]


def draw_paths(
    ax: Any,
    population: Population,
    behaviors: Behaviors,
    best: int = 3,
) -> None:
    """Draw the Fig. 1-style top-down picture of ``behaviors`` on a matplotlib Axes."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon, Rectangle

    task = population.config.task
    assert behaviors.poses is not None and behaviors.pose_every is not None
    poses = behaviors.poses  # (n, frames, 5, 7)
    order = np.argsort(behaviors.d_end, kind="stable")
    shown = order[: max(1, min(best, len(order)))]
    rest = order[len(shown) :]
    half_frame = task.half_step // behaviors.pose_every

    for i, box in enumerate(task.obstacles):
        (x0, x1), (y0, y1) = box.x_range, box.y_range
        ax.add_patch(
            Rectangle(
                (x0, y0),
                x1 - x0,
                y1 - y0,
                facecolor="0.55",
                edgecolor="0.3",
                label="barrier" if i == 0 else None,
                zorder=2,
            )
        )
    for j, index in enumerate(rest):
        ax.plot(
            poses[index, :, 0, 0],
            poses[index, :, 0, 1],
            color="0.7",
            linewidth=0.8,
            zorder=1,
            label="other policies of the population" if j == 0 else None,
        )
    colors = ["tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive"]
    for rank, index in enumerate(shown):
        color = colors[rank % len(colors)]
        ax.plot(
            poses[index, :, 0, 0],
            poses[index, :, 0, 1],
            color=color,
            linewidth=2.2 if rank == 0 else 1.5,
            zorder=4,
            label=f"best #{rank + 1}: dEnd {behaviors.d_end[index]:.2f}, "
            f"dEdge {behaviors.d_edge[index]:.2f}",
        )
        hx, hy = behaviors.position_half[index]
        ex, ey = behaviors.position_end[index]
        ax.plot(hx, hy, "o", color=color, markeredgecolor="k", markersize=8, zorder=6)
        ax.plot(ex, ey, "s", color=color, markeredgecolor="k", markersize=8, zorder=6)
    # The best robot's body at T/2 and at T; its back-left leg carries s5 (section 4.1).
    top = shown[0]
    for frame_index in (half_frame, poses.shape[1] - 1):
        frame = poses[top, frame_index]
        ax.add_patch(
            Polygon(
                _body_outline(frame),
                closed=True,
                facecolor="none",
                edgecolor="k",
                linewidth=1.2,
                zorder=7,
            )
        )
        ax.plot(*frame[_BACK_LEFT, :2], "o", color="k", markersize=4, zorder=8)

    sx, sy = task.start
    tx, ty = task.target
    px, py = task.edge_point
    ax.plot(sx, sy, "^", color="tab:green", markeredgecolor="k", markersize=11, zorder=9)
    ax.plot(tx, ty, "*", color="gold", markeredgecolor="k", markersize=18, zorder=9)
    ax.plot(px, py, "X", color="tab:red", markeredgecolor="k", markersize=11, zorder=9)

    handles, labels = ax.get_legend_handles_labels()
    extra = [
        (Line2D([], [], marker="^", ls="", color="tab:green", mec="k", ms=9), "start"),
        (Line2D([], [], marker="*", ls="", color="gold", mec="k", ms=13), "target (light)"),
        (
            Line2D([], [], marker="X", ls="", color="tab:red", mec="k", ms=9),
            "edge point (eq. 6)",
        ),
        (Line2D([], [], marker="o", ls="", color="w", mec="k", ms=8), "position at T/2"),
        (Line2D([], [], marker="s", ls="", color="w", mec="k", ms=8), "position at T"),
        (
            Line2D([], [], marker="o", ls="-", color="k", lw=1.2, ms=4),
            "best robot's body at T/2 and T;\ndot: its back-left leg (s5)",
        ),
    ]
    for handle, label in extra:
        handles.append(handle)
        labels.append(label)
    ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8.5)

    xs: list[np.ndarray] = [poses[..., 0, 0].ravel(), np.array([sx, tx, px])]
    ys: list[np.ndarray] = [poses[..., 0, 1].ravel(), np.array([sy, ty, py])]
    for box in task.obstacles:
        xs.append(np.array(box.x_range))
        ys.append(np.array(box.y_range))
    all_x, all_y = np.concatenate(xs), np.concatenate(ys)
    cx, cy = (all_x.max() + all_x.min()) / 2, (all_y.max() + all_y.min()) / 2
    half = max(all_x.max() - all_x.min(), all_y.max() - all_y.min()) / 2 + 1.0
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)
    ax.set_aspect("equal")
    ax.grid(True, color="0.92", zorder=0)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"{population.label}\npaths of the best policies seen from above (T = {task.steps})",
        fontsize=10,
    )


def save_paths_figure(
    store: Store,
    trial_id: int,
    path: Path,
    generation: int | None = None,
    *,
    best: int = 3,
    threads: int | None = None,
) -> Path:
    """Write a PNG of the trial's robots seen from above, like the paper's Fig. 1.

    Re-simulates the final population (``generation`` None) or the snapshot at
    ``generation`` and draws the barrier, target, start, edge point and the paths of
    the ``best`` policies with the smallest dEnd (eq. 7), with their positions at
    T/2 and T. Works for FS, PPL and FS-PPL trials alike. The image is
    :data:`PATHS_FIGURE_PIXELS` in size. Returns ``path``.

    Raises StoreError for an unknown trial, an unfinished one (generation None) or a
    generation without a snapshot; UsageError when matplotlib is not installed.
    """
    _require_matplotlib()
    from matplotlib.figure import Figure

    population = population_at(store, trial_id, generation)
    behaviors = simulate_population(population, threads=threads)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # constrained layout keeps the legend right of the map inside the picture
    figure = Figure(figsize=FIGURE_INCHES, dpi=FIGURE_DPI, layout="constrained")
    ax = figure.add_subplot()
    draw_paths(ax, population, behaviors, best=best)
    figure.savefig(path, format="png", dpi=FIGURE_DPI)
    return path


# --- the video -----------------------------------------------------------------------------


def qpos_from_poses(poses: np.ndarray, hinge_axes: np.ndarray) -> np.ndarray:
    """MuJoCo qpos ``(frames, 11)`` from recorded poses ``(frames, 5, 7)`` of one robot.

    The torso's freejoint qpos is its recorded position and quaternion; each hip
    angle is recovered from the leg's orientation relative to the torso, a rotation
    by that angle about the hinge's axis (``hinge_axes``, ``(4, 3)``, torso frame).
    Setting these and calling mj_forward reproduces the recorded bodies exactly,
    so the video shows what was simulated without a second controller loop.
    """
    torso = poses[:, 0, 3:7]
    out = np.empty((poses.shape[0], 7 + 4))
    out[:, :3] = poses[:, 0, :3]
    out[:, 3:7] = torso
    conj = torso * np.array([1.0, -1.0, -1.0, -1.0])
    for leg in range(4):
        rel = _quat_mul(conj, poses[:, 1 + leg, 3:7])
        sin_half = rel[:, 1:] @ hinge_axes[leg]
        out[:, 7 + leg] = 2.0 * np.arctan2(sin_half, rel[:, 0])
    return out


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.column_stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def _require_video_writer() -> None:
    try:
        import imageio.v3  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        raise UsageError(
            "--video needs imageio and imageio-ffmpeg: pip install 'prefevo[video]'"
        ) from None


def save_video(
    store: Store,
    trial_id: int,
    path: Path,
    generation: int | None = None,
    *,
    width: int = 640,
    height: int = 480,
    fps: int = 25,
    threads: int | None = None,
    backend: str | None = None,
) -> Path:
    """Render an MP4 of the population's best policy (smallest dEnd) with MuJoCo.

    One frame per recorded pose (every second control step, so 25 fps is real
    time with the default 0.02 s physics step); a tracking camera follows the
    torso from behind and above. ``backend`` is the OpenGL backend ("egl" or
    "osmesa"); None honours ``MUJOCO_GL`` if it is set and otherwise tries
    :data:`GL_BACKENDS` in order. Raises UsageError naming the system package to
    install when no backend works, or the ``video`` extra when imageio is missing.
    """
    _require_video_writer()
    if width < 16 or height < 16 or width % 2 or height % 2:
        raise UsageError(f"video size must be even and at least 16 pixels, got {width}x{height}")
    if fps < 1:
        raise UsageError(f"fps must be at least 1, got {fps}")
    from prefevo.robot.model import LEG_CORNERS, build_mjcf, leg_axis

    population = population_at(store, trial_id, generation)
    # every 2 control steps of 0.02 s: 25 frames per simulated second
    behaviors = simulate_population(population, threads=threads, at_most=2)
    assert behaviors.poses is not None
    best = int(np.argmin(behaviors.d_end))
    axes = np.array([leg_axis(corner) for corner in LEG_CORNERS])
    qpos = qpos_from_poses(behaviors.poses[best], axes)
    xml = build_mjcf(population.config.task)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if backend is not None:
        if backend not in GL_BACKENDS:
            raise UsageError(f"backend must be one of {', '.join(GL_BACKENDS)}, got {backend!r}")
        candidates: tuple[str, ...] = (backend,)
    elif os.environ.get("MUJOCO_GL", "").strip().lower() in GL_BACKENDS:
        candidates = (os.environ["MUJOCO_GL"].strip().lower(),)
    else:
        candidates = GL_BACKENDS
    failures = []
    with tempfile.TemporaryDirectory() as scratch:
        job = Path(scratch) / "frames.npz"
        np.savez(
            job,
            xml=np.array(xml),
            qpos=qpos,
            size=np.array([width, height, fps]),
            title=np.array(population.label),
        )
        for name in candidates:
            env = {**os.environ, "MUJOCO_GL": name, "PYOPENGL_PLATFORM": name}
            done = subprocess.run(
                [sys.executable, "-m", "prefevo.analysis.show", str(job), str(path)],
                env=env,
                capture_output=True,
                text=True,
                check=False,
            )
            if done.returncode == 0:
                return path
            lines = (done.stderr or done.stdout).strip().splitlines()
            failures.append(f"{name}: {lines[-1] if lines else f'exit {done.returncode}'}")
            if done.returncode != _NO_GL:
                raise RuntimeError(f"rendering the video failed ({failures[-1]})")
    packages = " or ".join(
        f"{GL_PACKAGES[n]} ({n.upper()})" for n in candidates if n in GL_PACKAGES
    )
    raise UsageError(
        "--video needs an OpenGL backend for MuJoCo's offscreen renderer and none works "
        f"here ({'; '.join(failures)}); install the system package {packages}, e.g. "
        f"apt-get install {GL_PACKAGES.get(candidates[0], 'libegl1')}"
    )


_NO_GL = 3
"""Exit code of the render process when its OpenGL backend cannot start."""


def _render_main(job: str, out: str) -> int:
    """Child process: render the frames of ``job`` (npz) into the video file ``out``."""
    data = np.load(job)
    try:
        import mujoco

        model = mujoco.MjModel.from_xml_string(str(data["xml"]))
        width, height, fps = (int(v) for v in data["size"])
        model.vis.global_.offwidth = max(width, model.vis.global_.offwidth)
        model.vis.global_.offheight = max(height, model.vis.global_.offheight)
        # The world has no light of its own: a brighter headlight shows it in daylight.
        model.vis.headlight.ambient[:] = 0.45
        model.vis.headlight.diffuse[:] = 0.6
        renderer = mujoco.Renderer(model, height=height, width=width)
    except Exception as error:  # the backend's library is missing or cannot start
        sys.stderr.write(f"{type(error).__name__}: {error}\n")
        return _NO_GL
    import imageio.v2 as imageio

    state = mujoco.MjData(model)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = model.body("torso").id
    camera.distance = 6.0
    camera.elevation = -35.0
    camera.azimuth = 90.0  # looking along +y, the way to the target
    with imageio.get_writer(
        out, format="FFMPEG", fps=fps, codec="libx264", macro_block_size=1
    ) as writer:
        for qpos in data["qpos"]:
            state.qpos[:] = qpos
            mujoco.mj_forward(model, state)
            renderer.update_scene(state, camera=camera)
            writer.append_data(renderer.render())  # type: ignore[attr-defined]
    renderer.close()
    return 0


_PROBE = (
    "import mujoco\n"
    "model = mujoco.MjModel.from_xml_string('<mujoco><worldbody/></mujoco>')\n"
    "mujoco.Renderer(model, height=16, width=16).close()\n"
)
"""Python run with a candidate MUJOCO_GL: does MuJoCo's offscreen renderer start?"""


def available_gl_backend() -> str | None:
    """The first of :data:`GL_BACKENDS` with which MuJoCo can render here, or None.

    Each is tried in a fresh process (the backend is fixed when mujoco is imported).
    """
    for name in GL_BACKENDS:
        env = {**os.environ, "MUJOCO_GL": name, "PYOPENGL_PLATFORM": name}
        done = subprocess.run(
            [sys.executable, "-c", _PROBE],
            env=env,
            capture_output=True,
            check=False,
        )
        if done.returncode == 0:
            return name
    return None


if __name__ == "__main__":
    raise SystemExit(_render_main(sys.argv[1], sys.argv[2]))
