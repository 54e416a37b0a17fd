"""Where numba keeps the compiled kernels: one cache directory per version of the source.

numba's own cache (`cache=True`) checks only the file of the function it caches. A kernel that
calls kernels of other files (the FC's compiled step calls the laws, the laws call Eq. (3), …)
keeps its cached machine code when one of those files changes: after an edit of
`fc/smc/surface.py`, the compiled step would go on computing the old sliding variable. So the
cache directory is named after a hash of every source file of the four packages: any change
compiles everything afresh (once: `ground warm-up`), an unchanged tree loads at once. The three
newest directories are kept (switching between branches stays cheap), older ones are removed.

`configure()` runs when any of the packages is imported, before numba compiles or loads anything;
`NUMBA_CACHE_DIR` set by the user wins.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("plant_sitl", "fc", "ground", "sitl_common")
CACHE_ROOT = REPO / ".numba-cache"
KEEP = 3


@functools.cache  # (pure: the tree does not change under a running process)
def source_hash(suffixes: tuple[str, ...] = (".py",)) -> str:
    """A hash of every file of the four packages ending in one of `suffixes` (paths and contents):
    the kernels' identity (.py), or with .toml the product's as a sweep records it."""
    digest = hashlib.sha256()
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*")):
            if path.suffix in suffixes and "__pycache__" not in path.parts:
                digest.update(str(path.relative_to(REPO)).encode())
                digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def configure() -> Path | None:
    """Point numba at this source version's cache directory (see the module docstring); the
    directory, or None when the user chose one."""
    if os.environ.get("NUMBA_CACHE_DIR") and os.environ.get("SITL_NUMBA_CACHE") is None:
        return None  # the user's own choice
    directory = CACHE_ROOT / source_hash()
    os.environ["NUMBA_CACHE_DIR"] = str(directory)
    os.environ["SITL_NUMBA_CACHE"] = "1"  # (children inherit it: ours, not the user's)
    if "numba" in sys.modules:  # numba already imported: its config was read from the old value
        from numba.core import config

        config.CACHE_DIR = str(directory)
    if not directory.exists():
        directory.mkdir(parents=True, exist_ok=True)
        _prune()
    return directory


def _prune() -> None:
    try:
        versions = sorted((p for p in CACHE_ROOT.iterdir() if p.is_dir()), key=lambda p: p.stat().st_mtime)
    except OSError:
        return
    for old in versions[:-KEEP]:
        shutil.rmtree(old, ignore_errors=True)
