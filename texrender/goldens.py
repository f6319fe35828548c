"""The golden store: reference renders of the example scenes and their tolerances.

Every scene in ``scenes/`` has a reference ``golden/<stem>.exr`` (beauty + every AOV, at the
reduced size ``golden/goldens.toml`` gives, half-float except depth) and an entry in
``golden/goldens.toml`` with its tolerances and why they are what they are. ``texrender golden
update`` regenerates references and reports what changed; the test suite and ``texrender
golden check`` render each scene and compare it, layer by layer, with
``texrender.golden.compare_images``.

Renders are bit-identical across runs and thread counts, so on one machine a fresh render
matches its golden exactly; tolerances only absorb what another CPU or compiler may change
(FMA contraction, libm) and the half-float storage of the golden.
"""

from __future__ import annotations

import tempfile
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

from texrender.errors import SceneError, UsageError
from texrender.golden import Comparison, compare_images

SETTINGS_FILE = "goldens.toml"
_KEYS = {"width", "fail", "failpercent", "hardfail", "why"}


@dataclass(frozen=True)
class GoldenSettings:
    width: int = 320          # golden width in pixels; height keeps the scene's aspect ratio
    fail: float = 2e-3        # per-channel absolute difference counted as a failing pixel
    failpercent: float = 0.0  # share of pixels (%) allowed above `fail`
    hardfail: float = 0.05    # no value may ever differ by more
    why: str = ""


def load_settings(golden_dir: Path) -> dict[str, GoldenSettings]:
    """``{"default": ..., "<scene stem>": ...}`` from ``golden_dir/goldens.toml``."""
    path = golden_dir / SETTINGS_FILE
    if not path.is_file():
        return {"default": GoldenSettings()}
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise SceneError(str(err), file=path) from None
    default = _settings(data.get("default", {}), GoldenSettings(), path, "default")
    out = {"default": default}
    for stem, table in data.get("scenes", {}).items():
        out[stem] = _settings(table, default, path, f"scenes.{stem}")
    return out


def _settings(table, base: GoldenSettings, path: Path, key: str) -> GoldenSettings:
    unknown = set(table) - _KEYS
    if unknown:
        raise SceneError(f"unknown key(s) {', '.join(sorted(unknown))}; allowed: "
                         f"{', '.join(sorted(_KEYS))}", file=path, key=key)
    return replace(base, **table)


def settings_for(scene_path: Path, golden_dir: Path) -> GoldenSettings:
    table = load_settings(golden_dir)
    return table.get(Path(scene_path).stem, table["default"])


def golden_path(scene_path: Path, golden_dir: Path) -> Path:
    return Path(golden_dir) / f"{Path(scene_path).stem}.exr"


def render_for_golden(scene_path: Path, settings: GoldenSettings):
    """The scene at the golden size with every AOV the renderer has."""
    from texrender import api
    from texrender.scene.model import AOV_NAMES

    scene = api.load_scene(scene_path)
    w, h = scene.render.width, scene.render.height
    width = min(settings.width, w)
    height = max(1, round(width * h / w))
    scene = api.load_scene(scene_path, {"render.width": width, "render.height": height})
    # Every AOV of the image itself; light_depth maps are whole shadow maps (files of their
    # own, up to 2048^2 x 6): the shadow and shadow_test AOVs already guard what they do.
    scene = api.with_aovs(scene, [a for a in AOV_NAMES if a != "light_depth"])
    return api.render(scene)


def compare_with_golden(scene_path: Path, golden_dir: Path, result=None) -> Comparison:
    """Render (unless ``result`` is given) and compare with the golden, through an EXR file
    written exactly as the golden was, so both sides carry the same half-float rounding."""
    settings = settings_for(scene_path, golden_dir)
    ref = golden_path(scene_path, golden_dir)
    if not ref.is_file():
        raise UsageError(f"no golden for {scene_path}: expected {ref}; create it with "
                         f"`texrender golden update {scene_path}`")
    if result is None:
        result = render_for_golden(scene_path, settings)
    with tempfile.TemporaryDirectory() as tmp:
        test = Path(tmp) / ref.name
        result.save(test)
        return compare_images(ref, test, fail=settings.fail, failpercent=settings.failpercent,
                              hardfail=settings.hardfail, warn=settings.fail,
                              warnpercent=settings.failpercent, hardwarn=settings.hardfail)


def update_golden(scene_path: Path, golden_dir: Path) -> tuple[Path, Comparison | None]:
    """Re-render the golden of ``scene_path``; returns its path and the comparison with the
    previous golden (None when there was none)."""
    settings = settings_for(scene_path, golden_dir)
    result = render_for_golden(scene_path, settings)
    ref = golden_path(scene_path, golden_dir)
    before = compare_with_golden(scene_path, golden_dir, result) if ref.is_file() else None
    if before is not None and identical(before):
        return ref, before  # same pixels: keep the file (no churn from its DateTime)
    ref.parent.mkdir(parents=True, exist_ok=True)
    result.save(ref)
    return ref, before


def identical(comparison: Comparison) -> bool:
    """Whether a comparison found the same channels and every value exactly equal."""
    return (comparison.status == 0 and not comparison.missing_in_reference
            and not comparison.missing_in_test
            and all(layer.max_error == 0 for layer in comparison.layers))
