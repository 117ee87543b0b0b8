"""The geometry of the 14 target types (what the hand places), built like `obstacle_shapes`.
"""

from __future__ import annotations

import numpy as np
import trimesh

from bila_sim.world import solids
from bila_sim.world.solids import Parts, Prims, Vec

BUILDERS: dict[str, solids.Builder] = {}
"""Catalogue name -> geometry builder, in the order they are written here."""
_builder = solids.registrar(BUILDERS)


@_builder("plastic_bottle")
def _plastic_bottle() -> tuple[Parts, Prims]:
    body = solids.lathe([(0, 0.0), (0.025, 0.0), (0.031, 0.003), (0.034, 0.008), (0.034, 0.03),
                         (0.0325, 0.034), (0.034, 0.038), (0.034, 0.13), (0.0325, 0.134),
                         (0.034, 0.138), (0.034, 0.145), (0.03, 0.16), (0.022, 0.172),
                         (0.0145, 0.18), (0.0135, 0.184), (0, 0.184)])
    collar = solids.ring(0.013, 0.0175, 0.179, 0.181, 16)
    water = solids.lathe([(0, 0.004), (0.0315, 0.004), (0.0315, 0.14), (0, 0.14)])
    label = solids.ring(0.0332, 0.035, 0.062, 0.112)
    cap = solids.lathe([(0, 0.183), (0.0155, 0.183), (0.0155, 0.208), (0.014, 0.21), (0, 0.21)], 20)
    return (solids.parts("body", body, collar) + solids.parts("water", water) + solids.parts("label", label)
            + solids.parts("cap", cap)), []


_RUBIK_FACES = {(0, 0, 1): "white", (0, 0, -1): "yellow", (0, -1, 0): "green",
                (0, 1, 0): "blue", (1, 0, 0): "red", (-1, 0, 0): "orange"}


@_builder("rubiks_cube")
def _rubiks_cube() -> tuple[Parts, Prims]:
    edge, cubie, sticker, lift = 0.0555, 0.0185, 0.0158, 0.00075
    half = edge / 2
    parts = solids.parts("body", solids.box((edge,) * 3, (0, 0, half)))
    for normal, colour in _RUBIK_FACES.items():
        n = np.array(normal, float)
        u, v = [np.roll(n, 1), np.roll(n, 2)]
        stickers = []
        for i in (-1, 0, 1):
            for j in (-1, 0, 1):
                pos = n * (half + lift / 2) + u * i * cubie + v * j * cubie + (0, 0, half)
                ext = np.where(n != 0, lift, sticker)
                stickers.append(solids.box(ext, pos))
        parts += solids.parts(colour, trimesh.util.concatenate(stickers))
    return parts, []


@_builder("blue_cigarette_box")
def _cigarette_box() -> tuple[Parts, Prims]:
    box = solids.box((0.056, 0.024, 0.066), (0, 0, 0.033))
    lid = solids.box((0.0562, 0.0242, 0.022), (0, 0, 0.077))
    band = [solids.box((0.0564, 0.0244, 0.012), (0, 0, 0.038)),
            solids.box((0.03, 0.0246, 0.006), (0, 0, 0.078))]
    return solids.parts("box", box) + solids.parts("lid", lid) + solids.parts("band", *band), []


@_builder("hourglass")
def _hourglass() -> tuple[Parts, Prims]:
    plate = [(0, 0), (0.033, 0), (0.035, 0.002), (0.035, 0.01), (0.033, 0.012), (0, 0.012)]
    frame = [solids.lathe(plate, 24), solids.lathe([(r, 0.15 - z) for r, z in plate[::-1]], 24)]
    glass = solids.lathe([(0, 0.012), (0.008, 0.012), (0.02, 0.02), (0.025, 0.035), (0.024, 0.05),
                          (0.016, 0.064), (0.004, 0.075), (0.016, 0.086), (0.024, 0.1),
                          (0.025, 0.115), (0.02, 0.13), (0.008, 0.138), (0, 0.138)], 20)
    sand = [solids.lathe([(0, 0.013), (0.0075, 0.013), (0.019, 0.02), (0.0235, 0.032), (0.012, 0.042),
                          (0, 0.047)], 20),
            solids.lathe([(0, 0.076), (0.004, 0.076), (0.0155, 0.086), (0.021, 0.095), (0, 0.097)], 20),
            solids.rod((0, 0, 0.047), (0, 0, 0.076), 0.0007, 6)]
    prims = [solids.prim("cylinder", (0.035, 0.006), (0, 0, 0.006)),
             solids.prim("cylinder", (0.035, 0.006), (0, 0, 0.144)),
             solids.prim("sphere", (0.024,), (0, 0, 0.042)), solids.prim("sphere", (0.024,), (0, 0, 0.108))]
    for k in range(3):
        a = np.pi / 2 + k * 2 * np.pi / 3
        xy = (0.029 * np.cos(a), 0.029 * np.sin(a))
        frame.append(solids.rod((*xy, 0.012), (*xy, 0.138), 0.0035, 8))
        prims.append(solids.prim_between("cylinder", (*xy, 0.012), (*xy, 0.138), 0.0035))
    return solids.parts("frame", *frame) + solids.parts("glass", glass) + solids.parts("sand", *sand), prims


@_builder("soda_can")
def _soda_can() -> tuple[Parts, Prims]:
    bottom = solids.lathe([(0, 0.005), (0.022, 0.0015), (0.024, 0), (0.027, 0), (0.033, 0.008),
                           (0.033, 0.01), (0, 0.01)])
    body = solids.lathe([(0, 0.01), (0.033, 0.01), (0.033, 0.106), (0, 0.106)])
    top = solids.lathe([(0, 0.106), (0.033, 0.106), (0.03, 0.113), (0.0265, 0.118), (0.0272, 0.122),
                        (0.0258, 0.122), (0.025, 0.118), (0, 0.118)])
    tab = solids.box((0.016, 0.008, 0.001), (0, -0.008, 0.1185))
    band = [solids.ring(0.0325, 0.0334, 0.055, 0.068), solids.ring(0.0325, 0.0334, 0.072, 0.075)]
    return solids.parts("body", body) + solids.parts("top", bottom, top, tab) + solids.parts("band", *band), []


def _tennis_seam(radius: float, count: int = 48) -> np.ndarray:
    """The classic tennis-ball seam curve, projected onto a sphere."""
    t = 2 * np.pi * np.arange(count) / count
    a, b = 0.75, 0.25
    curve = np.stack([a * np.cos(t) + b * np.cos(3 * t), a * np.sin(t) - b * np.sin(3 * t),
                      2 * np.sqrt(a * b) * np.sin(2 * t)], axis=1)
    return radius * curve / np.linalg.norm(curve, axis=1, keepdims=True)


@_builder("tennis_ball")
def _tennis_ball() -> tuple[Parts, Prims]:
    radius = 0.033
    centre = np.array([0.0, 0.0, 0.0335])
    felt = solids.ellipsoid((radius,) * 3, centre, rings=14, segments=24)
    seam = solids.tube(_tennis_seam(radius) + centre, 0.0011, 6, closed=True)
    return solids.parts("felt", felt) + solids.parts("seam", seam), []


@_builder("coffee_mug")
def _coffee_mug() -> tuple[Parts, Prims]:
    outer, inner = solids.cup_profile(0.0425, 0.0425, 0.1, 0.004, 0.008)
    body = solids.lathe(outer, 28)
    inside = solids.shell(inner, 0.0004, sections=28)
    a = np.linspace(-1.75, 1.75, 11)
    pts = np.stack([0.05 + 0.021 * np.cos(a), np.zeros_like(a), 0.052 + 0.03 * np.sin(a)], axis=1)
    pts[[0, -1], 0] = 0.04
    handle = solids.tube(pts, 0.0065, 10)
    parts = solids.parts("body", body) + solids.parts("inside", inside) + solids.parts("handle", handle)
    prims = [solids.prim("cylinder", (0.0425, 0.05), (0, 0, 0.05)),
             solids.prim("box", (0.0065, 0.0065, 0.022), (0.0645, 0, 0.052)),
             solids.prim("box", (0.011, 0.0065, 0.0065), (0.053, 0, 0.081)),
             solids.prim("box", (0.011, 0.0065, 0.0065), (0.053, 0, 0.023))]
    return parts, prims


@_builder("milk_carton")
def _milk_carton() -> tuple[Parts, Prims]:
    carton = [solids.box((0.07, 0.07, 0.15), (0, 0, 0.075)),
              solids.prism([(-0.035, 0.15), (0.035, 0.15), (0.0, 0.18)], 0.07, "yz"),
              solids.box((0.07, 0.005, 0.012), (0, 0, 0.184))]
    label = [solids.box((0.0706, 0.0706, 0.06), (0, 0, 0.075)),
             solids.prism([(-0.03, 0.152), (0.03, 0.152), (0.0, 0.174)], 0.0706, "yz")]
    normal = np.array([0.0, -0.035, 0.03])
    normal /= np.linalg.norm(normal)
    cap = solids.cylinder(0.011, 0.008, np.array([0.0, -0.016, 0.15 + 0.03 * 19 / 35]) + normal * 0.004,
                          normal, 16)
    return solids.parts("carton", *carton) + solids.parts("label", *label) + solids.parts("cap", cap), []


@_builder("orange")
def _orange() -> tuple[Parts, Prims]:
    peel = solids.ellipsoid((0.0375, 0.0375, 0.035), (0, 0, 0.035), rings=12, segments=24)
    stem = [solids.cylinder(0.006, 0.002, (0, 0, 0.0705), sections=8),
            solids.cylinder(0.002, 0.002, (0, 0, 0.072), sections=6)]
    return solids.parts("peel", peel) + solids.parts("stem", *stem), []


@_builder("tv_remote")
def _tv_remote() -> tuple[Parts, Prims]:
    body = solids.prism([(-0.022, 0), (0.022, 0), (0.025, 0.004), (0.025, 0.016), (0.02, 0.021),
                         (-0.02, 0.021), (-0.025, 0.016), (-0.025, 0.004)], 0.17)
    buttons = [solids.cylinder(0.0042, 0.004, (x, y, 0.022), sections=12)
               for x in (-0.012, 0.0, 0.012) for y in (-0.06, -0.045, -0.03, -0.015)]
    buttons.append(solids.cylinder(0.011, 0.003, (0, 0.02, 0.0215), sections=20))
    buttons += [solids.box((0.007, 0.022, 0.004), (x, -0.0, 0.022)) for x in (-0.017, 0.017)]
    power = solids.cylinder(0.005, 0.006, (0.012, 0.065, 0.022), sections=12)
    return solids.parts("body", body) + solids.parts("buttons", *buttons) + solids.parts("power", power), []


@_builder("juice_box")
def _juice_box() -> tuple[Parts, Prims]:
    carton = [solids.box((0.06, 0.04, 0.086), (0, 0, 0.043)),
              solids.box((0.06, 0.004, 0.004), (0, 0, 0.087))]
    label = [solids.box((0.046, 0.0406, 0.05), (0, 0, 0.038)),
             solids.ellipsoid((0.012, 0.0006, 0.012), (0.008, -0.0205, 0.045), rings=4, segments=12)]
    straw = [solids.rod((0.016, 0.008, 0.08), (0.021, 0.01, 0.1), 0.0025, 8),
             solids.rod((0.027, -0.002, 0.01), (0.027, -0.002, 0.075), 0.0022, 6)]
    straw[1] = solids.placed(straw[1], (0, 0.0225, 0))
    return solids.parts("carton", *carton) + solids.parts("label", *label) + solids.parts("straw", *straw), []


def _letter_a(normal: Vec, centre: Vec, up: Vec, size: float, lift: float) -> list[trimesh.Trimesh]:
    """A raised letter "A" (two slanted strokes and a bar) on a face with ``normal``."""
    n, u = np.asarray(normal, float), np.asarray(up, float)
    right = np.cross(u, n)
    frame = np.stack([right, u, n], axis=1)
    c = np.asarray(centre, float) + n * lift / 2
    strokes = []
    for side in (-1, 1):
        tilt = solids.rot("z", side * 0.36)
        strokes.append(solids.box((0.006, size, lift), c + frame @ [side * size * 0.18, 0, 0],
                                  frame @ tilt))
    strokes.append(solids.box((size * 0.4, 0.005, lift), c + frame @ [0, -size * 0.12, 0], frame))
    return strokes


@_builder("toy_block")
def _toy_block() -> tuple[Parts, Prims]:
    edge, lift = 0.058, 0.001
    half = edge / 2
    centre = np.array([0, 0, 0.03])
    wood = solids.box((edge,) * 3, centre)
    letters = []
    for normal in [(0, -1, 0), (1, 0, 0), (0, 1, 0), (-1, 0, 0)]:
        letters += _letter_a(normal, centre + np.array(normal) * half, (0, 0, 1), 0.036, lift)
    letters += _letter_a((0, 0, 1), centre + [0, 0, half], (0, 1, 0), 0.036, lift)
    return solids.parts("wood", wood) + solids.parts("letter", *letters), []


@_builder("rubber_duck")
def _rubber_duck() -> tuple[Parts, Prims]:
    body = solids.ellipsoid((0.037, 0.033, 0.032), (-0.011, 0, 0.03), rings=10, segments=16)
    vertices = np.array(body.vertices)
    vertices[:, 2] = np.maximum(vertices[:, 2], 0.0)
    body = solids.solid(vertices, np.asarray(body.faces))
    head_c = np.array([0.016, 0.0, 0.066])
    head = solids.ellipsoid((0.024, 0.023, 0.024), head_c, rings=10, segments=16)
    tail = solids.ellipsoid((0.013, 0.015, 0.008), (-0.04, 0, 0.045), solids.rot("y", 0.6))
    wings = [solids.ellipsoid((0.022, 0.006, 0.013), (-0.012, s * 0.034, 0.036), solids.rot("y", 0.3))
             for s in (-1, 1)]
    beak = solids.ellipsoid((0.011, 0.011, 0.005), (0.036, 0, 0.06), rings=6)
    eyes = []
    for s in (-1, 1):
        d = np.array([0.012, s * 0.013, 0.009])
        eyes.append(solids.sphere(0.0035, head_c + 0.0225 * d / np.linalg.norm(d), 4, 8))
    parts = solids.parts("body", body, head, tail, *wings) + solids.parts("beak", beak) + solids.parts("eyes", *eyes)
    prims = [solids.prim("ellipsoid", (0.035, 0.032, 0.03), (-0.011, 0, 0.03)),
             solids.prim("box", (0.014, 0.012, 0.002), (-0.011, 0, 0.002)),
             solids.prim("sphere", (0.023,), head_c)]
    return parts, prims


@_builder("spray_can")
def _spray_can() -> tuple[Parts, Prims]:
    body = solids.lathe([(0, 0.002), (0.024, 0.0), (0.0275, 0.004), (0.0275, 0.138), (0.025, 0.146),
                         (0.018, 0.152), (0.012, 0.154), (0, 0.154)])
    cap = solids.lathe([(0, 0.15), (0.02, 0.15), (0.02, 0.181), (0.018, 0.185), (0, 0.185)], 20)
    nozzle = [solids.box((0.01, 0.008, 0.005), (0, -0.004, 0.1875)),
              solids.cylinder(0.0015, 0.002, (0, -0.0085, 0.1885), (0, 1, 0), 6)]
    return solids.parts("body", body) + solids.parts("cap", cap) + solids.parts("nozzle", *nozzle), []
