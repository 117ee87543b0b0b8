"""The geometry of the 25 obstacle types: each a handful of coloured solids and its collision primitives.

Frame convention (see `bila_sim.world.catalog`): origin at the centre of the face the object rests on,
+z up, the robot looks from -y, so faces and labels point -y.
"""

from __future__ import annotations

import numpy as np
import trimesh

from bila_sim.world import solids
from bila_sim.world.solids import Parts, Prims

BUILDERS: dict[str, solids.Builder] = {}
"""Catalogue name -> geometry builder, in the order they are written here."""
_builder = solids.registrar(BUILDERS)


@_builder("apple")
def _apple() -> tuple[Parts, Prims]:
    body = solids.lathe([(0, 0.006), (0.012, 0.002), (0.022, 0.0), (0.030, 0.004), (0.036, 0.012),
                         (0.0395, 0.024), (0.040, 0.036), (0.039, 0.048), (0.036, 0.058),
                         (0.030, 0.066), (0.022, 0.071), (0.013, 0.072), (0.006, 0.068), (0, 0.064)])
    stem = solids.rod((0, 0, 0.062), (0.003, 0, 0.08), 0.0022, 8)
    leaf = solids.ellipsoid((0.014, 0.006, 0.0015), (0.013, 0.0, 0.0735), solids.rot("y", -0.35),
                            rings=4, segments=8)
    return solids.parts("body", body) + solids.parts("stem", stem) + solids.parts("leaf", leaf), []


@_builder("ketchup_container")
def _ketchup() -> tuple[Parts, Prims]:
    squash = (1.0, 0.05 / 0.07, 1.0)
    body = solids.lathe([(0, 0), (0.030, 0), (0.0335, 0.006), (0.0345, 0.02), (0.0345, 0.12),
                         (0.0325, 0.135), (0.027, 0.148), (0.02, 0.152), (0, 0.152)], scale=squash)
    label = solids.placed(solids.ring(0.033, 0.035, 0.045, 0.11), scale=squash)
    cap = solids.lathe([(0, 0.150), (0.021, 0.150), (0.021, 0.172), (0.016, 0.177), (0.007, 0.179),
                        (0.005, 0.19), (0, 0.19)], sections=16)
    return solids.parts("body", body) + solids.parts("label", label) + solids.parts("cap", cap), []


@_builder("wooden_toy_car")
def _toy_car() -> tuple[Parts, Prims]:
    body = solids.box((0.14, 0.056, 0.028), (0, 0, 0.026))
    cabin = solids.box((0.07, 0.05, 0.03), (-0.008, 0, 0.055))
    window = solids.box((0.0712, 0.0512, 0.016), (-0.008, 0, 0.056))
    pillar = solids.box((0.008, 0.0522, 0.016), (-0.008, 0, 0.056))
    wheels, hubs = [], []
    for x in (-0.045, 0.045):
        for y in (-0.029, 0.029):
            wheels.append(solids.cylinder(0.015, 0.012, (x, y, 0.015), (0, 1, 0), 20))
            hubs.append(solids.cylinder(0.006, 0.002, (x, y * 1.22, 0.015), (0, 1, 0), 12))
    parts = (solids.parts("body", body, *hubs) + solids.parts("cabin", cabin, pillar) + solids.parts("window", window)
             + solids.parts("wheels", *wheels))
    prims = [solids.prim("box", (0.07, 0.035, 0.02), (0, 0, 0.02)),
             solids.prim("box", (0.035, 0.025, 0.015), (-0.008, 0, 0.055))]
    return parts, prims


@_builder("teddy_bear")
def _teddy_bear() -> tuple[Parts, Prims]:
    body_c, head_c = (0.0, 0.008, 0.062), (0.0, 0.002, 0.163)
    fur = [solids.ellipsoid((0.048, 0.042, 0.06), body_c, rings=10, segments=16),
           solids.ellipsoid((0.045, 0.043, 0.042), head_c, rings=10, segments=16)]
    prims = [solids.prim("ellipsoid", (0.048, 0.042, 0.06), body_c),
             solids.prim("sphere", (0.043,), head_c),
             solids.prim("box", (0.02, 0.018, 0.003), (0.0, 0.008, 0.003))]
    muzzle = [solids.ellipsoid((0.021, 0.015, 0.016), (0, -0.036, 0.152)),
              solids.ellipsoid((0.028, 0.008, 0.034), (0, -0.028, 0.062))]
    nose = [solids.ellipsoid((0.008, 0.005, 0.006), (0, -0.05, 0.16), rings=4, segments=8)]
    eyes = []
    for s in (-1, 1):
        fur.append(solids.ellipsoid((0.017, 0.009, 0.017), (s * 0.034, 0.006, 0.203)))
        muzzle.append(solids.ellipsoid((0.009, 0.004, 0.009), (s * 0.034, 0.0, 0.203), rings=4))
        eyes.append(solids.sphere(0.005, (s * 0.017, -0.035, 0.176), 4, 8))
        arm_rot = solids.rot("y", s * 0.55) @ solids.rot("x", 0.35)
        arm_c = (s * 0.055, -0.01, 0.085)
        fur.append(solids.ellipsoid((0.017, 0.018, 0.042), arm_c, arm_rot))
        prims.append(solids.prim("ellipsoid", (0.017, 0.018, 0.042), arm_c, arm_rot))
        leg_c = (s * 0.03, -0.03, 0.021)
        fur.append(solids.ellipsoid((0.022, 0.038, 0.021), leg_c))
        prims.append(solids.prim("ellipsoid", (0.022, 0.038, 0.021), leg_c))
        muzzle.append(solids.ellipsoid((0.014, 0.003, 0.014), (s * 0.03, -0.067, 0.022), rings=4))
    parts = (solids.parts("fur", *fur) + solids.parts("muzzle", *muzzle)
             + solids.parts("nose", *nose) + solids.parts("eyes", *eyes))
    return parts, prims


@_builder("baby_bottle")
def _baby_bottle() -> tuple[Parts, Prims]:
    body = solids.lathe([(0, 0), (0.029, 0), (0.032, 0.004), (0.032, 0.118), (0, 0.118)])
    milk = solids.lathe([(0, 0.003), (0.029, 0.003), (0.0295, 0.08), (0, 0.08)])
    collar = solids.lathe([(0, 0.114), (0.035, 0.114), (0.035, 0.14), (0.031, 0.143), (0, 0.143)])
    nipple = solids.lathe([(0, 0.14), (0.02, 0.14), (0.02, 0.146), (0.011, 0.152), (0.008, 0.16),
                           (0.009, 0.168), (0.007, 0.175), (0.003, 0.18), (0, 0.18)], sections=16)
    marks = [solids.box((0.008, 0.0008, 0.0012), (0, -0.0322, z)) for z in (0.04, 0.06, 0.08, 0.1)]
    return (solids.parts("body", body) + solids.parts("milk", milk) + solids.parts("collar", collar, *marks)
            + solids.parts("nipple", nipple)), []


@_builder("white_cup")
def _white_cup() -> tuple[Parts, Prims]:
    outer, inner = solids.cup_profile(0.033, 0.04, 0.1, 0.003, 0.008)
    return solids.parts("body", solids.lathe(outer)) + solids.parts("inside", solids.shell(inner, 0.0004)), []


@_builder("camera")
def _camera() -> tuple[Parts, Prims]:
    body = [solids.box((0.13, 0.044, 0.068), (0, 0.018, 0.034)),
            solids.box((0.042, 0.034, 0.022), (0, 0.02, 0.079)),
            solids.box((0.024, 0.01, 0.062), (-0.048, -0.008, 0.034))]
    lens = [solids.cylinder(0.026, 0.03, (0, -0.018, 0.034), (0, 1, 0)),
            solids.cylinder(0.028, 0.006, (0, -0.007, 0.034), (0, 1, 0))]
    glass = [solids.cylinder(0.02, 0.006, (0, -0.0365, 0.034), (0, 1, 0)),
             solids.box((0.016, 0.004, 0.008), (0, 0.001, 0.081))]
    button = [solids.cylinder(0.006, 0.006, (0.045, 0.018, 0.071), sections=12),
              solids.cylinder(0.009, 0.004, (-0.038, 0.018, 0.07), sections=16)]
    parts = (solids.parts("body", *body) + solids.parts("lens", *lens)
             + solids.parts("glass", *glass) + solids.parts("button", *button))
    prims = [solids.prim("box", (0.065, 0.022, 0.034), (0, 0.018, 0.034)),
             solids.prim("box", (0.021, 0.017, 0.011), (0, 0.02, 0.079)),
             solids.prim_between("cylinder", (0, -0.004, 0.034), (0, -0.04, 0.034), 0.027)]
    return parts, prims


@_builder("black_soy_sauce_bottle")
def _soy_sauce() -> tuple[Parts, Prims]:
    body = solids.lathe([(0, 0), (0.026, 0), (0.029, 0.004), (0.0295, 0.02), (0.0295, 0.055),
                         (0.027, 0.08), (0.019, 0.1), (0.014, 0.11), (0.013, 0.118), (0, 0.118)])
    cap = solids.lathe([(0, 0.115), (0.017, 0.115), (0.018, 0.12), (0.018, 0.13), (0.013, 0.137),
                        (0.007, 0.14), (0.005, 0.15), (0, 0.15)], sections=16)
    spout = solids.rod((0.004, 0, 0.138), (0.014, 0, 0.145), 0.0025, 8)
    label = solids.ring(0.028, 0.03, 0.022, 0.052)
    return solids.parts("body", body) + solids.parts("cap", cap, spout) + solids.parts("label", label), []


@_builder("salt_container")
def _salt() -> tuple[Parts, Prims]:
    body = solids.lathe([(0, 0), (0.032, 0), (0.034, 0.002), (0.034, 0.106), (0, 0.106)])
    label = solids.ring(0.033, 0.035, 0.03, 0.078)
    lid = solids.lathe([(0, 0.104), (0.035, 0.104), (0.035, 0.112), (0.03, 0.119), (0.018, 0.123),
                        (0, 0.124)])
    spout = solids.box((0.02, 0.012, 0.008), (0, -0.012, 0.124))
    return solids.parts("body", body) + solids.parts("label", label) + solids.parts("lid", lid, spout), []


def _arc(radius: float, half_angle: float, count: int) -> np.ndarray:
    """Points of a circular arc in the x-y plane, bulging towards -y, centred on x = 0."""
    a = np.linspace(-half_angle, half_angle, count)
    return np.stack([radius * np.sin(a), radius * (1 - np.cos(a)), np.zeros(count)], axis=1)


@_builder("banana")
def _banana() -> tuple[Parts, Prims]:
    """Lying on a flattened belly that runs the whole length, so it cannot tip onto its side."""
    count, r_max, flat = 15, 0.024, 0.003
    t = np.linspace(-1, 1, count)
    radii = r_max * np.sqrt(1 - 0.75 * t**6)
    centre = _arc(0.15, 0.6, count)
    centre[:, 2] = radii - flat
    peel = solids.tube(centre, radii, sides=8)
    vertices = np.array(peel.vertices)
    vertices[:, 2] = np.maximum(vertices[:, 2], 0.0)
    peel = solids.solid(vertices, np.asarray(peel.faces))
    ends = centre[[0, -1]]
    out_dir = ends - centre[[1, -2]]
    out_dir[:, 2] = 0.0
    out_dir /= np.linalg.norm(out_dir, axis=1, keepdims=True)
    stem = solids.rod(ends[1], ends[1] + out_dir[1] * 0.012, 0.0045, 8)
    tip = solids.sphere(0.0055, ends[0] + out_dir[0] * 0.001, 4, 8)
    return solids.parts("peel", peel) + solids.parts("tips", stem, tip), []


@_builder("book")
def _book() -> tuple[Parts, Prims]:
    covers = [solids.box((0.15, 0.003, 0.22), (0, y, 0.11)) for y in (-0.0185, 0.0185)]
    pages = solids.box((0.144, 0.034, 0.214), (0.0, 0, 0.11))
    spine = [solids.box((0.004, 0.04, 0.22), (-0.073, 0, 0.11)),
             solids.box((0.09, 0.0006, 0.012), (0.005, -0.0203, 0.172)),
             solids.box((0.06, 0.0006, 0.006), (0.005, -0.0203, 0.152))]
    return solids.parts("cover", *covers) + solids.parts("pages", pages) + solids.parts("spine", *spine), []


@_builder("vase")
def _vase() -> tuple[Parts, Prims]:
    body = solids.lathe([(0, 0), (0.032, 0), (0.035, 0.004), (0.044, 0.03), (0.049, 0.06),
                         (0.05, 0.085), (0.046, 0.115), (0.036, 0.145), (0.026, 0.17), (0.022, 0.185),
                         (0.023, 0.2), (0, 0.2)])
    rim = solids.lathe([(0.019, 0.198), (0.024, 0.198), (0.032, 0.214), (0.032, 0.22), (0.029, 0.22),
                        (0.019, 0.205), (0.019, 0.198)])
    band = solids.lathe([(0.048, 0.055), (0.0502, 0.06), (0.0507, 0.085), (0.0489, 0.1),
                         (0.0469, 0.1), (0.0487, 0.085), (0.0482, 0.06), (0.046, 0.055),
                         (0.048, 0.055)])
    return solids.parts("body", body) + solids.parts("rim", rim, band), []


def _leaf(angle: float, tilt: float, base_r: float, base_z: float, length: float,
          width: float) -> tuple[trimesh.Trimesh, np.ndarray]:
    """A flat leaf pointing outwards at compass ``angle``, raised ``tilt`` above horizontal."""
    rot = solids.rot("z", angle) @ solids.rot("y", -tilt)
    centre = np.array([base_r, 0, base_z]) @ solids.rot("z", angle).T + rot @ [length, 0, 0]
    return solids.ellipsoid((length, width, 0.0025), centre, rot, rings=4, segments=12), centre


@_builder("potted_plant")
def _potted_plant() -> tuple[Parts, Prims]:
    pot = solids.lathe([(0, 0), (0.042, 0), (0.053, 0.085), (0.0585, 0.086), (0.0585, 0.097),
                        (0.052, 0.097), (0.05, 0.09), (0, 0.09)])
    soil = solids.lathe([(0, 0.086), (0.0505, 0.086), (0.0505, 0.092), (0, 0.092)])
    leaves = [solids.rod((0, 0, 0.09), (0, 0, 0.17), 0.004, 8)]
    for k in range(8):
        leaves.append(_leaf(k * np.pi / 4, 0.42, 0.006, 0.115, 0.0325, 0.013)[0])
        leaves.append(_leaf((k + 0.5) * np.pi / 4, 0.95, 0.004, 0.14, 0.03, 0.012)[0])
    for k in range(3):
        leaves.append(_leaf(k * 2 * np.pi / 3 + 0.3, 1.35, 0.002, 0.165, 0.028, 0.01)[0])
    parts = solids.parts("pot", pot) + solids.parts("soil", soil) + solids.parts("leaves", *leaves)
    prims = [solids.prim("cylinder", (0.055, 0.0485), (0, 0, 0.0485)),
             solids.prim("ellipsoid", (0.055, 0.055, 0.05), (0, 0, 0.155))]
    return parts, prims


@_builder("alarm_clock")
def _alarm_clock() -> tuple[Parts, Prims]:
    centre = (0.0, 0.0, 0.062)
    body = [solids.cylinder(0.045, 0.05, centre, (0, 1, 0), 28),
            solids.cylinder(0.006, 0.008, (0, 0.029, 0.062), (0, 1, 0), 12)]
    face = solids.cylinder(0.039, 0.002, (0, -0.0255, 0.062), (0, 1, 0), 28)
    hands = [solids.box((0.003, 0.001, 0.022), (0.006, -0.027, 0.07), solids.rot("y", -0.8)),
             solids.box((0.002, 0.001, 0.032), (-0.004, -0.027, 0.076), solids.rot("y", 0.3))]
    for k in range(12):
        a = k * np.pi / 6
        hands.append(solids.box((0.002, 0.001, 0.005), (0.033 * np.sin(a), -0.027,
                                                   0.062 + 0.033 * np.cos(a)), solids.rot("y", -a)))
    bells = [solids.rod((0, 0, 0.105), (0, 0, 0.124), 0.0025, 8), solids.sphere(0.004, (0, 0, 0.126), 4, 8)]
    prims = [solids.prim_between("cylinder", (0, -0.025, 0.062), (0, 0.025, 0.062), 0.045)]
    for s in (-1, 1):
        bell_c = (s * 0.034, 0.0, 0.105)
        bells.append(solids.lathe([(0, -0.001), (0.021, -0.001), (0.02, 0.008), (0.014, 0.016),
                                   (0.006, 0.02), (0, 0.021)], 16, bell_c, solids.rot("y", s * 0.5)))
        body.append(solids.rod((s * 0.028, 0, 0.025), (s * 0.036, 0, 0.006), 0.0035, 8))
        body.append(solids.tube([(s * 0.036, -0.018, 0.004), (s * 0.036, 0.018, 0.004)], 0.004, 8))
        prims.append(solids.prim_between("capsule", (s * 0.036, -0.018, 0.004), (s * 0.036, 0.018, 0.004),
                                         0.004))
        prims.append(solids.prim("sphere", (0.018,), (s * 0.034, 0, 0.108)))
    parts = (solids.parts("body", *body) + solids.parts("face", face)
             + solids.parts("hands", *hands) + solids.parts("bells", *bells))
    return parts, prims


@_builder("lemon")
def _lemon() -> tuple[Parts, Prims]:
    z = np.linspace(-0.039, 0.039, 15)
    body = np.stack([0.03 * np.sqrt(1 - (z / 0.0405) ** 2), z], axis=1)
    tip = [(0, 0.045), (0.0035, 0.0445), (0.0065, 0.0425)]
    profile = [(r, -h) for r, h in tip] + [tuple(p) for p in body] + tip[::-1]
    peel = solids.lathe(profile, 20, (0, 0, 0.03), solids.rot("y", np.pi / 2))
    return solids.parts("peel", peel), []


@_builder("desk_lamp")
def _desk_lamp() -> tuple[Parts, Prims]:
    base = [solids.cylinder(0.06, 0.018, (-0.02, 0, 0.009), sections=32),
            solids.cylinder(0.012, 0.012, (-0.03, 0, 0.024), sections=12),
            solids.sphere(0.009, (-0.012, 0, 0.2), 6, 8)]
    elbow, head = (-0.012, 0, 0.2), np.array([0.022, 0, 0.307])
    arm = [solids.rod((-0.03, 0, 0.024), elbow, 0.0055), solids.rod(elbow, head, 0.0055)]
    shade_rot = solids.rot("y", np.pi - 0.45)
    shade = solids.lathe([(0.006, 0.0), (0.014, 0.0), (0.04, 0.055), (0.038, 0.057),
                          (0.012, 0.004), (0.006, 0.004), (0.006, 0.0)], 24, head, shade_rot)
    cap = solids.sphere(0.013, head, 6, 12)
    bulb = solids.sphere(0.017, head + shade_rot @ [0, 0, 0.03], 6, 12)
    parts = (solids.parts("base", *base, cap) + solids.parts("arm", *arm) + solids.parts("shade", shade)
             + solids.parts("bulb", bulb))
    prims = [solids.prim("cylinder", (0.06, 0.009), (-0.02, 0, 0.009)),
             solids.prim_between("capsule", (-0.03, 0, 0.024), elbow, 0.0055),
             solids.prim_between("capsule", elbow, head, 0.0055),
             solids.prim_between("cylinder", head, head + shade_rot @ [0, 0, 0.055], 0.032)]
    return parts, prims


@_builder("pencil_cup")
def _pencil_cup() -> tuple[Parts, Prims]:
    outer, _ = solids.cup_profile(0.039, 0.04, 0.1, 0.003, 0.006)
    body = solids.lathe(outer, 16)
    pencils, erasers = [], []
    for k, (length, lean) in enumerate([(0.138, 0.1), (0.128, 0.14), (0.134, 0.08),
                                       (0.122, 0.13), (0.13, 0.11)]):
        a = 0.4 + k * 2 * np.pi / 5
        base = np.array([0.014 * np.cos(a), 0.014 * np.sin(a), 0.006])
        direction = np.array([np.sin(lean) * np.cos(a), np.sin(lean) * np.sin(a), np.cos(lean)])
        top = base + direction * length
        pencils.append(solids.rod(base, top, 0.0038, 6))
        erasers.append(solids.rod(top, top + direction * 0.008, 0.0036, 8))
    return solids.parts("body", body) + solids.parts("pencils", *pencils) + solids.parts("tips", *erasers), []


@_builder("stapler")
def _stapler() -> tuple[Parts, Prims]:
    base = [solids.prism([(-0.075, 0), (0.075, 0), (0.075, 0.006), (0.07, 0.012), (-0.075, 0.012)],
                         0.04),
            solids.box((0.02, 0.03, 0.03), (-0.064, 0, 0.024))]
    top = solids.prism([(-0.074, 0.026), (-0.05, 0.022), (0.074, 0.02), (0.075, 0.03),
                        (0.064, 0.04), (-0.05, 0.06), (-0.07, 0.058)], 0.032)
    return solids.parts("base", *base) + solids.parts("top", top), []


@_builder("bowl")
def _bowl() -> tuple[Parts, Prims]:
    inner = [(0.066, 0.06), (0.062, 0.042), (0.054, 0.028), (0.042, 0.018), (0.026, 0.0115),
             (0.0, 0.01)]
    outside = solids.lathe([(0, 0.003), (0.028, 0.003), (0.028, 0), (0.033, 0), (0.034, 0.006),
                            (0.046, 0.012), (0.059, 0.025), (0.067, 0.04), (0.07, 0.058),
                            (0.069, 0.06), *inner], 32)
    inside = solids.shell(inner, 0.0004, sections=32)
    prims = [solids.prim("cylinder", (0.034, 0.005), (0, 0, 0.005))]
    wall_lo, wall_hi = np.array([0.034, 0.012]), np.array([0.067, 0.059])
    along = (wall_hi - wall_lo) / np.linalg.norm(wall_hi - wall_lo)
    normal = np.array([-along[1], along[0]])
    mid = (wall_lo + wall_hi) / 2 - normal * 0.003
    half_len = np.linalg.norm(wall_hi - wall_lo) / 2
    for k in range(12):
        a = k * np.pi / 6
        radial, tangent = np.array([np.cos(a), np.sin(a), 0]), np.array([-np.sin(a), np.cos(a), 0])
        axis_z = along[0] * radial + [0, 0, along[1]]
        axis_x = np.cross(tangent, axis_z)  # the wall's normal, so the frame is right-handed
        rot = np.stack([axis_x, tangent, axis_z], axis=1)
        pos = mid[0] * radial + [0, 0, mid[1]]
        prims.append(solids.prim("box", (0.003, 0.0165, half_len), pos, rot))
    return solids.parts("outside", outside) + solids.parts("inside", inside), prims


@_builder("teapot")
def _teapot() -> tuple[Parts, Prims]:
    body = solids.lathe([(0, 0), (0.04, 0), (0.045, 0.004), (0.057, 0.02), (0.0645, 0.05),
                         (0.063, 0.075), (0.055, 0.095), (0.042, 0.108), (0.035, 0.11), (0, 0.11)], 28)
    pattern = solids.lathe([(0.0595, 0.03), (0.0612, 0.03), (0.0653, 0.05), (0.0644, 0.066),
                            (0.0627, 0.066), (0.0636, 0.05), (0.0595, 0.03)], 28)
    lid = solids.lathe([(0, 0.107), (0.037, 0.107), (0.035, 0.116), (0.026, 0.126), (0.012, 0.131),
                        (0.006, 0.133), (0.0075, 0.14), (0.01, 0.145), (0.007, 0.15), (0, 0.15)], 20)
    t = np.linspace(0, 1, 7)
    spout_pts = np.stack([0.05 + 0.045 * t, np.zeros_like(t), 0.035 + 0.07 * t**1.3], axis=1)
    spout = solids.tube(spout_pts, 0.013 - 0.0065 * t, 10)
    a = np.linspace(-np.pi / 2, np.pi / 2, 9)
    handle_pts = np.stack([-0.058 - 0.034 * np.cos(a), np.zeros_like(a), 0.063 + 0.03 * np.sin(a)],
                          axis=1)
    handle = solids.tube(handle_pts, 0.0065, 8)
    parts = solids.parts("body", body, spout, handle) + solids.parts("pattern", pattern) + solids.parts("lid", lid)
    prims = [solids.prim("cylinder", (0.06, 0.053), (0, 0, 0.053)),
             solids.prim_between("capsule", (0, 0, 0.11), (0, 0, 0.14), 0.02),
             solids.prim_between("capsule", spout_pts[1], spout_pts[-1], 0.008),
             solids.prim("box", (0.007, 0.007, 0.022), (-0.092 + 0.007, 0, 0.063)),
             solids.prim("box", (0.016, 0.0065, 0.0065), (-0.072, 0, 0.092)),
             solids.prim("box", (0.016, 0.0065, 0.0065), (-0.072, 0, 0.034))]
    return parts, prims


@_builder("candle")
def _candle() -> tuple[Parts, Prims]:
    holder = solids.lathe([(0, 0), (0.025, 0), (0.025, 0.003), (0.022, 0.006), (0.011, 0.008),
                           (0.009, 0.012), (0.017, 0.015), (0.018, 0.026), (0.0165, 0.026), (0, 0.024)])
    wax = solids.lathe([(0, 0.022), (0.0145, 0.022), (0.0145, 0.127), (0.0125, 0.13), (0.004, 0.128),
                        (0, 0.128)], 20)
    wick = solids.tube([(0, 0, 0.127), (0, 0, 0.135), (0.0015, 0, 0.14)], 0.0011, 6)
    return solids.parts("holder", holder) + solids.parts("wax", wax) + solids.parts("wick", wick), []


@_builder("pepper_mill")
def _pepper_mill() -> tuple[Parts, Prims]:
    wood = solids.lathe([(0, 0), (0.028, 0), (0.03, 0.006), (0.03, 0.018), (0, 0.018)])
    wood_top = solids.lathe([(0, 0.021), (0.028, 0.021), (0.025, 0.035), (0.02, 0.06), (0.018, 0.08),
                             (0.021, 0.1), (0.027, 0.12), (0.029, 0.13), (0.027, 0.145), (0.02, 0.157),
                             (0.014, 0.162), (0, 0.162)])
    ring = solids.lathe([(0, 0.017), (0.0295, 0.017), (0.0295, 0.022), (0, 0.022)])
    knob = solids.lathe([(0, 0.16), (0.008, 0.16), (0.006, 0.165), (0.0085, 0.172), (0.006, 0.178),
                         (0, 0.18)], 12)
    return solids.parts("wood", wood, wood_top) + solids.parts("knob", ring, knob), []


@_builder("flashlight")
def _flashlight() -> tuple[Parts, Prims]:
    radius = 0.0225
    lay = (-0.08, 0.0, radius)
    lay_rot = solids.rot("y", np.pi / 2)
    body = solids.lathe([(0, 0), (0.016, 0), (0.018, 0.003), (0.018, 0.02), (0.0185, 0.022),
                         (0.0185, 0.03), (0.018, 0.032), (0.018, 0.102), (0, 0.102)], 20, lay, lay_rot)
    head = solids.lathe([(0, 0.1), (0.0185, 0.1), (0.019, 0.11), (0.0225, 0.135), (0.0225, 0.16),
                         (0.019, 0.16), (0.019, 0.156), (0, 0.156)], 20, lay, lay_rot)
    lens = solids.lathe([(0, 0.155), (0.019, 0.155), (0.019, 0.158), (0, 0.158)], 20, lay, lay_rot)
    switch = solids.box((0.012, 0.007, 0.006), (-0.005, 0, radius + 0.0175))
    return (solids.parts("body", body) + solids.parts("head", head)
            + solids.parts("lens", lens) + solids.parts("switch", switch)), []


@_builder("toy_robot")
def _toy_robot() -> tuple[Parts, Prims]:
    body = [solids.box((0.06, 0.04, 0.055), (0, 0, 0.0775)),
            solids.box((0.03, 0.002, 0.02), (0, -0.021, 0.08))]
    head = [solids.box((0.046, 0.04, 0.04), (0, 0, 0.128)), solids.rod((0, 0, 0.105), (0, 0, 0.108), 0.008)]
    eyes = [solids.cylinder(0.005, 0.003, (x, -0.0205, 0.132), (0, 1, 0), 12) for x in (-0.011, 0.011)]
    eyes.append(solids.box((0.02, 0.002, 0.003), (0, -0.0205, 0.118)))
    limbs = [solids.rod((0, 0, 0.148), (0, 0, 0.154), 0.0015, 6), solids.sphere(0.004, (0, 0, 0.156), 4, 8)]
    prims = [solids.prim("box", (0.03, 0.02, 0.0275), (0, 0, 0.0775)),
             solids.prim("box", (0.023, 0.02, 0.022), (0, 0, 0.13))]
    for s in (-1, 1):
        limbs += [solids.box((0.024, 0.03, 0.05), (s * 0.016, 0, 0.025)),
                  solids.box((0.026, 0.06, 0.008), (s * 0.016, -0.0, 0.004)),
                  solids.box((0.015, 0.022, 0.045), (s * 0.0425, 0, 0.077)),
                  solids.box((0.012, 0.016, 0.01), (s * 0.0425, -0.002, 0.05))]
        prims += [solids.prim("box", (0.012, 0.015, 0.025), (s * 0.016, 0, 0.025)),
                  solids.prim("box", (0.013, 0.03, 0.004), (s * 0.016, 0, 0.004)),
                  solids.prim("box", (0.0075, 0.011, 0.0225), (s * 0.0425, 0, 0.077))]
    parts = (solids.parts("body", *body) + solids.parts("head", *head)
             + solids.parts("eyes", *eyes) + solids.parts("limbs", *limbs))
    return parts, prims


@_builder("tissue_box")
def _tissue_box() -> tuple[Parts, Prims]:
    box = solids.box((0.24, 0.12, 0.075), (0, 0, 0.0375))
    slot = solids.box((0.13, 0.034, 0.0012), (0, 0, 0.0756))
    tissue = [solids.prism([(-0.012, 0.074), (0.012, 0.074), (0.004, 0.09), (-0.005, 0.089)],
                           0.07, "yz"),
              solids.prism([(-0.01, 0.074), (0.01, 0.074), (0.006, 0.086), (-0.004, 0.087)],
                           0.03, "yz", 0.04)]
    return solids.parts("box", box) + solids.parts("slot", slot) + solids.parts("tissue", *tissue), []
