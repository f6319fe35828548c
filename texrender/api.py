"""What scripts and the CLI call: load a scene, plan it, render it, save the result.

    import texrender
    scene = texrender.load_scene("scenes/example.toml", overrides={"render.samples": 1})
    result = texrender.render(scene)
    result.image            # H x W x 3 float32, linear
    result.aovs["depth"]    # H x W float32
    result.save("out.exr")  # or .png (+ out.<aov>.png)
    result.stats            # per-pass wall times, triangle and pixel counts

Importing texrender is cheap; numba and the kernels load on the first ``render``.
"""

from __future__ import annotations

import dataclasses
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from texrender.plan import Plan, make_plan
from texrender.scene import load_scene as _load_scene
from texrender.scene.model import Scene


def load_scene(path, overrides=None) -> Scene:
    """Read and validate a TOML scene; ``overrides`` maps key paths to values
    (``{"lights[0].intensity": 5}``) or is a list of ``"path=value"`` strings."""
    return _load_scene(path, overrides)


def check_aov_names(names) -> None:
    """UsageError, with a suggestion, for the first name that is not an AOV."""
    import difflib

    from texrender.errors import UsageError
    from texrender.scene.model import AOV_NAMES

    for name in names:
        if name not in AOV_NAMES:
            close = difflib.get_close_matches(name, AOV_NAMES, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise UsageError(f"--aov {name!r}: unknown AOV; {hint}"
                             f"allowed: {', '.join(AOV_NAMES)}")


def with_aovs(scene: Scene, names) -> Scene:
    """The scene with extra AOV outputs (unknown names are a UsageError with a suggestion)."""
    from dataclasses import replace

    check_aov_names(names)
    aovs = list(scene.render.aovs)
    for name in names:
        if name not in aovs:
            aovs.append(name)
    return replace(scene, render=replace(scene.render, aovs=tuple(aovs)))


def plan(scene: Scene) -> Plan:
    """The passes, textures and buffers ``render`` will use for this scene."""
    with _naming_the_scene(scene):
        return make_plan(scene)


@contextmanager
def _naming_the_scene(scene: Scene):
    """Scene errors raised while planning or rendering name the scene file first: a key path
    alone (``objects[0].segments``) gets the file; an error about another file (a mesh's
    ``cube.obj:12``) keeps that file and line after the key path."""
    from texrender.errors import SceneError

    try:
        yield
    except SceneError as err:
        if scene.path is None or err.file == str(scene.path):
            raise
        message = err.message
        if err.file is not None:
            where = err.file + (f":{err.line}" if err.line is not None else "")
            message = f"{where}: {message}"
        raise type(err)(message, file=scene.path, key=err.key) from None


@dataclass
class RenderResult:
    image: np.ndarray                 # float32 (H, W, 3), linear RGB
    alpha: np.ndarray                 # float32 (H, W), sample coverage
    aovs: dict[str, np.ndarray]
    stats: dict
    scene: Scene
    plan: Plan
    light_depth: dict[str, np.ndarray] = field(default_factory=dict)  # per shadow-mapped light
    warnings: list[str] = field(default_factory=list)
    outputs: list[Path] = field(default_factory=list)

    def save(self, path, half: bool = True, exposure: float | None = None) -> list[Path]:
        """Write by extension: .exr (beauty + AOV layers) or .png (+ out.<aov>.png).

        Files are written to temporaries and renamed, so a failure leaves nothing partial.
        """
        from texrender.output import write_light_depth, write_outputs

        t0 = time.perf_counter()
        if exposure is None:
            exposure = self.scene.render.exposure
        written = write_outputs(Path(path), self.image, self.alpha, self.aovs, half=half,
                                exposure=exposure)
        for light, depth in self.light_depth.items():
            written.append(write_light_depth(Path(path), light, depth))
        self.stats.setdefault("passes", {})
        self.stats["passes"]["write"] = self.stats["passes"].get("write", 0.0) + round(
            time.perf_counter() - t0, 6)
        self.outputs.extend(written)
        return written


def render(scene: Scene, threads: int | None = None, progress=None,
           plan: Plan | None = None, on_compile=None) -> RenderResult:
    """Render a loaded scene. ``threads`` caps numba's worker threads; ``progress`` is called
    with each pass name as it starts; ``plan``, from :func:`plan` of this same scene, saves
    planning it again (planning predicts displaced objects' tessellation);
    ``on_compile(functions, seconds, name)`` as numba compiles each kernel function (only on
    a machine that has not compiled this plan's kernels: ``plan.kernels_to_compile()``).
    ``result.stats["compile"]`` gives the compile's seconds and function count."""
    from texrender import pipeline

    with _naming_the_scene(scene):
        return pipeline.run(scene, plan if plan is not None else make_plan(scene),
                            threads=threads, progress=progress, on_compile=on_compile)


@dataclass
class CompileReport:
    scene: Path
    compiled: tuple[str, ...]  # the kernel groups this call compiled (empty: all cached)
    seconds: float             # numba's compile time
    functions: int             # functions numba compiled
    # the scene's groups that the second compile process compiled for it (compile_kernels)
    by_worker: tuple[str, ...] = ()


def compile_kernels(paths, on_scene=None) -> list[CompileReport]:
    """Compile (and cache) the kernels the scenes at ``paths`` use, ahead of their renders.

    Each scene whose kernel groups this machine has not compiled is rendered once in memory
    (nothing is written): numba compiles what the scene's plan runs, exactly as the real
    render would. ``on_scene(report)`` is called after each scene. For CI images and
    containers: ``texrender compile scenes/*.toml``.

    With two cores or more the shading variants compile in parallel: a second process
    (shading.precompile) compiles the distinct variants after the first scene's, in order,
    while this process renders the first scene (the pipeline's kernels), then the others from
    the far end of the list, each with its own variant unless the worker has claimed it
    (those render last, from the cache). The reports, in the order of ``paths`` (scenes with
    nothing to compile last), go to ``on_scene`` at the end.
    """
    from texrender.features import kernel_variant
    from texrender.kernel_cache import is_compiled
    from texrender.shading import precompile

    loaded = []
    for path in paths:
        scene = load_scene(path)
        scene_plan = plan(scene)
        loaded.append((path, scene, scene_plan, scene_plan.kernels_to_compile()))
    loaded.sort(key=lambda entry: not entry[3])  # (the ones with work to do first)
    variants = []
    for _, _, scene_plan, todo in loaded:
        v = kernel_variant(scene_plan.features)
        if todo and not is_compiled(v.key()) and v not in variants:
            variants.append(v)
    worker = None
    rest = variants[1:]
    if rest and precompile.workers_allowed():
        precompile.clear_claims()
        worker = precompile.start(rest, claim=True)
    reports: dict[int, CompileReport] = {}

    def compile_scene(i):
        # A scene that had anything to compile renders, even if its groups are compiled by
        # now: it may use kernels of its own (an environment map's, displacement's).
        path, scene, scene_plan, had_todo = loaded[i]
        todo = scene_plan.kernels_to_compile()  # (what the scenes before left to do)
        seconds, functions = 0.0, 0
        if had_todo:
            stats = render(scene, plan=scene_plan).stats["compile"]
            seconds, functions = stats["seconds"], stats["functions"]
        reports[i] = CompileReport(Path(path), todo, seconds, functions)

    try:
        order = list(range(len(loaded)))
        if worker is None:
            for i in order:
                compile_scene(i)
        else:
            # The first scene (the pipeline's kernels and the first variant), then the
            # others from the far end, whose variants the worker reaches last: each one this
            # process claims renders now, compiling its variant here; the ones the worker has
            # claimed render after it is done, loading theirs from the cache.
            compile_scene(order[0])
            deferred = []
            for i in reversed(order[1:]):
                v = kernel_variant(loaded[i][2].features)
                if is_compiled(v.key()) or v not in rest or precompile.claim(v):
                    compile_scene(i)
                else:
                    deferred.append(i)
            worker.wait()
            worker = None
            for i in reversed(deferred):
                compile_scene(i)
            # What the worker compiled: the groups some scene needed that no render here did.
            here = {g for r in reports.values() for g in r.compiled}
            credited = set()
            for i in sorted(reports):
                mine = tuple(g for g in loaded[i][3] if g not in here and g not in credited)
                credited.update(mine)
                if mine:
                    reports[i] = dataclasses.replace(reports[i], by_worker=mine)
    finally:
        if worker is not None:
            worker.wait()
    done = [reports[i] for i in sorted(reports)]
    if on_scene is not None:
        for report in done:
            on_scene(report)
    return done


