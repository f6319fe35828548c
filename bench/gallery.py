"""Contact sheets of every example scene: its beauty and every AOV, for docs/gallery.md.

    .venv/bin/python bench/gallery.py                      # every scene (about a minute warm)
    .venv/bin/python bench/gallery.py scenes/bump_sphere.toml --out /tmp/gallery

Each scene is rendered at its golden size (golden/goldens.toml) with every AOV, written as PNG
the way `texrender scene.toml -o x.png --aov ...` writes it (the AOV registry's remaps), and
the images are laid out as one labelled sheet per scene in docs/images/gallery/<scene>.png.
docs/gallery.md is rewritten with one line per scene on what a reader should see there (and so
what would be wrong). Look at the sheets before regenerating a golden: a golden keeps whatever
the render shows, a defect included (issue #25: the scrambled bump-demo height map).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import OpenImageIO as oiio  # noqa: E402

from texrender import api  # noqa: E402
from texrender.goldens import settings_for  # noqa: E402
from texrender.output.writers import write_image, write_text  # noqa: E402
from texrender.scene.model import AOV_NAMES  # noqa: E402

GOLDEN = ROOT / "golden"
DOC = ROOT / "docs" / "gallery.md"
TILE = 240          # tile width in pixels; tiles keep the image's aspect ratio
LABEL = 18          # label strip above each tile
COLUMNS = 4
GAP = 4

# What a reader should see in each sheet, and so what would be wrong. One line per scene.
LOOK_FOR = {
    "bump_cylinder": "Two brick cylinders, plain (left) and bump-mapped (right): only the right "
                     "one's mortar reads as grooves in the beauty and `normal_perturbed` and has "
                     "a `height`, while both outlines are the same smooth cylinder and both cast "
                     "the same straight-edged shadow (bump moves no geometry).",
    "bump_sphere": "Two gravel spheres, the right one bump-mapped with the swirl: `height` shows "
                   "smooth spiral bands with no cut along a meridian, `normal_perturbed` and "
                   "`reflection` swirl only on the right sphere, and both outlines are the same "
                   "circle. A dark seam down the right sphere's front means a bad height map.",
    "displacement": "A swirl-displaced sphere on a displaced brick floor: the sphere's outline "
                    "is wavy (the geometry moved), its shadow and its `light_depth` outline are "
                    "wavy too, and the floor's mortar lines are recessed.",
    "envmap_cube": "A mirror sphere and a cube in a studio cross map with box projection: the "
                   "floor and the bright studio light are reflected where a room-sized box "
                   "puts them, and `reflection` is smooth with no seams between cube faces.",
    "envmap_latlong": "Mirror, glossy and Fresnel-glazed spheres in the courtyard HDR: the "
                      "courtyard wraps around each sphere with no vertical seam and no pinch at "
                      "the poles, the glossy one is blurred, and each casts a soft (PCSS) "
                      "contact shadow on the grey floor.",
    "envmap_sphere": "A torus and a sphere lit only by a red car-paint matcap (`albedo` is "
                     "black: all colour comes from the map): both show the same lit-ball "
                     "shading, highlights from the same side, no ring at the outlines.",
    "example": "The format's baseline: a checker floor with hard texel edges, a Lambert sphere "
               "and a Blinn-Phong cube, shadows from a directional light (`light_depth.light0`) "
               "and a point light (`light_depth.light1`, a cube cross).",
    "filters": "Five checker strips and five brick panels, left to right nearest, bilinear, "
               "trilinear, anisotropic, sat: the first two turn to moire towards the horizon, "
               "trilinear greys out there, the last two stay sharp; `mip_level` is one colour "
               "for the first two and bands of levels for the others.",
    "globe": "The day/night Earth lit from the left: daylight continents on the lit side, warm "
             "city lights only past the terminator on the right, no seam along a meridian in "
             "the beauty or `uv`.",
    "showcase": "Every technique at once: three shadow kinds (`shadow.sun` hard-edged PCF, "
                "`shadow.spot` soft PCSS, `shadow.bulb` from a cube map, a cross in "
                "`light_depth.bulb`), the courtyard in the chrome torus, the bumped brick cube "
                "and displaced pillar (`height`), the globe and an anisotropic checker floor.",
    "synth": "A brick wall and a gravel floor synthesized from 64x64 samples: neither shows a "
             "seam or an obvious repeat, and the wall keeps whole bricks between mortar lines, upright "
             "as in the sample photo.",
}


def render_sheet(scene_path: Path, tmp: Path) -> list[tuple[str, Path]]:
    """Render ``scene_path`` at its golden size with every AOV as PNGs; (label, file) pairs,
    beauty first."""
    settings = settings_for(scene_path, GOLDEN)
    scene = api.load_scene(scene_path)
    w, h = scene.render.width, scene.render.height
    width = min(settings.width, w)
    height = max(1, round(width * h / w))
    scene = api.load_scene(scene_path, {"render.width": width, "render.height": height})
    scene = api.with_aovs(scene, AOV_NAMES)
    result = api.render(scene)
    out = tmp / f"{scene_path.stem}.png"
    written = result.save(out)
    files = [("beauty", out)]
    prefix = f"{scene_path.stem}."
    for path in sorted(Path(p) for p in written):
        if path != out:
            files.append((path.name[len(prefix):-len(".png")], path))
    return files


def _read_rgb(path: Path) -> np.ndarray:
    pixels = np.asarray(oiio.ImageBuf(str(path)).get_pixels(oiio.FLOAT), np.float32)
    if pixels.shape[2] == 1:
        pixels = np.repeat(pixels, 3, axis=2)
    return pixels[:, :, :3]


def _resize(pixels: np.ndarray, width: int) -> np.ndarray:
    h, w = pixels.shape[:2]
    height = max(1, round(h * width / w))
    src = oiio.ImageBuf(np.ascontiguousarray(pixels))
    roi = oiio.ROI(0, width, 0, height, 0, 1, 0, 3)
    return np.asarray(oiio.ImageBufAlgo.resize(src, roi=roi).get_pixels(oiio.FLOAT), np.float32)


def contact_sheet(files: list[tuple[str, Path]]) -> np.ndarray:
    """One labelled grid of tiles, COLUMNS wide, on a dark grey background."""
    tiles = [(label, _resize(_read_rgb(path), TILE)) for label, path in files]
    row_heights = []
    for start in range(0, len(tiles), COLUMNS):
        row_heights.append(max(t.shape[0] for _, t in tiles[start:start + COLUMNS]) + LABEL)
    width = COLUMNS * TILE + (COLUMNS + 1) * GAP
    height = sum(row_heights) + (len(row_heights) + 1) * GAP
    sheet = oiio.ImageBuf(oiio.ImageSpec(width, height, 3, oiio.FLOAT))
    oiio.ImageBufAlgo.fill(sheet, (0.12, 0.12, 0.12))
    y = GAP
    for r, row_height in enumerate(row_heights):
        for c, (label, tile) in enumerate(tiles[r * COLUMNS:(r + 1) * COLUMNS]):
            x = GAP + c * (TILE + GAP)
            oiio.ImageBufAlgo.render_text(sheet, x + 2, y + LABEL - 5, label, 13,
                                          textcolor=(0.9, 0.9, 0.9))
            oiio.ImageBufAlgo.paste(sheet, x, y + LABEL, 0, 0, oiio.ImageBuf(tile))
        y += row_height + GAP
    return np.asarray(sheet.get_pixels(oiio.FLOAT), np.float32)


def gallery_doc(stems: list[str]) -> str:
    lines = ["# Gallery: every example scene and its AOVs", "",
             "Each sheet is the scene at its golden size (`golden/goldens.toml`) with every AOV, "
             "as the PNG writer shows them. The line under each heading says what to look "
             "for: if a sheet shows something else, the render (or an asset) is wrong, and a "
             "golden made from it would keep the defect. Look here before `texrender golden "
             "update`, and list the scenes and the largest change in the commit that updates "
             "goldens.", "",
             "Regenerate: `.venv/bin/python bench/gallery.py` (every scene; give scene files to "
             "redo some).", ""]
    for stem in stems:
        lines += [f"## {stem}", "", LOOK_FOR.get(stem, "(no description yet: add one to "
                                                       "bench/gallery.py's LOOK_FOR)"), "",
                  f"![{stem}](images/gallery/{stem}.png)", ""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", type=Path,
                        help="scene files (default: every scenes/*.toml)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images" / "gallery",
                        help="where the sheets go")
    args = parser.parse_args()
    scenes = args.scenes or sorted((ROOT / "scenes").glob("*.toml"))
    args.out.mkdir(parents=True, exist_ok=True)
    for scene in scenes:
        with tempfile.TemporaryDirectory() as tmp:
            sheet = contact_sheet(render_sheet(scene, Path(tmp)))
        codes = np.floor(np.clip(sheet, 0, 1) * 255 + 0.5).astype(np.uint8)
        print(f"wrote {write_image(args.out / f'{scene.stem}.png', codes)}")
    if args.out == ROOT / "docs" / "images" / "gallery":
        every = sorted(p.stem for p in (ROOT / "scenes").glob("*.toml"))
        print(f"wrote {write_text(DOC, gallery_doc(every))}")


if __name__ == "__main__":
    main()
