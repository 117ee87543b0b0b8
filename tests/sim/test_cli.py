"""The ``bila-sim`` command line: the preview sheet and its errors."""

import subprocess
import sys


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bila_sim.cli", *args], capture_output=True, text=True)


def test_preview_is_byte_deterministic(tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    for path in (a, b):
        done = _run("preview", "--seed", "3", "--out", str(path))
        assert done.returncode == 0, done.stderr
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and a.stat().st_size > 100_000


def test_preview_into_a_missing_folder_is_one_clear_line(tmp_path):
    done = _run("preview", "--out", str(tmp_path / "nope" / "sheet.png"))
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "does not exist" in done.stderr
    assert not (tmp_path / "nope").exists()


def test_generate_into_a_link_to_nowhere_is_one_clear_line(tmp_path):
    (tmp_path / "data").symlink_to(tmp_path / "elsewhere")
    done = _run("generate", "--out", str(tmp_path / "data"), "--episodes", "1")
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "which does not exist" in done.stderr and "remove the link" in done.stderr
    assert not (tmp_path / "elsewhere").exists()
