"""Where compiled kernels live, and which kernel variants this machine has compiled.

Plain Python (no numba), so that the plan and the CLI can say what a render will compile
before anything imports numba. :mod:`texrender.jit` points numba's cache here.

Numba keys a cached kernel on the source of *its own* file only: editing a jitted helper in
another module leaves callers stale. So the cache is a directory named after a hash of every
file a kernel can depend on (:func:`kernel_sources`): any edit to kernel source gives a fresh
cache (old ones are pruned), while edits to orchestration code keep it. A user who sets
``NUMBA_CACHE_DIR`` gets the same scheme below that directory.

Beside numba's files, ``compiled/<name>`` markers record the kernel groups and shading
variants a render has compiled (and so cached) here: ``texrender plan`` and the CLI's
"compiling kernels once" notice read them.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
_KEEP_CACHES = 3  # how many source-hash cache dirs survive pruning


_KERNEL_MARK = re.compile(rb"^@\w*kernel\b", re.M)
_IMPORT = re.compile(rb"^from (texrender(?:\.\w+)*) import ([\w ,()]+)", re.M)


def _module_file(name: str) -> Path | None:
    rel = Path(*name.split(".")[1:])
    for cand in (_PACKAGE_DIR / rel.with_suffix(".py"), _PACKAGE_DIR / rel / "__init__.py"):
        if cand.is_file():
            return cand
    return None


def _imported_files(src: bytes) -> set[Path]:
    """Package files named by the top-level ``from texrender.x import y`` lines of ``src``."""
    out = set()
    for mod, names in _IMPORT.findall(src):
        mod = mod.decode()
        for cand in [mod] + [f"{mod}.{n.strip()}" for n in names.decode().strip("()").split(",")]:
            f = _module_file(cand.split(" as ")[0].strip())
            if f is not None:
                out.add(f)
    return out


def kernel_sources() -> list[Path]:
    """The files whose content a compiled kernel can depend on.

    Kernel files (a ``@kernel``-style decorator at column 0), plus two levels of the modules
    they import: a kernel sees its module's globals, which are frozen into the machine code,
    and those globals may be computed from the next module's. Orchestration code (api,
    pipeline, scene loading, outputs, CLI) is outside this set, so editing it keeps the cache.
    """
    files = {p: p.read_bytes() for p in _PACKAGE_DIR.rglob("*.py")}
    chosen = {p for p, src in files.items() if _KERNEL_MARK.search(src)}
    chosen.add(_PACKAGE_DIR / "jit.py")
    frontier = set(chosen)
    for _ in range(2):
        frontier = set().union(*(_imported_files(files[p]) for p in frontier if p in files))
        chosen |= frontier
    return sorted(chosen)


def _source_hash() -> str:
    h = hashlib.sha1()
    for path in kernel_sources():
        h.update(str(path.relative_to(_PACKAGE_DIR)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _cache_root() -> Path:
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return Path(user)
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(xdg) / "texrender" / "numba"


def _prune(root: Path, keep: str) -> None:
    try:
        dirs = [d for d in root.iterdir() if d.is_dir() and d.name.startswith("src-")]
    except OSError:
        return
    dirs.sort(key=lambda d: d.stat().st_mtime, reverse=True)
    for d in dirs[_KEEP_CACHES:]:
        if d.name != keep:
            shutil.rmtree(d, ignore_errors=True)


CACHE_DIR = _cache_root() / f"src-{_source_hash()}"
_MARKERS = CACHE_DIR / "compiled"


def is_compiled(name: str) -> bool:
    """Whether a render on this machine compiled (and cached) kernel group ``name``."""
    return (_MARKERS / name).is_file()


def mark_compiled(name: str) -> None:
    """Record that kernel group ``name`` is compiled and cached (best effort)."""
    try:
        _MARKERS.mkdir(parents=True, exist_ok=True)
        (_MARKERS / name).touch()
    except OSError:
        pass  # an unwritable cache only loses the notice, never the render


def ensure_cache_dir() -> None:
    """Create this source's cache directory and prune old ones (best effort)."""
    if not CACHE_DIR.exists():
        try:
            CACHE_DIR.mkdir(parents=True, exist_ok=True)
            _prune(CACHE_DIR.parent, CACHE_DIR.name)
        except OSError:
            pass  # numba falls back to not caching; rendering still works
