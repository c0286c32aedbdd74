"""Small helpers shared by the plotting modules."""
import numpy as np
import matplotlib.pyplot as plt


def axes(ax=None, figsize=(6.4, 4.4)):
    """Return ``(fig, ax)``: the given axes and its figure, or a new pair."""
    if ax is None:
        fig, ax = plt.subplots(figsize=figsize, layout="constrained")
        return fig, ax
    return ax.figure, ax


def is_geometric(v) -> bool:
    """Whether ``v`` (three or more positive values) is a geometric progression and not an arithmetic one."""
    v = np.asarray(v, dtype=float)
    if v.size < 3 or np.any(v <= 0):
        return False
    r = v[1:] / v[:-1]
    d = np.diff(v)
    return np.allclose(r, r[0], rtol=1e-6) and not np.allclose(d, d[0], rtol=1e-6)


def cell_edges(v, log):
    """Cell edges around the map values ``v`` (for ``pcolormesh(..., shading="flat")``): midway
    between neighbours (geometrically with ``log``), the outer ones half a step beyond the ends;
    on a linear axis of positive values clipped at zero."""
    v = np.asarray(v, dtype=float)
    if v.size == 1:
        return np.array([v[0] * 0.95, v[0] * 1.05])
    if log:
        lv = np.log(v)
        mid = 0.5 * (lv[1:] + lv[:-1])
        return np.exp(np.concatenate([[lv[0] - (mid[0] - lv[0])], mid, [lv[-1] + (lv[-1] - mid[-1])]]))
    mid = 0.5 * (v[1:] + v[:-1])
    edges = np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])
    if np.all(v > 0):       # a positive quantity (a volume, a diameter, a flow): no cell reaches below zero
        edges = np.maximum(edges, 0.0)
    return edges


def close(fig):
    """Close a figure made by the plotting functions (frees its memory in pyplot's registry)."""
    plt.close(fig)


def save_figure(fig, path, *, dpi=110, format=None):
    """:func:`reliefvalve_lti.plotting.save_figure`: one layout pass, then one draw."""
    import os
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    fmt = (format or os.path.splitext(os.fspath(path))[1].lstrip(".") or "png").lower()
    engine = fig.get_layout_engine()
    if engine is not None and fig.axes and fmt == "png" and isinstance(fig.canvas, FigureCanvasAgg):
        # the layout measures text in pixels: run it on the renderer savefig draws with (same dpi)
        shown = fig.dpi
        fig.set_dpi(dpi)
        try:
            engine.execute(fig)
        finally:
            fig.set_dpi(shown)
        fig.set_layout_engine(None)      # laid out: savefig then draws once
        if fig.get_layout_engine() is not None:   # rcParams ask for an engine by default: keep the positions
            fig.set_layout_engine("none")
    fig.savefig(path, dpi=dpi, format=format)
    return path


def write_image(fig, path, *, dpi=110):
    """Save ``fig`` to the image file ``path`` atomically (format from the extension, default PNG;
    the file gets the permissions the umask gives), close the figure and return ``path``.

    An unwritable path raises :class:`~reliefvalve_lti.errors.OutputError` naming ``--png``."""
    import os
    from ..export import atomic_path
    path = os.fspath(path)
    try:
        with atomic_path(path) as tmp:
            save_figure(fig, tmp, dpi=dpi, format=(os.path.splitext(path)[1].lstrip(".") or "png"))
    except OSError as exc:
        from ..errors import OutputError
        raise OutputError(f"--png: {path!r} cannot be written: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return path
