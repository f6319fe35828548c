"""``texrender sweep``: what accuracy costs in time, on your scene.

Click only: parses the options, shows progress, maps library errors to exit codes (2 for scene
and usage errors). The work is :mod:`texrender.sweep`, which imports numba only when it renders.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import click

from texrender.errors import RenderError, TexrenderError, UsageError
from texrender.scene.model import MAX_SAMPLES


def _fail(err) -> None:
    click.echo(f"texrender: error: {err}", err=True)
    sys.exit(getattr(err, "exit_code", 1))


def _base_overrides(sets, size, samples):
    from texrender.sweep import parse_assignment

    base = [parse_assignment(text) for text in sets]
    if size is not None:
        try:
            w, h = (int(v) for v in size.lower().split("x"))
            if w < 1 or h < 1:
                raise ValueError
        except ValueError:
            raise UsageError(f"--size: expected WIDTHxHEIGHT such as 640x360, got {size!r}")
        base += [("render.width", w), ("render.height", h)]
    if samples is not None:
        base.append(("render.samples", samples))
    return base


class _Reporter:
    """Progress on stderr: one status line on a terminal (as ``texrender render`` shows it),
    and one line per finished point."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.tty = sys.stderr.isatty()

    def __call__(self, event) -> None:
        if self.quiet:
            return
        where = f"[{event.index}/{event.total}]"
        if event.phase in ("render", "reference") and self.tty:
            label = "reference" if event.phase == "reference" else event.label
            click.echo(f"\r\x1b[K{where} {label}: run {event.run}/{event.runs} "
                       f"{event.pass_name}...", err=True, nl=False)
        elif event.phase == "warmup" and self.tty:
            click.echo("\r\x1b[Kloading kernels...", err=True, nl=False)
        elif event.phase in ("point", "skip"):
            self.clear()
            row = event.row
            verb = "reused" if event.phase == "skip" else f"{row['total']['median'] * 1e3:.1f} ms"
            e = row["errors"]["beauty"]["rmse"]
            click.echo(f"{where} {event.label}: {verb}, beauty RMSE {e:.4g}", err=True)

    def clear(self) -> None:
        if self.tty and not self.quiet:
            click.echo("\r\x1b[K", err=True, nl=False)


@click.command("sweep")
@click.argument("scene_path", type=click.Path(path_type=Path), metavar="SCENE")
@click.option("--vary", "varies", multiple=True, metavar="KEY=V1,V2,...",
              help="A knob and its values (TOML values, split at top-level commas); repeat "
                   "for more knobs: every combination is rendered.")
@click.option("--preset", type=click.Choice(("shadows", "textures", "envmap", "displacement",
                                             "antialiasing")),
              help="A ready-made sweep, with its own reference and AOV.")
@click.option("--target", metavar="NAME",
              help="Preset shadows: light index or name; textures: texture; displacement: "
                   "material (default: the first that fits).")
@click.option("--reference", "references", multiple=True, metavar="KEY=VALUE",
              help="Override giving the exact reference, applied to the base scene; "
                   "repeatable. Without it (and without a preset) the reference is texrender's "
                   "converged render: render.shading = \"sample\" at 256 samples, ray-traced "
                   "shadows, sat-filtered textures.")
@click.option("-o", "--output", type=click.Path(path_type=Path, file_okay=False),
              help="Report directory (results.json/.csv/.md, pareto.png). "
                   "Default: sweep-<scene name>.")
@click.option("--repeat", type=click.IntRange(1, 100), default=3, show_default=True,
              help="Runs per point; times are their median, with min and max.")
@click.option("--aov", "aovs", multiple=True, metavar="NAME",
              help="AOV to compare besides the beauty (default: the one the knob affects); "
                   "repeatable.")
@click.option("--metric", metavar="IMAGE.MEASURE",
              help="Error the Pareto front uses, e.g. beauty.rmse, beauty.flip, shadow.over "
                   "(default: the first AOV's rmse, else beauty.rmse).")
@click.option("--threshold", type=click.FloatRange(0, None), default=0.01, show_default=True,
              help="A pixel counts as wrong when its largest channel differs by more.")
@click.option("--time-stat", type=click.Choice(("median", "min")), default="median",
              show_default=True,
              help="Time the Pareto front uses: the median of the runs, or the fastest (steadier "
                   "on a machine shared with other jobs).")
@click.option("--fresh", is_flag=True, help="Render every point again, ignoring results.json.")
@click.option("--cold", is_flag=True,
              help="Clear the renderer's in-process caches (environment levels) before every "
                   "run, so each costs what a one-shot render pays (the envmap preset does).")
@click.option("--size", metavar="WxH", help="Image size for every render, e.g. 640x360.")
@click.option("--samples", type=click.IntRange(1, MAX_SAMPLES),
              help="Anti-aliasing samples per pixel.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Override a scene key for every render (base scene).")
@click.option("--threads", type=click.IntRange(1, None), help="Worker threads.")
@click.option("-q", "--quiet", is_flag=True, help="No progress on stderr.")
def sweep_command(scene_path, varies, preset, target, references, output, repeat, aovs, metric,
                  threshold, time_stat, fresh, cold, size, samples, sets, threads, quiet):
    """Render SCENE over a grid of settings and measure error against time.

    \b
    texrender sweep scene.toml --vary 'lights[0].shadow.resolution=256,512,1024' \\
        --vary 'lights[0].shadow.technique="pcf","vsm"' \\
        --reference 'lights[0].shadow.technique="raytraced"' -o report/
    texrender sweep scene.toml --preset shadows --size 640x360 -o report/
    """
    from texrender import api, sweep

    reporter = _Reporter(quiet)
    try:
        if preset and varies:
            raise UsageError("--preset and --vary cannot be combined")
        if not preset and not varies:
            raise UsageError("nothing to sweep: give --vary KEY=V1,V2,... or --preset NAME")
        if target is not None and not preset:
            raise UsageError("--target only applies with --preset")
        base = _base_overrides(sets, size, samples)
        reference = tuple(sweep.parse_assignment(text) for text in references)
        out_dir = output or Path(f"sweep-{scene_path.stem}")
        if preset:
            spec = sweep.preset(preset, api.load_scene(scene_path, dict(base)), target=target,
                                work_dir=out_dir)
            if references:
                spec = dataclasses.replace(spec, reference=reference,
                                                 reference_label="reference")
        else:
            label = "reference"
            if not references:  # the exact image: texrender's converged render
                reference = sweep.converged_reference(api.load_scene(scene_path, dict(base)))
                label = "converged (every sample shaded, ray-traced shadows, sat textures)"
            spec = sweep.SweepSpec(axes=tuple(sweep.parse_vary(v) for v in varies),
                                   reference=reference, reference_label=label)
        if aovs:
            spec = dataclasses.replace(spec, aovs=tuple(aovs))
        if metric:
            spec = dataclasses.replace(spec, metric=metric)
        if cold:
            spec = dataclasses.replace(spec, cold=True)
        result = sweep.run_sweep(scene_path, spec, out_dir, base_overrides=base, repeat=repeat,
                                 threshold=threshold, fresh=fresh, threads=threads,
                                 progress=reporter, time_stat=time_stat)
    except TexrenderError as err:
        reporter.clear()
        _fail(err)
    except KeyboardInterrupt:
        reporter.clear()
        click.echo("texrender: interrupted; finished points are in results.json, run the same "
                   "command again to resume", err=True)
        sys.exit(130)
    except Exception as err:  # a bug, not bad input
        reporter.clear()
        _fail(RenderError(f"sweep failed: {type(err).__name__}: {err}"))
    reporter.clear()
    if not quiet:
        click.echo(f"{len(result.rendered)} point(s) rendered, {len(result.reused)} reused "
                   f"from {out_dir / 'results.json'}", err=True)
        if result.plot_skipped:
            click.echo(f"texrender: note: pareto.png skipped: {result.plot_skipped}", err=True)
        for path in result.files:
            click.echo(f"wrote {path}", err=True)
