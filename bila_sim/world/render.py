"""Offscreen rendering of RGB, metric depth and segmentation.

Why not ``mujoco.Renderer``: it creates a GL context per model, and a scene is
a new model every episode. Here one GL context lives for the whole process
(created on first use, never at import) and each `Renderer` only uploads its
model's meshes and textures into it. Likewise one abstract scene (`MjvScene`, the
list of geoms to draw) serves every model without skins or flexes: its buffer of
`MAX_GEOMS` geoms is rewritten by each frame, and allocating it took about 4 ms,
a tenth of an episode's three renders. Headless machines select the backend with
``MUJOCO_GL=egl`` (Mesa's llvmpipe on a CPU), set before mujoco is imported.
"""

from __future__ import annotations

import os
import sys

import mujoco
import numpy as np

from bila_sim.errors import BilaError
from bila_sim.world.physics import COLLISION_GROUP, OFFSCREEN_SIZE

_GL_CONTEXT = None
_SHARED_SCENE: mujoco.MjvScene | None = None

MAX_GEOMS = 2000
"""Geoms an abstract scene holds: far more than a scene draws (up to about 70)."""


HEADLESS_HINT = ("set MUJOCO_GL=egl before Python starts (the Makefile and tests do) "
                 "and install Mesa's EGL (apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri)")


def has_gl_context() -> bool:
    """Whether this process has made its GL context: a child forked from it could not render."""
    return _GL_CONTEXT is not None


def gl_context():
    """The process-wide GL context, created and made current on first use."""
    global _GL_CONTEXT
    if _GL_CONTEXT is None:
        backend = os.environ.get("MUJOCO_GL", "glfw")
        if backend == "glfw" and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            raise BilaError(f"cannot render: no screen (DISPLAY is unset) and MUJOCO_GL={backend}; "
                            + HEADLESS_HINT)
        try:
            context = mujoco.GLContext(OFFSCREEN_SIZE, OFFSCREEN_SIZE)
            context.make_current()
        except Exception as error:
            raise BilaError(f"cannot create an OpenGL context with MUJOCO_GL={backend} ({error}); "
                            + HEADLESS_HINT) from error
        _GL_CONTEXT = context
    return _GL_CONTEXT


def _abstract_scene(model: mujoco.MjModel) -> mujoco.MjvScene:
    """The process's shared `MjvScene`, or a scene of its own for a model with skins or flexes
    (whose vertex buffers are sized for that model). Every `mjv_updateScene` rewrites the geoms,
    lights and cameras a frame draws, so what an earlier model left there is never drawn."""
    global _SHARED_SCENE
    if model.nskin or model.nflex:
        return mujoco.MjvScene(model, maxgeom=MAX_GEOMS)
    if _SHARED_SCENE is None:
        _SHARED_SCENE = mujoco.MjvScene(model, maxgeom=MAX_GEOMS)
    return _SHARED_SCENE


class Renderer:
    """Renders one model's cameras at a fixed image size.

    Lifecycle: create it for a compiled model, call `rgbd` / `segmentation` as
    often as needed, `close` it (or use it as a context manager) before the
    model goes away. Collision geometry (group 3) is never drawn.
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int) -> None:
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(
                f"image {width}x{height} exceeds the offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}; "
                "use a smaller size or raise physics.OFFSCREEN_SIZE")
        gl_context()
        self.model = model
        self.width, self.height = width, height
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = _abstract_scene(model)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[COLLISION_GROUP] = 0
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rect = mujoco.MjrRect(0, 0, width, height)

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Free the model's GPU-side resources; the GL context stays for the next model."""
        if self._context is not None:
            self._context.free()
            self._context = None

    def _draw(self, data: mujoco.MjData, camera: str, segment: bool) -> None:
        if self._context is None:
            raise RuntimeError("Renderer used after close()")
        cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam_id < 0:
            raise ValueError(f"model has no camera {camera!r}")
        self._camera.fixedcamid = cam_id
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = segment
        self._scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = segment
        mujoco.mjr_render(self._rect, self._scene, self._context)

    def rgbd(self, data: mujoco.MjData, camera: str) -> tuple[np.ndarray, np.ndarray]:
        """RGB (H, W, 3) uint8 and depth (H, W) float32 in metres along the optical axis.

        Both come from one render pass. Depth is ``inf`` where nothing was hit.
        """
        self._draw(data, camera, segment=False)
        rgb = np.empty((self.height, self.width, 3), np.uint8)
        z = np.empty((self.height, self.width), np.float32)
        mujoco.mjr_readPixels(rgb, z, self._rect, self._context)
        extent = self.model.stat.extent
        near = self.model.vis.map.znear * extent
        far = self.model.vis.map.zfar * extent
        # Reversed-Z buffer (1 at the near plane, 0 at the far one) to metres.
        zd = z.astype(np.float64)
        depth = near * far / (near + zd * (far - near))
        depth[zd <= 0.0] = np.inf
        return np.flipud(rgb).copy(), np.flipud(depth.astype(np.float32)).copy()

    def segmentation(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        """Geom id per pixel (H, W) int32; -1 where no geom was drawn."""
        self._draw(data, camera, segment=True)
        rgb = np.empty((self.height, self.width, 3), np.uint8)
        mujoco.mjr_readPixels(rgb, None, self._rect, self._context)
        code = rgb[..., 0].astype(np.int32) | (rgb[..., 1].astype(np.int32) << 8) | (
            rgb[..., 2].astype(np.int32) << 16)
        n = self._scene.ngeom
        lut = np.full(n + 1, -1, np.int32)
        for i in range(n):
            geom = self._scene.geoms[i]
            if geom.segid >= 0 and geom.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lut[geom.segid + 1] = geom.objid
        return np.flipud(lut[np.clip(code, 0, n)]).copy()
