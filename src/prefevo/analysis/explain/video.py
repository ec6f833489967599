"""``show --video``: the best policy of a stored population, filmed with MuJoCo.

:func:`save_video` simulates here and renders elsewhere: MuJoCo picks its OpenGL
backend when it is first imported (``MUJOCO_GL``), which has happened long before
a command runs, so the frames are rendered in a fresh Python process
(:mod:`prefevo.analysis.explain.video_render`) started with ``MUJOCO_GL=egl`` (or
``osmesa``). The parent hands it the recorded poses, so the video shows what was
simulated without a second controller loop.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from prefevo.analysis.explain.population import population_at, simulate_population
from prefevo.analysis.explain.video_render import NO_GL
from prefevo.errors import UsageError
from prefevo.robot.model import build_mjcf, leg_axis
from prefevo.robot.parameters import LEG_CORNERS
from prefevo.store import Store

GL_BACKENDS = ("egl", "osmesa")
"""MuJoCo offscreen backends tried in order (Linux): EGL, then OSMesa."""
GL_PACKAGES = {"egl": "libegl1", "osmesa": "libosmesa6"}
"""The Debian/Ubuntu package that provides each backend's library."""


def qpos_from_poses(poses: np.ndarray, hinge_axes: np.ndarray) -> np.ndarray:
    """MuJoCo qpos ``(frames, 11)`` from recorded poses ``(frames, 5, 7)`` of one robot.

    The torso's freejoint qpos is its recorded position and quaternion; each hip
    angle is recovered from the leg's orientation relative to the torso, a rotation
    by that angle about the hinge's axis (``hinge_axes``, ``(4, 3)``, torso frame).
    Setting these and calling mj_forward reproduces the recorded bodies exactly.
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


def _backends_to_try(backend: str | None) -> tuple[str, ...]:
    if backend is not None:
        if backend not in GL_BACKENDS:
            raise UsageError(f"backend must be one of {', '.join(GL_BACKENDS)}, got {backend!r}")
        return (backend,)
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    return (chosen,) if chosen in GL_BACKENDS else GL_BACKENDS


def _gl_environment(backend: str) -> dict[str, str]:
    """The environment of a child process that is to use the OpenGL ``backend``."""
    return {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}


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
    """Render an MP4 of the population's best policy (smallest dEnd, eq. 7) with MuJoCo.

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

    population = population_at(store, trial_id, generation)
    # every 2 control steps of 0.02 s: 25 frames per simulated second
    behaviors = simulate_population(population, threads=threads, at_most=2)
    assert behaviors.poses is not None
    best = int(np.argmin(behaviors.d_end))
    axes = np.array([leg_axis(corner) for corner in LEG_CORNERS])
    qpos = qpos_from_poses(behaviors.poses[best], axes)
    xml = build_mjcf(population.config.task, population.config.robot)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    candidates = _backends_to_try(backend)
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
            done = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "prefevo.analysis.explain.video_render",
                    str(job),
                    str(path),
                ],
                env=_gl_environment(name),
                capture_output=True,
                text=True,
                check=False,
            )
            if done.returncode == 0:
                return path
            lines = (done.stderr or done.stdout).strip().splitlines()
            failures.append(f"{name}: {lines[-1] if lines else f'exit {done.returncode}'}")
            if done.returncode != NO_GL:
                raise RuntimeError(f"rendering the video failed ({failures[-1]})")
    packages = " or ".join(
        f"{GL_PACKAGES[n]} ({n.upper()})" for n in candidates if n in GL_PACKAGES
    )
    raise UsageError(
        "--video needs an OpenGL backend for MuJoCo's offscreen renderer and none works "
        f"here ({'; '.join(failures)}); install the system package {packages}, e.g. "
        f"apt-get install {GL_PACKAGES.get(candidates[0], 'libegl1')}"
    )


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
        done = subprocess.run(
            [sys.executable, "-c", _PROBE],
            env=_gl_environment(name),
            capture_output=True,
            check=False,
        )
        if done.returncode == 0:
            return name
    return None
