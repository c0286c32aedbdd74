"""Running studies in parallel: local cores or a Dask cluster, with resumable results files.

Every study of the design-exploration part (sweeps, stability maps, Monte Carlo)
is split into *tasks* of a fixed size (a chunk of design points); each task is a
pure function of a picklable payload and returns a dict of NumPy arrays.  This
module runs the tasks and collects their results in task order.

Where the tasks run
-------------------
``executor=None`` (default)
    all local cores, threads: ``ThreadPoolExecutor(os.cpu_count())``.  The tasks are
    vectorised NumPy (bisection, lambdified expressions, stacked LAPACK ``geev``);
    threads start at once and share the compiled expressions, where a new worker
    process pays about 1.5 s for the symbolic derivation.  The compiled nonlinear
    simulator uses every core by itself (tasks take turns, see
    :mod:`reliefvalve_lti.batch`).
``executor="threads"`` / ``"processes"`` / ``"serial"``
    threads, a process pool kept for the session (``spawn``; each worker imports the
    toolkit once, the first study pays about 1-2 s for it), or the calling thread.
    (NumPy's stacked ``eigvals`` holds the GIL, so threads overlap only the rest of a
    linear task; but for a 100 x 100 linear map a warm process pool was still slower
    than threads on the 2-core development machine, 0.14 s against 0.09 s, because of
    the inter-process transfers.  Processes pay off for heavier tasks.)
``executor=<concurrent.futures.Executor>``
    any executor you own (it is not shut down).
``client=<dask.distributed.Client>`` (or ``executor=client``)
    the tasks are submitted to the Dask cluster (``client.get_executor()``).

Results are identical whichever runs them: the chunking is fixed by the study, not
by the number of workers, and every task is deterministic, so each point is
computed from the same inputs by the same code.

Resumable results files
-----------------------
With ``results_file=PATH`` each finished task is appended to ``PATH`` as one JSON
line (floats written with ``repr``, which round-trips exactly) and flushed to disk
(``fsync``) at once.  The first line holds a fingerprint of the study; a re-run of
the same study skips the tasks already in the file (an interrupted run, e.g. with
Ctrl-C, resumes where it stopped), a different study refuses the file.  A line
left incomplete by an interruption is discarded.  One results file must not be
shared by runs that go on at the same time.
"""
from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import os
import sys
from typing import Any, Callable, Sequence

import numpy as np

from .errors import ReliefValveError

__all__ = ["run_tasks", "resolve_executor", "ResultsFile", "chunk_slices", "EXECUTORS",
           "study_fingerprint"]

EXECUTORS = ("threads", "processes", "serial")
"""Names accepted by ``executor=`` besides an executor object or a Dask client."""

_FORMAT = "reliefvalve_lti results v1"


def chunk_slices(n: int, chunk_size: int) -> list[slice]:
    """Fixed chunks ``[0, c), [c, 2c), ...`` of ``n`` points (independent of the workers)."""
    if chunk_size < 1:
        raise ReliefValveError(f"chunk_size: {chunk_size!r} must be a positive integer")
    return [slice(i, min(i + chunk_size, n)) for i in range(0, n, chunk_size)]


def _is_dask_client(obj) -> bool:
    mod = sys.modules.get("distributed")
    return mod is not None and isinstance(obj, mod.Client)


def resolve_executor(executor=None, client=None, max_workers: int | None = None):
    """Turn the ``executor=`` / ``client=`` arguments into ``(executor or None, owned, label)``.

    ``None`` as the returned executor means: run serially in the calling thread.
    ``owned`` tells whether the caller must shut it down.
    """
    if client is not None and executor is not None:
        raise ReliefValveError("executor: give either executor= or client=, not both")
    if client is None and _is_dask_client(executor):
        client, executor = executor, None
    if client is not None:
        if not _is_dask_client(client):
            raise ReliefValveError(f"client: expected a dask.distributed.Client, got {type(client).__name__}")
        return client.get_executor(pure=False), False, f"dask ({client.scheduler.address})"
    if isinstance(executor, cf.Executor):
        return executor, False, type(executor).__name__
    name = "threads" if executor is None else executor
    if not isinstance(name, str) or name not in EXECUTORS:
        raise ReliefValveError(
            f"executor: {executor!r} is not one of {', '.join(EXECUTORS)}, a concurrent.futures.Executor "
            f"or a dask.distributed.Client")
    n = max_workers or os.cpu_count() or 1
    if name == "serial":
        return None, False, "serial"
    if name == "threads":
        return cf.ThreadPoolExecutor(max_workers=n, thread_name_prefix="reliefvalve"), True, f"{n} threads"
    return _shared_process_pool(n), False, f"{n} processes"


_POOLS: dict = {}


def _shared_process_pool(n: int) -> cf.ProcessPoolExecutor:
    """A process pool kept for the whole session (``spawn``), so that the workers import
    the toolkit and compile its expressions once, not at every study."""
    pool = _POOLS.get(n)
    if pool is None or getattr(pool, "_broken", False) or getattr(pool, "_shutdown_thread", False):
        import atexit
        import multiprocessing
        pool = cf.ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"))
        _POOLS[n] = pool
        if len(_POOLS) == 1:
            atexit.register(_shutdown_pools)
    return pool


def _shutdown_pools():
    for pool in _POOLS.values():
        pool.shutdown(wait=False, cancel_futures=True)
    _POOLS.clear()


def study_fingerprint(study: Any) -> str:
    """SHA-256 of the canonical JSON of a study description."""
    text = json.dumps(_plain(study), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _plain(obj):
    """JSON-able copy of a study description (arrays as lists of exact floats)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return repr(obj)
    return obj


def _encode(result: dict) -> dict:
    out = {}
    for k, v in result.items():
        a = np.asarray(v)
        if a.dtype.kind not in "biuf":
            raise ReliefValveError(f"results file: task result {k!r} has dtype {a.dtype}, expected numbers")
        vals = a.ravel().tolist()
        if a.dtype.kind == "f":
            vals = [x if np.isfinite(x) else repr(x) for x in vals]
        out[k] = {"dtype": a.dtype.str, "shape": list(a.shape), "values": vals}
    return out


def _decode(data: dict) -> dict:
    out = {}
    for k, d in data.items():
        vals = [float(x) if isinstance(x, str) else x for x in d["values"]]
        out[k] = np.array(vals, dtype=np.dtype(d["dtype"])).reshape(d["shape"])
    return out


class ResultsFile:
    """An append-only JSON-lines file of finished tasks of one study.

    Parameters
    ----------
    path : path-like
        The file; created with a header line if missing.
    study : dict
        Description of the study (everything its results depend on); its
        fingerprint is stored in the header and checked on resume.
    """

    def __init__(self, path, study: Any):
        self.path = os.fspath(path)
        self.fingerprint = study_fingerprint(study)
        self.done: dict[str, dict] = {}
        self._fh = None
        self._study = study
        self._load()

    def _load(self):
        if not os.path.exists(self.path) or os.path.getsize(self.path) == 0:
            return
        if os.path.isdir(self.path):
            raise ReliefValveError(f"results file: {self.path!r} is a folder")
        with open(self.path, "rb") as fh:
            raw = fh.read()
        complete = raw[: raw.rfind(b"\n") + 1]
        if len(complete) != len(raw):  # a record cut short by an interruption
            with open(self.path, "r+b") as fh:
                fh.truncate(len(complete))
        lines = complete.decode("utf-8", errors="replace").splitlines()
        if not lines:
            return
        try:
            header = json.loads(lines[0])
        except json.JSONDecodeError:
            header = None
        if not isinstance(header, dict) or header.get("format") != _FORMAT:
            raise ReliefValveError(f"results file: {self.path!r} is not a reliefvalve_lti results file")
        if header.get("fingerprint") != self.fingerprint:
            raise ReliefValveError(
                f"results file: {self.path!r} holds the results of a different study "
                f"(another grid, parameter set, model or option); use another file or delete it")
        for line in lines[1:]:
            try:
                rec = json.loads(line)
                self.done[rec["key"]] = _decode(rec["data"])
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                continue

    def _open(self):
        if self._fh is None:
            folder = os.path.dirname(os.path.abspath(self.path))
            try:
                os.makedirs(folder, exist_ok=True)
                new = not os.path.exists(self.path) or os.path.getsize(self.path) == 0
                self._fh = open(self.path, "a", encoding="utf-8")
            except OSError as exc:
                raise ReliefValveError(f"results file: {self.path!r} cannot be written: "
                                       f"{exc.strerror or exc}") from None
            if new:
                self._write_line({"format": _FORMAT, "fingerprint": self.fingerprint,
                                  "study": _plain(self._study)})

    def _write_line(self, obj):
        self._fh.write(json.dumps(obj, separators=(",", ":")) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def add(self, key: str, result: dict):
        """Append one finished task and flush it to disk."""
        self._open()
        self._write_line({"key": key, "data": _encode(result)})
        self.done[key] = {k: np.asarray(v) for k, v in result.items()}

    def close(self):
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def _progress(total, initial, desc, enabled):
    from tqdm import tqdm  # text bar everywhere (tqdm.auto needs ipywidgets in notebooks)
    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, initial=initial, desc=desc, disable=not enabled, leave=False, file=sys.stderr,
                unit="task")


def run_tasks(func: Callable[[Any], dict], payloads: Sequence[Any], *, keys: Sequence[str] | None = None,
              executor=None, client=None, max_workers: int | None = None, results_file=None,
              study: Any = None, progress: bool | None = None, desc: str = "") -> list[dict]:
    """Run ``func(payload)`` for every payload and return the results in payload order.

    Parameters
    ----------
    func : callable
        A picklable (module-level) function ``payload -> dict of arrays``.
    payloads : sequence
        Picklable task inputs.
    keys : sequence of str, optional
        A unique key per task (default ``"0", "1", ...``), used in the results file.
    executor, client
        Where to run (see the module docstring); default all local cores (threads).
    max_workers : int, optional
        Size of a pool created here (default ``os.cpu_count()``).
    results_file : path-like, optional
        Append each finished task here; tasks already in the file are not run again.
    study : dict, optional
        Description of the study for the results file's fingerprint (required with
        ``results_file``).
    progress : bool, optional
        Show a tqdm progress bar on stderr (default: when stderr is a terminal).
    desc : str
        Label of the progress bar.

    Returns
    -------
    list of dict
        ``func``'s results (arrays), in the order of ``payloads``.

    Notes
    -----
    An interruption (``KeyboardInterrupt``) or a failing task cancels the tasks not yet
    started and propagates; every task finished before is already in the results file.
    """
    payloads = list(payloads)
    keys = [str(i) for i in range(len(payloads))] if keys is None else [str(k) for k in keys]
    if len(set(keys)) != len(keys) or len(keys) != len(payloads):
        raise ReliefValveError("run_tasks: keys must be unique, one per payload")
    store = None
    if results_file is not None:
        if study is None:
            raise ReliefValveError("results_file: a study description is needed to check resumed results")
        store = ResultsFile(results_file, study)
    results: dict[str, dict] = dict(store.done) if store else {}
    todo = [(k, p) for k, p in zip(keys, payloads) if k not in results]
    bar = _progress(len(payloads), len(payloads) - len(todo), desc, progress)

    def finish(key, res):
        if store is not None:
            store.add(key, res)
        results[key] = res
        bar.update(1)

    pool, owned, _label = (None, False, "serial") if not todo else resolve_executor(executor, client, max_workers)
    try:
        if pool is None:
            for key, payload in todo:
                finish(key, func(payload))
        else:
            futures = {}
            try:
                futures = {pool.submit(func, payload): key for key, payload in todo}
                for fut in cf.as_completed(futures):
                    finish(futures[fut], fut.result())
            except BaseException:
                for fut in futures:
                    fut.cancel()
                if owned:  # let the running tasks end, and keep what they computed
                    pool.shutdown(wait=True, cancel_futures=True)
                    for fut, key in futures.items():
                        if (key not in results and fut.done() and not fut.cancelled()
                                and fut.exception() is None):
                            finish(key, fut.result())
                raise
    finally:
        bar.close()
        if store is not None:
            store.close()
        if owned:
            pool.shutdown(wait=True, cancel_futures=True)
    return [results[k] for k in keys]
