"""Typed errors of bila_sim.

Every error says what went wrong and what to do about it in one line, so a
command-line tool can print ``str(error)`` and exit non-zero.
"""

from __future__ import annotations

from collections.abc import Iterable


class BilaError(Exception):
    """Base class of every error bila_sim raises on purpose."""


class UnknownNameError(BilaError, KeyError):
    """A name that is not one bila knows: a room, destination or object of the catalogue, or a
    caption language that is not registered."""

    def __init__(self, kind: str, name: str, valid: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.valid = sorted(valid)
        super().__init__(
            f"unknown {kind} {name!r}; valid {kind} names are: {', '.join(self.valid)}"
        )

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0])


class SceneSamplingError(BilaError):
    """A scene that cannot be built from the requested options."""


class DatasetError(BilaError):
    """A dataset's shard, futures file, manifest or split file that is missing, damaged or inconsistent."""


class AssetError(BilaError):
    """The baked assets are missing, stale or corrupt."""


class ConfigError(BilaError, ValueError):
    """An option or configuration value that is out of range or malformed."""


class MissingDependencyError(BilaError, ImportError):
    """An optional dependency (an extra such as ``ja`` or ``model``) that is not installed."""
