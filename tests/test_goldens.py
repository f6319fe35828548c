"""Every example scene against its golden reference (beauty and every AOV layer).

On a failure, the actual, expected and difference images are written to test-output/ and
their paths printed. `pytest --update-golden` (or `texrender golden update`) regenerates.
"""

from pathlib import Path

import numpy as np
import pytest

from texrender.features import VARIANT_ENV
from texrender.goldens import (compare_with_golden, golden_path, load_settings,
                               render_for_golden, settings_for, update_golden)
from texrender.testing import assert_images_close

ROOT = Path(__file__).resolve().parents[1]
SCENES = sorted((ROOT / "scenes").glob("*.toml"))
GOLDEN = ROOT / "golden"


@pytest.mark.parametrize("scene", SCENES, ids=[s.stem for s in SCENES])
def test_golden_scene_matches_reference(scene, request, tmp_path, exact_variants, monkeypatch):
    # The scene's own kernel variant (exact_variants), as a user renders it.
    if request.config.getoption("--update-golden"):
        path, before = update_golden(scene, GOLDEN)
        print(f"updated {path}")
        return
    ref = golden_path(scene, GOLDEN)
    assert ref.is_file(), (f"no golden for {scene.name}: expected {ref}; run "
                           f"`texrender golden update scenes/{scene.name}`")
    settings = settings_for(scene, GOLDEN)
    assert settings.why, f"golden/goldens.toml gives no reason for {scene.stem}'s tolerances"
    test = tmp_path / ref.name
    exact = render_for_golden(scene, settings)
    exact.save(test)
    assert_images_close(test, ref, fail=settings.fail, failpercent=settings.failpercent,
                        hardfail=settings.hardfail, name=f"golden-{scene.stem}")
    # The all-features kernel the rest of the suite uses gives the same image bit for bit
    # (issue #19: variants of one feature set render identically).
    monkeypatch.setenv(VARIANT_ENV, "full")
    full = render_for_golden(scene, settings)
    assert np.array_equal(full.image, exact.image)
    assert np.array_equal(full.alpha, exact.alpha)
    for name, value in exact.aovs.items():
        pairs = value.items() if isinstance(value, dict) else [(name, value)]
        for key, plane in pairs:
            other = full.aovs[name][key] if isinstance(value, dict) else full.aovs[name]
            assert np.array_equal(other, plane), key


def test_golden_every_scene_has_settings_and_nothing_stale():
    table = load_settings(GOLDEN)
    stems = {s.stem for s in SCENES}
    assert set(table) - {"default"} <= stems, "goldens.toml names scenes that do not exist"
    stale = {p.stem for p in GOLDEN.glob("*.exr")} - stems
    assert not stale, f"golden images without a scene: {sorted(stale)}"


def test_golden_store_total_size_under_20_mb():
    total = sum(p.stat().st_size for p in GOLDEN.glob("*"))
    assert total < 20 * 2**20


def example_with_goldens(tmp_path, width):
    """A copy of the example scene and an empty golden/ for it whose goldens are ``width`` wide."""
    scene = tmp_path / "tiny.toml"
    scene.write_text((ROOT / "scenes" / "example.toml").read_text())
    (tmp_path / "golden").mkdir()
    (tmp_path / "golden" / "goldens.toml").write_text(
        f'[default]\nwidth = {width}\nwhy = "test"\n')
    return scene


def test_golden_compare_detects_a_changed_scene(tmp_path):
    # A golden made from one scene must not match the render of a changed scene.
    scene = example_with_goldens(tmp_path, 64)
    path, before = update_golden(scene, tmp_path / "golden")
    assert before is None and path.is_file()
    same = compare_with_golden(scene, tmp_path / "golden")
    assert same.status == 0
    assert all(layer.max_error == 0 for layer in same.layers)  # deterministic: exact
    scene.write_text(scene.read_text().replace("intensity = 3.0", "intensity = 3.3"))
    changed = compare_with_golden(scene, tmp_path / "golden")
    assert changed.status == 2
    assert changed.layer("default").max_error > 0.01
    assert changed.layer("depth").max_error == 0  # light changes no geometry


def test_golden_update_keeps_an_unchanged_file_and_rewrites_a_changed_one(tmp_path):
    scene = example_with_goldens(tmp_path, 32)
    path, _ = update_golden(scene, tmp_path / "golden")
    first = path.read_bytes()
    stat = path.stat()
    path, before = update_golden(scene, tmp_path / "golden")
    # Same pixels: the file is not rewritten (same inode and mtime: no atomic replace ran).
    assert before is not None and path.read_bytes() == first
    assert (path.stat().st_ino, path.stat().st_mtime_ns) == (stat.st_ino, stat.st_mtime_ns)
    scene.write_text(scene.read_text().replace("intensity = 3.0", "intensity = 3.3"))
    path, before = update_golden(scene, tmp_path / "golden")
    assert before.status == 2 and path.read_bytes() != first
