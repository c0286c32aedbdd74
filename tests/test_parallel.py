"""Scale-out layer (reliefvalve_lti.parallel): executors, a real Dask LocalCluster, resumable
results files, interruption and resume (in-process and with a real SIGINT to the CLI)."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters, linear_stability_map, nonlinear_stability_map, uncertainty_study
from reliefvalve_lti.errors import ReliefValveError
from reliefvalve_lti import study
from reliefvalve_lti.parallel import run_tasks, ResultsFile, chunk_slices

D_R2 = np.linspace(0.2e-3, 2.0e-3, 12)
FLOWS = np.linspace(10.0, 120.0, 9) / 60e3


def _square(payload):
    x = np.asarray(payload, dtype=float)
    return {"y": x ** 2, "n": np.array([x.size])}


@pytest.fixture(scope="module")
def dask_client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, processes=False, threads_per_worker=1, dashboard_address=None)
    client = distributed.Client(cluster)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(scope="module")
def local_map():
    return linear_stability_map(ValveParameters(), x=("d_r2", D_R2), y=("flow", FLOWS), executor="serial",
                                chunk_size=25)


# -- executors ------------------------------------------------------------------------------
def test_chunks_are_fixed_by_the_study():
    sl = chunk_slices(10, 4)
    assert [(s.start, s.stop) for s in sl] == [(0, 4), (4, 8), (8, 10)]
    with pytest.raises(ReliefValveError, match="chunk_size"):
        chunk_slices(10, 0)


@pytest.mark.parametrize("executor", ["serial", "threads"])
def test_run_tasks_keeps_payload_order(executor):
    payloads = [np.arange(i, i + 3) for i in range(7)]
    out = run_tasks(_square, payloads, executor=executor, progress=False)
    for p, r in zip(payloads, out):
        np.testing.assert_array_equal(r["y"], p.astype(float) ** 2)


def test_unknown_executor_names_the_option():
    with pytest.raises(ReliefValveError, match=r"^executor: 'gpu' is not one of"):
        run_tasks(_square, [[1.0]], executor="gpu")


@pytest.mark.parametrize("executor", ["threads", pytest.param("processes", marks=pytest.mark.slow)])
def test_local_executors_give_identical_maps(local_map, executor):
    m = linear_stability_map(ValveParameters(), x=("d_r2", D_R2), y=("flow", FLOWS), executor=executor,
                             chunk_size=25)
    np.testing.assert_array_equal(m.max_real_part, local_map.max_real_part)
    np.testing.assert_array_equal(m.min_damping, local_map.min_damping)


# -- Dask LocalCluster ------------------------------------------------------------------------
def test_dask_cluster_gives_identical_linear_map(dask_client, local_map):
    m = linear_stability_map(ValveParameters(), x=("d_r2", D_R2), y=("flow", FLOWS), client=dask_client,
                             chunk_size=25)
    np.testing.assert_array_equal(m.max_real_part, local_map.max_real_part)
    np.testing.assert_array_equal(m.min_damping, local_map.min_damping)
    np.testing.assert_array_equal(m.main_open, local_map.main_open)
    # the same call with the client passed as executor=
    m2 = linear_stability_map(ValveParameters(), x=("d_r2", D_R2), y=("flow", FLOWS), executor=dask_client,
                              chunk_size=25)
    np.testing.assert_array_equal(m2.min_damping, local_map.min_damping)


def test_dask_cluster_gives_identical_nonlinear_map(dask_client):
    kw = dict(x=("d_r2", [0.2e-3, 0.8e-3]), y=("V_A", [20e-6, 1.5e-3]), chunk_size=2)
    local = nonlinear_stability_map(ValveParameters(), executor="serial", **kw)
    remote = nonlinear_stability_map(ValveParameters(), client=dask_client, **kw)
    np.testing.assert_array_equal(remote.ripple, local.ripple)
    np.testing.assert_array_equal(remote.reach_time, local.reach_time)


def test_dask_cluster_gives_identical_uncertainty(dask_client):
    kw = dict(d_r2=[0.3e-3, 0.8e-3], samples=40, seed=11, flows=[30 / 60e3, 90 / 60e3], chunk_size=16)
    local = uncertainty_study(executor="serial", **kw)
    remote = uncertainty_study(client=dask_client, **kw)
    np.testing.assert_array_equal(remote.metrics["min_damping"], local.metrics["min_damping"])
    np.testing.assert_array_equal(remote.factors, local.factors)


def test_client_and_executor_together_is_an_error(dask_client):
    with pytest.raises(ReliefValveError, match="not both"):
        run_tasks(_square, [[1.0]], executor="threads", client=dask_client)


# -- results file: interruption and resume ------------------------------------------------------
class _Interrupting:
    """Task function that raises KeyboardInterrupt on its ``stop``-th call (an interrupted run)."""

    def __init__(self, stop):
        self.stop = stop
        self.calls = 0
        self.task = study._run_chunk

    def __call__(self, payload):
        self.calls += 1
        if self.calls == self.stop:
            raise KeyboardInterrupt
        return self.task(payload)


def test_interrupted_map_resumes_to_the_same_result(tmp_path, monkeypatch, local_map):
    path = tmp_path / "map.jsonl"
    n_chunks = len(chunk_slices(D_R2.size * FLOWS.size, 25))
    assert n_chunks >= 4
    stopper = _Interrupting(stop=3)
    monkeypatch.setattr(study, "_run_chunk", stopper)
    with pytest.raises(KeyboardInterrupt):
        linear_stability_map(ValveParameters(), x=("d_r2", D_R2), y=("flow", FLOWS), executor="serial",
                             chunk_size=25, results_file=path)
    assert stopper.calls == 3
    lines = path.read_text().splitlines()
    assert len(lines) == 1 + 2            # header + the two chunks finished before the interruption
    monkeypatch.undo()
    counter = _Interrupting(stop=-1)
    monkeypatch.setattr(study, "_run_chunk", counter)
    m = linear_stability_map(ValveParameters(), x=("d_r2", D_R2), y=("flow", FLOWS), executor="serial",
                             chunk_size=25, results_file=path)
    assert counter.calls == n_chunks - 2   # only the missing chunks were computed
    np.testing.assert_array_equal(m.max_real_part, local_map.max_real_part)
    np.testing.assert_array_equal(m.min_damping, local_map.min_damping)
    np.testing.assert_array_equal(m.main_open, local_map.main_open)
    # a third run computes nothing
    counter.calls = 0
    linear_stability_map(ValveParameters(), x=("d_r2", D_R2), y=("flow", FLOWS), executor="serial",
                         chunk_size=25, results_file=path)
    assert counter.calls == 0


def test_results_file_survives_a_cut_last_line(tmp_path):
    path = tmp_path / "r.jsonl"
    payloads = [[float(i)] for i in range(5)]
    study = {"kind": "square"}
    run_tasks(_square, payloads, executor="serial", results_file=path, study=study)
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    path.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])   # last record cut in half
    store = ResultsFile(path, study)
    assert len(store.done) == 4
    out = run_tasks(_square, payloads, executor="serial", results_file=path, study=study)
    assert [float(r["y"][0]) for r in out] == [0.0, 1.0, 4.0, 9.0, 16.0]
    assert len(path.read_text().splitlines()) == 1 + 5


def test_results_file_refuses_another_study(tmp_path):
    path = tmp_path / "r.jsonl"
    run_tasks(_square, [[1.0]], executor="serial", results_file=path, study={"grid": [1, 2]})
    with pytest.raises(ReliefValveError, match="different study"):
        run_tasks(_square, [[1.0]], executor="serial", results_file=path, study={"grid": [1, 3]})
    other = tmp_path / "other.txt"
    other.write_text("hello\n")
    with pytest.raises(ReliefValveError, match="not a reliefvalve_lti results file"):
        run_tasks(_square, [[1.0]], executor="serial", results_file=other, study={"grid": [1]})


def test_results_file_round_trips_floats_exactly(tmp_path):
    path = tmp_path / "r.jsonl"
    vals = np.array([np.pi, 1e-300, -2.5e17, np.nan, np.inf])
    run_tasks(lambda p: {"v": p}, [vals], executor="serial", results_file=path, study={"k": 1})
    back = ResultsFile(path, {"k": 1}).done["0"]["v"]
    np.testing.assert_array_equal(back, vals)


@pytest.mark.slow
def test_sigint_to_the_cli_then_resume(tmp_path):
    """A real interruption: SIGINT to `reliefvalve map --nonlinear --results`, then a re-run resumes."""
    res = tmp_path / "nl.jsonl"
    args = [sys.executable, "-m", "reliefvalve_lti", "map", "--x", "d_r2=0.2mm:2mm:30", "--y",
            "V_A=1mL:5L:30:log", "--nonlinear", "--results", str(res), "--executor", "serial", "--quiet", "--json"]
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    nl_file = str(res) + ".nonlinear"
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None:
        if os.path.exists(nl_file) and len(open(nl_file).read().splitlines()) >= 3:   # header + 2 chunks
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()
    assert out == b""
    done = len(open(nl_file).read().splitlines()) - 1
    total = len(chunk_slices(900, study.NONLINEAR_CHUNK))
    assert 2 <= done < total
    # resume in-process through the CLI, and compare with an uninterrupted library run
    from reliefvalve_lti.cli import main
    import io
    import contextlib
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(args[3:]) == 0
    assert len(open(nl_file).read().splitlines()) - 1 == total
    got = json.loads(buf.getvalue())["nonlinear"]
    ref = nonlinear_stability_map(ValveParameters(), x=("d_r2", got["x_values"]), y=("V_A", got["y_values"]),
                                  executor="serial")
    np.testing.assert_array_equal(np.array(got["ripple"], dtype=float), ref.ripple)
