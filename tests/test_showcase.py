"""scenes/showcase.toml keeps using every technique (the README's first command renders it)."""

from pathlib import Path

import texrender

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "showcase.toml"


def test_showcase_uses_every_technique():
    scene = texrender.load_scene(SCENE)
    shadowed = {l.type for l in scene.lights if l.shadow.technique != "none"}
    assert shadowed == {"directional", "point", "spot"}
    assert any(l.shadow.technique == "pcss" for l in scene.lights)  # soft shadows too
    assert scene.environment is not None
    used = {o.material for o in scene.objects}
    mats = {name: m for name, m in scene.materials.items() if name in used}
    assert any(m.reflect is not None and m.reflect.strength > 0 for m in mats.values())
    assert any(m.bump is not None for m in mats.values())
    assert any(m.displacement is not None for m in mats.values())
    assert any(layer.blend == "day_night" for m in mats.values() for layer in m.layers)
    assert {scene.textures[t].filter for t in scene.textures} >= {"anisotropic", "trilinear"}


def test_showcase_plan_runs_every_pass():
    plan = texrender.plan(texrender.load_scene(SCENE))
    text = plan.describe()
    for needed in ("sun", "bulb", "spot", "environment", "displace"):
        assert needed in text, needed
