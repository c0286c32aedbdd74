"""Benchmark: start-up time of the command line and of ``import reliefvalve_lti``, as whole processes.

Each command is run as a fresh process (what a user or a shell loop pays) next to
``python -c "import numpy"`` in the same run: the commands are interleaved round by round,
so a busy machine slows all of them alike, and the medians over the rounds are printed with
their ratio to the numpy import.  The package timed is the one the interpreter imports
(set ``PYTHONPATH`` to time another checkout); its path is printed.  With
``--baseline DIR`` every command is also run with ``DIR`` (another checkout, e.g. the main
branch) first on ``PYTHONPATH``, interleaved with the rest, and its medians are printed beside.

Targets (2-core machine): ``reliefvalve --help`` < 0.3 s; ``operating-point``, ``coefficients``,
``poles`` < 0.7 s; ``import reliefvalve_lti`` < 0.3 s.

    python bench/bench_startup.py [--repeats 9] [--baseline ../main]
"""
import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time


def _cli():
    """The installed ``reliefvalve`` console script next to this interpreter, else ``python -m``."""
    script = os.path.join(os.path.dirname(sys.executable), "reliefvalve")
    if os.path.exists(script):
        return [script], "reliefvalve"
    found = shutil.which("reliefvalve")
    if found:
        return [found], "reliefvalve"
    return [sys.executable, "-m", "reliefvalve_lti"], "python -m reliefvalve_lti"


def commands():
    """``(label, argv, target [s] or None)`` of every timed process."""
    cli, name = _cli()
    py = sys.executable
    return [
        ('python -c "import numpy"', [py, "-c", "import numpy"], None),
        ('python -c "import reliefvalve_lti"', [py, "-c", "import reliefvalve_lti"], 0.3),
        (f"{name} --help", cli + ["--help"], 0.3),
        (f"{name} operating-point --json", cli + ["operating-point", "--json"], 0.7),
        (f"{name} coefficients", cli + ["coefficients"], 0.7),
        (f"{name} poles", cli + ["poles"], 0.7),
    ]


def _env(root):
    """The environment with ``root`` first on PYTHONPATH (None: unchanged)."""
    env = dict(os.environ)
    if root is not None:
        env["PYTHONPATH"] = os.path.abspath(root) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _run(argv, cwd, env=None):
    t0 = time.perf_counter()
    proc = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=cwd, env=env)
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed (exit {proc.returncode}): {proc.stderr.strip()[-500:]}")
    return dt


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=9, help="rounds (each runs every command once; default 9)")
    ap.add_argument("--baseline", metavar="DIR", default=None,
                    help="also time the package of another checkout (put first on PYTHONPATH), interleaved")
    args = ap.parse_args(argv)
    # every process runs in an empty directory, so that the package comes from PYTHONPATH or the
    # installation, never from the current directory (``python -c`` puts it first on sys.path)
    with tempfile.TemporaryDirectory(prefix="bench_startup_") as cwd:
        return _bench(args.repeats, cwd, args.baseline)


def _where(cwd, env):
    code = "import os, reliefvalve_lti; print(os.path.dirname(reliefvalve_lti.__file__))"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=cwd,
                          env=env).stdout.strip()


def _bench(repeats, cwd, baseline=None):
    cmds = commands()
    envs = {"this": _env(None)}
    if baseline is not None:
        envs["baseline"] = _env(baseline)
    where = {k: _where(cwd, env) for k, env in envs.items()}
    for env in envs.values():  # warm-up: byte-code caches, file system caches
        for _, cmd, _ in cmds:
            _run(cmd, cwd, env)
    times = {(k, label): [] for k in envs for label, _, _ in cmds}
    for _ in range(repeats):
        for label, cmd, _ in cmds:
            for k, env in envs.items():
                times[k, label].append(_run(cmd, cwd, env))
    med = {key: statistics.median(ts) for key, ts in times.items()}
    numpy_label = cmds[0][0]
    print(f"package: {where['this']}; {os.cpu_count()} cores; medians of {repeats} rounds, commands interleaved")
    if baseline is not None:
        print(f"baseline: {where['baseline']} (same rounds)")
    width = max(len(label) for label, _, _ in cmds)
    met = True
    for label, _, target in cmds:
        t = med["this", label]
        line = f"{label:<{width}}  {t:6.3f} s  {t / med['this', numpy_label]:5.1f}x import numpy"
        if target is not None:
            ok = t < target
            met &= ok
            line += f"  (target < {target:g} s: {'yes' if ok else 'no'})"
        if baseline is not None and target is not None:
            tb = med["baseline", label]
            line += f"  baseline {tb:6.3f} s ({tb / med['baseline', numpy_label]:4.1f}x numpy, {tb / t:4.1f}x slower)"
        print(line)
    print(f"all start-up targets met: {'yes' if met else 'no'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
