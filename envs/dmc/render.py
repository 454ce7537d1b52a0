"""Camera-0 RGB frames for the agent, fast by default, exactly mirror-symmetric on request.

Fast (default), each change measured against ``physics.render(64, 64, camera_id=0)`` by
``benchmarks/dmc_speed.py``:

- ``mujoco.Renderer`` on its own small offscreen buffer instead of dm_control's renderer:
  pixel-identical.
- ``vis.quality.shadowsize = 256`` instead of 2048 (set before the first frame): the 2048² shadow map
  dominated the cost; it changes < 0.1 % of the pixels.
- ball_in_cup: its slack string is drawn by MuJoCo as ~28 capsule segments (a catenary), most of
  the frame's cost; one straight capsule from the ball to the cup is drawn instead (~0.5 % of pixels).

Exact symmetry (``exact=True``): the standard frames are not mirror images of each other's scenes
(mean error 3–7 on 0–255) because of the checker floor's phase, the skybox's random stars, per-vertex
lighting across the floor's large triangles, and MSAA sample positions. This mode regenerates the
skybox without stars, paints the floor in the checker's mean colour, tessellates it finely and turns
MSAA off, so that render(g·s) = g·render(s) to a mean error ≤ 0.1. It looks different from the
benchmark's pixels; it is off by default.
"""
from __future__ import annotations

import pickle
import subprocess
import sys

import mujoco
import numpy as np
from dm_control import suite
from dm_control.suite import common

from .domains import DOMAINS, SPLIT, set_scene

SHADOW_SIZE = 256  # 512 changes 0.01 % of pixels but misses 250 steps/s here; 256: 0.05 %
EXACT_FLOOR_CELLS = 100  # grid cells across a floor: its lighting tessellation in the exact mode


class PixelRenderer:
    """Renders ``physics`` from camera 0 as (size, size, 3) uint8 RGB, row 0 at the top."""

    def __init__(self, physics, size: int, exact: bool = False):
        model = physics.model.ptr
        model.vis.quality.shadowsize = SHADOW_SIZE
        # The offscreen buffer (640×480 in the suite's XML) is cleared every frame: size it to the frame.
        model.vis.global_.offwidth = model.vis.global_.offheight = size
        if exact:
            _remove_asymmetries(model)
        self._data = physics.data.ptr
        self._renderer = mujoco.Renderer(model, size, size)
        self._string = _two_site_tendon(model)

    def __call__(self) -> np.ndarray:
        self._renderer.update_scene(self._data, camera=0)
        if self._string is not None:
            self._straighten(*self._string)
        return self._renderer.render()

    def _straighten(self, width: float, site_a: int, site_b: int) -> None:
        # MuJoCo appends a tendon's segments after every other geom: keep the first as one capsule.
        scene = self._renderer.scene
        first = scene.ngeom
        while first > 0 and scene.geoms[first - 1].objtype == mujoco.mjtObj.mjOBJ_TENDON:
            first -= 1
        if first == scene.ngeom:  # nothing drawn (tendons hidden)
            return
        xpos = self._data.site_xpos
        mujoco.mjv_connector(
            scene.geoms[first], mujoco.mjtGeom.mjGEOM_CAPSULE, width, xpos[site_a], xpos[site_b]
        )
        scene.ngeom = first + 1

    def close(self) -> None:
        self._renderer.close()


def _two_site_tendon(model):
    """(width, site, site) of the model's tendon when it is its only one, a spatial tendon between two
    sites (ball_in_cup's string); None otherwise."""
    if model.ntendon != 1 or model.tendon_num[0] != 2:
        return None
    wraps = range(model.tendon_adr[0], model.tendon_adr[0] + 2)
    if any(model.wrap_type[w] != mujoco.mjtWrap.mjWRAP_SITE for w in wraps):
        return None
    return (float(model.tendon_width[0]), *(int(model.wrap_objid[w]) for w in wraps))


def _remove_asymmetries(model) -> None:
    model.vis.quality.offsamples = 0  # MSAA's sample pattern is not mirror-symmetric
    sky = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXTURE, "skybox")
    if sky >= 0:  # the suite's common skybox: the same gradient, without the random stars
        xml = common.ASSETS["./common/skybox.xml"].decode().replace('mark="random"', 'mark="none"')
        _texture(model, sky)[:] = mujoco.MjModel.from_xml_string(xml).tex_data
    grid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, "grid")
    if grid < 0:
        return
    # The checker's cells start at the plane's corner, so a mirror swaps their colours: paint it plain.
    texture = model.mat_texid[grid].max()
    if texture >= 0:
        mean = _texture(model, texture).reshape(-1, model.tex_nchannel[texture])[:, :3].mean(0) / 255
        model.mat_rgba[grid, :3] *= mean
        model.mat_texid[grid] = -1
    floors = (model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE) & (model.geom_matid == grid)
    model.geom_size[floors, 2] = 2 * model.geom_size[floors, :2].max(1) / EXACT_FLOOR_CELLS


def _texture(model, texture: int) -> np.ndarray:
    start = model.tex_adr[texture]
    size = model.tex_width[texture] * model.tex_height[texture] * model.tex_nchannel[texture]
    return model.tex_data[start : start + size]


def standard_frames(task: str, states: list[dict[str, np.ndarray]], size: int = 64) -> np.ndarray:
    """The benchmark's own frames of each scene state, ``physics.render(size, size, camera_id=0)`` on the
    suite's unmodified model, as (N, size, size, 3) uint8: what the fast frames are measured against.

    Rendered in a fresh process: dm_control remembers which of its GL contexts it made current and
    skips making it current again, so in a thread where a ``mujoco.Renderer`` has rendered it would
    draw into (and corrupt) that renderer's context.
    """
    child = subprocess.run([sys.executable, "-m", __name__], input=pickle.dumps((task, states, size)),
                           capture_output=True, check=True)
    return pickle.loads(child.stdout)


def _standard_frames(task, states, size):
    domain, name = SPLIT[task]
    env = suite.load(domain, name)
    env.reset()  # the task's own model settings (reacher_hard's smaller target)
    physics = env.physics
    target = DOMAINS[domain].target_geom if domain in DOMAINS else None
    frames = []
    for state in states:
        set_scene(physics, target, state)
        frames.append(physics.render(size, size, camera_id=0))
    physics.free()  # before exit, while MuJoCo's EGL display is still up
    return np.array(frames)


if __name__ == "__main__":  # the child process of standard_frames
    sys.stdout.buffer.write(pickle.dumps(_standard_frames(*pickle.load(sys.stdin.buffer))))
