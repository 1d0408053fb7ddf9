"""docker/slim_venv.py: identical copies become symlinks to one file, compiler-only files go."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("slim_venv", ROOT / "docker" / "slim_venv.py")
slim = importlib.util.module_from_spec(spec)
spec.loader.exec_module(slim)  # type: ignore[union-attr]


def _venv(tmp_path: Path) -> Path:
    casadi = tmp_path / "lib" / "python3.11" / "site-packages" / "casadi"
    (casadi / "include" / "casadi").mkdir(parents=True)
    (casadi / "include" / "casadi" / "casadi.hpp").write_bytes(b"h" * 1000)
    lib = b"\x7fELF" + bytes(range(256)) * 400  # 102,404 bytes
    for name in ("libcasadi.so", "libcasadi.so.3", "libcasadi.so.3.7"):
        (casadi / name).write_bytes(lib)
    (casadi / "libother.so").write_bytes(lib[:-1] + b"x")  # same size, other content
    (casadi / "libuno.a").write_bytes(b"a" * 5000)
    (casadi / "__init__.py").write_bytes(b"# small\n")
    (casadi / "copy.py").write_bytes(b"# small\n")  # identical but small: left alone
    return tmp_path


def test_identical_copies_become_links_to_one_file_and_load_the_same_bytes(tmp_path: Path) -> None:
    root = _venv(tmp_path)
    casadi = root / "lib" / "python3.11" / "site-packages" / "casadi"
    before = {p.name: p.read_bytes() for p in casadi.glob("lib*.so*")}
    assert slim.link_duplicates(root) == 2 * 102_404
    assert not (casadi / "libcasadi.so").is_symlink()  # the first in path order is kept
    for name in ("libcasadi.so.3", "libcasadi.so.3.7"):
        link = casadi / name
        assert link.is_symlink() and str(link.readlink()) == "libcasadi.so"
    assert not (casadi / "libother.so").is_symlink() and not (casadi / "copy.py").is_symlink()
    assert {p.name: p.read_bytes() for p in casadi.glob("lib*.so*")} == before


def test_headers_and_static_archives_go_and_the_rest_stays(tmp_path: Path) -> None:
    root = _venv(tmp_path)
    casadi = root / "lib" / "python3.11" / "site-packages" / "casadi"
    assert slim.drop_build_only(root) == 1000 + 5000
    assert not (casadi / "include").exists() and not (casadi / "libuno.a").exists()
    assert (casadi / "libcasadi.so").is_file() and (casadi / "__init__.py").is_file()


def test_the_build_stage_slims_its_venv() -> None:
    text = (ROOT / "Dockerfile").read_text()
    assert "COPY docker/slim_venv.py /tmp/" in text and "python /tmp/slim_venv.py /opt/venv" in text
