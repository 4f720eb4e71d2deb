"""The segments' processes (hipwear.workers): the same answer as one process, loud failures."""

import dataclasses
import os
import pickle
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from hipwear.config import scenario_from_dict
from hipwear.lubrication.cycle import SegmentTask, segment_bounds
from hipwear.lubrication.ehl import ConvergenceError
from hipwear.model import build_model
from hipwear.simulation import Simulation
from hipwear.workers import _SHARED_FROM, SegmentPool, WorkerError, _Link

TINY = {"name": "tiny-segments",
        "numerics": {"n_theta": 16, "n_phi": 16, "steps_per_cycle": 8, "cycle_segments": 2,
                     "cycles_per_update": 250_000, "total_cycles": 1_000_000}}


def _steps(processes: bool, n: int = 3, **settings):
    model = build_model(scenario_from_dict(TINY))
    if settings:  # a variant of the solver (as a benchmark makes one)
        model.solver.settings = dataclasses.replace(model.solver.settings, **settings)
    sim = Simulation(model, processes=processes)
    st = sim.initial_state()
    try:
        for _ in range(n):
            st = sim.step(st)
        counts = sim.worker_counts()
    finally:
        sim.close()
    return sim, st, counts


def test_processes_give_the_one_process_answer_bit_for_bit():
    """Segment 1 of every update after the first in its own process, against both segments
    in this process: the same surfaces, cycles and stored preconditioners (a resumed run
    refactorises those, so it needs them exact), and the process did the work."""
    _, a, counts = _steps(True)
    sim_b, b, none = _steps(False)
    assert counts["deformations"] > 0 and counts["factorizations"] > 0
    assert none == dict(deformations=0, factorizations=0, local_factorizations=0)
    assert np.array_equal(a.w_cup, b.w_cup) and np.array_equal(a.w_head, b.w_head)
    assert np.array_equal(a.warm_h, b.warm_h) and np.array_equal(a.warm_p, b.warm_p)
    assert [r["steps_solved"] for r in a.records] == [r["steps_solved"] for r in b.records]
    assert sorted(a.preconditioners) == sorted(b.preconditioners) == list(range(8))
    for slot, d in a.preconditioners.items():
        assert sorted(d) == sorted(b.preconditioners[slot])
        for key in d:
            assert np.array_equal(d[key], b.preconditioners[slot][key]), (slot, key)
    assert sim_b.bounds == segment_bounds(8, 2)


def test_the_processes_solve_with_the_callers_solver_settings():
    """A solver variant set on the model (not in the scenario) reaches the segments'
    processes: with a tighter Newton tolerance, processes and one process agree bit for bit,
    and both differ from the default (so the variant changed the solve)."""
    _, a, _ = _steps(True, pressure_tolerance=1e-7)
    _, b, _ = _steps(False, pressure_tolerance=1e-7)
    _, c, _ = _steps(False)
    assert np.array_equal(a.w_cup, b.w_cup) and np.array_equal(a.warm_h, b.warm_h)
    assert not np.array_equal(a.warm_p, c.warm_p)


def test_a_convergence_error_in_a_segment_process_reaches_the_caller_whole():
    err = ConvergenceError("step 3 did not converge", [1.0, 0.5, 0.4], dict(dt=0.01))
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is ConvergenceError and str(back) == str(err)
    assert back.history == err.history and back.inputs == err.inputs
    # a segment that cannot converge in one Newton iteration, marched in its process
    d = {**TINY, "numerics": {**TINY["numerics"], "max_iterations": 1}}
    sc = scenario_from_dict(d)
    model = build_model(sc)
    bounds = segment_bounds(8, 2)
    pool = SegmentPool(sc, bounds)
    try:
        n = model.grid.shape
        p0 = np.zeros((8, *n))
        e0 = np.zeros((8, 3))
        h0 = np.full((8, *n), sc.radial_clearance)
        task = SegmentTask.of(4, 8, h0[3], _Warm(p0, e0, h0),
                              np.broadcast_to(model.h_static(), (8, *n)))
        with pytest.raises(ConvergenceError, match="residual history"):
            pool.execute([task], local=None)
        # the process is still there and answers the next task the same way
        with pytest.raises(ConvergenceError):
            pool.execute([task], local=None)
    finally:
        pool.close()


def _links():
    import multiprocessing as mp

    a, b = mp.get_context("spawn").Pipe()
    return _Link(a), _Link(b)


def _through(src: _Link, dst: _Link, msg, shared: bool = True):
    """``msg`` sent by ``src`` and received by ``dst``, the reader in a thread of its own (as
    the other process reads in a pool: a pipe holds less than such a message)."""
    import threading

    out = []
    reader = threading.Thread(target=lambda: out.append(dst.recv()))
    reader.start()
    src.send(msg, shared)
    reader.join(timeout=60)
    assert out, "the message did not arrive"
    return out[0]


def _root(a):
    """The object that owns the memory of array ``a`` (through arrays and memoryviews)."""
    while True:
        if isinstance(a, np.ndarray) and a.base is not None:
            a = a.base
        elif isinstance(a, memoryview):
            a = a.obj
        else:
            return a


def _same(x, y):
    assert type(x) is type(y)
    if isinstance(x, np.ndarray):
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes()  # every bit, NaN and −0 included
    elif isinstance(x, (tuple, list)):
        assert len(x) == len(y)
        for u, v in zip(x, y):
            _same(u, v)
    elif isinstance(x, dict):
        assert list(x) == list(y)
        for k in x:
            _same(x[k], y[k])
    else:
        assert x == y


@pytest.mark.skipif(not hasattr(os, "memfd_create"), reason="shared regions need memfd")
def test_a_large_message_goes_through_the_shared_region_bit_for_bit():
    """The arrays of a large message go through the sender's shared region (made, then
    remade larger), a small one through the pipe; what arrives equals what was sent in every
    bit and type, owns its memory (the next message, written over the same region, leaves it
    as it was) and leaves no descriptor open."""
    fds = len(os.listdir("/proc/self/fd"))
    a, b = _links()
    rng = np.random.default_rng(3)
    big = rng.standard_normal((50, 64, 64))
    big[0, 0, :3] = [np.nan, -0.0, np.inf]
    msg = ("run", {"p": big, "e": rng.standard_normal((50, 3)),
                   "t": big[:, ::2, 1::3],  # not contiguous: in the pickle itself
                   "i": np.arange(7, dtype=np.int32), "n": 3, "s": "x"})
    try:
        got = _through(a, b, msg)
        _same(got, msg)
        assert a._out is not None and len(a._out) >= big.nbytes
        assert got[1]["p"].flags.writeable and got[1]["p"].flags.aligned
        # each array in memory of its own: one kept does not keep the message's others alive
        assert _root(got[1]["p"]) is not _root(got[1]["e"])
        first = len(a._out)
        larger = ("ok", rng.standard_normal((3, *big.shape)))
        # the region grows: a new one, its descriptor sent with the message
        _same(_through(a, b, larger), larger)
        assert len(a._out) > first
        assert not np.any(_through(a, b, ("ok", np.zeros_like(big)))[1])  # the same region
        _same(got, msg)  # the first message's arrays are the receiver's own
        small = ("ok", np.ones(_SHARED_FROM // 16))
        _same(_through(b, a, small), small)
        assert b._out is None  # under the threshold: through the pipe
        _same(_through(b, a, msg, shared=False), msg)  # through the pipe when asked
        assert b._out is None
    finally:
        a.close()
        b.close()
    assert len(os.listdir("/proc/self/fd")) == fds


def test_without_a_region_every_message_goes_through_the_pipe(monkeypatch):
    """Where no shared region can be made (memfd refused), the link says nothing and sends
    through the pipe, the same bits."""
    def refused(*args):
        raise OSError(38, "Function not implemented")

    monkeypatch.setattr(os, "memfd_create", refused, raising=False)
    a, b = _links()
    msg = ("ok", np.random.default_rng(5).standard_normal((20, 64, 64)))
    try:
        _same(_through(a, b, msg), msg)
        assert a._out is None and not a._regions
        _same(_through(a, b, msg), msg)
    finally:
        a.close()
        b.close()


class _Warm:
    def __init__(self, p, e, h):
        self.p, self.e, self.h = p, e, h


def test_a_segment_process_that_dies_is_reported():
    sc = scenario_from_dict(TINY)
    pool = SegmentPool(sc, segment_bounds(8, 2))
    try:
        proc = pool._procs[0]
        proc.kill()
        proc.join(timeout=10)
        with pytest.raises(WorkerError, match="segment 1"):
            pool.changed()
    finally:
        pool.close()


_ORPHAN = """
import os, signal, sys
from hipwear.config import scenario_from_dict
from hipwear.lubrication.cycle import segment_bounds
from hipwear.workers import SegmentPool
if __name__ == "__main__":
    pool = SegmentPool(scenario_from_dict({"numerics": {"n_theta": 16, "n_phi": 16,
                                                        "steps_per_cycle": 8}}),
                       segment_bounds(8, 4))
    print(" ".join(str(p.pid) for p in pool._procs), flush=True)
    os.kill(os.getpid(), signal.SIGKILL)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as f:
            return "\\tZ" not in next(x for x in f if x.startswith("State:"))
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_segment_processes_end_when_their_owner_is_killed(tmp_path):
    """A run killed with SIGKILL leaves no segment process behind: each reads the end of its
    pipe and stops."""
    script = tmp_path / "owner.py"
    script.write_text(_ORPHAN)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == -signal.SIGKILL
    pids = [int(x) for x in out.stdout.split()]
    assert len(pids) == 3
    deadline = time.time() + 60
    while time.time() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids)
    assert os.getpid() not in pids


def test_one_blas_thread_unless_the_user_set_the_threads():
    # the runs' parallelism is their processes: the command line pins its BLAS to one thread
    # (and the processes it starts), but keeps a user's own setting
    import subprocess
    import sys

    code = ("import os, numpy, threadpoolctl, hipwear\n"
            "pinned = hipwear.pin_one_blas_thread()\n"
            "n = [i['num_threads'] for i in threadpoolctl.threadpool_info()"
            " if i['user_api'] == 'blas']\n"
            "print(pinned, max(n), os.environ.get('OPENBLAS_NUM_THREADS'))\n")
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                        "BLIS_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out == ["True", "1", "1"]
    out = subprocess.run([sys.executable, "-c", code], env={**env, "OPENBLAS_NUM_THREADS": "2"},
                         capture_output=True, text=True, check=True).stdout.split()
    assert out[0] == "False" and out[2] == "2"
