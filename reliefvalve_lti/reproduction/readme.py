"""The README's generated block: the reproduction summary and key findings.

``reliefvalve figures --readme README.md`` replaces the text between
:data:`BEGIN` and :data:`END` in the README with :func:`readme_block`, so the
README's numbers are generated like the report's; a test checks that the
committed README block equals what the code produces.
"""
from __future__ import annotations

import os

from ..errors import OutputError

BEGIN = "<!-- BEGIN GENERATED: reliefvalve figures --readme README.md -->"
END = "<!-- END GENERATED -->"


def readme_block(sections, outdir_rel: str = "figures") -> str:
    """Markdown for the README: the verdict table and each section's key findings."""
    lines = ["| result | paper | toolkit | verdict |", "|---|---|---|---|"]
    for s in sections:
        for v in s.verdicts:
            lines.append(f"| {v.item} | {v.paper} | {v.toolkit} | {v.verdict} |")
    lines.append("")
    for s in sections:
        if s.readme.strip():
            lines += [f"**{s.title}**", "", s.readme.strip(), ""]
    lines.append(f"Full report with figures and reasons: [`{outdir_rel}/REPORT.md`]({outdir_rel}/REPORT.md).")
    return "\n".join(lines).strip() + "\n"


def replace_block(text: str, block: str) -> str:
    """Return ``text`` with the generated block replaced by ``block``."""
    if BEGIN not in text or END not in text:
        raise OutputError(f"--readme: the file has no generated block (markers {BEGIN!r} ... {END!r})")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{block}{END}{tail}"


def current_block(text: str) -> str:
    """The generated block currently in ``text``."""
    head, rest = text.split(BEGIN, 1)
    return rest.split(END, 1)[0].lstrip("\n")


def update_readme(path, sections, outdir_rel: str = "figures"):
    """Rewrite the generated block of the README at ``path`` (atomically)."""
    from ..export import atomic_write_text
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise OutputError(f"--readme: {path!r} cannot be read: {exc.strerror or exc}") from None
    atomic_write_text(path, replace_block(text, readme_block(sections, outdir_rel)))
