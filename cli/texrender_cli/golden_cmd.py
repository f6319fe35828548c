"""``texrender golden update|check``: keep golden/ in step with scenes/."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from texrender.errors import TexrenderError


def _scenes(scenes) -> list[Path]:
    if scenes:
        return [Path(s) for s in scenes]
    found = sorted(Path("scenes").glob("*.toml"))
    if not found:
        raise click.UsageError("no scenes given and none found in scenes/*.toml")
    return found


def _change(comparison) -> str:
    if comparison is None:
        return "new"
    from texrender.goldens import identical

    if identical(comparison):
        return "unchanged (file kept)"
    worst = max(comparison.layers, key=lambda layer: layer.max_error, default=None)
    if worst is None:
        return f"changed: {comparison.message}"
    return (f"changed ({comparison.status.label}): worst layer {worst.name}, max error "
            f"{worst.max_error:.3g} at {worst.max_pixel}, {worst.fail_percent:.3g}% of pixels "
            "over the fail threshold")


@click.group("golden")
def golden_group():
    """Golden reference images of the example scenes (golden/)."""


@golden_group.command("update")
@click.argument("scenes", nargs=-1, type=click.Path(exists=True, dir_okay=False))
@click.option("--golden-dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("golden"), show_default=True)
def update_command(scenes, golden_dir):
    """Re-render the goldens of SCENES (default: scenes/*.toml) and say what changed."""
    from texrender.goldens import update_golden

    try:
        for scene in _scenes(scenes):
            path, before = update_golden(scene, golden_dir)
            click.echo(f"{scene} -> {path}: {_change(before)}")
    except TexrenderError as err:
        click.echo(f"texrender: error: {err}", err=True)
        sys.exit(err.exit_code)


@golden_group.command("check")
@click.argument("scenes", nargs=-1, type=click.Path(exists=True, dir_okay=False))
@click.option("--golden-dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("golden"), show_default=True)
def check_command(scenes, golden_dir):
    """Render SCENES and compare each with its golden; exit with the worst status."""
    from texrender.goldens import compare_with_golden

    worst = 0
    try:
        for scene in _scenes(scenes):
            comparison = compare_with_golden(scene, golden_dir)
            click.echo(f"{scene}: {comparison.status.label}")
            if comparison.status:
                click.echo(comparison.format_text())
            worst = max(worst, comparison.exit_code)
    except TexrenderError as err:
        click.echo(f"texrender: error: {err}", err=True)
        sys.exit(err.exit_code)
    sys.exit(worst)
