"""The ``texrender`` command: a thin click layer over ``texrender.api``.

``texrender scene.toml -o out.exr`` renders (the default command); ``texrender plan``,
``texrender diff`` ... are subcommands. Library errors become exit codes here and only here:
2 for scene and usage errors, 1 for render failures. This package never imports numba.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import click

from texrender import api
from texrender.errors import TexrenderError, UsageError
from texrender.scene.model import MAX_SAMPLES, SHADING_MODES
from texrender_cli.diff import diff_command
from texrender_cli.envmap import envmap_group
from texrender_cli.golden_cmd import golden_group
from texrender_cli.synth import synth_command
from texrender_cli.sweep import sweep_command


class _DefaultGroup(click.Group):
    """A group whose unknown first word is a scene file for the ``render`` command."""

    default_command = "render"

    def parse_args(self, ctx, args):
        if args and args[0] not in self.commands and args[0] not in ("--help", "-h",
                                                                      "--version"):
            args = [self.default_command] + list(args)
        elif not args:
            args = [self.default_command]
        return super().parse_args(ctx, args)


def _fail(err: TexrenderError | Exception) -> None:
    code = getattr(err, "exit_code", 1)
    click.echo(f"texrender: error: {err}", err=True)
    sys.exit(code)


def _parse_size(text: str | None):
    if text is None:
        return None
    try:
        w, h = text.lower().split("x")
        w, h = int(w), int(h)
        if w < 1 or h < 1:
            raise ValueError
    except ValueError:
        raise UsageError(f"--size: expected WIDTHxHEIGHT such as 1280x720, got {text!r}")
    return w, h


def _overrides(sets, size, samples, shading=None) -> list:
    overrides = list(sets)
    if size is not None:
        overrides += [f"render.width={size[0]}", f"render.height={size[1]}"]
    if samples is not None:
        overrides.append(f"render.samples={samples}")
    if shading is not None:
        overrides.append(f'render.shading="{shading}"')
    return overrides


_SHADING_HELP = ("Where shading runs: once per pixel and triangle (pixel), at every covered "
                 "sample (sample: converges to the exact image), or per sample only where "
                 "neighbouring pixels differ (adaptive). Sets render.shading.")


@click.group(cls=_DefaultGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="texrender")
def cli():
    """texrender: an offline texture-mapping renderer.

    \b
    texrender scene.toml -o out.exr            render (EXR with AOV layers)
    texrender scene.toml -o out.png            render to PNG (+ out.<aov>.png)
    texrender plan scene.toml                  show which passes and buffers a render needs
    texrender diff ref.exr test.exr            compare two images, per AOV layer
    texrender golden update [scenes...]        regenerate golden/ references
    texrender envmap convert in.exr -o out.exr --to cube    convert environment maps
    texrender synth sample.png -o out.png --size 512x512     grow a texture (Efros-Leung)
    texrender sweep scene.toml --preset shadows -o report/   accuracy against time
    """


@cli.command("render")
@click.argument("scenes", nargs=-1, type=click.Path(path_type=Path), required=True)
@click.option("-o", "--output", "outputs", multiple=True, default=("{stem}.exr",),
              show_default=True,
              help="Output file (.exr or .png); repeat for several. '{stem}' is the scene "
                   "file's name without extension.")
@click.option("--aov", "aovs", multiple=True, metavar="NAME",
              help="Add an AOV output (depth, normal, uv, albedo); repeatable.")
@click.option("--size", metavar="WxH", help="Override the image size, e.g. 1280x720.")
@click.option("--samples", type=click.IntRange(1, MAX_SAMPLES),
              help="Anti-aliasing samples per pixel.")
@click.option("--shading", type=click.Choice(SHADING_MODES), help=_SHADING_HELP)
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Override a scene key with a TOML value: --set lights[0].intensity=5")
@click.option("--stats", is_flag=True, help="Print per-pass times and counts as JSON.")
@click.option("--threads", type=click.IntRange(1, None),
              help="Worker threads per render (default: all cores, shared out by --jobs).")
@click.option("--float", "full_float", is_flag=True, help="Write 32-bit float EXR (default half).")
@click.option("--skip-existing", is_flag=True,
              help="Skip scenes whose outputs all exist and are newer than the scene file and "
                   "every file it references (textures, meshes, environment).")
@click.option("-j", "--jobs", "jobs_n", type=click.IntRange(1, None), default=1,
              show_default=True, help="Render this many scenes at once, in separate processes.")
@click.option("--scheduler", metavar="ADDRESS",
              help="Render on a Dask distributed cluster, e.g. tcp://host:8786 (needs "
                   "pip install 'texrender[dask]').")
@click.option("--progress/--no-progress", "progress_lines", default=None,
              help="Pass-by-pass progress on stderr (default: only on a terminal); off a "
                   "terminal it is one line per pass.")
@click.option("-q", "--quiet", is_flag=True, help="No progress or warnings on stderr.")
def render_command(scenes, outputs, aovs, size, samples, shading, sets, stats, threads,
                   full_float, skip_existing, jobs_n, scheduler, progress_lines, quiet):
    """Render SCENES (TOML files) to images.

    \b
    Exit codes: 0 every scene rendered (or skipped as up to date); 2 a scene or usage error
    (the message names the file and the key path); 1 a render failure; 130 interrupted
    (Ctrl-C), 143 terminated (SIGTERM). A batch renders every scene it can, then lists
    every failure and exits with the largest failure's code.
    """
    from texrender import batch

    with batch.terminate_on_sigterm():
        try:
            _render_batch(batch, scenes, outputs, aovs, size, samples, shading, sets, stats,
                          threads, full_float, skip_existing, jobs_n, scheduler,
                          progress_lines, quiet)
        except KeyboardInterrupt as err:  # Ctrl-C or SIGTERM: temp files are already gone
            click.echo("\r\x1b[K" if sys.stderr.isatty() else "", err=True, nl=False)
            what = "terminated" if isinstance(err, batch.Terminated) else "interrupted"
            click.echo(f"texrender: {what}; outputs written so far are complete, nothing "
                       "partial was left", err=True)
            sys.exit(batch.interrupt_exit_code(err))


def _render_batch(batch, scenes, outputs, aovs, size, samples, shading, sets, stats, threads,
                  full_float, skip_existing, jobs_n, scheduler, progress_lines, quiet):
    try:
        size_wh = _parse_size(size)
        overrides = tuple(_overrides(sets, size_wh, samples, shading))
        options = batch.BatchOptions(overrides=overrides,
                                     aovs=tuple(aovs), threads=threads, half=not full_float,
                                     skip_existing=skip_existing)
        api.check_aov_names(aovs)
        jobs = batch.make_jobs(scenes, outputs)  # every output checked before any render
    except TexrenderError as err:
        _fail(err)
    many = len(jobs) > 1
    parallel = jobs_n > 1 or scheduler is not None
    tty = sys.stderr.isatty()
    live = not quiet and (tty if progress_lines is None else progress_lines)

    def prefix(i):
        return f"[{i + 1}/{len(jobs)}] " if many else ""

    def on_event(kind, i, job, payload):
        name = job.scene.name
        if kind == "pass" and live:
            if tty:  # one status line: which scene of the batch, which pass
                click.echo(f"\r\x1b[K{prefix(i)}{name}: {payload}...", err=True, nl=False)
            else:
                click.echo(f"texrender: {prefix(i)}{name}: {payload}", err=True)
        elif kind == "compile" and not quiet:
            what, detail = payload
            if what == "start":
                _clear_line(live and tty)
                click.echo(f"texrender: {prefix(i)}{name}: compiling kernels for this CPU, once "
                           f"(later renders load them from the cache): {'; '.join(detail)}",
                           err=True)
            elif live and tty:  # a live status line: functions compiled so far, seconds
                count, seconds, function = detail
                click.echo(f"\r\x1b[K{prefix(i)}{name}: compiling kernels: {count} functions, "
                           f"{seconds:.0f} s ({function})", err=True, nl=False)
        elif kind == "warning" and not quiet:
            _clear_line(live and tty)
            click.echo(f"texrender: warning: {job.scene}: {payload}", err=True)
        elif kind == "done":
            _report_done(payload, prefix(i), many, quiet, live and tty, stats, parallel)

    try:
        report = batch.run_batch(jobs, options, workers=jobs_n, scheduler=scheduler,
                                 on_event=on_event)
    except TexrenderError as err:
        _fail(err)
    failures = report.failures
    if not many:
        if failures:
            click.echo(f"texrender: error: {failures[0].error}", err=True)
            sys.exit(failures[0].exit_code)
        return
    if not quiet:
        click.echo(f"texrender: {len(report.rendered)} rendered, {len(report.skipped)} "
                   f"skipped (up to date), {len(failures)} failed, of {len(jobs)} scene(s)",
                   err=True)
    if failures:
        click.echo(f"texrender: {len(failures)} of {len(jobs)} scene(s) failed:", err=True)
        for r in failures:
            where = "" if r.error.startswith(str(r.scene)) else f"{r.scene}: "
            click.echo(f"  {where}{r.error}", err=True)
        sys.exit(report.exit_code)


def _clear_line(on: bool) -> None:
    if on:
        click.echo("\r\x1b[K", err=True, nl=False)


def _report_done(result, prefix: str, many: bool, quiet: bool, status_line: bool, stats: bool,
                 parallel: bool) -> None:
    _clear_line(status_line)
    name = result.scene.name
    if parallel and not quiet:  # warnings of other processes arrive with their result
        for w in result.warnings:
            click.echo(f"texrender: warning: {result.scene}: {w}", err=True)
    if result.status == "failed":
        if many:
            click.echo(f"texrender: {prefix}{name}: error: {result.error}", err=True)
        return
    if not quiet:
        compiled = (result.stats or {}).get("compile", {})
        if compiled.get("seconds", 0.0) >= 0.5:
            worker = compiled.get("worker")  # the shading variant, in a second process
            beside = (f", and {worker['variant']} in a second process meanwhile, in "
                      f"{worker['seconds']:.1f} s" if worker and worker["ok"] else "")
            click.echo(f"texrender: {prefix}{name}: compiled {compiled['functions']} kernel "
                       f"functions in {compiled['seconds']:.1f} s{beside} (cached for later "
                       "renders)", err=True)
        if result.status == "skipped":
            click.echo(f"texrender: {prefix}{name}: skipped, outputs are up to date", err=True)
        else:
            for path in result.outputs:
                click.echo(f"wrote {path}", err=True)
            if many:
                click.echo(f"texrender: {prefix}{name}: rendered in {result.seconds:.1f} s",
                           err=True)
    if stats and result.stats is not None:
        click.echo(json.dumps({"scene": str(result.scene), **result.stats}))


@cli.command("plan")
@click.argument("scene_path", type=click.Path(path_type=Path))
@click.option("--aov", "aovs", multiple=True, metavar="NAME", help="Add an AOV output.")
@click.option("--size", metavar="WxH", help="Override the image size.")
@click.option("--samples", type=click.IntRange(1, MAX_SAMPLES),
              help="Anti-aliasing samples per pixel.")
@click.option("--shading", type=click.Choice(SHADING_MODES), help=_SHADING_HELP)
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a scene key.")
@click.option("--json", "as_json", is_flag=True, help="Print the plan as JSON.")
def plan_command(scene_path, aovs, size, samples, shading, sets, as_json):
    """Show which passes, textures and buffers rendering SCENE_PATH needs."""
    try:
        scene = api.load_scene(scene_path, _overrides(sets, _parse_size(size), samples, shading))
        if aovs:
            scene = api.with_aovs(scene, aovs)
        p = api.plan(scene)
    except TexrenderError as err:
        _fail(err)
    click.echo(p.to_json() if as_json else p.describe())


@cli.command("compile")
@click.argument("scenes", nargs=-1, type=click.Path(path_type=Path))
@click.option("--all", "all_scenes", is_flag=True,
              help="Every example scene of the source checkout (scenes/*.toml).")
def compile_command(scenes, all_scenes):
    """Compile the kernels SCENES use, once per machine, before any render needs them.

    For CI images and containers: later renders of these scenes (and of any scene with the
    same feature set) load the kernels from the cache instead of compiling them.
    """
    scenes = list(scenes)
    if all_scenes:
        examples = Path(api.__file__).resolve().parents[1] / "scenes"
        found = sorted(examples.glob("*.toml"))
        if not found:
            _fail(UsageError(f"--all: no example scenes in {examples} (it needs a source "
                             "checkout); name the scene files instead"))
        scenes += found
    if not scenes:
        _fail(UsageError("name the scene files to compile for, or give --all"))

    def report(r):
        if r.by_worker:
            click.echo(f"texrender: {r.scene}: compiled {'; '.join(r.by_worker)} in a second "
                       "process", err=True)
        if r.compiled:
            click.echo(f"texrender: {r.scene}: compiled {'; '.join(r.compiled)} "
                       f"({r.functions} functions) in {r.seconds:.1f} s", err=True)
        elif r.functions:  # its groups were compiled meanwhile, but it has kernels of its own
            click.echo(f"texrender: {r.scene}: compiled {r.functions} functions of its own in "
                       f"{r.seconds:.1f} s", err=True)
        elif not r.by_worker:
            click.echo(f"texrender: {r.scene}: already compiled on this machine", err=True)

    click.echo("texrender: compiling kernels for this CPU, once per scene feature set",
               err=True)
    t0 = time.perf_counter()
    try:
        reports = api.compile_kernels(scenes, on_scene=report)
    except TexrenderError as err:
        _fail(err)
    total = time.perf_counter() - t0  # wall time: the variants compile in two processes
    groups = {g for r in reports for g in r.compiled + r.by_worker}
    click.echo(f"texrender: {len(groups)} kernel group(s) compiled in {total:.1f} s for "
               f"{len(reports)} scene(s)", err=True)


cli.add_command(diff_command)
cli.add_command(golden_group)
cli.add_command(envmap_group)
cli.add_command(synth_command)
cli.add_command(sweep_command)


def main():
    cli(prog_name="texrender")
