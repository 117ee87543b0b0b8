"""Generator configuration: one JSON file (or nothing) says how a dataset is made.

The file is a JSON object with up to six sections, every key optional::

    {
      "scene":  {"n_obstacles": [2, 8], "obstacle_pool": null, "room": null, "destination": null,
                 "target": null, "duplicate_share": 0.2, "image_size": 224, "settle_seconds": 0.5},
      "policy": {"candidates": 64, "temperature": 0.05, "risk_mix": 0.8},
      "motion": {"approach_speed": 0.4, "settle_seconds": 0.7, ...},
      "attention": {"provider": "geometric", "sigma": 0.03, "cam_run": null},
      "dataset": {"shard_size": 64, "captions_per_episode": 5, "captioned": null,
                  "unseen_room": "sunroom", "unseen_obstacles": ["teddy_bear", ...]},
      "futures": {"rollouts": 8, "train_rollouts": 2, "position_sd": 0.003, "yaw_sd": 2.0,
                  "release_sd": 0.002}
    }

Unknown sections or keys, wrong types and out-of-range values raise
`ConfigError` naming the key and the valid choices.

Named presets ship inside the package (``bila_sim/presets/NAME.json``, so that an installed
wheel has them): ``--config default`` is the default preset that ``make dataset`` makes.
"""

from __future__ import annotations

import json
import types
import typing
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

from bila_sim.episode.futures import FuturesOptions
from bila_sim.episode.policy import AttentionProvider, PlacementPolicy, attention_providers, make_attention
from bila_sim.episode.run import MotionOptions
from bila_sim.errors import ConfigError, UnknownNameError
from bila_sim.world.scene import SceneOptions

PRESET_DIR = Path(__file__).resolve().parent / "presets"
"""The named configurations (``NAME.json``) that `load_config` accepts by name."""

UNSEEN_OBSTACLES = ("alarm_clock", "vase")
"""Obstacle types held out of training in the ``unseen_objects`` split. Scenes hold
several obstacles, so even two held-out types touch about a third of them."""


@dataclass(frozen=True)
class AttentionOptions:
    """Which attention provider guides the placement policy, and its parameters."""

    provider: str = "geometric"
    sigma: float = 0.03
    cam_run: str | None = None

    def __post_init__(self) -> None:
        providers = attention_providers()
        if self.provider not in providers:
            raise ConfigError(f"attention.provider={self.provider!r}; valid providers are: "
                              + ", ".join(providers))
        if not 0.001 <= self.sigma <= 0.5:
            raise ConfigError(f"attention.sigma={self.sigma} must be in [0.001, 0.5] m")
        if self.provider == "cam" and not self.cam_run:
            raise ConfigError("attention.provider 'cam' needs attention.cam_run, a trained CAM run folder "
                              "(bila-model train cam)")

    def provider_instance(self) -> AttentionProvider:
        """The provider, found in the registry (`bila_sim.episode.policy.attention_providers`);
        the CAM one imports torch and bila_model, and only then."""
        return make_attention(self.provider, self)


@dataclass(frozen=True)
class DatasetOptions:
    """How episodes are grouped into shards and splits."""

    shard_size: int = 64
    captions_per_episode: int = 5
    captioned: int | None = None
    unseen_room: str = "sunroom"
    unseen_obstacles: tuple[str, ...] = UNSEEN_OBSTACLES

    def __post_init__(self) -> None:
        from bila_sim.world import catalog

        if not 1 <= self.shard_size <= 4096:
            raise ConfigError(f"dataset.shard_size={self.shard_size} must be in [1, 4096]")
        if not 3 <= self.captions_per_episode <= 20:
            raise ConfigError(f"dataset.captions_per_episode={self.captions_per_episode} must be in [3, 20]")
        if self.captioned is not None and self.captioned < 1:
            raise ConfigError(f"dataset.captioned={self.captioned} must be a positive count or null")
        catalog.get_room(self.unseen_room)
        for name in self.unseen_obstacles:
            catalog.get_object(name, "obstacle")


@dataclass(frozen=True)
class GeneratorConfig:
    """Everything that decides a dataset's content, except the base seed and the size."""

    scene: SceneOptions = field(default_factory=SceneOptions)
    policy: PlacementPolicy = field(default_factory=PlacementPolicy)
    motion: MotionOptions = field(default_factory=MotionOptions)
    attention: AttentionOptions = field(default_factory=AttentionOptions)
    dataset: DatasetOptions = field(default_factory=DatasetOptions)
    futures: FuturesOptions = field(default_factory=FuturesOptions)
    """The execution-noise model and rollout counts of `bila-sim futures` (`bila_sim.episode.futures`)."""

    def to_json(self) -> str:
        """Canonical JSON (sorted keys): stored in every shard and compared on resume."""
        return json.dumps(asdict(self), sort_keys=True)


_SECTIONS = {"scene": SceneOptions, "policy": PlacementPolicy, "motion": MotionOptions,
             "attention": AttentionOptions, "dataset": DatasetOptions, "futures": FuturesOptions}
_TUPLES = {"obstacles", "obstacle_pool", "unseen_obstacles"}


def config_from_dict(data: object) -> GeneratorConfig:
    """Build and validate a `GeneratorConfig` from parsed JSON."""
    if not isinstance(data, dict):
        raise ConfigError("the configuration must be a JSON object of sections: " + ", ".join(_SECTIONS))
    sections = {}
    for name, values in data.items():
        cls = _SECTIONS.get(name)
        if cls is None:
            raise ConfigError(f"unknown configuration section {name!r}; valid sections are: "
                              + ", ".join(_SECTIONS))
        if not isinstance(values, dict):
            raise ConfigError(f"configuration section {name!r} must be an object of keys")
        valid = {f.name for f in fields(cls)}
        hints = typing.get_type_hints(cls)
        for key, value in values.items():
            if key not in valid:
                raise ConfigError(f"unknown key {name}.{key}; valid keys are: {', '.join(sorted(valid))}")
            if not _matches(value, hints[key]):
                raise ConfigError(f"{name}.{key}={value!r} has the wrong type; expected {_describe(hints[key])}")
        kwargs = {k: (tuple(v) if k in _TUPLES and v is not None else
                      tuple(v) if k == "n_obstacles" and isinstance(v, list) else v)
                  for k, v in values.items()}
        try:
            sections[name] = cls(**kwargs)
        except (TypeError, UnknownNameError) as error:
            raise ConfigError(f"configuration section {name!r}: {error}") from None
    config = GeneratorConfig(**sections)
    try:
        config.scene.validate()
    except ConfigError:
        raise
    except (TypeError, ValueError, UnknownNameError) as error:
        raise ConfigError(f"configuration section 'scene': {error}") from None
    return config


def with_attention(config: GeneratorConfig, provider: str, cam_run: str | None) -> GeneratorConfig:
    """``config`` with another attention provider (the ``--attention`` option)."""
    return replace(config, attention=AttentionOptions(provider=provider, sigma=config.attention.sigma,
                                                      cam_run=str(Path(cam_run).resolve()) if cam_run else None))


def _matches(value: object, hint) -> bool:
    """Whether parsed-JSON ``value`` fits type ``hint`` (ints, floats, bools, strings, tuples, unions)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_matches(value, h) for h in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_matches(v, args[0]) for v in value)
        return len(value) == len(args) and all(_matches(v, a) for v, a in zip(value, args, strict=True))
    if hint is bool:
        return isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, hint)


def _describe(hint) -> str:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return " or ".join(_describe(h) for h in typing.get_args(hint))
    if typing.get_origin(hint) is tuple:
        return "a list"
    return {type(None): "null", bool: "true/false", int: "an integer", float: "a number",
            str: "a string"}.get(hint, str(hint))


def presets() -> list[str]:
    """The names of the packaged presets (`PRESET_DIR`)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.json"))


def load_config(path: str | Path | None) -> GeneratorConfig:
    """The configuration in JSON file ``path``, or of the packaged preset of that name (a bare name
    without ``.json`` or a folder, e.g. ``default``), or the defaults for None."""
    if path is None:
        return GeneratorConfig()
    path = Path(path)
    if path.suffix == "" and path.parent == Path(".") and not path.is_file():  # a folder `default` (data/) is none
        if path.name not in presets():
            raise ConfigError(f"no configuration file or preset {path.name!r}; give a JSON file or one of the "
                              f"presets: {', '.join(presets())}")
        path = PRESET_DIR / f"{path.name}.json"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ConfigError(f"cannot read configuration {path}: {error.strerror}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        raise ConfigError(f"configuration {path} is not valid JSON (line {error.lineno}: {error.msg})") from None
    return config_from_dict(data)
