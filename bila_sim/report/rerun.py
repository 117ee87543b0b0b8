"""Rerun recordings of stored episodes: the replayed placement in 3D, on a timeline, for the Rerun viewer.

A clip shows what the head camera saw; a recording lets one walk around the scene, scrub the
time, and read the contacts, their impulses and the outcomes where and when they happened.
`episode_recording` (``bila-sim show DIR --episode K --rerun K.rrd``) re-simulates the stored
plan as `bila_sim.data.replay.replay` does and logs into one ``.rrd`` file: every body's
visible geoms once (static), the poses of the moving bodies on the timelines ``step`` and
``sim_time``, the stored contact events and outcomes at their steps, the head camera with
its stored before-images and frames re-rendered during the replay, the plan, and the
captions. ``bila-sim browse`` makes one beside each clip, in the clip's replay
(`bila_sim.report.clips.recorded_clip`). The entity tree is in docs/rerun.md.

A replay that does not reproduce the stored events is still recorded: the contacts and
outcomes logged are the stored ones, the poses the re-simulated ones, and the recording
says (``replay`` log, the episode document) that the two disagree.

rerun-sdk is an optional extra (``pip install 'bila[rerun]'``), imported only when a
recording is written; its logging API changes between minor versions, so one is supported
(`SUPPORTED_RERUN`).
"""

from __future__ import annotations

import importlib.metadata
import os
import uuid
from collections.abc import Collection, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bila_sim.data.replay import ReplayReport, made_with, replay, stored_plan
from bila_sim.data.schema import depth_to_mm
from bila_sim.data.shards import DatasetDir, EpisodeRecord, ShardReader
from bila_sim.episode.policy import Plan
from bila_sim.episode.run import MotionOptions, approach_path
from bila_sim.errors import BilaError, ConfigError, MissingDependencyError
from bila_sim.facts import FIRST_OBSTACLE_ID, OUTCOME_VERBS
from bila_sim.files import replacing
from bila_sim.report.views import distinct_labels
from bila_sim.viz.colours import palette
from bila_sim.viz.video import step_grid
from bila_sim.world.physics import COLLISION_GROUP, TIMESTEP
from bila_sim.world.scene import HEAD_CAMERA, Scene

SUPPORTED_RERUN = ((0, 47), (0, 48))
"""rerun-sdk versions [low, high) whose API this module is written against."""
RERUN_OFF = ("0", "false", "off", "no")
"""Values of the environment variable RERUN with which rerun-sdk logs nothing."""
POSE_EVERY = 5
"""Steps between logged poses (10 ms); the steps where something happens are logged too."""
FRAME_EVERY = 50
"""Steps between the head camera frames re-rendered into a recording (0.1 s; a frame costs about 70 ms of
llvmpipe). One made beside a clip keeps the clip's frames about as far apart (`bila_sim.report.clips.recorded_clip`)."""
JPEG_QUALITY = 80
"""Quality of the re-rendered frames (JPEG: about 6 kB each instead of 150 kB raw)."""
UNIQUE_ROLES = ("target", "destination", "hand", "forearm")
"""Roles there is one instance of, its entity named after the role; obstacles go by their catalogue names."""
MOVING_ROLES = ("target", "obstacle", "hand", "forearm")
"""Instances whose poses are logged over time (the room and the destination stand still)."""
ROOM = "room"
"""Entity name of the world body's geoms (floor, walls, furniture of the room)."""
PLAN_COLOUR = (230, 57, 70)
"""The planned placement, its yaw and the approach."""
CONTACT_COLOURS = ((255, 140, 0), (150, 150, 150))
"""Colours of the contacts that touch an obstacle, and of the others (the target on the destination, say)."""
EYE_TURN, EYE_BACK = 35.0, 1.5
"""Degrees the 3D view's eye is turned about the planned placement from the head camera's (from which it would
see through the camera's frustum), and how much farther from the placement it is."""
CAMERA_IMAGES = ("rgb", "depth", "segmentation", "replay")
"""The head camera's images (``world/head_camera/NAME``): shown in its 2D views, not in the 3D one."""


@dataclass(frozen=True)
class RecordingInfo:
    """What `episode_recording` wrote."""

    path: Path
    steps: int
    """Physics steps whose poses were logged."""
    frames: int
    """Head camera frames re-rendered into it."""
    entities: int
    bytes: int
    agrees: bool
    """Whether the replay reproduced the stored events and outcomes."""

    def line(self) -> str:
        verdict = "agrees" if self.agrees else "DIFFERS"
        return (f"wrote {self.path} ({self.steps} poses, {self.frames} frames, {self.entities} entities, "
                f"{self.bytes / 1e6:.2f} MB; replay {verdict}); open it with: rerun {self.path}")


# ---- the optional dependency and the output path ----------------------------------------------------


def rerun_unavailable() -> str | None:
    """Why no recording can be written here, as one line saying what to do (install rerun-sdk, or switch it
    on); None when rerun-sdk is usable. Asked without importing it."""
    try:
        version = importlib.metadata.version("rerun-sdk")
    except importlib.metadata.PackageNotFoundError:
        return "Rerun recordings need rerun-sdk: pip install 'bila[rerun]'"
    minor = tuple(int(part) for part in version.split(".")[:2] if part.isdigit())
    low, high = SUPPORTED_RERUN
    if not low <= minor < high:
        return (f"Rerun recordings need rerun-sdk {low[0]}.{low[1]} (this is {version}): "
                "pip install 'bila[rerun]'")
    if os.environ.get("RERUN", "").strip().lower() in RERUN_OFF:  # it would write nothing, and warn
        return f"rerun-sdk is switched off here (RERUN={os.environ['RERUN']}): unset RERUN to write recordings"
    return None


def require_rerun() -> Any:
    """The ``rerun`` module, or a `MissingDependencyError` saying what to do."""
    if why := rerun_unavailable():
        raise MissingDependencyError(why)
    import rerun

    return rerun


def check_recording_path(out: str | Path) -> Path:
    """``out`` as a Path, refused (before anything is simulated) unless it is an ``.rrd`` in a folder that exists."""
    out = Path(out)
    if out.suffix.lower() != ".rrd":
        raise ConfigError(f"cannot write a Rerun recording to {out}: name it .rrd")
    if not out.parent.is_dir():
        raise BilaError(f"cannot write {out}: folder {out.parent} does not exist; create it first")
    return out


# ---- names, steps, texts -----------------------------------------------------------------------------


def entity_names(record: EpisodeRecord) -> dict[int, str]:
    """The entity name (under ``world/``) of every instance id: its role, or an obstacle's catalogue name
    (with ``_ID`` where two obstacles share one)."""
    counts: dict[str, int] = {}
    for inst in record.instances:
        counts[inst.name] = counts.get(inst.name, 0) + 1
    out = {}
    for inst in record.instances:
        name = inst.role if inst.role in UNIQUE_ROLES else inst.name
        out[inst.id] = f"{name}_{inst.id}" if inst.role == "obstacle" and counts[inst.name] > 1 else name
    return out


def pose_steps(record: EpisodeRecord) -> set[int]:
    """The steps whose poses a recording logs: every `POSE_EVERY`-th, and those where an event begins or ends,
    an outcome happens, the grasp opens, and the last one."""
    last = int(record.steps) - 1
    marks = {last, int(record.release_step), int(record.first_hit_step)}
    marks |= {e.onset for e in record.events} | {e.offset for e in record.events} | {o.step for o in record.outcomes}
    return set(range(0, last + 1, POSE_EVERY)) | {s for s in marks if 0 <= s <= last}


def outcome_text(record: EpisodeRecord, index: int, names: dict[int, str]) -> str:
    """Outcome ``index`` as a timeline line: "white_cup tips over (after: coffee_mug hits white_cup, 0.84 N s)"."""

    def said(o) -> str:
        text = f"{names.get(o.subject, o.subject)} {OUTCOME_VERBS.get(o.kind, o.kind)}"
        return text + (f" {names.get(o.object, o.object)}" if o.object >= 0 else "")

    o = record.outcomes[index]
    text = said(o)
    if o.cause >= 0:
        text += f" (after: {said(record.outcomes[o.cause])}"
        text += f", {o.impulse:.3g} N s)" if o.evidenced else ")"
    return text


def contact_radius(impulse: float) -> float:
    """Radius (m) of a contact's point: 6 mm, plus 4 mm per decade of impulse above 0.01 N s (impulses span
    1e-3 to 1e4 N s: a tap to an object resting on another for the whole episode)."""
    return 0.006 + 0.004 * float(np.log10(1.0 + max(impulse, 0.0) / 0.01))


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo's (w, x, y, z) quaternions as Rerun's (x, y, z, w)."""
    return np.asarray(wxyz)[..., [1, 2, 3, 0]]


def _rgba(colour: np.ndarray) -> np.ndarray:
    return np.round(np.clip(colour, 0.0, 1.0) * 255).astype(np.uint8)


# ---- the scene's geometry --------------------------------------------------------------------------


def geom_colour(m: Any, g: int) -> np.ndarray:
    """Geom ``g``'s RGBA in [0, 1]: its material's, times its texture's mean colour (the floor's checker: Rerun
    draws primitives in one colour), else its own."""
    material = m.geom_matid[g]
    if material < 0:
        return m.geom_rgba[g]
    colour = m.mat_rgba[material].copy()
    texture = m.mat_texid[material].max()  # the one texture a material of bila's has, in whichever role
    if texture >= 0:
        channels = m.tex_nchannel[texture]
        texels = m.tex_data[m.tex_adr[texture]:m.tex_adr[texture] + m.tex_height[texture] * m.tex_width[texture]
                            * channels].reshape(-1, channels)
        colour[:3] *= texels[:, :3].mean(axis=0) / 255.0
    return colour


def geom_archetype(rr: Any, m: Any, g: int) -> Any | None:
    """Geom ``g`` of model ``m`` as a Rerun archetype in the geom's own frame (a mesh as `Mesh3D` from the
    compiled model's vertices and faces, primitives as boxes, ellipsoids, capsules, cylinders); None for a
    kind bila's scenes have none of."""
    kind, size, rgba = int(m.geom_type[g]), m.geom_size[g], _rgba(geom_colour(m, g))
    if kind == 7:  # mesh
        mesh = m.geom_dataid[g]
        v0, nv = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
        f0, nf = m.mesh_faceadr[mesh], m.mesh_facenum[mesh]
        return rr.Mesh3D(vertex_positions=m.mesh_vert[v0:v0 + nv], triangle_indices=m.mesh_face[f0:f0 + nf],
                         albedo_factor=rgba)
    if kind in (0, 6):  # plane (a thin box, 5 m where MuJoCo's is infinite), box
        half = [size[0] or 5.0, size[1] or 5.0, 0.001] if kind == 0 else size[:3]
        return rr.Boxes3D(half_sizes=[half], colors=[rgba], fill_mode="solid")
    if kind in (2, 4):  # sphere, ellipsoid
        half = [size[0]] * 3 if kind == 2 else size[:3]
        return rr.Ellipsoids3D(half_sizes=[half], colors=[rgba], fill_mode="solid")
    if kind == 3:  # capsule: MuJoCo's is centred, Rerun's starts at the origin
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0.0, 0.0, -size[1]]],
                             colors=[rgba], fill_mode="solid")
    if kind == 5:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[rgba], fill_mode="solid")
    return None


def geom_path(m: Any, g: int, body_name: str) -> str:
    """The geom's entity name below its body's: its MuJoCo name without the body's (or the room's or the
    destination's) prefix, e.g. ``visual/0``, ``wall/2``, ``box/0``."""
    name = m.geom(g).name
    if not name:
        return f"geom_{g}"
    prefix = f"{body_name}/"
    return name[len(prefix):] if name.startswith(prefix) else name.partition("/")[2] or name


# ---- the recorder ----------------------------------------------------------------------------------


class EpisodeRecorder:
    """Logs one replay of a stored episode into a recording stream: `observe` is the replay's observer
    (`bila_sim.data.replay.replay`), `finish` logs what the record says happened and the verdict."""

    def __init__(self, rr: Any, stream: Any, record: EpisodeRecord, plan: Plan, motion: MotionOptions,
                 frames_at: Collection[int] = (), logged: Collection[int] | None = None) -> None:
        self.rr, self.stream, self.record, self.plan, self.motion = rr, stream, record, plan, motion
        self.names = entity_names(record)
        self.poses_at, self.frames_at = pose_steps(record), set(frames_at)
        self.logged = set(frames_at if logged is None else logged)
        """The steps whose rendered frames go into the recording (all of ``frames_at`` unless told)."""
        self.frames: dict[int, np.ndarray] = {}
        """The frames rendered, by step."""
        self.frames_logged = 0
        self.entities: set[str] = set()
        self.steps: list[int] = []
        """The steps whose poses were sampled."""
        self._bodies: dict[str, int] = {}
        self._poses: list[np.ndarray] = []

    def log(self, path: str, *archetypes: Any, static: bool = False) -> None:
        """Log to ``path``, raising on data Rerun cannot take (its default is a warning and nothing logged)."""
        self.stream.log(path, *archetypes, static=static, strict=True)
        self.entities.add(path)

    def at(self, step: int) -> None:
        """Log what follows at physics ``step``."""
        self.stream.set_time("step", sequence=int(step))
        self.stream.set_time("sim_time", duration=step * TIMESTEP)

    def observe(self, scene: Scene, step: int) -> None:
        """After physics ``step`` of the replay: the static scene at the first, poses and frames where due."""
        if not self._bodies:
            self._static_scene(scene)
        if step in self.poses_at:
            bodies = list(self._bodies.values())
            self.steps.append(step)
            self._poses.append(np.concatenate([scene.data.xpos[bodies], scene.data.xquat[bodies]], axis=1))
        if step in self.frames_at:
            frame = scene.renderer.rgbd(scene.data, HEAD_CAMERA)[0]
            self.frames[step] = frame
            if step in self.logged:
                self.at(step)
                self.log("world/head_camera/replay", self.rr.Image(frame).compress(jpeg_quality=JPEG_QUALITY))
                self.frames_logged += 1

    def finish(self, report: ReplayReport) -> None:
        """Log the poses sampled, the contacts, the outcomes, the plan, the document and the replay's verdict."""
        rr = self.rr
        steps = np.asarray(self.steps, np.int64)
        poses = np.asarray(self._poses).reshape(len(steps), len(self._bodies), 7)
        times = [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=steps * TIMESTEP)]
        for i, path in enumerate(self._bodies):
            columns = rr.Transform3D.columns(translation=poses[:, i, :3], quaternion=_xyzw(poses[:, i, 3:]))
            self.stream.send_columns(path, indexes=times, columns=columns, strict=True)
            self.entities.add(path)
        self._contacts()
        self._outcomes()
        self.at(0)
        verdict = ("the replay reproduces the stored events and outcomes" if report.agrees else
                   "the replay DIFFERS from the stored events: the contacts and outcomes shown are the stored "
                   "ones, the poses the re-simulated ones (`bila-sim replay` says how)")
        self.log("replay", rr.TextLog(verdict, level="INFO" if report.agrees else "WARN"))
        self.log("episode", rr.TextDocument(self._document(report.agrees), media_type="text/markdown"), static=True)

    # -- what is logged once --

    def _static_scene(self, scene: Scene) -> None:
        """Every body's visible geoms in its frame (the room's and the destination's in place), the plan, the
        head camera; which bodies move, for `observe`."""
        rr, m, d = self.rr, scene.model, scene.data
        self.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        paths = {m.body(inst.body).id: f"world/{self.names[inst.id]}" for inst in scene.instances}
        moving = {m.body(inst.body).id for inst in scene.instances if inst.role in MOVING_ROLES}
        for b in range(m.nbody):
            path = paths.get(b, f"world/{ROOM}")
            if b in moving:
                self._bodies[path] = b
            elif b:  # the destination; the room's geoms are in the world's frame
                self.log(path, rr.Transform3D(translation=d.xpos[b], quaternion=_xyzw(d.xquat[b])), static=True)
            for g in np.nonzero((m.geom_bodyid == b) & (m.geom_group != COLLISION_GROUP) & (m.geom_rgba[:, 3] > 0))[0]:
                shape = geom_archetype(rr, m, int(g))
                if shape is not None:
                    self.log(f"{path}/{geom_path(m, int(g), m.body(b).name)}", shape,
                             rr.Transform3D(translation=m.geom_pos[g], quaternion=_xyzw(m.geom_quat[g])), static=True)
        self._plan(scene)
        self._camera()

    def _plan(self, scene: Scene) -> None:
        """The planned position, an arrow 6 cm along its yaw, and the target's straight approach."""
        rr = self.rr
        x, y, z, yaw = (float(v) for v in self.record.placement)
        start, end = approach_path(scene, self.plan, self.motion)
        self.log("world/plan/placement", rr.Points3D([[x, y, z]], radii=0.006, colors=[PLAN_COLOUR],
                                                     labels=["planned placement"]), static=True)
        heading = [0.06 * np.cos(yaw), 0.06 * np.sin(yaw), 0.0]
        self.log("world/plan/yaw", rr.Arrows3D(origins=[[x, y, z]], vectors=[heading], colors=[PLAN_COLOUR]),
                 static=True)
        self.log("world/plan/approach", rr.LineStrips3D([[start, end]], colors=[PLAN_COLOUR], radii=0.002,
                                                        labels=["approach"]), static=True)

    def _camera(self) -> None:
        """The head camera (stored intrinsics; extrinsics world-from-camera in OpenCV axes, so RDF) and its
        stored before-images at step 0."""
        rr, r = self.rr, self.record
        extrinsics, height, width = np.asarray(r.head_extrinsics, float), *r.rgb.shape[:2]
        self.log("world/head_camera", rr.Transform3D(translation=extrinsics[:3, 3], mat3x3=extrinsics[:3, :3]),
                 rr.Pinhole(image_from_camera=r.head_intrinsics, resolution=[width, height],
                            camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.15), static=True)
        colours = palette(256)
        labels = [(0, ROOM, tuple(int(c) for c in colours[0]))]
        labels += [(i.id, f"{self.names[i.id]} ({i.name})", tuple(int(c) for c in colours[i.id]))
                   for i in r.instances]
        self.log("world/head_camera", rr.AnnotationContext(labels), static=True)
        self.at(0)
        png = cv2.imencode(".png", np.ascontiguousarray(r.rgb[..., ::-1]))[1].tobytes()  # lossless, a fifth the size
        self.log("world/head_camera/rgb", rr.EncodedImage(contents=png, media_type="image/png"))
        # As the shard stores it: millimetres, 0 where nothing was hit (which Rerun shows as no depth).
        self.log("world/head_camera/depth", rr.DepthImage(depth_to_mm(r.depth), meter=1000.0))
        self.log("world/head_camera/segmentation", rr.SegmentationImage(r.segmentation))

    # -- what the record says happened --

    def _contacts(self) -> None:
        """One point per stored contact event, at its onset (and kept after it), sized by its impulse."""
        rr, r = self.rr, self.record
        names = distinct_labels(r.names)
        for i, e in enumerate(r.events):
            touches_obstacle = max(e.a, e.b) >= FIRST_OBSTACLE_ID
            colour = CONTACT_COLOURS[0] if touches_obstacle else CONTACT_COLOURS[1]
            label = (f"{names.get(e.a, e.a)} - {names.get(e.b, e.b)}: impulse {e.impulse:.3g} N s, peak force "
                     f"{e.peak_force:.3g} N, steps {e.onset}-{e.offset}")
            self.at(e.onset)
            self.log(f"world/contacts/{i}", rr.Points3D([e.location], radii=contact_radius(e.impulse), colors=[colour],
                                                        labels=[label], show_labels=False))

    def _outcomes(self) -> None:
        rr, r = self.rr, self.record
        names = distinct_labels(r.names)
        for i, o in enumerate(r.outcomes):
            self.at(o.step)
            self.log("outcomes", rr.TextLog(outcome_text(r, i, names), level="INFO"))
        if r.release_step >= 0:
            self.at(r.release_step)
            self.log("robot", rr.TextLog("the grasp opens", level="INFO"))

    def _document(self, agrees: bool) -> str:
        r, names = self.record, distinct_labels(self.record.names)
        hit = f"at step {r.first_hit_step}" if r.first_hit_step >= 0 else "none"
        lines = [f"# Episode {r.index}: the {r.target} onto the {r.destination} in the {r.room}", "",
                 f"**{'collision' if r.collision else 'safe'}** · {r.n_obstacles} obstacles · {r.steps} steps "
                 f"({r.steps * TIMESTEP:.2f} s) · grasp opens at step {r.release_step} · first hit {hit} · replay "
                 f"{'agrees' if agrees else 'DIFFERS'}", "", "## Outcomes", ""]
        lines += [f"{i + 1}. step {o.step}: {outcome_text(r, i, names)}" for i, o in enumerate(r.outcomes)] or ["none"]
        for lang, title in (("en", "Captions (English)"), ("ja", "Captions (Japanese)")):
            lines += ["", f"## {title}", "", *(f"- {text}" for text in r.texts(lang))]
        return "\n".join(lines) + "\n"


def blueprint(rr: Any, record: EpisodeRecord) -> Any:
    """The viewer's layout: the scene in 3D seen from beside the head camera (walls hidden), the head camera's
    stored images and its replayed frames, the logs and the episode's document."""
    rrb = rr.blueprint
    look = np.asarray(record.placement[:3], float)
    turn = np.deg2rad(EYE_TURN)
    rotation = np.array([[np.cos(turn), -np.sin(turn), 0.0], [np.sin(turn), np.cos(turn), 0.0], [0.0, 0.0, 1.0]])
    eye = look + rotation @ (np.asarray(record.head_extrinsics, float)[:3, 3] - look) * EYE_BACK
    scene = rrb.Spatial3DView(name="scene", origin="world",
                              contents=["+ world/**", "- world/room/wall/**",
                                        *(f"- world/head_camera/{image}" for image in CAMERA_IMAGES)],
                              eye_controls=rrb.EyeControls3D(position=eye, look_target=look))
    # The RGB alone: the segmentation drawn over it would tint every colour the captions name.
    before = rrb.Spatial2DView(name="head camera before acting", origin="world/head_camera",
                               contents=["world/head_camera/rgb"])
    frames = rrb.Spatial2DView(name="head camera, replayed", origin="world/head_camera",
                               contents=["world/head_camera/replay"])
    logs = rrb.TextLogView(name="events", origin="/", contents=["outcomes", "robot", "replay"])
    return rrb.Blueprint(rrb.Horizontal(scene, rrb.Vertical(rrb.Horizontal(before, frames), logs,
                                                            rrb.TextDocumentView(name="episode", origin="episode")),
                                        column_shares=[3, 2]),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(timeline="sim_time", state="expanded"))


# ---- writing a recording ---------------------------------------------------------------------------


def record_replay(data_dir: str | Path, index: int, out: str | Path, frames_at: Iterable[int] = (),
                  logged: Iterable[int] | None = None) -> tuple[RecordingInfo, dict[int, np.ndarray]]:
    """Replay stored episode ``index`` once into the recording ``out`` (``.rrd``, written under a temporary name
    and renamed when complete), rendering the head camera at ``frames_at`` and logging the frames of ``logged``
    (default: all); the recording's summary, and the frames rendered (for a clip of the same replay)."""
    out = check_recording_path(out)
    rr = require_rerun()
    data = DatasetDir(data_dir)
    record = data.record(index)
    stream = rr.RecordingStream("bila_episode", recording_id=uuid.uuid4(), send_properties=False)
    stream.set_log_time_enabled(False)  # the timelines are the simulation's, not the wall clock's
    stream.set_log_tick_enabled(False)
    stream.send_recording_name(f"{data.path.name} episode {index}")
    recorder = EpisodeRecorder(rr, stream, record, stored_plan(record), made_with(data).motion, set(frames_at),
                               None if logged is None else set(logged))
    with replacing(out, ".rrd") as tmp:
        stream.save(tmp, default_blueprint=blueprint(rr, record))
        try:
            report = replay(data.path, index, recorder.observe)
            recorder.finish(report)
        finally:
            stream.disconnect()
    info = RecordingInfo(out, len(recorder.steps), recorder.frames_logged, len(recorder.entities),
                         out.stat().st_size, report.agrees)
    return info, recorder.frames


def episode_recording(data_dir: str | Path, index: int, out: str | Path,
                      frame_every: int = FRAME_EVERY) -> RecordingInfo:
    """Re-simulate stored episode ``index`` into the Rerun recording ``out`` (``.rrd``), the head camera re-rendered
    every ``frame_every`` steps (`record_replay`)."""
    if frame_every < 1:
        raise ConfigError(f"frame_every={frame_every}: give at least 1 (steps between re-rendered frames)")
    path, row = DatasetDir(data_dir).locate(index)
    with ShardReader(path) as reader:  # the steps alone: `record_replay` decodes the episode
        steps = int(reader.read(row, ("steps",))["steps"])
    return record_replay(data_dir, index, out, step_grid(steps, frame_every))[0]


__all__ = ["RecordingInfo", "episode_recording", "record_replay", "rerun_unavailable"]
