"""Export of results: CSV text and atomic file writes, shared by every result object and the CLI.

A file is written to a temporary file in the same folder and renamed over the target,
so an interrupted write never leaves a half-written file.
"""
from __future__ import annotations

import csv
import io
import os
import tempfile
from typing import Mapping

import numpy as np

from .errors import OutputError

__all__ = ["atomic_write_text", "csv_text", "write_csv"]


def atomic_write_text(path, text: str):
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, then rename).

    Raises :class:`OutputError` when the folder cannot be created or written."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise OutputError(f"output {path!r} cannot be written: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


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
