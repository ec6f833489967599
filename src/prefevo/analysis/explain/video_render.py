"""The render process of ``show --video``: recorded poses in, MP4 frames out.

Run as ``python -m prefevo.analysis.explain.video_render JOB.npz OUT.mp4`` by
:func:`prefevo.analysis.explain.video.save_video`, with ``MUJOCO_GL`` naming the OpenGL
backend to try: MuJoCo fixes its backend when it is first imported, so each
backend needs a fresh process. This module imports nothing of prefevo, so the
process starts light.
"""

from __future__ import annotations

import sys

import numpy as np

NO_GL = 3
"""Exit code of the render process when its OpenGL backend cannot start."""


def render_frames(job: str, out: str) -> int:
    """Render the frames of ``job`` (npz: xml, qpos, size, title) into the video ``out``."""
    data = np.load(job)
    try:
        # imported inside the try: a backend that cannot load may already fail here,
        # and that must end as NO_GL so that the parent tries the next backend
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
        return NO_GL
    import imageio.v2 as imageio  # optional (prefevo[video]); the parent checked it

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


if __name__ == "__main__":
    raise SystemExit(render_frames(sys.argv[1], sys.argv[2]))
