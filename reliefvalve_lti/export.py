"""Export of results: CSV text and atomic file writes, shared by every result object and the CLI.

A file is written to a temporary file in the same folder and renamed over the target,
so an interrupted write never leaves a half-written file.  The file gets the permissions
a plain ``open(path, "w")`` would give it: those of the file it replaces, or for a new
file ``0666`` less the process umask (0644 under the usual umask 022), not the 0600 of
the temporary file.
"""
from __future__ import annotations

import contextlib
import csv
import io
import os
import stat
import tempfile
from typing import Mapping

import numpy as np

from .errors import OutputError

__all__ = ["atomic_write_text", "atomic_write_bytes", "atomic_path", "staged_outputs", "json_safe", "json_ready",
           "csv_text", "write_csv"]

_STAGED: list | None = None
"""While :func:`staged_outputs` is active: the ``(temporary, target)`` pairs written so far."""
_STAGED_PID: int | None = None
"""The process that entered :func:`staged_outputs` (a forked worker renames its files at once)."""


def _umask() -> int:
    """The process umask, read without changing it where the OS allows (Linux /proc)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)      # elsewhere: set and restore at once
    os.umask(mask)
    return mask


def _target_mode(path) -> int:
    """Permission bits for ``path``: those of an existing file, else ``0o666 & ~umask``."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_path(path):
    """Context manager yielding a temporary path next to ``path``; on success the file written
    there is given the target's permissions and renamed over ``path``, on error removed.

    The temporary name keeps the extension of ``path`` (``savefig`` picks the format from it).

    Parameters
    ----------
    path : str or os.PathLike
        The file to write.

    Raises
    ------
    OutputError
        When the folder cannot be created or written.

    Examples
    --------
    >>> import os, tempfile
    >>> d = tempfile.mkdtemp()
    >>> with atomic_path(os.path.join(d, "a.txt")) as tmp:
    ...     _ = open(tmp, "w").write("hello")
    >>> open(os.path.join(d, "a.txt")).read()
    'hello'
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix="." + base + ".", suffix=".tmp" + os.path.splitext(base)[1], dir=folder)
        os.close(fd)
    except OSError as exc:
        raise OutputError(f"output {path!r} cannot be written: {exc.strerror or exc}") from None
    try:
        yield tmp
        os.chmod(tmp, _target_mode(path))
        if _STAGED is not None and _STAGED_PID == os.getpid():
            _STAGED.append((tmp, path))          # renamed when the staged block ends without error
        else:
            os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


@contextlib.contextmanager
def staged_outputs():
    """Context manager: the files written with :func:`atomic_path` inside it are renamed into place
    together when the block ends without an error; after an error none is (their temporary
    files are removed), so a command whose second output fails leaves not even its first.

    Nested use joins the outer block.  Files written by other processes (forked workers) are
    not staged.

    Examples
    --------
    >>> import os, tempfile
    >>> d = tempfile.mkdtemp()
    >>> try:
    ...     with staged_outputs():
    ...         atomic_write_text(os.path.join(d, "a.csv"), "x\\n")
    ...         raise OSError("the second output fails")
    ... except OSError:
    ...     pass
    >>> os.listdir(d)
    []
    """
    global _STAGED, _STAGED_PID
    if _STAGED is not None and _STAGED_PID == os.getpid():
        yield
        return
    _STAGED, _STAGED_PID = [], os.getpid()
    staged = _STAGED
    try:
        yield
    except BaseException:
        _STAGED = _STAGED_PID = None
        for tmp, _ in staged:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        raise
    _STAGED = _STAGED_PID = None
    for k, (tmp, path) in enumerate(staged):
        try:
            os.replace(tmp, path)
        except OSError as exc:
            for rest, _ in staged[k:]:
                with contextlib.suppress(OSError):
                    os.unlink(rest)
            raise OutputError(f"output {path!r} cannot be written: {exc.strerror or exc}") from None


def atomic_write_text(path, text: str):
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, then rename),
    with the permissions described in the module docstring.

    Raises :class:`OutputError` when the folder cannot be created or written."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            fh.write(text)


def atomic_write_bytes(path, data: bytes):
    """Write ``data`` to ``path`` atomically, as :func:`atomic_write_text` does for text."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)


def _cell(v):
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (int, np.integer, str)):
        return v
    return repr(float(v))


def csv_text(columns: Mapping[str, object]) -> str:
    """CSV with one column per ``{header: values}`` item (arrays are flattened; floats
    are written with full precision, booleans as 0/1)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(list(columns))
    flat = [np.ravel(np.asarray(v, dtype=object)) for v in columns.values()]
    for row in zip(*flat):
        w.writerow([_cell(v) for v in row])
    return buf.getvalue()


def write_csv(path, columns: Mapping[str, object]) -> str:
    """:func:`csv_text` of ``columns``, written atomically to ``path`` unless it is None; returns the text."""
    text = csv_text(columns)
    if path is not None:
        atomic_write_text(path, text)
    return text


def json_safe(obj):
    """``obj`` with numpy scalars and arrays made plain Python and NaN/inf made None, so that
    ``json.dumps(..., allow_nan=False)`` writes strict JSON (``null`` where a number is undefined);
    a complex number becomes ``[real, imag]``.

    Examples
    --------
    >>> json_safe({"t": np.float64("nan"), "n": np.int64(3), "z": np.array([1.0, np.inf])})
    {'t': None, 'n': 3, 'z': [1.0, None]}
    """
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind == "f":                      # vectorised: long traces stay fast
            out = obj.astype(object)
            bad = ~np.isfinite(obj)
            if bad.any():
                out[bad] = None
            return out.tolist()
        return json_safe(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if np.isfinite(f) else None
    if isinstance(obj, (complex, np.complexfloating)):
        return [json_safe(obj.real), json_safe(obj.imag)]
    return obj


def json_ready(to_dict):
    """Decorator of a result's ``to_dict`` method: its dict made strict-JSON-ready with
    :func:`json_safe` (plain Python numbers and lists, ``None`` for NaN and inf), so that
    ``json.dumps(result.to_dict(), allow_nan=False)`` never fails on an undefined number."""
    import functools

    @functools.wraps(to_dict)
    def wrapper(*args, **kwargs):
        return json_safe(to_dict(*args, **kwargs))
    return wrapper
