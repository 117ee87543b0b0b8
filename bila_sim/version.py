"""The version of bila, in one place: pyproject.toml reads it from here (``[tool.setuptools.dynamic]``),
``bila-sim --version`` and ``bila-model --version`` print it, and every shard and manifest records it."""

__version__ = "0.1.0"
