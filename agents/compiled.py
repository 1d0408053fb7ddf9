"""CasADi's compiled code path for an OCP: the NLP's functions as C, built with the system's
C compiler once and cached on disk, then handed to Ipopt in place of CasADi's virtual
machine (``solver.compiled = true``).

The cache key is the SHA-256 of the generated C source, so a problem with other weights,
horizon, bounds or neighbour distances gets its own library, and agents of the same shape
share one.  Several agent processes starting at once may compile the same source: each
builds into a private temporary file and renames it into place (atomic on one file
system), so none ever loads a half-written library.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from common.errors import SetupError

CC_FLAGS = ("-O1", "-fPIC", "-shared")
"""-O1: gcc -O2 takes 3x longer on this code (9 s against 3 s per problem) for no faster solve."""


class CompileError(SetupError):
    """The C source could not be compiled (no compiler, or the compiler failed)."""


def cache_dir() -> Path:
    """``$QUAD_FORMATION_CACHE``, else ``$XDG_CACHE_HOME/quad-formation``, else ``~/.cache/...``."""
    if os.environ.get("QUAD_FORMATION_CACHE"):
        return Path(os.environ["QUAD_FORMATION_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "quad-formation"


def nlp_source(solver: ca.Function) -> str:
    """The C source of everything Ipopt evaluates for ``solver``: the NLP and its derivatives."""
    gen = ca.CodeGenerator("ocp", {"with_header": False})
    gen.add(solver.oracle())  # "nlp": nlpsol looks the others up by its name
    for name in solver.get_function():
        gen.add(solver.get_function(name))
    return gen.dump()


class NotCached(CompileError):
    """The library is not in the cache and the caller asked not to compile it now."""


def compiled_library(
    source: str, directory: Path | None = None, compiler: str = "cc", compile_missing: bool = True
) -> Path:
    """The shared library built from ``source``: from the cache, or compiled into it now
    (``compile_missing``; else :class:`NotCached`)."""
    directory = directory or cache_dir()
    digest = hashlib.sha256(source.encode() + " ".join(CC_FLAGS).encode()).hexdigest()[:24]
    library = directory / f"ocp-{digest}.so"
    if library.exists():
        return library
    if not compile_missing:
        raise NotCached(f"no compiled library for this OCP in {directory}")
    if shutil.which(compiler) is None:
        raise CompileError(f"solver.compiled needs a C compiler: {compiler!r} is not on PATH")
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=directory) as tmp:
        c_file = Path(tmp) / "ocp.c"
        c_file.write_text(source)
        built = Path(tmp) / "ocp.so"
        done = subprocess.run(
            [compiler, *CC_FLAGS, str(c_file), "-o", str(built)], capture_output=True, text=True
        )
        if done.returncode != 0:
            raise CompileError(f"{compiler} failed on the OCP's C source: {done.stderr.strip()[:500]}")
        os.replace(built, library)
    return library


def compiled_nlpsol(
    solver: ca.Function, options: dict, directory: Path | None = None, compile_missing: bool = True
) -> ca.Function:
    """``solver`` (an Ipopt ``nlpsol``) rebuilt on its compiled functions, same options."""
    library = compiled_library(nlp_source(solver), directory, compile_missing=compile_missing)
    return ca.nlpsol(solver.name(), "ipopt", str(library), options)
