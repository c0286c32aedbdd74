"""Benchmark: ``reliefvalve figures`` warm, as a whole process, against a baseline in the same run.

The command is run as a fresh process (what a user pays) into a temporary folder, warm
(the numba cache of the checkout present: one untimed warm-up run of each variant first,
skipped with ``--no-warmup``).  The variants are interleaved round by round, so a busy
machine slows them alike; the medians over the rounds are printed, wall clock and CPU
time (user + system of the process and its workers), with the ratio to the baseline and
the machine's load average before and after.

Baseline: the serial path of the same checkout (``--jobs 1``), or with ``--baseline DIR``
another checkout (e.g. the starting commit, ``git -C /work/main archive <commit> | tar -x -C DIR``)
run with ``DIR`` first on ``PYTHONPATH``; then this checkout's serial path is timed too (unless
``--jobs 1``), so that the cuts of the work and the parallel sections show apart.  Every run's REPORT.md is checked to equal the
first one's apart from its wall-clock timings, and its figures to have the same pixels.

A third variant (left out with ``--no-bound``) runs the same command with every figure built but
neither laid out, drawn nor saved (the report's computations and the plot calls, as a lower bound of what
drawing faster could give); its REPORT.md is checked against the others, it has no figures.

Target (2 cores, warm): under 10 s.

    python bench/bench_figures.py [--repeats 3] [--baseline DIR] [--only SECTION ...] [--no-bound]
"""
import argparse
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

TARGET = 10.0
"""Wall-clock target for the whole report on 2 cores, warm [s]."""

_UNDRAWN = ("import sys, matplotlib.pyplot as plt, reliefvalve_lti.reproduction as r\n"
            "def save(self, fig, name, dpi=110):\n"
            "    plt.close(fig)\n"
            "    self.written.append(name)\n"
            "    return name\n"
            "r.Context.save_figure = save\n"
            "from reliefvalve_lti.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
"""``python -c`` program: the CLI with :meth:`Context.save_figure` closing each figure unsaved."""


def _env(root):
    """The environment with ``root`` first on PYTHONPATH (None: unchanged)."""
    env = dict(os.environ, MPLBACKEND="Agg")
    if root is not None:
        env["PYTHONPATH"] = os.path.abspath(root) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _run(argv, env, cwd):
    """Wall and CPU time [s] of one process (CPU: user + system of it and its children).

    ``cwd`` is a folder without the package: ``python -m`` puts the working folder first on
    ``sys.path``, so the checkout that runs is the one first on ``PYTHONPATH``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(argv, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({proc.returncode}):\n{proc.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def _untimed(path):
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    text = re.sub(r"\) in \d+ s\. Every number", ") in <time> s. Every number", text)
    return re.sub(r"(\d+ steps), \d+(\.\d+)? ms\)", r"\1, <time> ms)", text)


def _pixels(folder):
    import matplotlib.image as mpimg
    return {f: mpimg.imread(os.path.join(folder, f)) for f in sorted(os.listdir(folder)) if f.endswith(".png")}


def _same_output(a, b, figures=True):
    """'' when folders ``a`` and ``b`` hold the same report (timings aside) and pixels, else what differs."""
    if _untimed(os.path.join(a, "REPORT.md")) != _untimed(os.path.join(b, "REPORT.md")):
        return "REPORT.md differs"
    if not figures:
        return ""
    pa, pb = _pixels(a), _pixels(b)
    if sorted(pa) != sorted(pb):
        return f"figures differ: {sorted(set(pa) ^ set(pb))}"
    bad = [f for f in pa if pa[f].shape != pb[f].shape or not (pa[f] == pb[f]).all()]
    return f"pixels differ: {bad}" if bad else ""


def _load():
    return ", ".join(f"{v:.2f}" for v in os.getloadavg())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="timed rounds (default 3)")
    ap.add_argument("--baseline", metavar="DIR", default=None,
                    help="checkout to compare with (default: this one with --jobs 1)")
    ap.add_argument("--jobs", type=int, default=None, help="--jobs of the timed variant (default: all cores)")
    ap.add_argument("--only", action="append", default=None, help="time only these sections")
    ap.add_argument("--no-warmup", action="store_true", help="skip the untimed first run of each variant")
    ap.add_argument("--no-bound", dest="bound", action="store_false",
                    help="leave out the variant with the figures built but not drawn or saved (a lower bound)")
    args = ap.parse_args(argv)

    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cmd = [sys.executable, "-m", "reliefvalve_lti", "figures", "--quiet"]
    for s in args.only or []:
        cmd += ["--only", s]
    jobs = [] if args.jobs is None else ["--jobs", str(args.jobs)]
    if args.baseline:
        variants = [("baseline: " + os.path.abspath(args.baseline), cmd, _env(args.baseline)),
                    ("this checkout" + (f", --jobs {args.jobs}" if args.jobs else ", all cores"), cmd + jobs, _env(here))]
        if args.jobs != 1:   # also this checkout one section after the other: what the cuts alone give
            variants.insert(1, ("this checkout, --jobs 1 (serial)", cmd + ["--jobs", "1"], _env(here)))
    else:
        variants = [("baseline: --jobs 1 (serial)", cmd + ["--jobs", "1"], _env(here)),
                    ("this checkout" + (f", --jobs {args.jobs}" if args.jobs else ", all cores"), cmd + jobs, _env(here))]
    if args.bound:
        variants.append(("this checkout, figures not drawn (lower bound)",
                         [sys.executable, "-c", _UNDRAWN] + cmd[3:] + jobs, _env(here)))
    ncores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"reliefvalve figures, warm, {ncores} cores; package: {here}")
    print(f"load average before: {_load()}")
    tmp = tempfile.mkdtemp(prefix="bench_figures_")
    times = {label: [] for label, *_ in variants}
    first = None
    try:
        if not args.no_warmup:
            for i, (label, argv_, env) in enumerate(variants):
                _run(argv_ + ["--out", os.path.join(tmp, f"warm{i}")], env, tmp)
        for r in range(args.repeats):
            for i, (label, argv_, env) in enumerate(variants):
                out = os.path.join(tmp, f"run{r}_{i}")
                load = os.getloadavg()[0]
                times[label].append(_run(argv_ + ["--out", out], env, tmp) + (load,))
                if first is None:
                    first = out
                else:
                    diff = _same_output(first, out, figures="not drawn" not in label)
                    if diff:
                        raise SystemExit(f"{label}: output differs from the first run: {diff}")
                    shutil.rmtree(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"load average after:  {_load()}")
    print("\n| variant | wall median [s] | CPU median [s] | runs: wall [s] (1-min load average at its start) |"
          "\n|---|---|---|---|")
    med = {}
    for label, t in times.items():
        med[label] = statistics.median(w for w, _, _ in t)
        print(f"| {label} | {med[label]:.2f} | {statistics.median(c for _, c, _ in t):.2f} | "
              f"{', '.join(f'{w:.1f} ({ld:.1f})' for w, _, ld in t)} |")
    timed = [v for v in variants if "not drawn" not in v[0]]
    base, new = med[timed[0][0]], med[timed[-1][0]]
    extra = "".join(f"; baseline / {label}: {base / med[label]:.2f}" for label, *_ in timed[1:-1])
    print(f"\nratio baseline / this checkout (wall): {base / new:.2f}{extra}; target {TARGET:g} s on 2 cores: "
          f"{'met' if new < TARGET else 'not met'} ({new:.2f} s); every run's REPORT.md and figures identical.")
    if args.bound:
        low = med[variants[-1][0]]
        print(f"without laying out, drawing and saving the figures: {low:.2f} s "
              f"({'under' if low < TARGET else 'over'} the target by itself).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
