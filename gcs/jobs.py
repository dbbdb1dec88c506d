"""Long operations of the daemon as jobs: each runs in its own thread, one at a time, and is
followed through ``GET /jobs/{id}`` (state, progress, result or error) instead of holding an
HTTP request open past a client's timeout.
"""
from __future__ import annotations

import enum
import itertools
import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger(__name__)
KEEP_JOBS = 50  # finished jobs remembered for GET /jobs (the oldest are forgotten first)
INTERNAL_ERROR = 500  # the status of a failure that is a bug (``Failure.status_code``); 502 is a vehicle's refusal


class JobState(str, enum.Enum):
    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"


class JobKind(str, enum.Enum):
    PLAN = "plan"
    UPLOAD = "upload"
    START = "start"


@dataclass(frozen=True)
class Failure:
    """Why a job (or a request) failed, as the HTTP status it would have answered with."""

    status_code: int  # 422 bad input, 409 conflict, 502 a vehicle failed, 500 a bug
    detail: str
    vehicles: tuple[str, ...] = ()


class Busy(Exception):
    """Another job is queued or running (HTTP 409)."""


@dataclass
class Job:
    id: str
    kind: JobKind
    state: JobState = JobState.QUEUED
    created_utc_s: float = field(default_factory=time.time)
    started_utc_s: float | None = None
    finished_utc_s: float | None = None
    #: what the work reports as it goes (stage, counts per vehicle); replaced or updated by the work
    progress: dict[str, Any] = field(default_factory=lambda: {"stage": "queued"})  # until the work says more
    result: Any = None
    error: Failure | None = None
    #: progress computed when asked (a flight's state and clock), merged over ``progress``
    live: Callable[[], dict] | None = None

    @property
    def active(self) -> bool:
        return self.state in (JobState.QUEUED, JobState.RUNNING)

    def current_progress(self) -> dict[str, Any]:
        return {**self.progress, **(self.live() if self.live is not None else {})}


class JobBoard:
    """The jobs of one daemon: at most one active at a time."""

    def __init__(self, classify: Callable[[BaseException, JobKind], Failure], keep: int = KEEP_JOBS):
        self._classify = classify
        self._keep = keep
        self._jobs: OrderedDict[str, Job] = OrderedDict()
        self._lock = threading.Lock()
        self._numbers = itertools.count(1)

    def active(self) -> Job | None:
        with self._lock:
            return next((j for j in self._jobs.values() if j.active), None)

    def submit(self, kind: JobKind, work: Callable[[Job], Any], check: Callable[[], None] | None = None) -> Job:
        """Run ``work(job)`` in a new thread; its return value is the job's result. ``check()``
        runs first, under the board's lock (its exceptions go to the caller, nothing starts);
        ``Busy`` when another job is active."""
        with self._lock:
            busy = next((j for j in self._jobs.values() if j.active), None)
            if busy is not None:
                raise Busy(f"job {busy.id} ({busy.kind.value}) is {busy.state.value}: one operation at a time, "
                           f"follow it at /jobs/{busy.id}")
            if check is not None:
                check()
            job = Job(f"{kind.value}-{next(self._numbers)}", kind)
            self._jobs[job.id] = job
            finished = [k for k, j in self._jobs.items() if not j.active]
            for k in finished[:max(0, len(self._jobs) - self._keep)]:
                del self._jobs[k]
        threading.Thread(target=self._run, args=(job, work), name=f"job-{job.id}", daemon=True).start()
        return job

    def _run(self, job: Job, work) -> None:
        job.started_utc_s = time.time()
        job.state = JobState.RUNNING
        try:
            job.result = work(job)
            state = JobState.DONE
        except Exception as exc:  # every failure becomes the job's error, a bug included (with its log)
            job.error = self._classify(exc, job.kind)
            if job.error.status_code == INTERNAL_ERROR:  # a programming error: its traceback, for whoever fixes it
                log.exception("job %s failed", job.id)
            else:  # an expected refusal (bad input, a vehicle that failed a check): what the client is told, one line
                log.warning("job %s failed (%d): %s", job.id, job.error.status_code, job.error.detail)
            state = JobState.FAILED
        job.finished_utc_s = time.time()
        job.state = state  # last: whoever sees the job finished sees its result or error

    def get(self, job_id: str) -> Job:
        """The job (KeyError when unknown or forgotten)."""
        with self._lock:
            return self._jobs[job_id]

    def all(self) -> list[Job]:
        with self._lock:
            return list(self._jobs.values())
