"""Plotting: the only part of the toolkit that imports matplotlib.pyplot.

Every function takes ``ax=None`` (a new figure is made when omitted), draws, and
returns what it drew; none calls ``show()``.
"""
