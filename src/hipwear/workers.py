"""Processes that march the segments of a wear update's cycle at the same time.

A wear update's cycle is cut into ``numerics.cycle_segments`` ranges of steps
(:func:`hipwear.lubrication.cycle.run_segmented_cycle`), each marched from its own start
film. :class:`SegmentPool` gives every segment but the first its own process, which keeps the
solver's per-instant preconditioners of its segment's instants from one update to the next;
the first segment is marched by the calling process, with its own solver, meanwhile. A
segment's march is a pure function of its task and of the preconditioners of its instants
(``lubrication.cycle.run_segment``), so the result is the same, bit for bit, whether the
segments run in these processes or one after the other in one process
(``tests/test_workers.py``).

The processes are started with ``spawn`` (a fresh interpreter that builds the scenario's
model; no state inherited from a process that may run threads) and end when the pool is
closed or the process that owns the pool ends (their end of the pipe closes). The messages:

* ``("restore", stored)``: factorise these stored preconditioners (``EHLSolver.restore``);
  no answer (an error is reported with the next answer);
* ``("run", task)``: march the task; answers ``("ok", SegmentRun, counts)`` or
  ``("error", exception, counts)``;
* ``("changed",)``: answers the stored form of the preconditioners made or changed since
  the last ``restore`` or ``changed`` (``EHLSolver.stored_preconditioners``), by slot;
* ``("trim",)``, ``("stop",)``.

The arrays of a large message (a task's per-step fields, a segment's result, the stored
preconditioners) do not go through the pipe: :class:`_Link` puts them in a shared memory
region of the sending end, mapped by both ends, and sends only the rest of the pickle. The
pipe copied them about five times (pickled in, written, read, unpickled out): a 20 MB task took
30–80 ms to send at 128², while the main process waited, and the whole transfer of a later
128² update was ≈ 7–10 % of its wall time (NOTES.md, session 32). The bytes are the same, so
the answer is too, bit for bit.
"""

from __future__ import annotations

import mmap
import multiprocessing as mp
import os
import pickle
from multiprocessing import reduction

import numpy as np

__all__ = ["SegmentPool", "WorkerError"]


class WorkerError(RuntimeError):
    """A segment's process failed outside the solver (it died, or its answer was lost)."""


# the out-of-band bytes from which a message's arrays go through the shared region
_SHARED_FROM = 1 << 16
_ALIGN = 64


class _Link:
    """One end of a segment process's pipe (a ``multiprocessing`` connection over a Unix
    socket). :meth:`send` pickles a message with protocol 5; where its out-of-band buffers
    (the contiguous numpy arrays in it) hold at least ``_SHARED_FROM`` bytes and ``shared``
    is true, they are copied into this end's shared region (an anonymous ``memfd`` mapped by
    both ends, so nothing is left behind when a process is killed) and only the pickle's
    in-band bytes and the buffers' places go through the pipe; the region is made, or
    remade larger, as a message needs, and its descriptor then follows the message on the
    socket. :meth:`recv` copies the buffers out of the other end's region at once, so the
    sender may reuse its region for its next message once the receiver has answered one.

    So a shared message must be one the other end answers before the next shared one is
    sent the same way: a task (answered by its result) and every answer (the owner reads it
    before it sends again). ``("restore", ...)``, which is not answered, goes through the
    pipe (``shared=False``). Without ``os.memfd_create`` (not Linux), or once making a region
    has failed, this end sends every message through the pipe."""

    def __init__(self, conn):
        self.conn = conn
        self._regions = hasattr(os, "memfd_create")  # whether this end sends through one
        self._out: mmap.mmap | None = None  # this end's region
        self._in: mmap.mmap | None = None   # the other end's, as last sent

    def send(self, msg, shared: bool = True) -> None:
        if not shared or not self._regions:
            self.conn.send((0, msg))
            return
        bufs: list = []
        head = pickle.dumps(msg, protocol=5, buffer_callback=bufs.append)
        raws = [b.raw() for b in bufs]
        if sum(r.nbytes for r in raws) < _SHARED_FROM:
            self.conn.send((0, msg))
            return
        places, end = [], 0
        for r in raws:
            places.append((end, r.nbytes))
            end += -(-r.nbytes // _ALIGN) * _ALIGN
        fd = None
        if self._out is None or len(self._out) < end:
            size = max(end + end // 4, mmap.PAGESIZE)
            try:
                fd = os.memfd_create("hipwear-segment", os.MFD_CLOEXEC)
                try:
                    os.ftruncate(fd, size)
                    region = mmap.mmap(fd, size)
                except BaseException:
                    os.close(fd)
                    raise
            except OSError:
                # no region to be had (memfd refused, memory): the pipe, from now on
                self._regions = False
                self.conn.send((0, msg))
                return
            if self._out is not None:
                self._out.close()
            self._out = region
        for (at, n), r in zip(places, raws):
            self._out[at:at + n] = r
        try:
            self.conn.send((1, head, places, end, None if fd is None else len(self._out)))
            if fd is not None:
                reduction.send_handle(self.conn, fd, None)
        finally:
            if fd is not None:
                os.close(fd)  # the mapping stays; the other end holds its own descriptor

    def recv(self):
        msg = self.conn.recv()
        if msg[0] == 0:
            return msg[1]
        _, head, places, end, size = msg
        if size is not None:
            fd = reduction.recv_handle(self.conn)
            try:
                region = mmap.mmap(fd, size, access=mmap.ACCESS_READ)
            finally:
                os.close(fd)
            if self._in is not None:
                self._in.close()
            self._in = region
        # each buffer copied into memory of its own, so that an array kept from a message
        # (one stored preconditioner of many, say) does not keep the others alive
        bufs = [np.frombuffer(self._in, np.uint8, count=n, offset=at).copy()
                for at, n in places]
        return pickle.loads(head, buffers=bufs)

    def close(self) -> None:
        for region in (self._out, self._in):
            if region is not None:
                region.close()
        self._out = self._in = None
        self.conn.close()


def _serve(conn, scenario, solver_settings=None) -> None:
    """The loop of one segment's process (module docstring); ``solver_settings``: the
    ``SolverSettings`` its solver uses (None: the scenario's)."""
    # one BLAS thread: the segment's process is the parallel unit (numpy is loaded by now,
    # so the environment variable alone would come too late; _blas.pin_one_thread)
    from ._blas import pin_one_thread

    pin_one_thread(force=True)
    from .lubrication.cycle import run_segment
    from .model import build_model, cycle_settings

    model = build_model(scenario)
    solver = model.solver
    if solver_settings is not None:
        solver.settings = solver_settings
    s = model.samples
    settings = cycle_settings(scenario)
    count = [0]
    deform = solver.deform

    def counted(x):
        count[0] += 1
        return deform(x)

    solver.deform = counted  # the deformation evaluations, reported with every answer
    link = _Link(conn)
    sent: dict[int, tuple] = {}
    pending: BaseException | None = None

    def counts():
        return dict(deformations=count[0], factorizations=solver.factorizations,
                    local_factorizations=solver.local_factorizations)

    while True:
        try:
            msg = link.recv()
        except (EOFError, OSError):
            return  # the owner is gone
        kind = msg[0]
        if kind == "stop":
            return
        if kind == "restore":
            try:
                solver.restore(msg[1])
            except Exception as exc:  # noqa: BLE001 (reported with the next answer)
                pending = exc
            sent = solver.slot_versions()
        elif kind == "trim":
            solver.trim_memory()
        elif kind == "changed":
            now = solver.slot_versions()
            stored = solver.stored_preconditioners()
            link.send({k: stored[k] for k, m in now.items() if sent.get(k) != m})
            sent = now
        elif kind == "run":
            if pending is not None:
                exc, pending = pending, None
                _send(link, ("error", exc, counts()))
                continue
            try:
                run = run_segment(solver, s.load, s.omega, s.dt, model.cold, settings, msg[1])
            except Exception as exc:  # noqa: BLE001 (re-raised by the owner)
                _send(link, ("error", exc, counts()))
            else:
                link.send(("ok", run, counts()))


def _send(link: _Link, msg) -> None:
    try:
        pickle.dumps(msg[1])
    except Exception:  # noqa: BLE001
        msg = (msg[0], RuntimeError(repr(msg[1])), msg[2])
    link.send(msg)


class SegmentPool:
    """One process for each of the segments ``1..segments−1`` of ``scenario``'s cycle.

    :meth:`execute` marches a list of tasks: those of segment 0 with ``local`` (the caller's
    own solver), the others in their processes, all at the same time. ``solver_settings``:
    the ``SolverSettings`` of the processes' solvers, which should be the caller's, as they
    are when the pool is made (None: the scenario's, which a caller that changed its
    solver's settings does not have)."""

    def __init__(self, scenario, bounds, solver_settings=None):
        self.bounds = tuple(bounds)
        ctx = mp.get_context("spawn")
        self._links = []
        self._procs = []
        for _ in self.bounds[1:]:
            ours, theirs = ctx.Pipe()
            proc = ctx.Process(target=_serve, args=(theirs, scenario, solver_settings),
                               daemon=True, name="hipwear-segment")
            proc.start()
            theirs.close()
            self._links.append(_Link(ours))
            self._procs.append(proc)
        self._counts = [dict(deformations=0, factorizations=0, local_factorizations=0)
                        for _ in self._procs]

    # --- the owner's side ------------------------------------------------------------------
    def segment_of(self, k0: int) -> int:
        for s, (a, _) in enumerate(self.bounds):
            if a == k0:
                return s
        raise ValueError(f"no segment starts at step {k0}; segments {self.bounds}")

    def slots(self, s: int) -> range:
        return range(*self.bounds[s])

    def restore(self, stored: dict) -> None:
        """Each process factorises the stored preconditioners of its own instants (``{}``:
        it forgets its preconditioners). Does not wait for it."""
        for s in range(1, len(self.bounds)):
            r = self.slots(s)
            # not answered, so through the pipe (_Link)
            self._send(s, ("restore", {k: v for k, v in stored.items() if k in r}),
                       shared=False)

    def trim(self) -> None:
        for s in range(1, len(self.bounds)):
            self._send(s, ("trim",))

    def changed(self) -> dict:
        """The stored form of the preconditioners the processes made or changed since the
        last :meth:`restore` or :meth:`changed`, by slot."""
        out: dict = {}
        for s in range(1, len(self.bounds)):
            self._send(s, ("changed",))
        for s in range(1, len(self.bounds)):
            out.update(self._recv(s))
        return out

    def execute(self, tasks, local):
        """:func:`~hipwear.lubrication.cycle.run_segment` of each task, in order: segment
        0's by ``local(task)`` in this process, the others in theirs, at the same time.
        An error in any (the first in segment order) is raised after all have answered."""
        owners = [self.segment_of(t.k0) for t in tasks]
        for s, t in zip(owners, tasks):
            if s:
                self._send(s, ("run", t))
        out: list = [None] * len(tasks)
        errors: list = []
        for i, (s, t) in enumerate(zip(owners, tasks)):
            if not s:
                try:
                    out[i] = local(t)
                except Exception as exc:  # noqa: BLE001 (raised below, in segment order)
                    errors.append((s, exc))
        for i, s in enumerate(owners):
            if s:
                kind, value, counts = self._recv(s)
                self._counts[s - 1] = counts
                if kind == "ok":
                    out[i] = value
                else:
                    errors.append((s, value))
        if errors:
            raise min(errors, key=lambda x: x[0])[1]
        return out

    def counts(self) -> dict:
        """Deformation evaluations and factorisations of all the processes so far."""
        keys = ("deformations", "factorizations", "local_factorizations")
        return {k: sum(c[k] for c in self._counts) for k in keys}

    def close(self) -> None:
        for link in self._links:
            try:
                link.send(("stop",))
            except (OSError, ValueError):
                pass
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
        for link in self._links:
            link.close()
        self._links, self._procs = [], []

    # --- the pipes -------------------------------------------------------------------------
    def _send(self, s: int, msg, shared: bool = True) -> None:
        try:
            self._links[s - 1].send(msg, shared)
        except (OSError, ValueError) as exc:
            raise WorkerError(f"the process of cycle segment {s} is gone ({exc})") from exc

    def _recv(self, s: int):
        try:
            return self._links[s - 1].recv()
        except (EOFError, OSError, RuntimeError) as exc:  # (RuntimeError: a lost descriptor)
            proc = self._procs[s - 1]
            raise WorkerError(f"the process of cycle segment {s} ended (exit code "
                              f"{proc.exitcode}) before it answered") from exc
