"""`reliefvalve figures`: every named figure, REPORT.md, atomic writes, interruption, README block."""
import os
import re
import signal
import subprocess
import sys
import time

import matplotlib.image as mpimg
import pytest

from reliefvalve_lti.cli import main
from reliefvalve_lti.reproduction import SECTIONS, generate
from reliefvalve_lti.reproduction.readme import current_block, readme_block

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

EXPECTED = {
    "core": ["static_pq_characteristic.png"],
    "frequency": ["fig07_bode_pilot.png", "fig08_bode_main.png", "fig09_normalisation_alpha.png",
                  "fig10_normalisation_beta.png", "fig11_bode_main_condition1.png",
                  "fig12_bode_main_condition2.png", "poles_original_vs_contrast.png", "pole_locus_dr2.png"],
    "simulation": ["fig15_pq_characteristic.png", "fig17_step_contrast.png", "fig18_step_dr2_1.6mm.png",
                   "fig19_step_dr2_1.2mm.png", "fig20_step_dr2_1.0mm.png", "fig21_step_dr2_0.8mm.png"],
    "design": ["stability_map_dr2_VA.png", "tradeoff_dr2.png", "uncertainty_dr2.png"],
    "calibration": ["calibration_paper_numbers.png"],
    "conclusions": [],
    "circuit": ["circuit_nyquist.png", "circuit_stability_map.png", "circuit_ripple.png"],
    "circuit_dynamics": ["circuit_dynamics_steps.png", "circuit_dynamics_bifurcation.png"],
}


@pytest.fixture(scope="module")
def report_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("figures")
    (out / "my_notes.txt").write_text("not the toolkit's")
    ctx = generate(out, quiet=True)
    return out, ctx


def table_shape_errors(markdown: str) -> list:
    """Rows of the markdown tables in ``markdown`` whose number of cells (bars not escaped as
    ``\\|``) differs from their table's header row."""
    import re
    bad, width = [], None
    for line in markdown.splitlines():
        if not line.startswith("|"):
            width = None
            continue
        cells = len(re.findall(r"(?<!\\)\|", line))
        if width is None:
            width = cells
        elif cells != width:
            bad.append(line)
    return bad


def test_every_table_row_has_its_header_s_cells():
    assert table_shape_errors("| a | b |\n|---|---|\n| 1 | x \\| y |\n\n| c |\n|---|\n| 1 | 2 |\n") == ["| 1 | 2 |"]
    committed = open(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "figures",
                                  "REPORT.md"), encoding="utf-8").read()
    assert table_shape_errors(committed) == []


def test_every_named_figure_and_report(report_run):
    out, ctx = report_run
    for section in SECTIONS:
        for name in EXPECTED[section]:
            assert (out / name).is_file(), name
            img = mpimg.imread(out / name)
            assert img.shape[0] > 200 and img.shape[1] > 300
    report = (out / "REPORT.md").read_text()
    assert report.startswith("# Reproduction report")
    assert "## Summary" in report and "| Table 4 p_s |" in report
    for name in ctx.written:
        if name.endswith(".png"):
            assert f"({name})" in report, f"{name} not embedded in REPORT.md"
    assert table_shape_errors(report) == []
    assert (out / "my_notes.txt").read_text() == "not the toolkit's"   # left alone
    assert not [f for f in os.listdir(out) if ".tmp" in f]


def test_readme_block_is_generated(report_run):
    """The README's summary block equals what the code produces now (no hand-typed numbers)."""
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        text = fh.read()
    _, ctx = report_run
    # wall-clock timings move with the machine's load; every computed result must not
    assert _untimed(current_block(text)) == _untimed(readme_block(ctx.cache["sections"], "figures"))


def test_readme_digest_counts_and_headline_rows(report_run):
    """The digest's count of reproduced results is the count of the report's verdict rows, each
    section's headline is its first key finding, and every row of the paper's conclusions is shown
    with its verdict and reason."""
    _, ctx = report_run
    sections = ctx.cache["sections"]
    block = readme_block(sections, "figures")
    rows = [v for s in sections for v in s.verdicts]
    ok = sum(v.verdict == "reproduced" for v in rows)
    assert block.startswith(f"Of the {len(rows)} results of the paper that the toolkit checks, {ok} ")
    assert f"reproduced and {len(rows) - ok} differ" in block
    for s in sections:
        if s.key == "conclusions":
            for v in s.verdicts:
                assert f"| {v.item} | {v.toolkit} | {v.verdict} | {v.reason} |" in block
        elif s.readme.strip():
            first = " ".join(s.readme.strip()[2:].split("\n- ", 1)[0].split())
            assert f"**{s.title}**" in block and first in block
    assert block.rstrip().endswith("[`figures/REPORT.md`](figures/REPORT.md).")


def test_reproducing_doc_lists_every_section():
    """docs/reproducing.md names every report section (the names `--only` takes), in the report's order."""
    with open(os.path.join(ROOT, "docs", "reproducing.md"), encoding="utf-8") as fh:
        text = fh.read()
    where = [text.find(f"`{name}` (") for name in SECTIONS]
    assert min(where) >= 0 and where == sorted(where), dict(zip(SECTIONS, where))


def test_circuit_dynamics_numbers_are_library_calls(report_run):
    """The section "The valve in its circuit: nonlinear dynamics": its step responses with the 1.5 L
    line are simulate_step(..., circuit=) runs (Figs. 17 and 21 redone here, bit for bit), its table
    rows and verdict rows carry their metrics, and its bifurcation sweep is the line-length grid of
    sweep_values with the coupled linear model's least damping ratios (linear_model.poles)."""
    import numpy as np
    from reliefvalve_lti import ValveParameters
    from reliefvalve_lti.circuit import Circuit
    from reliefvalve_lti.linear_model import poles
    from reliefvalve_lti.lti import damping_ratio
    from reliefvalve_lti.simulation import WINDOW, simulate_step
    from reliefvalve_lti.reproduction import circuit_dynamics as cd
    from reliefvalve_lti.reproduction.circuit import BORE, CHAMBER
    from reliefvalve_lti.units import to_mpa
    out, ctx = report_run
    (sec,) = [s for s in ctx.cache["sections"] if s.key == "circuit_dynamics"]
    report = (out / "REPORT.md").read_text()
    assert f"## {cd.TITLE}" in report and sec.body.strip() in report
    p0 = ValveParameters()
    p, c = p0.replace(V_A=CHAMBER), Circuit.equal_volume(p0.V_A, line_diameter=BORE)
    verdicts = {v.item: v for v in sec.verdicts}
    for key, fig, model, d_r2, paper_t in (("contrast", "Fig. 17", "contrast", None, 9.9e-3),
                                           ("d_r2=0.8mm", "Fig. 21", "original", 0.8e-3, 31.6e-3)):
        pv = p if d_r2 is None else p.replace(d_r2=d_r2)
        r = simulate_step(pv, model=model, circuit=c, t_end=cd.STEP_END)
        lumped = simulate_step(p0 if d_r2 is None else p0.replace(d_r2=d_r2), model=model)
        pump = float(np.ptp(r.p_pump[r.t >= r.t[-1] - WINDOW]))
        m = r.metrics
        row = (f"| {cd.LABELS[key]}, {fig} | {m['reach_time'] * 1e3:.2f} ms | {lumped.metrics['reach_time'] * 1e3:.2f} ms "
               f"| {paper_t * 1e3:.2f} ms | {to_mpa(m['ripple']):#.3g} MPa | {to_mpa(pump):#.3g} MPa |")
        assert row in sec.body, row
        v = verdicts[f"response time with the {float(c.line_length):.3g} m line, {cd.LABELS[key]} ({fig})"]
        assert v.toolkit == f"{m['reach_time'] * 1e3:.2f} ms"
        assert v.verdict == ("reproduced" if abs(m["reach_time"] - paper_t) <= cd.TIME_TOL else "differs")
        valve = "contrast" if model == "contrast" else "original"
        paper_a = {"contrast": 1.64e6, "original": 0.39e6}[valve]          # Sec. 5.3, measured
        v = verdicts[f"fluctuation amplitude with the {float(c.line_length):.3g} m line, {valve} valve (Sec. 5.3)"]
        assert v.toolkit == f"{to_mpa(m['ripple']):#.3g} MPa"
        assert v.verdict == ("reproduced" if abs(m["ripple"] - paper_a) <= cd.AMPLITUDE_TOL else "differs")
        assert f"{m['pilot_seat_impacts']:.0f} pilot seat impacts" in v.reason
    # the bifurcation sweep: its grid, its linear damping, its verdict and boundary in the text
    # (read from the section's text: with the sections built in worker processes, the report's
    # context keeps no section's private cache)
    values = cd.sweep_values(p, flow=ctx.flow)[0]
    assert "| line length [m] | " + " | ".join(f"{v:.3g}" for v in values) + " |" in sec.body
    pl = poles(p, flow=ctx.flow, circuit=Circuit(line_length=values, line_diameter=BORE))
    zeta = np.where(np.isnan(pl), np.inf, damping_ratio(pl)).min(axis=-1)      # NaN: padding of shorter lines
    assert "| zeta_min (linear) | " + " | ".join(f"{z:+.4f}" for z in zeta) + " |" in sec.body
    found = re.search(r"\*\*(\w+)\*\* \(hard self-excitation\).*?onset ([\d.]+) m, offset ([\d.]+) m.*?"
                      r"lies at ([\d.]+) m", sec.body, flags=re.S)
    assert found, sec.body
    verdict, onset, offset, boundary = found.group(1), *map(float, found.groups()[1:])
    pb = poles(p, flow=ctx.flow, circuit=Circuit(line_length=boundary + np.array([-1e-4, 1e-4]), line_diameter=BORE))
    zb = np.where(np.isnan(pb), np.inf, damping_ratio(pb)).min(axis=-1)
    assert zb[0] > 0 > zb[1]                                # zeta_min changes sign at the stated boundary
    assert verdict == "subcritical" and offset < boundary < onset   # measured by this section


def _untimed(text):
    """The text with its wall-clock timings ("in about 3 ms") replaced by a placeholder."""
    return re.sub(r"in about \d+(\.\d+)? (ms|s)\b", "in about <time>", text)


def _run_and_interrupt(out, sig, wait_for_files=1):
    proc = subprocess.Popen([sys.executable, "-m", "reliefvalve_lti", "figures", "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None:
        done = [f for f in os.listdir(out) if f.endswith(".png")] if out.exists() else []
        if len(done) >= wait_for_files:
            break
        time.sleep(0.05)
    if proc.poll() is None:
        proc.send_signal(sig)
    proc.communicate(timeout=60)
    return proc.returncode


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_run_leaves_no_partial_file(tmp_path, sig):
    out = tmp_path / "figs"
    rc = _run_and_interrupt(out, sig)
    files = os.listdir(out) if out.exists() else []
    assert not [f for f in files if ".tmp" in f], files
    for f in files:
        if f.endswith(".png"):
            assert mpimg.imread(out / f).size > 0          # complete, readable PNG
    if "REPORT.md" in files:
        assert (out / "REPORT.md").read_text().rstrip().endswith(")") or rc == 0
    assert rc in (0, 130)


def test_stale_temporaries_are_removed(tmp_path):
    out = tmp_path / "figs"
    out.mkdir()
    (out / ".fig07_bode_pilot.png.abc123.tmp.png").write_bytes(b"\x89PNG half")
    (out / "keep.tmp.txt").write_text("user file")
    generate(out, quiet=True, only=["core"])
    assert not (out / ".fig07_bode_pilot.png.abc123.tmp.png").exists()
    assert (out / "keep.tmp.txt").exists()


def test_output_folder_errors(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("x")
    rc = main(["figures", "--out", str(f)])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1 and "is not a folder" in err
    rc = main(["figures", "--out", str(f / "sub")])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1 and "cannot be created" in err
    rc = main(["figures", "--out", str(tmp_path / "x"), "--only", "nosuch"])
    out, err = capsys.readouterr()
    assert rc == 2 and "unknown section" in err


def _run_all():
    import runpy
    return runpy.run_path(os.path.join(ROOT, "bench", "run_all.py"), run_name="run_all")


def test_readme_benchmark_block_is_generated():
    """The README's performance lines are the headline lines bench/run_all.py takes from
    bench/RESULTS.md (what the benchmarks printed): no typed number."""
    run_all = _run_all()
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        readme = fh.read()
    begin = run_all["BEGIN"] + "\n"
    block = readme.split(begin, 1)[1].split(run_all["END"], 1)[0]
    results = run_all["read_results"]()
    assert block == run_all["readme_block"](results)
    # each headline clause is copied from one line of RESULTS.md (after its label)
    for bullet in [b for b in block.splitlines() if b.startswith("- **")]:
        for clause in bullet.split("`): ", 1)[1].split("; "):
            tail = clause.rsplit(": ratio", 1)[-1] if ": ratio" in clause else clause
            assert tail in " ".join(results.split()), clause
    assert "ratio loop / toolkit" in block and "all start-up targets met" in block


def test_benchmark_headlines_of_a_known_output():
    """headlines() on a made-up output: the ratio clauses with their labels, an indented line with
    its parent's label, the targets line; nothing else."""
    out = ("toolkit: median 1.0 s\n"
           "baseline loop (sample 3, scaled): 9.0 s ratio 9.0x (target >= 5x); max difference 1e-15\n"
           "batch of 10: toolkit 0.1 s\n"
           "  ratio = 20x  (target >= 10x)\n"
           "map under 2 s: yes; all targets met: yes")
    assert _run_all()["headlines"](out) == ["baseline loop (sample 3, scaled): ratio 9.0x (target >= 5x)",
                                            "batch of 10: ratio = 20x (target >= 10x)",
                                            "all targets met: yes"]


def test_run_all_no_run_rewrites_the_readme_block_only(tmp_path):
    """`python bench/run_all.py --readme README.md --no-run` writes the README block from the
    committed bench/RESULTS.md without running a benchmark: on a copy of the README whose block
    is emptied, it restores the committed README exactly."""
    run_all = _run_all()
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        readme = fh.read()
    copy = tmp_path / "README.md"
    copy.write_text(run_all["replace_block"](readme, ""), encoding="utf-8")
    assert copy.read_text(encoding="utf-8") != readme
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "bench", "run_all.py"), "--readme", str(copy),
                           "--no-run"], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert copy.read_text(encoding="utf-8") == readme


class _Terminal:
    """A stderr that says it is a terminal (the progress bar shows only on one) and keeps what it gets."""

    def __init__(self):
        self.parts = []

    def isatty(self):
        return True

    def write(self, text):
        self.parts.append(text)
        return len(text)

    def flush(self):
        pass

    @property
    def text(self):
        return "".join(self.parts)


@pytest.mark.parametrize("quiet", [False, True])
def test_progress_bar_and_one_final_line(tmp_path, capsys, monkeypatch, quiet):
    """On a terminal `figures` draws a progress bar over the report sections on stderr, unless
    --quiet; either way it ends with one line on stdout naming what it wrote and where."""
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    out = tmp_path / "figs"
    rc = main(["figures", "--out", str(out), "--only", "core"] + (["--quiet"] if quiet else []))
    stdout = capsys.readouterr().out
    assert rc == 0
    lines = stdout.splitlines()
    assert len(lines) == 1
    assert re.fullmatch(rf"wrote REPORT\.md and 1 figure \(2 files\) to {re.escape(str(out) + os.sep)} in \d+ s",
                        lines[0])
    assert sorted(os.listdir(out)) == ["REPORT.md", "static_pq_characteristic.png"]
    if quiet:
        assert term.text == ""
    else:
        assert "report sections" in term.text and "1/1" in term.text


def test_final_line_when_not_a_terminal_and_help_says_so(tmp_path, capsys):
    """Without a terminal there is no bar (nothing on stderr) but the final line is printed; --help
    documents what --quiet suppresses."""
    rc = main(["figures", "--out", str(tmp_path / "f"), "--only", "core"])
    cap = capsys.readouterr()
    assert rc == 0 and cap.err == "" and cap.out.startswith("wrote REPORT.md and 1 figure (2 files) to ")
    assert main(["figures", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "no progress bar on stderr" in text and "the final line saying what was written where is still printed" in text


def _untimed_report(folder):
    """REPORT.md without its wall-clock timings (the run's duration, the solver's wall time)."""
    text = (folder / "REPORT.md").read_text()
    text = re.sub(r"\) in \d+ s\. Every number", ") in <time> s. Every number", text)
    return re.sub(r"(\d+ steps), \d+(\.\d+)? ms\)", r"\1, <time> ms)", text)


@pytest.mark.slow
def test_parallel_run_gives_the_serial_report_and_figures(tmp_path):
    """Sections built in worker processes (--jobs 2) give REPORT.md and the figures of the serial
    run (--jobs 1) exactly: the same numbers, the same pixels, the same files in the same order."""
    names = ["core", "conclusions"]
    serial = generate(tmp_path / "serial", quiet=True, only=names, jobs=1)
    parallel = generate(tmp_path / "parallel", quiet=True, only=names, jobs=2)
    assert parallel.written == serial.written == ["static_pq_characteristic.png", "REPORT.md"]
    report = _untimed_report(tmp_path / "parallel")
    assert report == _untimed_report(tmp_path / "serial")
    assert "| Table 4 p_s | 23 MPa |" in report and "Conclusion (4)" in report
    a = mpimg.imread(tmp_path / "serial" / "static_pq_characteristic.png")
    b = mpimg.imread(tmp_path / "parallel" / "static_pq_characteristic.png")
    assert a.shape == b.shape and (a == b).all()
    assert [s.key for s in parallel.cache["sections"]] == names


def test_jobs_must_be_a_positive_number(tmp_path, capsys):
    rc = main(["figures", "--out", str(tmp_path / "x"), "--jobs", "0"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1 and "--jobs" in err
    assert not (tmp_path / "x").exists()


def _worker_settings(_):
    """In a report worker: its collector thresholds and BLAS thread counts."""
    import gc
    from threadpoolctl import threadpool_info
    return gc.get_threshold(), sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_report_settings_in_the_workers_and_restored_after(method):
    """While the report is built, the collector runs with GC_THRESHOLD and BLAS on one thread, in
    this process and in a worker forked or spawned meanwhile; both are put back afterwards."""
    import concurrent.futures as cf
    import gc
    import multiprocessing
    from threadpoolctl import threadpool_info
    import reliefvalve_lti.reproduction as R

    def blas_threads():
        return sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
    before, blas_before = gc.get_threshold(), blas_threads()
    assert before != R.GC_THRESHOLD
    with R._report_settings():
        assert gc.get_threshold() == R.GC_THRESHOLD and blas_threads() == [1]
        with cf.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context(method),
                                    initializer=R._worker_init) as pool:
            assert pool.submit(_worker_settings, None).result() == (R.GC_THRESHOLD, [1])
    assert gc.get_threshold() == before and blas_threads() == blas_before
