"""Batch rendering: many scenes in one call, nothing lost when some of them fail.

    from texrender.batch import BatchOptions, make_jobs, run_batch

    jobs = make_jobs(["scenes/a.toml", "scenes/b.toml"], ["out/{stem}.exr"])
    report = run_batch(jobs, BatchOptions(overrides=("render.samples=1",), skip_existing=True),
                       workers=2)                 # or scheduler="tcp://host:8786" (Dask)
    report.exit_code                             # 0, or the largest failure's exit code
    [(r.scene, r.error) for r in report.failures]

Every scene is an independent :class:`Job`; :func:`render_job` renders one and never raises
for bad input or a failed render: the failure becomes a :class:`JobResult` with the message
(naming the file and the key path) and the exit code the command line uses. Three ways to run
the jobs, with the same results:

- serially in this process (``workers=1``): the kernels compile (or load from the cache) once;
- in ``workers`` processes on this machine (``concurrent.futures`` with the *spawn* start
  method: numba's OpenMP runtime is not fork-safe); each renders with
  ``max(1, cores // workers)`` threads unless ``threads`` is given;
- on a Dask distributed cluster (``scheduler="tcp://host:port"``, the optional extra
  ``pip install 'texrender[dask]'``). Workers need texrender installed and must see the
  scene, asset and output paths at the same absolute paths (a shared file system).

``skip_existing`` skips a scene whose outputs all exist and are newer than the scene file and
every file it references (textures, synthesis samples, meshes, the environment map). It
compares modification times only: a changed ``--set`` does not make an output stale.

Interrupts: SIGINT raises ``KeyboardInterrupt`` as usual, and :func:`terminate_on_sigterm`
turns SIGTERM into :class:`Terminated` (a ``KeyboardInterrupt``), so the writers' temporary
files are removed the same way on both; parallel workers are sent SIGTERM and clean up too.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
from concurrent.futures.process import BrokenProcessPool
import os
import signal
import threading
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

from texrender.errors import RenderError, TexrenderError, UsageError

FACE_NAMES = ("px", "nx", "py", "ny", "pz", "nz")  # an environment path's {face}

RENDERED, SKIPPED, FAILED = "rendered", "skipped", "failed"


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: handled like Ctrl-C (temporary files removed), exit code 143."""

    exit_code = 143

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__(f"terminated by signal {signum}")
        self.signum = signum


def interrupt_exit_code(err: BaseException) -> int:
    """130 for Ctrl-C (SIGINT), 143 for SIGTERM: 128 + the signal number, as shells report."""
    return getattr(err, "exit_code", 128 + signal.SIGINT)


def _raise_terminated(signum, frame):
    raise Terminated(signum)


@contextmanager
def terminate_on_sigterm():
    """Within the block, SIGTERM raises :class:`Terminated` in the main thread (a no-op
    outside the main thread, where Python cannot install handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@dataclass(frozen=True)
class BatchOptions:
    """What every job of a batch shares (picklable: it travels to worker processes)."""

    overrides: tuple = ()           # "key=value" strings or (key, value) pairs, as load_scene
    aovs: tuple[str, ...] = ()      # extra AOVs (api.with_aovs)
    threads: int | None = None      # per render; None: all cores (serial) or cores // workers
    half: bool = True               # half-float EXR
    skip_existing: bool = False


@dataclass(frozen=True)
class Job:
    scene: Path                     # absolute
    outputs: tuple[Path, ...]       # absolute


@dataclass
class JobResult:
    scene: Path
    status: str                     # RENDERED, SKIPPED or FAILED
    outputs: tuple[Path, ...] = ()  # files written (PNG AOVs and light-depth files included)
    error: str | None = None        # the message, naming the file and the key path
    exit_code: int = 0              # 2 scene or usage error, 1 render failure
    stats: dict | None = None
    warnings: tuple[str, ...] = ()
    seconds: float = 0.0


@dataclass
class BatchReport:
    results: list[JobResult] = field(default_factory=list)

    def _with(self, status: str) -> list[JobResult]:
        return [r for r in self.results if r.status == status]

    @property
    def rendered(self) -> list[JobResult]:
        return self._with(RENDERED)

    @property
    def skipped(self) -> list[JobResult]:
        return self._with(SKIPPED)

    @property
    def failures(self) -> list[JobResult]:
        return self._with(FAILED)

    @property
    def exit_code(self) -> int:
        return max((r.exit_code for r in self.failures), default=0)


# ------------------------------------------------------------------------------------ jobs

def make_jobs(scenes: Iterable, templates: Sequence[str] = ("{stem}.exr",)) -> list[Job]:
    """One job per scene file; ``templates`` name the outputs, ``{stem}`` being the scene
    file's name without extension (required when there are several scenes).

    Every output is checked here, before anything renders: a known extension, a directory
    that exists (it is created) and is writable, and no two scenes writing the same file.
    Raises UsageError.
    """
    from texrender.output import check_writable

    scenes = [Path(s) for s in scenes]
    if not scenes:
        raise UsageError("no scene files given")
    many = len(scenes) > 1
    jobs: list[Job] = []
    owner: dict[Path, Path] = {}
    for scene in scenes:
        outputs = []
        for t in templates:
            if many and "{stem}" not in t:
                raise UsageError(f"-o {t!r}: rendering several scenes needs '{{stem}}' in the "
                                 "output name, e.g. -o 'out/{stem}.exr'")
            try:
                name = t.format(stem=scene.stem)
            except (KeyError, IndexError, ValueError) as err:
                raise UsageError(f"-o {t!r}: bad output template ({err}); the only field is "
                                 "{stem}") from None
            path = Path(os.path.abspath(name))
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise UsageError(f"cannot create the directory of {path}: "
                                 f"{err.strerror or err}") from None
            check_writable(path)
            if path in owner and owner[path] != scene:
                raise UsageError(f"{owner[path]} and {scene} would both write {path}; use "
                                 "an output name that tells them apart")
            owner[path] = scene
            outputs.append(path)
        jobs.append(Job(Path(os.path.abspath(scene)), tuple(outputs)))
    return jobs


def referenced_files(scene) -> list[Path]:
    """The files a loaded scene reads besides itself: texture images, synthesis samples,
    mesh files and the environment map (every face of a ``{face}`` cube)."""
    files: list[Path] = []
    for texture in scene.textures.values():
        if texture.file is not None:
            files.append(texture.file)
        if texture.synth is not None and texture.synth.sample is not None:
            files.append(texture.synth.sample)
    for obj in scene.objects:
        if obj.file is not None:
            files.append(obj.file)
    env = scene.environment
    if env is not None and env.file is not None:
        text = str(env.file)
        if "{face}" in text:
            files.extend(Path(text.replace("{face}", f)) for f in FACE_NAMES)
        else:
            files.append(env.file)
    return list(dict.fromkeys(files))


def up_to_date(job: Job, scene) -> bool:
    """Whether every output of ``job`` exists and is newer than the scene file and every file
    it references (a missing referenced file makes the outputs stale)."""
    try:
        oldest_output = min(p.stat().st_mtime_ns for p in job.outputs)
    except OSError:
        return False
    for source in [job.scene, *referenced_files(scene)]:
        try:
            if source.stat().st_mtime_ns >= oldest_output:
                return False
        except OSError:
            return False
    return True


def _failure(job: Job, err: BaseException, t0: float) -> JobResult:
    if not isinstance(err, TexrenderError):  # a bug, not bad input: say what it was
        err = RenderError(f"{job.scene}: render failed: {type(err).__name__}: {err}")
    return JobResult(job.scene, FAILED, error=str(err), exit_code=err.exit_code,
                     seconds=time.perf_counter() - t0)


def render_job(job: Job, options: BatchOptions = BatchOptions(),
               progress: Callable[[str], None] | None = None,
               warn: Callable[[str], None] | None = None,
               compiling: Callable[[str, object], None] | None = None) -> JobResult:
    """Load, plan, render and save one scene; a failure is returned, not raised.

    ``progress(pass_name)`` is called as each pass starts (and with "write"); ``warn(text)``
    with each plan warning before the render (they are also in ``JobResult.warnings``);
    ``compiling("start", labels)`` before a render whose kernels this machine has not
    compiled yet, then ``compiling("function", (count, seconds, name))`` as numba compiles.
    KeyboardInterrupt (and :class:`Terminated`) propagate after the writers cleaned up.
    """
    from texrender import api

    t0 = time.perf_counter()
    warnings: list[str] = []
    try:
        scene = api.load_scene(job.scene, list(options.overrides) or None)
        if options.aovs:
            scene = api.with_aovs(scene, options.aovs)
        if options.skip_existing and up_to_date(job, scene):
            return JobResult(job.scene, SKIPPED, seconds=time.perf_counter() - t0)
        plan = api.plan(scene)
        for w in plan.warnings:  # before rendering: a long render shows them up front
            warnings.append(w)
            if warn is not None:
                warn(w)
        on_compile = None
        if compiling is not None:
            todo = plan.kernels_to_compile()
            if todo:
                compiling("start", todo)
            on_compile = lambda *status: compiling("function", status)  # noqa: E731
        result = api.render(scene, threads=options.threads, progress=progress, plan=plan,
                            on_compile=on_compile)
        for w in result.warnings:  # the render's own (the plan's come first in the list)
            if w not in warnings:
                warnings.append(w)
                if warn is not None:
                    warn(w)
        if progress is not None:
            progress("write")
        written: list[Path] = []
        for out in job.outputs:
            written.extend(result.save(out, half=options.half))
    except Exception as err:
        failed = _failure(job, err, t0)
        failed.warnings = tuple(warnings)
        return failed
    return JobResult(job.scene, RENDERED, tuple(written), stats=result.stats,
                     warnings=tuple(warnings), seconds=time.perf_counter() - t0)


# --------------------------------------------------------------------------------- running

Event = Callable[..., None]
"""``on_event(kind, index, job, payload)``: kind "start" (payload None), "pass" (the pass
name; serial and process runs), "warning" (the text; serial runs only), "compile"
(serial runs only: ("start", kernel labels) before a render that compiles kernels, then
("function", (count, seconds, name)) as numba compiles each function) or "done" (the
JobResult). Process runs call it for "pass" from a thread of their own.
``index`` counts from 0 in the order of the jobs."""


def run_batch(jobs: Sequence[Job], options: BatchOptions = BatchOptions(), workers: int = 1,
              scheduler=None, on_event: Event | None = None) -> BatchReport:
    """Render every job, serially, in ``workers`` processes, or on the Dask cluster at
    ``scheduler`` (an address such as ``tcp://host:8786``, or a ``distributed.Client``).

    Results come back in the order of ``jobs`` whatever order they finish in. Raises
    UsageError for bad arguments or an unreachable scheduler, KeyboardInterrupt/Terminated
    when interrupted (parallel workers are stopped first).
    """
    jobs = list(jobs)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise UsageError(f"--jobs: expected a whole number >= 1, got {workers!r}")
    emit = on_event or (lambda *a: None)
    if scheduler is not None:
        results = _run_dask(jobs, options, scheduler, emit)
    elif workers == 1 or len(jobs) <= 1:
        results = _run_serial(jobs, options, emit)
    else:
        results = _run_processes(jobs, options, workers, emit)
    return BatchReport(results)


def _run_serial(jobs, options, emit) -> list[JobResult]:
    results = []
    for i, job in enumerate(jobs):
        emit("start", i, job, None)
        result = render_job(job, options,
                            progress=lambda name, _i=i, _j=job: emit("pass", _i, _j, name),
                            warn=lambda text, _i=i, _j=job: emit("warning", _i, _j, text),
                            compiling=lambda kind, what, _i=i, _j=job: emit(
                                "compile", _i, _j, (kind, what)))
        results.append(result)
        emit("done", i, job, result)
    return results


# Set in each worker process by _worker_init: whether a render is in progress, and where its
# progress goes (a queue the parent drains).
_busy = False
_progress_queue = None


def _worker_sigterm(signum, frame):
    if _busy:
        raise Terminated(signum)  # unwinds the render: the writers remove their temp files
    os._exit(128 + signum)        # idle: nothing to clean up


def _worker_init(progress_queue=None) -> None:
    global _progress_queue
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides; it sends SIGTERM
    signal.signal(signal.SIGTERM, _worker_sigterm)
    _progress_queue = progress_queue


def _worker_render(index: int, job: Job, options: BatchOptions) -> JobResult:
    global _busy
    queue = _progress_queue
    _busy = True
    try:
        return render_job(job, options, progress=None if queue is None else
                          (lambda name: queue.put((index, name))))
    except Terminated as err:
        os._exit(err.exit_code)  # the writers have removed their temporary files
    finally:
        _busy = False


def _drain(queue, jobs, emit, stop: threading.Event) -> None:
    """Turn the workers' progress messages into "pass" events (in a thread of the parent)."""
    import queue as queue_module

    while not stop.is_set():
        try:
            i, name = queue.get(timeout=0.1)
        except (queue_module.Empty, EOFError, OSError):
            continue
        emit("pass", i, jobs[i], name)


def threads_per_worker(workers: int, threads: int | None = None) -> int:
    """Threads each of ``workers`` parallel renders uses: ``threads`` when given, else the
    machine's cores shared out, at least 1."""
    if threads is not None:
        return threads
    return max(1, (os.cpu_count() or 1) // workers)


def _stop_workers(pool: cf.ProcessPoolExecutor) -> None:
    """SIGTERM every worker (they remove their temporary files), then wait for them."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for p in processes:
        if p.is_alive():
            p.terminate()  # SIGTERM
    deadline = time.monotonic() + 30.0
    for p in processes:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
    pool.shutdown(wait=False, cancel_futures=True)


def _run_processes(jobs, options, workers, emit) -> list[JobResult]:
    workers = min(workers, len(jobs))
    per_job = BatchOptions(options.overrides, options.aovs,
                           threads_per_worker(workers, options.threads), options.half,
                           options.skip_existing)
    context = multiprocessing.get_context("spawn")
    progress = context.Queue()
    stop = threading.Event()
    drain = threading.Thread(target=_drain, args=(progress, jobs, emit, stop), daemon=True)
    drain.start()
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=context,
                                  initializer=_worker_init, initargs=(progress,))
    results: list[JobResult | None] = [None] * len(jobs)
    try:
        futures = {}
        for i, job in enumerate(jobs):
            futures[pool.submit(_worker_render, i, job, per_job)] = i
            emit("start", i, job, None)
        for future in cf.as_completed(futures):
            i = futures[future]
            try:
                result = future.result()
            except BrokenProcessPool as err:
                result = _failure(jobs[i], RenderError(
                    f"{jobs[i].scene}: render failed: its worker process died ({err})"), 0.0)
            results[i] = result
            emit("done", i, jobs[i], result)
    except BaseException:
        _stop_workers(pool)
        raise
    finally:
        stop.set()
        drain.join()
    pool.shutdown(wait=True)
    progress.close()
    return results


def _run_dask(jobs, options, scheduler, emit) -> list[JobResult]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise UsageError("--scheduler needs Dask: pip install 'texrender[dask]' (the "
                         "dask[distributed] extra)") from None
    own = not isinstance(scheduler, Client)
    if own:
        try:
            client = Client(scheduler, timeout="10s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as err:
            raise UsageError(f"--scheduler {scheduler}: cannot reach the Dask scheduler: "
                             f"{err}") from None
    else:
        client = scheduler
    results: list[JobResult | None] = [None] * len(jobs)
    futures = []
    batch_id = uuid.uuid4().hex[:12]  # keys unique per batch: a reused client never hands
    try:                              # back an earlier batch's results
        for i, job in enumerate(jobs):
            futures.append(client.submit(render_job, job, options, pure=False,
                                         key=f"texrender-{batch_id}-{i}-{job.scene.stem}"))
            emit("start", i, job, None)
        index = {f.key: i for i, f in enumerate(futures)}
        for future in as_completed(futures, loop=client.loop):
            i = index[future.key]
            try:
                result = future.result()
            except Exception as err:  # the worker died or could not run the task
                result = _failure(jobs[i], RenderError(
                    f"{jobs[i].scene}: render failed on the Dask cluster: "
                    f"{type(err).__name__}: {err}"), 0.0)
            results[i] = result
            emit("done", i, jobs[i], result)
    except BaseException:
        for f in futures:
            f.cancel()
        raise
    finally:
        if own:
            client.close()
    return results
