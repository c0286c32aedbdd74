"""The README's generated block: a short digest of the reproduction report.

``reliefvalve figures --readme README.md`` replaces the text between
:data:`BEGIN` and :data:`END` in the README with :func:`readme_block`, so the
README's numbers are generated like the report's; a test checks that the
committed README block equals what the code produces.

The block is a front page's digest, not the report: how many of the paper's
results the toolkit checks and reproduces, one headline finding per report
section (the first of its key findings, with the section's count of reproduced
results), the verdicts on the paper's conclusions with their reasons (the rows
of the section :data:`HEADLINE_SECTION`) and the link to the full report, whose summary table
gives every row with its reason.
"""
from __future__ import annotations

import os

from ..errors import OutputError

BEGIN = "<!-- BEGIN GENERATED: reliefvalve figures --readme README.md -->"
END = "<!-- END GENERATED -->"

HEADLINE_SECTION = "conclusions"
"""Key of the report section whose verdict rows the README shows in full (the paper's conclusions)."""


def _count(verdicts) -> int:
    return sum(1 for v in verdicts if v.verdict == "reproduced")


def _headline(findings: str) -> str:
    """The first key finding of a section's README markdown (its first bullet, or first paragraph)."""
    text = findings.strip()
    if not text:
        return ""
    if text.startswith("- "):
        first = text[2:].split("\n- ", 1)[0]
    else:
        first = text.split("\n\n", 1)[0]
    return " ".join(first.split())


def readme_block(sections, outdir_rel: str = "figures") -> str:
    """Markdown for the README: the count of reproduced results, one headline per section, the
    verdicts on the paper's conclusions and the link to the full report.

    Parameters
    ----------
    sections : list of Section
        The report's sections as built by :func:`reliefvalve_lti.reproduction.generate`.
    outdir_rel : str
        The report's folder relative to the README (the link's target).

    Returns
    -------
    str
        The block, ending with a newline.
    """
    report = f"[`{outdir_rel}/REPORT.md`]({outdir_rel}/REPORT.md)"
    verdicts = [v for s in sections for v in s.verdicts]
    n_ok = _count(verdicts)
    lines = [f"Of the {len(verdicts)} results of the paper that the toolkit checks, {n_ok} "
             f"{'is' if n_ok == 1 else 'are'} reproduced and {len(verdicts) - n_ok} differ; the summary "
             f"table of {report} gives each with the paper's value, the toolkit's and the reason for a "
             f"difference. Headline findings:", ""]
    headline = None
    for s in sections:
        if s.key == HEADLINE_SECTION and s.verdicts:
            headline = s
            continue
        first = _headline(s.readme)
        if not first:
            continue
        count = f" ({_count(s.verdicts)} of {len(s.verdicts)} reproduced)" if s.verdicts else ""
        lines.append(f"- **{s.title}**{count}: {first}")
    if headline is not None:
        lines += ["", f"**{headline.title}**", "", "| result | toolkit | verdict | reason |", "|---|---|---|---|"]
        lines += [f"| {v.item} | {v.toolkit} | {v.verdict} | {v.reason} |" for v in headline.verdicts]
        if headline.readme.strip():
            lines += ["", headline.readme.strip()]
    lines += ["", f"Full report with figures and reasons: {report}."]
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


def read_readme(path) -> str:
    """The text of the README at ``path``, checked to hold the generated block (the report checks
    this before it computes anything); :class:`OutputError` naming ``--readme`` otherwise."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise OutputError(f"--readme: {path!r} cannot be read: {getattr(exc, 'strerror', None) or exc}") from None
    replace_block(text, "")
    return text


def update_readme(path, sections, outdir_rel: str = "figures"):
    """Rewrite the generated block of the README at ``path`` (atomically)."""
    from ..export import atomic_write_text
    text = read_readme(path)
    atomic_write_text(path, replace_block(text, readme_block(sections, outdir_rel)))
