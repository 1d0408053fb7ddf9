"""Slim a venv for the runtime image: ``python slim_venv.py /opt/venv``.

Wheels cannot hold symlinks, so a library shipped under its sonames arrives as identical
copies (casadi: ``libcasadi.so``, ``.so.3.7``, ...: about 130 MB of the venv).  Each set of
identical files over 64 KiB becomes one file and relative symlinks to it.  What only a
compiler uses goes too: casadi's C headers (``include/``, for compiling generated code;
the runtime image has no compiler) and static archives (``*.a``).  Prints what it saved.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from collections import defaultdict
from pathlib import Path

MIN_BYTES = 64 * 1024


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def link_duplicates(root: Path) -> int:
    """Replace every identical copy (a regular file over MIN_BYTES) under ``root`` by a
    relative symlink to the first in path order; returns the bytes saved."""
    by_size: dict[int, list[Path]] = defaultdict(list)
    for path in sorted(root.rglob("*")):
        if path.is_file() and not path.is_symlink() and (size := path.stat().st_size) >= MIN_BYTES:
            by_size[size].append(path)
    saved = 0
    for size, paths in by_size.items():
        if len(paths) < 2:
            continue  # a size nobody else has: no copy, no digest to take
        by_digest: dict[str, list[Path]] = defaultdict(list)
        for path in paths:
            by_digest[_digest(path)].append(path)
        for keep, *copies in by_digest.values():
            for copy in copies:
                copy.unlink()
                copy.symlink_to(os.path.relpath(keep, copy.parent))
                saved += size
    return saved


def drop_build_only(root: Path) -> int:
    """Remove casadi's headers and every static archive under ``root``; returns the bytes."""
    gone = [p for p in root.rglob("*.a") if p.is_file() and not p.is_symlink()]
    saved = sum(p.stat().st_size for p in gone)
    for path in gone:
        path.unlink()
    for include in root.glob("lib/python*/site-packages/casadi/include"):
        saved += sum(p.stat().st_size for p in include.rglob("*") if p.is_file() and not p.is_symlink())
        shutil.rmtree(include)
    return saved


def main(argv: list[str]) -> int:
    if len(argv) != 1 or not Path(argv[0]).is_dir():
        print("usage: python slim_venv.py VENV_DIR", file=sys.stderr)
        return 2
    root = Path(argv[0])
    linked, dropped = link_duplicates(root), drop_build_only(root)
    print(f"slim_venv: {linked / 1e6:.0f} MB of identical copies linked, {dropped / 1e6:.0f} MB build-only")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
