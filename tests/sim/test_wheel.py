"""The installable package: the wheel carries what a user needs outside the repository, and one version
is printed, recorded and built.

The slow test does what a user of the wheel does: it builds the sdist and, from it, the wheel (``python -m
build``) out of a copy of the checkout, installs the wheel into a fresh virtual environment, and generates
and validates a dataset from a folder outside the checkout, with nothing of the repository on the path.
"""

import fnmatch
import json
import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest
import tomllib

from bila_sim.cli import main
from bila_sim.data import DatasetDir, ShardReader
from bila_sim.version import __version__

ROOT = Path(__file__).resolve().parents[2]
DATA_FOLDERS = ("bila_sim/assets", "bila_sim/presets", "bila_sim/report/static")
"""The package's folders of files that are not Python, which the code reads at run time."""


def _package_data() -> list[str]:
    """The package-data globs of pyproject.toml, as paths from the repository root."""
    table = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    return [f"{package.replace('.', '/')}/{glob}"
            for package, globs in table["tool"]["setuptools"]["package-data"].items() for glob in globs]


def test_package_data_names_every_data_file_the_package_reads():
    globs = _package_data()
    files = [p.relative_to(ROOT).as_posix() for folder in DATA_FOLDERS for p in (ROOT / folder).rglob("*")
             if p.is_file() and "__pycache__" not in p.parts]
    assert files, f"none of {DATA_FOLDERS} holds a file"
    left_out = [f for f in files if not any(fnmatch.fnmatch(f, g) for g in globs)]
    assert not left_out, f"a wheel would lack {left_out[:5]}: add them to [tool.setuptools.package-data]"


def test_one_version_is_printed_and_recorded(tiny_data, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"bila-sim {__version__}"
    data = DatasetDir(tiny_data)
    assert data.manifest["bila_version"] == __version__
    assert json.loads((tiny_data / "futures" / "manifest.json").read_text())["bila_version"] == __version__
    with ShardReader(tiny_data / data.manifest["shards"][0]["file"]) as reader:
        assert json.loads(reader.attrs["provenance"])["bila"] == __version__


def _run(args: list[str], cwd: Path, env: dict[str, str], timeout: int = 1200) -> subprocess.CompletedProcess:
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{' '.join(args)} failed:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    return done


@pytest.mark.slow
def test_the_wheel_installs_and_makes_a_dataset_outside_the_checkout(tmp_path):
    pytest.importorskip("build", reason="the wheel test builds with `build` (bila[dev])")
    source = tmp_path / "source"
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"], cwd=ROOT,
                            capture_output=True, text=True, check=True).stdout.split("\0")
    for name in filter(None, listed):
        if (ROOT / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            (source / name).write_bytes((ROOT / name).read_bytes())
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["MUJOCO_GL"] = env.get("MUJOCO_GL", "egl")
    dist = tmp_path / "dist"
    _run([sys.executable, "-m", "build", "--outdir", str(dist), str(source)], tmp_path, env)
    wheels = sorted(dist.glob("bila-*.whl"))
    assert [w.name for w in wheels] == [f"bila-{__version__}-py3-none-any.whl"]
    assert (dist / f"bila-{__version__}.tar.gz").is_file()
    carried = set(zipfile.ZipFile(wheels[0]).namelist())
    assert {"bila_sim/assets/manifest.json", "bila_sim/presets/default.json", "bila_sim/report/static/site.css"} \
        <= carried

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    _run([str(python), "-m", "pip", "install", "--quiet", str(wheels[0])], tmp_path, env)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    bila_sim = str(env_dir / "bin" / "bila-sim")
    version = _run([bila_sim, "--version"], outside, env).stdout.strip()
    assert version == f"bila-sim {__version__}"
    where = _run([str(python), "-c", "import bila_sim; print(bila_sim.__file__)"], outside, env).stdout.strip()
    assert Path(where).is_relative_to(env_dir), f"bila_sim was imported from {where}, not the installed wheel"
    preset = _run([str(python), "-c", "import bila_sim; print(bila_sim.load_config('default').dataset.captioned)"],
                  outside, env).stdout.strip()
    assert preset == "5317", "the wheel lacks the default preset"
    _run([bila_sim, "generate", "--out", "D", "--episodes", "4", "--workers", "1"], outside, env)
    checked = _run([bila_sim, "validate", "D"], outside, env)
    assert "checksums and schema valid" in checked.stdout, checked.stdout
    assert json.loads((outside / "D" / "manifest.json").read_text())["bila_version"] == __version__
