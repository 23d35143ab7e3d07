"""What the embedded cluster's workers keep off the terminal (``bmpc.sim.runner.dask_client``).

Imported only where a cluster starts: it imports Dask's ``distributed``."""

from __future__ import annotations

import logging

from distributed import WorkerPlugin

HEARTBEAT_FAILED = "Failed to communicate with scheduler during heartbeat."  # distributed.worker's message


class QuietHeartbeat(WorkerPlugin):
    """Drops a worker's report of a heartbeat its scheduler did not answer, logged at ERROR with a
    traceback. While the embedded cluster closes, a worker's heartbeat can meet the scheduler
    closing its connection, and Dask then printed "distributed.comm.core.CommClosedError ...
    heartbeat_worker" after a run that went well (seen once in about 30 runs of ``bmpc simulate``).
    A scheduler that is really gone (the client killed) is the client's to report; its workers
    close themselves after ``DEATH_TIMEOUT`` s all the same. Registered as a plugin, it also reaches
    a worker that a nanny restarts."""

    def setup(self, worker) -> None:
        logging.getLogger("distributed.worker").addFilter(drop_heartbeat_failure)


def drop_heartbeat_failure(record: logging.LogRecord) -> bool:
    """A logging filter: False (drop) for the failed heartbeat's report, True for any other record."""
    return record.msg != HEARTBEAT_FAILED
