"""Where the time goes inside the jitted kernels: perf samples mapped to numba's functions and
instructions.

    .venv/bin/python bench/perf_jit.py record scenes/example.toml --out /tmp/prof [--renders 30]
        [--threads 1] [--set render.samples=4 ...]
    .venv/bin/python bench/perf_jit.py report /tmp/prof [--symbol env_lookup_batch] [--top 25]

``record`` renders the scene ``--renders`` times under ``perf record`` (software cpu-clock
sampling, which works on this VM) and, at the end of that process, writes what perf cannot
know: the address and size of every function numba loaded from its cache (``perf-PID.map`` in
/tmp, which perf reads by itself) and a copy of their machine code (``code/``). numba's own
profiling switch (NUMBA_ENABLE_PROFILING) also turns on debug info, which made the shading
kernel 2x slower, and emits nothing for kernels loaded from the cache.

``report`` prints the samples per function, and with ``--symbol`` the hottest instructions of
that function (disassembled by objdump) and an annotated listing (``annotate.txt`` in the
output directory). A sample lands on the instruction that was waiting to retire, so a hot
load is a cache miss and a hot arithmetic instruction usually waits for its inputs.
Compare two variants by recording both and subtracting their sample counts per function: one
sample is 1 / 4000 s of CPU time.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _render(args) -> None:
    """The body of ``record``, run under perf: render, then write the symbol map and code."""
    import ctypes

    from numba.core import codegen

    kept = {}
    original = codegen.CodeLibrary._set_compiled_object

    def keep(self, value):  # the object code numba loads from its cache, for its symbols
        kept[id(self)] = (self, value)
        return original(self, value)

    codegen.CodeLibrary._set_compiled_object = keep
    sys.path.insert(0, str(ROOT))
    import texrender

    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = json.loads(value)
    scene = texrender.load_scene(args.scene, overrides)
    texrender.render(scene, threads=args.threads)
    shade = []
    for _ in range(args.renders):
        shade.append(texrender.render(scene, threads=args.threads).stats["passes"]["shade"])
    print(f"shade pass: min {min(shade) * 1e3:.2f} ms over {args.renders} renders",
          file=sys.stderr)

    out = Path(args.out)
    (out / "code").mkdir(parents=True, exist_ok=True)
    symbols, regions = {}, []
    for library, obj in kept.values():
        with tempfile.NamedTemporaryFile(suffix=".o", delete=False) as f:
            f.write(obj)
        listing = subprocess.run(["nm", "-S", "--defined-only", f.name], capture_output=True,
                                 text=True, check=True).stdout
        os.unlink(f.name)
        rows = []
        for line in listing.splitlines():
            parts = line.split()
            if len(parts) == 4 and parts[2] in "tTwW":
                rows.append((int(parts[0], 16), int(parts[1], 16), parts[3]))
        # One text section per object, loaded in one piece: a global symbol's runtime address
        # gives the section's base for the weak and local ones.
        base = None
        for offset, size, name in rows:
            if size and name.startswith("_ZN") and "_3cdynamic" not in name:
                address = library.get_pointer_to_function(name)
                if address:
                    base = address - offset
                    break
        if base is None:
            continue
        end = max(offset + size for offset, size, _ in rows)
        regions.append((base, end))
        for offset, size, name in rows:
            symbols.setdefault(name, (base + offset, size))
    with open(f"/tmp/perf-{os.getpid()}.map", "w") as f:
        for name, (address, size) in sorted(symbols.items(), key=lambda kv: kv[1]):
            f.write(f"{address:x} {size:x} {name}\n")
    with open(out / "code" / "index.txt", "w") as index:
        for base, end in regions:
            (out / "code" / f"{base:x}.bin").write_bytes(bytes((ctypes.c_char * end)
                                                               .from_address(base)))
            index.write(f"{base:x} {end:x}\n")


def record(args) -> None:
    if not shutil.which("perf"):
        sys.exit("perf_jit: perf is not installed (Debian: linux-perf)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    if args.threads:
        env["NUMBA_NUM_THREADS"] = str(args.threads)
    cmd = ["perf", "record", "-q", "-o", str(out / "perf.data"), sys.executable, __file__,
           "_render", str(args.scene), "--out", str(out), "--renders", str(args.renders)]
    if args.threads:
        cmd += ["--threads", str(args.threads)]
    for item in args.set:
        cmd += ["--set", item]
    subprocess.run(cmd, check=True, env=env)


def _samples(out: Path) -> list[tuple[int, str]]:
    script = subprocess.run(["perf", "script", "-i", str(out / "perf.data"), "-F", "ip,sym"],
                            capture_output=True, text=True, check=True).stdout
    rows = []
    for line in script.splitlines():
        parts = line.split(None, 1)
        if len(parts) == 2:
            rows.append((int(parts[0], 16), parts[1].strip()))
    return rows


def report(args) -> None:
    out = Path(args.out)
    samples = _samples(out)
    per_symbol = collections.Counter(name for _, name in samples)
    total = sum(per_symbol.values())
    print(f"{total} samples (1 / 4000 s of CPU each)")
    for name, count in per_symbol.most_common(args.top):
        print(f"{count:8d} {100 * count / total:5.1f}%  {name[:110]}")
    if not args.symbol:
        return
    ips = collections.Counter(ip for ip, name in samples if args.symbol in name)
    if not ips:
        sys.exit(f"perf_jit: no samples in a symbol containing {args.symbol!r}")
    regions = [tuple(int(v, 16) for v in line.split())
               for line in (out / "code" / "index.txt").read_text().splitlines()]
    base, end = max(regions, key=lambda r: sum(c for ip, c in ips.items()
                                                if r[0] <= ip < r[0] + r[1]))
    listing = subprocess.run(["objdump", "-D", "-b", "binary", "-mi386:x86-64",
                              f"--adjust-vma={base:#x}", str(out / "code" / f"{base:x}.bin")],
                             capture_output=True, text=True, check=True).stdout
    code = {}
    for line in listing.splitlines():
        m = re.match(r"\s*([0-9a-f]+):\s+(?:[0-9a-f]{2} )+\s*(.*)", line)
        if m:
            code[int(m.group(1), 16)] = m.group(2)
    inside = {ip: c for ip, c in ips.items() if base <= ip < base + end}
    n = sum(inside.values())
    print(f"\n{args.symbol}: {n} samples; hottest instructions (offset in its object):")
    for ip, count in sorted(inside.items(), key=lambda kv: -kv[1])[:args.top]:
        print(f"{count:8d} {100 * count / n:5.1f}%  {ip - base:8x}  {code.get(ip, '?')}")
    lo, hi = min(inside), max(inside)
    with open(out / "annotate.txt", "w") as f:
        for address in sorted(a for a in code if lo - 64 <= a <= hi + 16):
            f.write(f"{inside.get(address, 0):6d} {address - base:8x}  {code[address]}\n")
    print(f"annotated listing: {out / 'annotate.txt'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    for name in ("record", "_render"):
        p = sub.add_parser(name)
        p.add_argument("scene", type=Path)
        p.add_argument("--out", required=True)
        p.add_argument("--renders", type=int, default=30)
        p.add_argument("--threads", type=int, default=None)
        p.add_argument("--set", action="append", default=[],
                       help="a scene override, key=JSON value (render.samples=4)")
    p = sub.add_parser("report")
    p.add_argument("out")
    p.add_argument("--symbol", help="a part of the function's name to annotate")
    p.add_argument("--top", type=int, default=25)
    args = ap.parse_args()
    {"record": record, "_render": _render, "report": report}[args.command](args)


if __name__ == "__main__":
    main()
