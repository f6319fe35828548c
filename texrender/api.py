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


def compile_kernels(paths, on_scene=None) -> list[CompileReport]:
    """Compile (and cache) the kernels the scenes at ``paths`` use, ahead of their renders.

    Each scene whose kernel groups this machine has not compiled is rendered once in memory
    (nothing is written): numba compiles what the scene's plan runs, exactly as the real
    render would. ``on_scene(report)`` is called after each scene. For CI images and
    containers: ``texrender compile scenes/*.toml``.
    """
    reports = []
    for path in paths:
        scene = load_scene(path)
        scene_plan = plan(scene)
        todo = scene_plan.kernels_to_compile()
        seconds, functions = 0.0, 0
        if todo:
            stats = render(scene, plan=scene_plan).stats["compile"]
            seconds, functions = stats["seconds"], stats["functions"]
        report = CompileReport(Path(path), todo, seconds, functions)
        reports.append(report)
        if on_scene is not None:
            on_scene(report)
    return reports

