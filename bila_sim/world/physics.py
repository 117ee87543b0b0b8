"""Physics settings shared by every model bila_sim builds.

One place decides the time step, solver and contact softness so that the asset
smoke tests, the scenes and the episodes all simulate the same world.
"""

from __future__ import annotations

import mujoco
import numpy as np

TIMESTEP = 0.002
"""Seconds per physics step: small enough for 2-cm objects, 500 steps per second."""

CONTACT_SOLREF = (0.005, 1.0)
"""Contact time constant (s) and damping ratio. MuJoCo's default 0.02 s lets a
0.5 kg object sink several millimetres; 5 ms (2.5 time steps) keeps resting
penetration well under a millimetre while staying stable."""

ROLLING_FRICTION = 0.01
"""Rolling friction (m) for round shapes, with ``condim=6``; without it spheres never stop."""

TORSIONAL_FRICTION = 0.005
"""Torsional friction (m) for round shapes."""

COLLISION_GROUP = 3
"""Geom group of collision geometry: hidden in renders (MuJoCo shows groups 0-2)."""

VISUAL_GROUP = 2
"""Geom group of visual-only geometry (contype = conaffinity = 0, no mass)."""

SHADOW_SIZE = 1024
"""Shadow map size: MuJoCo's 4096 default costs ~100 ms a frame on a CPU renderer."""

OFFSCREEN_SIZE = 640
"""Offscreen framebuffer edge in pixels; images up to this size can be rendered."""


def new_spec(model_name: str) -> mujoco.MjSpec:
    """An empty MjSpec with bila's physics, visual and compiler settings."""
    spec = mujoco.MjSpec()
    spec.modelname = model_name
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.option.noslip_iterations = 0
    spec.compiler.autolimits = True
    spec.compiler.degree = False
    spec.visual.quality.shadowsize = SHADOW_SIZE
    spec.visual.global_.offwidth = OFFSCREEN_SIZE
    spec.visual.global_.offheight = OFFSCREEN_SIZE
    spec.visual.map.znear = 0.01
    spec.visual.map.zfar = 50.0
    spec.stat.extent = 2.0
    spec.stat.center = (0.0, 0.0, 0.8)
    return spec


def collision_warnings(data: mujoco.MjData) -> list[str]:
    """Names of the MuJoCo warnings raised so far in ``data`` (empty when all is well)."""
    # One array read: asking each of the eight warnings in turn costs more than a physics step.
    return [mujoco.mjtWarning(int(i)).name for i in np.flatnonzero(data.warning.number)]
