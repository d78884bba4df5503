"""Work done off the simulator's thread, for a diagram that drives real hardware.

The completion, the grasp ranking and the motion planning take seconds. Run
inside the simulator's events, they stop it, and with it the command stream
that a robot's driver expects every few milliseconds (Drake's Franka driver
takes a command older than its ``expire_sec``, 50 ms in its example, as
expired). With ``background`` each of those systems hands its job to a worker
thread of its own and looks at it at every check, while the diagram keeps
stepping and publishing. In simulation the job runs in the event itself, as
before, so a trial's outcome does not depend on how fast the machine is.

Two things to know with threads beside a running simulator (pydrake 1.51.1):
``Simulator.AdvanceTo`` releases Python's lock, and Drake then calls Python
handlers subscribed on the bus (``DrakeLcm.Subscribe``) in a way that corrupted
memory while a worker ran (4 of 10 loopback runs crashed, 0 of 12 without such a
handler): listen with ``LcmSubscriberSystem`` or from another process. And the
workers are ordinary threads, so a run stopped mid-job (Ctrl-C) exits once the
job in hand is done, seconds later.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from typing import Callable, Hashable


class BackgroundJob:
    """At most one job at a time, known by a key (e.g. the request it serves). With
    ``background`` False (simulation) ``poll`` runs the job in the caller, at once."""

    def __init__(self, name: str, background: bool = True):
        self._name = name
        self.background = background
        self._pool: ThreadPoolExecutor | None = None
        self._key: Hashable = None
        self._future: Future | None = None

    def poll(self, key: Hashable, start: Callable[[], Callable[[], object]]) -> tuple[bool, object]:
        """(done, result) of the job ``key``. The first call for a key calls ``start()`` on this
        thread (it reads the inputs, e.g. from a Drake context) and runs the function it returns
        on the worker; later calls only look. The job's exception is raised here when it ends."""
        if not self.background:
            return True, start()()
        if self._key != key or self._future is None:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(1, thread_name_prefix=self._name)
            self._key, self._future = key, self._pool.submit(start())
        if not self._future.done():
            return False, None
        future, self._key, self._future = self._future, None, None
        return True, future.result()

    @property
    def running(self) -> bool:
        return self._future is not None and not self._future.done()
