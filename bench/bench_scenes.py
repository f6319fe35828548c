"""Scene tables the benches share, as plain data (no texrender import: bench/ab_checkouts.py
builds them for whichever checkout it measures)."""

from __future__ import annotations

from pathlib import Path


def mirror_sphere(root: Path, reflect: bool) -> dict:
    """A unit sphere seen from 3.2 units at 1280x720, 1 sample, no lights, in the courtyard
    lat-long map of checkout ``root``: a mirror (``reflect``) or black without a reflection."""
    material = {"albedo": [0.0, 0.0, 0.0]}
    if reflect:
        material["reflect"] = {"strength": 1.0}
    return {
        "render": {"width": 1280, "height": 720, "samples": 1},
        "camera": {"eye": [0.0, 0.0, 3.2], "look_at": [0.0, 0.0, 0.0], "fov": 40.0},
        "environment": {"file": str(Path(root) / "scenes/assets/env/courtyard.exr")},
        "materials": {"m": material},
        "objects": [{"mesh": "sphere", "radius": 1.0, "segments": [96, 48], "material": "m"}]}
