"""Pictures of the robot: headless MuJoCo rendering of recorded rollouts, with the mud coloured.

    tr = analysis.trace(cfg, "paper_ground", 60.0)          # tr["qpos"] [T, nq]
    frames = render.frames(cfg, tr["qpos"], [0, 20, 40])    # uint8 [3, H, W, 3]
    render.save_strip(frames, "strip.png"); render.save_gif(frames, "walk.gif", fps=10)

The physics never sees this: `render_model` is the robot's MJCF with visual-only world geoms added
(they neither collide nor change qpos), so any recorded qpos of the simulated model can be drawn.
In the simulation the mud is a negative contact margin on the robot's contact geoms (its firm
bottom lies `terrain.mud_depth` below z = 0; docs/terrain.md), so the picture hides the floor plane
and draws firm ground as a slab with its top at z = 0, the mud's bottom as a dark slab at
z = -mud_depth and the mud itself as a translucent brown layer from the bottom to z = 0, through
which the sunken feet and belly show.

Rendering needs an OpenGL library, chosen by MuJoCo when it is first imported from MUJOCO_GL: the
entry points (experiments/reproduce.py, tests/conftest.py) set MUJOCO_GL=egl (headless, Debian's
libegl1 + libgl1-mesa-dri) unless it is set; osmesa works too. `available()` says in one line
whether a context can be made, and why not.
"""

from __future__ import annotations

import functools
import os
import pathlib

import numpy as np

from salamander_mjx import robot
from salamander_mjx.config import Config

FLOOR_GROUP = 3
"""Geom group of the simulated floor plane in the render model (hidden in every picture)."""

MUD_RGBA = "0.45 0.3 0.15 0.55"
MUD_BOTTOM_RGBA = "0.3 0.2 0.1 1"
GROUND_RGBA = "0.62 0.6 0.52 1"


def _gl_backend() -> str:
    return os.environ.get("MUJOCO_GL", "")


def _terrain_xml(cfg: Config, half_width: float = 4.0) -> str:
    t = cfg.terrain
    y_lo, y_hi = -3.0, max(t.mud_end, cfg.task.target_distance) + 3.0
    ms, me = max(t.mud_start, y_lo), min(t.mud_end, y_hi)
    depth = max(t.mud_depth, 1e-3)
    slab = 0.05

    def box(name, y0, y1, z0, z1, rgba):
        if y1 <= y0:
            return ""
        return (
            f'\n    <geom name="{name}" type="box" pos="0 {0.5 * (y0 + y1):.4f} {0.5 * (z0 + z1):.4f}" '
            f'size="{half_width} {0.5 * (y1 - y0):.4f} {0.5 * (z1 - z0):.4f}" rgba="{rgba}" '
            f'contype="0" conaffinity="0" group="1"/>'
        )

    xml = box("render_ground_before", y_lo, ms, -slab, 0.0, GROUND_RGBA)
    xml += box("render_ground_after", me, y_hi, -slab, 0.0, GROUND_RGBA)
    xml += box("render_mud_bottom", ms, me, -depth - slab, -depth, MUD_BOTTOM_RGBA)
    xml += box("render_mud", ms, me, -depth, -0.002, MUD_RGBA)
    ty = cfg.task.target_distance
    xml += (
        f'\n    <geom name="render_target" type="cylinder" pos="0 {ty:.4f} 0.25" size="0.02 0.25" '
        f'rgba="0.1 0.7 0.1 1" contype="0" conaffinity="0" group="1"/>'
    )
    return xml


def render_model(cfg: Config):
    """The simulated model plus visual-only terrain geoms (C `mujoco.MjModel`; same qpos layout)."""
    import mujoco

    xml = robot.mjcf(cfg)
    floor = f'name="{robot.C.FLOOR_GEOM_NAME}"'
    if floor not in xml:
        raise RuntimeError("render: the robot MJCF has no floor geom to hide")
    xml = xml.replace(floor, f'{floor} group="{FLOOR_GROUP}"', 1)
    xml = xml.replace("<worldbody>", "<worldbody>" + _terrain_xml(cfg), 1)
    xml = xml.replace("<visual>", '<visual><headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5"/>', 1)
    xml = xml.replace(
        "<asset>",
        '<asset><texture type="skybox" builtin="gradient" rgb1="0.75 0.82 0.92" rgb2="0.98 0.98 1" '
        'width="64" height="64"/>',
        1,
    )
    return mujoco.MjModel.from_xml_string(xml)


@functools.lru_cache(maxsize=1)
def available() -> str | None:
    """None if a headless OpenGL context can be made, else a one-line reason."""
    backend = _gl_backend()
    try:
        import mujoco

        m = mujoco.MjModel.from_xml_string(
            "<mujoco><worldbody><geom size='1' type='sphere'/></worldbody></mujoco>"
        )
        with mujoco.Renderer(m, 16, 16) as r:
            r.update_scene(mujoco.MjData(m))
            r.render()
    except Exception as e:  # no libEGL / libOSMesa, no device, a broken driver
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        if not backend:
            return f"no OpenGL context ({msg}): set MUJOCO_GL=egl (or osmesa) before mujoco is imported"
        return (
            f"no OpenGL for MUJOCO_GL={backend} ({msg}); install Debian's libegl1 and libgl1-mesa-dri "
            "(or libosmesa6 with MUJOCO_GL=osmesa)"
        )
    return None


def _camera(lookat, distance: float, azimuth: float, elevation: float):
    import mujoco

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    return cam


def frames(
    cfg: Config,
    qpos: np.ndarray,
    indices,
    height: int = 240,
    width: int = 320,
    distance: float = 2.0,
    azimuth: float = 150.0,
    elevation: float = -22.0,
) -> np.ndarray:
    """Render the recorded states `qpos[indices]` ([T, nq] of the simulated model) from a camera
    that follows the girdle midpoint (`distance` [m], `azimuth`, `elevation` [deg]).
    Returns uint8 [len(indices), height, width, 3]; raises RuntimeError if OpenGL is missing."""
    reason = available()
    if reason is not None:
        raise RuntimeError(f"render: {reason}")
    import mujoco

    m = render_model(cfg)
    qpos = np.asarray(qpos, np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != m.nq:
        raise ValueError(f"render: qpos must be [T, {m.nq}] (the simulated model's), got {qpos.shape}")
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
    m.vis.global_.offheight = max(m.vis.global_.offheight, height)
    d = mujoco.MjData(m)
    opt = mujoco.MjvOption()
    opt.geomgroup[FLOOR_GROUP] = 0
    body = lambda k: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.C.LINK_NAMES[k])  # noqa: E731
    girdle = [body(robot.C.SHOULDER_LINK), body(robot.C.HIP_LINK)]
    out = []
    with mujoco.Renderer(m, height, width) as r:
        for i in indices:
            d.qpos[:] = qpos[int(i)]
            mujoco.mj_kinematics(m, d)
            look = 0.5 * (d.xpos[girdle[0]] + d.xpos[girdle[1]])
            look[2] = 0.0
            r.update_scene(d, _camera(look, distance, azimuth, elevation), opt)
            out.append(r.render().copy())
    return np.stack(out)


def save_strip(images: np.ndarray, path, labels=None) -> pathlib.Path:
    """Frames [K, H, W, 3] side by side as one PNG (optional text label under each)."""
    from salamander_mjx.plots import _plt

    plt = _plt()
    k = len(images)
    h, w = images.shape[1:3]
    fig, axes = plt.subplots(1, k, figsize=(k * w / 100, h / 100 + (0.35 if labels else 0)), squeeze=False)
    for j, ax in enumerate(axes[0]):
        ax.imshow(images[j])
        ax.set_axis_off()
        if labels:
            ax.set_title(labels[j], fontsize=8, pad=2)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.9 if labels else 1, wspace=0.02)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def save_gif(images: np.ndarray, path, fps: float = 10.0) -> pathlib.Path:
    """Frames [K, H, W, 3] as an animated GIF (looping)."""
    from PIL import Image

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pics = [Image.fromarray(np.asarray(x, np.uint8)) for x in images]
    pics[0].save(path, save_all=True, append_images=pics[1:], duration=int(1000 / fps), loop=0, optimize=True)
    return path
