"""Small helpers shared by the plotting modules."""
import matplotlib.pyplot as plt


def axes(ax=None, figsize=(6.4, 4.4)):
    """Return ``(fig, ax)``: the given axes and its figure, or a new pair."""
    if ax is None:
        fig, ax = plt.subplots(figsize=figsize, layout="constrained")
        return fig, ax
    return ax.figure, ax


def close(fig):
    """Close a figure made by the plotting functions (frees its memory in pyplot's registry)."""
    plt.close(fig)


def write_image(fig, path, *, dpi=110):
    """Save ``fig`` to the image file ``path`` atomically (format from the extension, default PNG;
    the file gets the permissions the umask gives), close the figure and return ``path``.

    An unwritable path raises :class:`~reliefvalve_lti.errors.OutputError` naming ``--png``."""
    import os
    from ..export import atomic_path
    from . import save_figure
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
