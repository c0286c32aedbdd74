"""The reproduction report: ``reliefvalve figures`` regenerates every figure and REPORT.md.

The report is assembled from sections, one module of this package each
(:data:`SECTIONS`).  A section module exposes ``build(ctx) -> Section``: it computes
its results with the library, saves its figures through ``ctx.save_figure`` and
returns markdown plus a list of :class:`Verdict` rows (paper value, toolkit value,
reproduced / differs and the computed reason).  Nothing in the report is typed by
hand.  Files are written atomically (temporary file, then rename); files in the
output folder that the toolkit did not write are left alone.

Adding a section: write the module with its ``build(ctx)`` and add its name to
:data:`SECTIONS` (the order of the report).  Sections are built at once in worker
processes (:func:`build_sections`, ``--jobs``), so a section gets another's results from
``ctx.cache`` only when it declares them in a module-level ``NEEDS = {cache key: section}``
(it is then started after that section); results it computes itself it keeps in
``ctx.cache`` as before.  A section missing from :data:`LONGEST_FIRST` is started first.
"""
from __future__ import annotations

import contextlib
import gc
import importlib
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..errors import OutputError, ReliefValveError
from ..parameters import ValveParameters, resolve_params
from ..steady_state import resolve_flow
from ..units import to_lpm

__all__ = ["Context", "Section", "Verdict", "generate", "SECTIONS", "render_report", "check_outdir"]

SECTIONS = ["core", "frequency", "simulation", "design", "circuit", "circuit_dynamics", "calibration", "conclusions"]
"""Report sections in order; each is a module ``reliefvalve_lti.reproduction.<name>``."""


@dataclass
class Verdict:
    """One row of the reproduction summary.

    ``verdict`` is ``"reproduced"`` or ``"differs"``; ``reason`` explains a difference
    with numbers the toolkit computed."""

    item: str
    paper: str
    toolkit: str
    verdict: str
    reason: str = ""


@dataclass
class Section:
    key: str
    title: str
    body: str
    figures: list = field(default_factory=list)
    verdicts: list = field(default_factory=list)
    readme: str = ""
    """Short markdown (key findings with computed numbers) for the README's generated block."""


class Context:
    """What a section builder gets: parameters, flow, output folder, atomic writers,
    progress, and a cache shared between sections."""

    def __init__(self, outdir, params: ValveParameters | None = None, flow: float | None = None,
                 quiet: bool = False):
        self.outdir = os.fspath(outdir)
        self.params = resolve_params(params)
        self.flow = resolve_flow(self.params, flow)
        self.quiet = quiet or not sys.stderr.isatty()
        self.cache: dict[str, Any] = {}
        self.written: list[str] = []
        self.elapsed: float | None = None
        self.readme: str | None = None

    @property
    def is_table3(self) -> bool:
        return not self.params.differences()

    def summary(self) -> str:
        """One line saying what was written where, e.g. ``wrote REPORT.md and 23 figures (24 files) to
        figures/ in 41 s`` (what ``reliefvalve figures`` prints at the end)."""
        figures = sum(1 for n in self.written if n.lower().endswith((".png", ".svg", ".pdf")))
        others = [n for n in self.written if not n.lower().endswith((".png", ".svg", ".pdf"))]
        what = " and ".join(x for x in (", ".join(others), f"{figures} figure{'s' if figures != 1 else ''}"
                                        if figures else "") if x) or "nothing"
        line = f"wrote {what} ({len(self.written)} files) to {os.path.join(self.outdir, '')}"
        if self.elapsed is not None:
            line += f" in {self.elapsed:.0f} s"
        if self.readme is not None:
            line += f"; updated the summary block of {self.readme}"
        return line

    def path(self, name: str) -> str:
        return os.path.join(self.outdir, name)

    def save_figure(self, fig, name: str, dpi: int = 110) -> str:
        """Save a matplotlib figure atomically as ``name`` in the output folder; close it."""
        from ..export import atomic_path
        from ..plotting import close_figure, save_figure
        try:
            with atomic_path(self.path(name)) as tmp:
                save_figure(fig, tmp, dpi=dpi, format=os.path.splitext(name)[1].lstrip(".") or "png")
        finally:
            close_figure(fig)
        self.written.append(name)
        return name

    def write_text(self, name: str, text: str) -> str:
        from ..export import atomic_write_text
        atomic_write_text(self.path(name), text)
        self.written.append(name)
        return name

    def progress(self, iterable=None, desc: str = "", total: int | None = None):
        """A tqdm progress bar on stderr (quiet when not a terminal or with --quiet)."""
        from tqdm import tqdm  # text bar everywhere (tqdm.auto needs ipywidgets in notebooks)
        return tqdm(iterable, desc=desc, total=total, disable=self.quiet, leave=False, file=sys.stderr)


def _unlink(path):
    try:
        os.unlink(path)
    except OSError:
        pass


def check_outdir(outdir):
    """Create the output folder ``outdir``; a file in its place or a folder that cannot be written
    is an :class:`~reliefvalve_lti.errors.OutputError` before any work is done."""
    if not isinstance(outdir, (str, os.PathLike)):
        raise OutputError(f"--out: {outdir!r} is not a folder path (library: out=...)")
    outdir = os.fspath(outdir)
    if os.path.exists(outdir) and not os.path.isdir(outdir):
        raise OutputError(f"--out: {outdir!r} exists and is not a folder")
    try:
        os.makedirs(outdir, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out: folder {outdir!r} cannot be created: {exc.strerror or exc}") from None
    if not os.access(outdir, os.W_OK | os.X_OK):
        raise OutputError(f"--out: folder {outdir!r} is not writable")
    try:
        fd, tmp = tempfile.mkstemp(dir=outdir, prefix=".write-test-")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise OutputError(f"--out: folder {outdir!r} is not writable: {exc.strerror or exc}") from None


def _remove_stale_temporaries(outdir):
    """Remove temporary files an earlier, killed run of ours left (``.<name>.<random>.tmp*``)."""
    for entry in os.listdir(outdir):
        if entry.startswith(".") and ".tmp" in entry and (
                entry.endswith(".tmp") or entry.endswith(".tmp.png") or ".tmp." in entry):
            _unlink(os.path.join(outdir, entry))


def _load(name) -> Callable:
    return importlib.import_module(f"{__name__}.{name}").build


def _g(value):
    """A parameter value for the report (SI, 6 digits); an unset stroke stop is "none"."""
    return "none" if value is None else f"{value:.6g}"


def default_jobs() -> int:
    """Worker processes used by default: every core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _check_jobs(jobs):
    if jobs is None:
        return default_jobs()
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise ReliefValveError(f"--jobs: {jobs!r} is not a positive whole number of processes")
    return int(jobs)


def section_needs(name: str) -> dict[str, str]:
    """What section ``name`` reads from ``ctx.cache`` that another section computes:
    ``{cache key: section that computes it}`` (the module's ``NEEDS``, default none)."""
    return dict(getattr(importlib.import_module(f"{__name__}.{name}"), "NEEDS", {}))


def build_sections(ctx: Context, names: list[str], jobs: int | None = None) -> list[Section]:
    """Build the sections ``names`` (in :data:`SECTIONS` order) and return them in that order.

    With ``jobs`` > 1 (default: all cores) independent sections are built at once in
    ``jobs`` worker processes: each builds one section with its own :class:`Context`
    on the same folder, saves that section's figures, and hands back the section,
    the files it wrote and the cache entries a later section needs (its ``NEEDS``).
    A section that needs another's results is started when that one has finished,
    so every section computes from the same inputs as when built one after the other
    (``jobs=1``, in this process, sharing one cache) and the report is identical.
    """
    jobs = _check_jobs(jobs)
    if jobs == 1 or len(names) == 1:
        return _build_serial(ctx, names)
    return _build_parallel(ctx, names, min(jobs, len(names)))


def _build_serial(ctx, names):
    sections = []
    bar = ctx.progress(names, desc="report sections")
    for name in bar:
        if hasattr(bar, "set_postfix_str"):
            bar.set_postfix_str(name)
        sections.append(_load(name)(ctx))
    return sections


LONGEST_FIRST = ["design", "core", "calibration", "frequency", "simulation", "circuit", "circuit_dynamics",
                 "conclusions"]
"""Order in which the sections are handed to free workers: longest first (measured on 2 cores), so
that the short ones fill the gaps at the end, except that core comes early because the frequency
section needs its result; it changes no result.  A section not listed here is handed out first
(a new section is assumed long)."""


PRELOAD = ("control",)
"""Libraries the section modules import only when they run (python-control: the frequency, simulation,
circuit and conclusions sections), imported in the parent before it forks the workers so that
they do not each import them (a new section's lazily imported libraries can be added here)."""


_IN_TASK = False
"""In a worker: whether it is building a section (an interruption then unwinds it)."""


def _section_task(payload):
    """Worker side: build one section with its own context; return what the parent needs."""
    global _IN_TASK
    name, outdir, params, flow, given, wanted = payload
    _IN_TASK = True
    try:
        ctx = Context(outdir, params, flow, quiet=True)
        ctx.cache.update(given)
        section = _load(name)(ctx)
    finally:
        _IN_TASK = False
    return section, list(ctx.written), {k: ctx.cache[k] for k in wanted if k in ctx.cache}


GC_THRESHOLD = (100_000, 50, 100)
"""Garbage-collector thresholds while the report is built (:func:`gc.set_threshold`; Python's
default is ``(700, 10, 10)``).  Drawing 25 figures makes millions of short-lived objects, and with
the default the collector ran often enough to take about 5 % of the report's CPU time, mostly
scanning the long-lived objects of the imported libraries; the cycles the figures leave are still
collected, in fewer and larger passes.  The previous thresholds are restored afterwards."""


@contextlib.contextmanager
def _report_settings():
    """While the report is built (and in the workers forked meanwhile): :data:`GC_THRESHOLD` and
    BLAS on one thread (:func:`_worker_init`); the previous settings are restored afterwards."""
    from threadpoolctl import threadpool_limits
    before = gc.get_threshold()
    gc.set_threshold(*GC_THRESHOLD)
    try:
        with threadpool_limits(1, user_api="blas"):
            yield
    finally:
        gc.set_threshold(*before)


_WORKER_SETTINGS = None
"""In a worker: :func:`_report_settings`, entered for the worker's life."""


def _worker_init():
    """In each worker: BLAS on one thread and the report's collector thresholds (as set by
    :func:`_report_settings` in the parent, which a forked worker inherits and a spawned one
    does not); SIGTERM and SIGINT unwind a running section like Ctrl-C (``atomic_path`` then
    removes its temporary file); an idle worker just ends.

    The workers already use every core and the report's matrices are small: a BLAS call that
    woke OpenBLAS's threads left them spinning for a while on a core the other worker needs
    (about 2 % of the report's CPU time)."""
    import signal
    global _WORKER_SETTINGS
    _WORKER_SETTINGS = _report_settings()     # also with the spawn start method
    _WORKER_SETTINGS.__enter__()

    def handler(signum, frame):
        if _IN_TASK:
            raise KeyboardInterrupt
        os._exit(128 + signum)
    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def _worker_context(names):
    """``fork`` where the platform has it (Linux), after importing here the section modules (and
    with them the toolkit's modules they use), so that the workers start with them instead of
    importing them each (whole report on 2 cores, measured on a loaded machine: 46 s of CPU time
    against 54 s with ``spawn``); ``spawn`` elsewhere, and also when this process has
    already started numba's parallel threads (a session that simulated before), which a forked
    child must not inherit."""
    import multiprocessing
    numba_parallel = sys.modules.get("numba.np.ufunc.parallel")
    if (sys.platform != "linux" or "fork" not in multiprocessing.get_all_start_methods()
            or getattr(numba_parallel, "_is_initialized", False)):
        return multiprocessing.get_context("spawn")
    for name in names:
        importlib.import_module(f"{__name__}.{name}")
    from ..plotting import preload
    preload()                                  # pyplot: every section draws
    for name in PRELOAD:
        importlib.import_module(name)
    return multiprocessing.get_context("fork")


def _build_parallel(ctx, names, jobs):
    import concurrent.futures as cf
    needs = {n: {k: src for k, src in section_needs(n).items() if src in names} for n in names}
    wanted = {n: sorted({k for m in names for k, src in needs[m].items() if src == n}) for n in names}
    order = sorted(names, key=lambda n: LONGEST_FIRST.index(n) if n in LONGEST_FIRST else -1)
    done: dict[str, tuple] = {}
    running: dict = {}
    bar = ctx.progress(desc="report sections", total=len(names))
    pool = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=_worker_context(names),
                                  initializer=_worker_init)
    try:
        while len(done) < len(names):
            # a section is handed out when a worker is free (not queued in advance), so that the
            # next one is always the first of `order` whose inputs are ready at that moment
            ready = [n for n in order if n not in done and n not in running.values()
                     and all(src in done for src in needs[n].values())]
            for n in ready[:jobs - len(running)]:
                given = {k: ctx.cache[k] for k in needs[n] if k in ctx.cache}
                payload = (n, ctx.outdir, ctx.params, ctx.flow, given, wanted[n])
                running[pool.submit(_section_task, payload)] = n
            if hasattr(bar, "set_postfix_str"):
                bar.set_postfix_str(", ".join(sorted(running.values(), key=SECTIONS.index)))
            finished, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
            for fut in finished:
                n = running.pop(fut)
                section, written, shared = fut.result()
                ctx.cache.update(shared)
                done[n] = (section, written)
                bar.update(1)
    except BaseException:
        _stop_workers(pool, ctx.outdir)
        raise
    finally:
        bar.close()
        pool.shutdown(wait=True, cancel_futures=True)
    for n in names:  # the files in the order a serial run writes them
        ctx.written.extend(done[n][1])
    return [done[n][0] for n in names]


def _stop_workers(pool, outdir, grace=2.0):
    """Cancel the sections not started and interrupt the running ones: each unwinds (removing its
    temporary file) within ``grace`` [s] or is killed; then no worker runs and the temporaries
    of killed ones are removed, so the folder holds complete files only."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + grace
    for p in procs:
        p.join(timeout=max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():  # inside compiled code or waiting for its threads: stop it now
            p.kill()
            p.join()
    _remove_stale_temporaries(outdir)


def render_report(ctx: Context, sections: list[Section], elapsed: float) -> str:
    """REPORT.md from the sections: a summary table of verdicts, then each section."""
    from .. import __version__
    lines = ["# Reproduction report", "",
             f"Generated by `reliefvalve figures` (reliefvalve_lti {__version__}) in {elapsed:.0f} s. "
             "Every number below is computed by the toolkit; paper values are quoted with their table, "
             "equation or figure.", ""]
    diffs = ctx.params.differences()
    if diffs:
        lines.append("**Parameter set differs from Table 3:** " + ", ".join(
            f"`{k}` = {_g(v[0])} (Table 3: {_g(v[1])})" for k, v in diffs.items()) + " (SI).")
    else:
        lines.append("Parameters: exactly Table 3 of the paper.")
    lines += [f"Operating flow: {to_lpm(ctx.flow):.4g} L/min.", "", "## Summary", "",
              "| result | paper | toolkit | verdict | reason |", "|---|---|---|---|---|"]
    for s in sections:
        for v in s.verdicts:
            lines.append(f"| {v.item} | {v.paper} | {v.toolkit} | **{v.verdict}** | {v.reason} |")
    lines.append("")
    for s in sections:
        lines += [f"## {s.title}", "", s.body.strip(), ""]
    return "\n".join(lines) + "\n"


def generate(outdir="figures", params: ValveParameters | None = None, flow: float | None = None,
             quiet: bool = False, only: list[str] | None = None, readme=None, jobs: int | None = None) -> Context:
    """Regenerate every figure and ``REPORT.md`` in ``outdir``.

    Parameters
    ----------
    outdir : path
        Output folder; created if missing.  Existing files the toolkit does not
        write are left alone.
    params : ValveParameters, optional
        Default Table 3.
    flow : float, optional
        Operating flow [m^3/s]; default the valve's rated flow (90 L/min for Table 3).
    quiet : bool
        No progress bar (there is none either when stderr is not a terminal).  The function
        prints nothing else: ``ctx.summary()`` is the one line ``reliefvalve figures`` prints
        at the end.
    only : list of str, optional
        Build only these sections (REPORT.md then holds only them).
    readme : path, optional
        A README whose generated block (see :mod:`.readme`) is rewritten with the summary.
    jobs : int, optional
        Worker processes building sections at once (default: all cores; 1 builds them one
        after the other in this process).  The report is the same whatever the number; with
        workers, ``ctx.cache`` of the result holds ``"sections"`` and the results sections
        share (their ``NEEDS``), with ``jobs=1`` everything the sections cached.

    Returns
    -------
    Context
        With ``.written`` the files written, ``.elapsed`` the seconds taken and
        ``.summary()`` the one-line account of what was written where.
    """
    from ..steady_state import operating_point
    params = resolve_params(params)
    flow = resolve_flow(params, flow)
    jobs = _check_jobs(jobs)
    operating_point(params, flow=flow).require_main_open("the reproduction report")   # before anything is written
    unknown = set(only or []) - set(SECTIONS)
    if unknown:
        raise OutputError(f"--only: unknown section(s) {sorted(unknown)}; known: {', '.join(SECTIONS)}")
    if readme is not None:
        from .readme import read_readme
        read_readme(readme)
    check_outdir(outdir)
    _remove_stale_temporaries(outdir)
    ctx = Context(outdir, params, flow, quiet)
    names = SECTIONS if not only else [n for n in SECTIONS if n in only]
    t0 = time.perf_counter()
    with _report_settings():
        sections = build_sections(ctx, names, jobs=jobs)
    ctx.cache["sections"] = sections
    ctx.write_text("REPORT.md", render_report(ctx, sections, time.perf_counter() - t0))
    if readme is not None:
        from .readme import update_readme
        rel = os.path.relpath(os.path.abspath(ctx.outdir), os.path.dirname(os.path.abspath(readme)))
        update_readme(readme, sections, rel.replace(os.sep, "/"))
        ctx.readme = os.fspath(readme)
    ctx.elapsed = time.perf_counter() - t0
    return ctx
