"""Cold-compile time per numba function: which kernels a cold start spends its time on.

    NUMBA_CACHE_DIR=$(mktemp -d) .venv/bin/python bench/bench_compile.py [scene.toml]

Renders the scene (default scenes/showcase.toml) once with a numba compile-event listener and
prints the 25 largest compile times. The events nest (a kernel's time includes the helpers it
compiles), so the column does not sum to the total. Give an empty NUMBA_CACHE_DIR, or every
kernel loads from the cache and nothing is compiled. Every extra call site of an
``inline_kernel`` is typed and optimised again: this is where that shows.
"""

from __future__ import annotations

import collections
import sys
import time
from pathlib import Path

from numba.core import event

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TIMES: dict[str, float] = collections.defaultdict(float)
_STARTS: dict[tuple, float] = {}


class _Listener(event.Listener):
    def on_start(self, e):
        _STARTS[id(e.data["dispatcher"]), str(e.data["args"])] = time.perf_counter()

    def on_end(self, e):
        key = (id(e.data["dispatcher"]), str(e.data["args"]))
        if key in _STARTS:
            name = e.data["dispatcher"].py_func.__qualname__
            TIMES[name] += time.perf_counter() - _STARTS.pop(key)


def main() -> None:
    event.register("numba:compile", _Listener())
    import texrender

    scene = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "scenes" / "showcase.toml"
    t0 = time.perf_counter()
    texrender.render(texrender.load_scene(scene))
    print(f"{scene}: first render {time.perf_counter() - t0:.1f} s")
    for name, seconds in sorted(TIMES.items(), key=lambda kv: -kv[1])[:25]:
        print(f"{seconds:8.2f} s  {name}")


if __name__ == "__main__":
    main()
