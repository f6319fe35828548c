"""Cold-compile time per numba function: which kernels a cold start spends its time on.

    NUMBA_CACHE_DIR=$(mktemp -d) .venv/bin/python bench/bench_compile.py [scene.toml ...]

Renders each scene (default scenes/showcase.toml) once, in order, in one process, with a numba
compile-event listener, and prints the first render's wall time per scene and the 25 largest
compile times: "total" includes the helpers a function's compile typed and compiled (events
nest), "self" excludes them, so the self column sums to the whole compile. Give an empty
NUMBA_CACHE_DIR, or every kernel loads from the cache and nothing is compiled. A function
compiled for several signatures (a kernel variant each, or a literal argument numba
specialised on) counts each compile. On an empty cache the first render compiles its shading
variant in a second process (texrender.shading.precompile), whose compiles this process does
not see: the table shows this process's, the line above it the worker's wall time;
``TEXRENDER_COMPILE_WORKER=0`` compiles everything here, for the full table.
"""

from __future__ import annotations

import collections
import sys
import time
from pathlib import Path

from numba.core import event

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TOTAL: dict[str, float] = collections.defaultdict(float)
SELF: dict[str, float] = collections.defaultdict(float)
COUNT: dict[str, int] = collections.defaultdict(int)
_STACK: list[list] = []  # [name, start, seconds of nested compiles]


class _Listener(event.Listener):
    def on_start(self, e):
        _STACK.append([e.data["dispatcher"].py_func.__qualname__, time.perf_counter(), 0.0])

    def on_end(self, e):
        name, start, nested = _STACK.pop()
        seconds = time.perf_counter() - start
        TOTAL[name] += seconds
        SELF[name] += seconds - nested
        COUNT[name] += 1
        if _STACK:
            _STACK[-1][2] += seconds


def main() -> None:
    event.register("numba:compile", _Listener())
    import texrender

    scenes = [Path(a) for a in sys.argv[1:]] or [ROOT / "scenes" / "showcase.toml"]
    for scene in scenes:
        t0 = time.perf_counter()
        result = texrender.render(texrender.load_scene(scene))
        print(f"{scene}: first render {time.perf_counter() - t0:.1f} s")
        worker = result.stats["compile"].get("worker")
        if worker:  # texrender.shading.precompile: the variant compiled in a second process
            print(f"  shading variant {worker['variant']} compiled in a second process: "
                  f"{worker['seconds']:.1f} s, {'ok' if worker['ok'] else 'FAILED'} (its "
                  f"functions are not in the table below)")
    print(f"compile, all functions: {sum(SELF.values()):.1f} s")
    print("    self    total  compiles  function")
    for name, seconds in sorted(SELF.items(), key=lambda kv: -kv[1])[:25]:
        print(f"{seconds:8.2f} {TOTAL[name]:8.2f} {COUNT[name]:9d}  {name}")


if __name__ == "__main__":
    main()
