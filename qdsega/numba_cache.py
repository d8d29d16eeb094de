"""Where numba keeps this package's compiled functions: one directory per version of its
sources.

numba keys a cached function on its own file alone. A jitted function that calls one from
another file keeps that callee compiled in after the other file is edited: the legged
physics step (``tasks/legged/physics.py``) would go on paying the old reward (17) of
``tasks/legged/task.py`` until its own file changed. With the cache in a directory named
after a digest of every source file of the package, any edit starts from an empty cache
(and compiles once); unchanged sources find their functions compiled.
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def sources_digest(root: Path = PACKAGE) -> str:
    """A short sha256 of every ``.py`` file under ``root``, names and contents."""
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


@functools.cache
def package_digest() -> str:
    """The package's digest as its sources were when first asked: a process's compiled
    functions are those of the sources it imported, even if the files are edited while it
    runs (a Dask worker's)."""
    return sources_digest(PACKAGE)


def cache_dir(root: Path = PACKAGE) -> Path:
    """``$XDG_CACHE_HOME`` (or ``~/.cache``) ``/qdsega/numba/<sources digest>``."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "qdsega" / "numba" / (package_digest() if root == PACKAGE
                                        else sources_digest(root))


def isolate() -> None:
    """Point numba's cache at ``cache_dir()`` unless ``NUMBA_CACHE_DIR`` is set already (the
    user's choice, or a parent process's, which made the same one). Where that directory
    cannot be made, numba keeps its default (beside the sources)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    where = cache_dir()
    try:
        where.mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    os.environ["NUMBA_CACHE_DIR"] = str(where)  # numba reads it on import; children inherit
    if "numba" in sys.modules:  # imported already: its config was read before
        sys.modules["numba"].config.CACHE_DIR = str(where)


def loops_dir() -> Path:
    """Where ``qlearning.specialised_loops`` writes its copies of the trial loop: in
    ``NUMBA_CACHE_DIR`` (``isolate``'s, or the user's), in a folder of this version of the
    sources, as a copy's compiled code holds the kernels it imports."""
    base = os.environ.get("NUMBA_CACHE_DIR")
    return (Path(base) if base else cache_dir()) / "trial_loops" / package_digest()
