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
