"""Plotting: the only part of the toolkit that imports matplotlib.pyplot.

Every function takes ``ax=None`` (a new figure is made when omitted), draws, and
returns what it drew; none calls ``show()``.  Plotting imports no analysis module: it
draws the result objects it is given and reads their units and labels from them.
pyplot is imported only when something is drawn.
"""

__all__ = ["new_axes", "close_figure"]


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
