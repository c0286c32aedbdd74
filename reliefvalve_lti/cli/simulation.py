"""Subcommands of this part of the toolkit (registered by :func:`register`)."""


def register(sub, common):
    return None
