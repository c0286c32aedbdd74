"""Plotting: the only part of the toolkit that imports matplotlib.pyplot.

Every function takes ``ax=None`` (a new figure is made when omitted), draws, and
returns what it drew; none calls ``show()``.  Plotting imports no analysis module: it
draws the result objects it is given and reads their units and labels from them.
pyplot is imported only when something is drawn.
"""

__all__ = ["new_axes", "close_figure", "save_figure", "write_image", "preload"]


def new_axes(ax=None, figsize=(6.4, 4.4)):
    """``(fig, ax)``: the given axes and its figure, or a new pair.

    Parameters
    ----------
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; a new figure is made when omitted.
    figsize : tuple of float
        Size of a new figure [inch].
    """
    from ._util import axes
    return axes(ax, figsize=figsize)


def close_figure(fig):
    """Close a figure made by the plotting functions (frees its memory in pyplot's registry).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure to close.
    """
    from ._util import close
    close(fig)


def save_figure(fig, path, *, dpi=110, format=None):
    """Save ``fig`` to ``path`` with one layout pass and one draw; return ``path``.

    The same file as ``fig.savefig(path, dpi=dpi)`` (the same pixels, the same bytes), with
    less work: with a layout engine (the toolkit's figures use constrained layout),
    ``savefig`` first draws the whole figure without rendering to run the layout, then
    draws it again to render it.  Here the layout runs on its own at the saving
    resolution, the engine is then removed (the positions stay), and ``savefig`` draws
    once.  The figure keeps its final layout and no engine afterwards.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or path-like
        The file; its format from ``format`` or the extension.
    dpi : float
        Resolution [dots per inch].
    format : str, optional
        File format (default: from the extension of ``path``).
    """
    from ._util import save_figure as _save
    return _save(fig, path, dpi=dpi, format=format)


def write_image(fig, path, *, dpi=110):
    """Save ``fig`` atomically to the image file ``path`` (:func:`save_figure`: one layout pass and
    one draw), close it and return ``path``.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure; closed afterwards, also when the file cannot be written.
    path : str or path-like
        The file; its format from the extension (default PNG); it gets the permissions the
        umask gives.
    dpi : float
        Resolution [dots per inch].

    Raises
    ------
    OutputError
        When ``path`` cannot be written (the message names ``--png``).
    """
    from ._util import write_image as _write
    return _write(fig, path, dpi=dpi)


def preload():
    """Import pyplot and the plotting modules now (e.g. once in a parent process before it forks
    workers that draw, so that they do not import them each)."""
    from . import _util, calibration, circuit, design, frequency, static, timeresp  # noqa: F401
