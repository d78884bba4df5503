"""Work done off the command path, for a diagram that drives real hardware.

The completion, the grasp ranking and the motion planning take seconds. Run
inside the simulator's events, they stop it, and with it the command stream
that a robot's driver expects every few milliseconds (Drake's Franka driver
takes a command older than its ``expire_sec``, 50 ms in its example, as
expired). A thread beside the simulator is not enough: the planning is Python
and holds Python's lock for tens of milliseconds at a time.

So on hardware the three jobs run in one ``PlanningWorker``: a process of its
own (spawned, at a lower scheduling priority than the diagram's), which is sent
each system's service object once, when the trial is built. A job's request
and its result cross the process boundary as plain pickled data (Drake's
configuration structs and trajectories as ``systems.pickling`` writes them);
the diagram's systems only look whether a job is done at each check. A result
the next jobs take as input (the shape estimate: 50 MB of sampled grids, whose
pickling alone held Python's lock for 60-85 ms) stays in the worker too, and
goes back there as a ``WorkerResult`` reference, not as itself. In
simulation (no worker) the job runs in the event itself, so a trial's outcome
does not depend on how fast the machine is, and the worker's job gives the
same result, to the bit, as the inline one.

``Simulator.AdvanceTo`` releases Python's lock, and Drake then calls Python
handlers subscribed on the bus (``DrakeLcm.Subscribe``) in a way that can
corrupt memory beside another Python thread: listen with
``LcmSubscriberSystem`` or from another process.
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import pickle
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from typing import Hashable

import usn_drake.systems.pickling  # noqa: F401  (Drake values made picklable, in this process)

WORKER_NICENESS = 10      # the worker yields the cores to the diagram and the robot's drivers
# The modules of the results' classes, imported before the diagram starts: unpickling a result
# would import them otherwise (1.6 s for the grasps' in a fresh process, Python's lock held).
RESULT_MODULES = ("usn_drake.systems.records", "usn_drake.grasping.grasp", "usn_drake.planning.grasp_motion")

_services: dict[str, object] = {}      # the worker process's installed services
_results: dict = {}                    # the worker process's kept results, by WorkerResult


@dataclass(frozen=True)
class WorkerResult:
    """A job's result kept in the worker: sent in its place when a later job takes it."""

    job: str
    key: Hashable


def _start_worker() -> None:
    import usn_drake.systems.pickling  # noqa: F401, F811  (and in the worker; deliberate, as at the top)

    try:
        os.nice(WORKER_NICENESS)
    except OSError:
        pass


def _install(key: str, payload: bytes) -> None:
    _services[key] = pickle.loads(payload)


def _call(key: str, method: str, args: tuple, keep: WorkerResult | None = None):
    args = tuple(_results[a] if isinstance(a, WorkerResult) else a for a in args)
    result = getattr(_services[key], method)(*args)
    if keep is not None:     # only the job's newest result is kept
        for old in [k for k in _results if k.job == keep.job]:
            del _results[old]
        _results[keep] = result
    return result


class PlanningWorker:
    """One worker process for a trial's heavy jobs, run one at a time in the order given."""

    _keys = itertools.count()

    def __init__(self):
        import importlib

        for module in RESULT_MODULES:
            importlib.import_module(module)
        self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_start_worker)
        self._installs: list[Future] = []
        self._kept: dict[int, tuple[object, WorkerResult]] = {}    # id(our copy) -> (it, its reference)

    def install(self, name: str, service) -> str:
        """Send ``service`` to the worker (pickled here and now, so an object that cannot cross
        fails at once, naming itself); returns the key its jobs are called by."""
        try:
            payload = pickle.dumps(service)
        except Exception as exc:
            raise TypeError(f"the {name} service ({type(service).__name__}) cannot be sent to the planning "
                            f"worker: {exc}") from exc
        key = f"{name}-{next(self._keys)}"
        self._installs.append(self._pool.submit(_install, key, payload))
        return key

    def submit(self, key: str, method: str, args: tuple, keep: WorkerResult | None = None) -> Future:
        """Run ``method`` of the service ``key`` on ``args``; a result the worker kept goes as
        its reference. ``keep``: keep this job's result there under that reference."""
        sent = tuple(self._kept[id(a)][1] if id(a) in self._kept and self._kept[id(a)][0] is a else a for a in args)
        return self._pool.submit(_call, key, method, sent, keep)

    def kept(self, result, reference: WorkerResult) -> None:
        """``result`` (this process's copy) is kept in the worker under ``reference``."""
        for old in [i for i, (_, ref) in self._kept.items() if ref.job == reference.job]:
            del self._kept[old]
        self._kept[id(result)] = (result, reference)

    def close(self) -> None:
        """Stop the worker; a job still running is abandoned."""
        self._pool.shutdown(wait=False, cancel_futures=True)
        processes = getattr(self._pool, "_processes", None) or {}
        for process in list(processes.values()):
            process.terminate()


class BackgroundJob:
    """At most one job at a time for ``service``, known by a key (e.g. the request it serves).
    Without a worker (simulation) ``poll`` runs the job in the caller, at once."""

    def __init__(self, name: str, service, worker: PlanningWorker | None = None, keep: bool = False):
        """``keep``: the worker keeps each result, for later jobs that take it as input."""
        self._name = name
        self.service = service
        self._worker = worker
        self._keep = keep
        self._service_key = None if worker is None else worker.install(name, service)
        self._key: Hashable = None
        self._future: Future | None = None

    @property
    def background(self) -> bool:
        return self._worker is not None

    def poll(self, key: Hashable, start) -> tuple[bool, object]:
        """(done, result) of the job ``key``. The first call for a key calls ``start()`` on this
        thread (it reads the inputs, e.g. from a Drake context) and returns ``(method, args)``:
        the service's method to run on them; later calls only look. The job's exception is
        raised here when it ends."""
        if self._worker is None:
            method, args = start()
            return True, getattr(self.service, method)(*args)
        if self._key != key or self._future is None:
            method, args = start()
            keep = WorkerResult(self._name, key) if self._keep else None
            self._key, self._future = key, self._worker.submit(self._service_key, method, args, keep)
        if not self._future.done():
            return False, None
        future, self._key, self._future = self._future, None, None
        result = future.result()
        if self._keep:
            self._worker.kept(result, WorkerResult(self._name, key))
        return True, result

    @property
    def running(self) -> bool:
        return self._future is not None and not self._future.done()
