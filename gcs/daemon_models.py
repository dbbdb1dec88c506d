"""The daemon's request and response bodies (pydantic, so that ``/openapi.json`` documents them).

Requests forbid unknown keys (a misspelt ``sed`` is an error, not a default). Floats that may be
infinite (a separation never measured) are sent as null: JSON has no infinity.
"""
from __future__ import annotations

import enum
import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from .flight import FlightState
from .jobs import JobKind, JobState
from .operations import Outcome


def finite(x: float | None) -> float | None:
    """x, or None where JSON cannot carry it (inf, NaN)."""
    return None if x is None or not math.isfinite(x) else float(x)


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ErrorBody(BaseModel):
    detail: str = Field(description="what went wrong, naming the vehicle where there is one")


# --- requests --------------------------------------------------------------------------------
class PlanRequest(Strict):
    seed: int | None = Field(None, ge=0, description="the planner's seed (default: the fleet file's)")
    time_limit_s: float | None = Field(None, gt=0, le=3600, description="planning deadline (default: the fleet "
                                                                        "file's, else 30 s)")


class UploadRequest(Strict):
    vehicles: list[str] | None = Field(None, min_length=1, description="upload to these vehicles only "
                                                                       "(default: every vehicle of the plan)")


class StartRequest(Strict):
    """No options yet: the flight flies the plan the vehicles hold."""


# --- vehicles --------------------------------------------------------------------------------
class VehicleState(str, enum.Enum):
    """``gcs.link.LinkState`` of the live link, or unavailable when there is no link."""

    WAITING = "waiting"  # link open, no HEARTBEAT yet
    CONNECTED = "connected"  # heartbeats arrive
    LOST = "lost"  # heard before, silent now (heartbeat_age_s says how long)
    REBOOTED = "rebooted"  # heartbeats arrive, and its boot time went back a moment ago
    UNAVAILABLE = "unavailable"  # the link cannot be opened (its error says why; tried again when asked)


#: states in which a vehicle takes part in an upload or a start
USABLE = frozenset({VehicleState.CONNECTED, VehicleState.REBOOTED})


class TelemetryOut(BaseModel):
    lat_deg: float | None
    lon_deg: float | None
    alt_rel_m: float | None
    mode: int | None = Field(description="ArduCopter custom mode number")
    mode_name: str | None
    armed: bool
    mission_seq: int | None
    gps_fix: int | None
    satellites: int | None
    battery_pct: int | None
    vehicle_utc_s: float | None


class VehicleOut(BaseModel):
    name: str
    url: str
    sysid: int
    state: VehicleState = Field(description="from the live link, at the time of the request")
    connected: bool = Field(description="heartbeats arrive (connected or rebooted): upload and start use it")
    heartbeat_age_s: float | None = Field(description="real seconds since its last HEARTBEAT (null: never)")
    error: str | None = Field(description="why it is not connected now (null when it is)")
    reboots: int = Field(description="times its boot clock went back since the daemon started")
    dropped_packets: dict[str, int] = Field(description="packets not believed, by reason")
    peer: str | None = Field(description="on UDP, the address the vehicle speaks from")
    telemetry: TelemetryOut | None
    x_m: float | None = Field(None, description="position east in the map frame (m), from its GLOBAL_POSITION_INT")
    y_m: float | None = Field(None, description="position north in the map frame (m)")
    signing: str | None = Field(None, description="a signing problem that explains missing traffic, else null")
    schedule_error_m: float | None = Field(
        None, description="during a flight: distance from its place on the plan at the fleet clock (m); else null")
    status: dict | None = Field(None, description="the vehicle's row of `gcs status --json` (position, heading, "
                                                "ground speed, GPS, EKF, battery, mission, distance to its start)")


# --- results of the operations ----------------------------------------------------------------
class PlanSummary(BaseModel):
    kind: Literal["plan"] = "plan"
    status: str
    planning_time_s: float
    sum_of_arrival_times_s: float | None
    rounds: int
    min_separation_m: float | None
    flyable_min_separation_m: float | None
    encoded_min_separation_m: float | None
    missions_verified: bool
    vehicles: list[str]


class VehicleResultOut(BaseModel):
    ok: bool
    error: str | None
    seconds: float
    outcome: Outcome  # "ok", "failed", "not confirmed" (an abort its telemetry did not confirm)


class UploadResult(BaseModel):
    kind: Literal["upload"] = "upload"
    vehicles: dict[str, VehicleResultOut]


class ParamChangeOut(BaseModel):
    vehicle: str
    name: str
    old: float
    new: float


class FlightReportOut(BaseModel):
    end_tau_s: float
    vehicle_seconds: float
    slow_s: float
    stopped_s: float
    lost_s: float
    min_separation_m: float | None
    max_error_m: dict[str, float]
    arrival_error_s: dict[str, float | None]
    holds: list[tuple[float, str]]


class LostOut(BaseModel):
    vehicle: str
    tau_s: float = Field(description="fleet time (of the clock then flying) at which it was declared lost")
    trouble: str


class ReplanOut(BaseModel):
    tau_s: float = Field(description="fleet time of the old clock at which the others were replanned")
    lost: list[str]
    seconds: float = Field(description="how long planning and judging the new plan took")


class FlightStatus(BaseModel):
    kind: Literal["start"] = "start"
    state: FlightState
    error: str | None = None
    tau_s: float | None = None
    rate: float | None = None
    holds: list[str] = []
    errors_m: dict[str, float] = {}
    parameters_changed: list[ParamChangeOut] = []
    report: FlightReportOut | None = None
    flying: list[str] = Field(default=[], description="the vehicles flying the plan now (lost ones left out)")
    lost: list[LostOut] = []
    replans: list[ReplanOut] = []


class AbortOut(BaseModel):
    flight: FlightStatus | None = Field(description="the flight that was cancelled, if one was in progress")
    vehicles: dict[str, VehicleResultOut] = Field(description="without a flight: each vehicle's stop and landing")


class MissionHeld(BaseModel):
    holds_mission: bool
    detail: str | None = Field(description="why not: what differs, or the link's state")


# --- jobs --------------------------------------------------------------------------------------
class VehicleProgress(BaseModel):
    state: Literal["waiting", "uploading", "verifying", "verified", "failed"]
    items_sent: int = 0
    items: int = 0
    error: str | None = None


class JobProgress(BaseModel):
    stage: str = Field(description="plan: queued, then the planner's stages (environment, attach, shortcuts, "
                                   "hcbs, cdps, done) and encoding; upload: uploading; start: the flight's state")
    stages: list[str] = Field([], description="plan: the stages passed so far, in order")
    detail: str | None = None
    elapsed_s: float | None = None
    round: int | None = Field(None, description="plan: the planner's run (a plan made flyable may take several)")
    vehicles: dict[str, VehicleProgress] = {}
    flight: FlightStatus | None = None
    messages: list[str] = Field([], description="start: what the flight said, newest last")


class JobError(BaseModel):
    status_code: int = Field(description="what it means: 422 bad input, 409 conflict, 502 a vehicle failed, "
                                         "500 a bug")
    detail: str
    vehicles: list[str] = []


JobResult = Annotated[PlanSummary | UploadResult | FlightStatus, Field(discriminator="kind")]


class JobOut(BaseModel):
    job: str = Field(description="its id, for GET /jobs/{id}")
    kind: JobKind
    state: JobState
    created_utc_s: float
    started_utc_s: float | None
    finished_utc_s: float | None
    progress: JobProgress
    result: JobResult | None = None
    error: JobError | None = None


def job_out(job) -> JobOut:
    err = job.error
    return JobOut(job=job.id, kind=job.kind, state=job.state, created_utc_s=job.created_utc_s,
                  started_utc_s=job.started_utc_s, finished_utc_s=job.finished_utc_s,
                  progress=JobProgress(**job.current_progress()), result=job.result,
                  error=None if err is None else JobError(status_code=err.status_code, detail=err.detail,
                                                          vehicles=list(err.vehicles)))

