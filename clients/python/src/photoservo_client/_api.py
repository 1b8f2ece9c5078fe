"""The REST API without I/O: each operation as a `Call` (method, path, body, what the reply
is), and the reply decoded or turned into a `PhotoservoError`. `Client` and `AsyncClient`
execute the same calls, one over a blocking connection and one over asyncio.

Request bodies are built from the keyword arguments given, and only those: the server fills in
the rest from its configuration and judges every value (its 422 names the field).
"""

from __future__ import annotations

import json
from urllib.parse import quote
from dataclasses import dataclass, field
from typing import Any, Generic, Literal, TypeVar, cast

from pydantic import BaseModel

from . import models as m
from .errors import PhotoservoError

T = TypeVar("T")
M = TypeVar("M", bound=BaseModel)

Kind = Literal["json", "bytes", "text"]


@dataclass(frozen=True)
class Call(Generic[T]):
    """One request and how its success reads."""

    method: str
    path: str
    body: dict[str, Any] | None = None
    params: dict[str, Any] = field(default_factory=dict)
    reply: type[BaseModel] | None = None
    kind: Kind = "json"

    def decode(self, status: int, content: bytes) -> T:
        """The reply of a success, or the server's error raised."""
        if status >= 400:
            raise error_of(status, content)
        if self.kind == "bytes":
            return cast(T, content)
        if self.kind == "text":
            return cast(T, content.decode("utf-8"))
        assert self.reply is not None
        return cast(T, self.reply.model_validate_json(content))


def error_of(status: int, content: bytes) -> PhotoservoError:
    """The server's `{error, field?}` body as an exception (any body: the status stands)."""
    try:
        body = m.ErrorBody.model_validate_json(content)
        return PhotoservoError(status, body.error, body.field)
    except ValueError:
        return PhotoservoError(status, content.decode("utf-8", "replace").strip() or f"HTTP {status}", None)


def _given(**kwargs: Any) -> dict[str, Any]:
    return {k: v for k, v in kwargs.items() if v is not None}


def _json(method: str, path: str, reply: type[M], body: dict[str, Any] | None = None,
          params: dict[str, Any] | None = None) -> Call[M]:
    return Call(method, path, body, params or {}, reply)


AXES = ("x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg")


def pose_fields(pose: dict[str, float]) -> dict[str, float]:
    """A pose given by axis (`x_um=`, ..., `rz_deg=`; `x=`, ..., `rz=` too), checked by name."""
    out: dict[str, float] = {}
    short = {a.split("_")[0]: a for a in AXES}
    for k, v in pose.items():
        name = short.get(k, k)
        if name not in AXES:
            raise TypeError(f"unknown axis {k!r} (axes: {', '.join(AXES)})")
        out[name] = float(v)
    return out


def health() -> Call[m.Health]:
    return _json("GET", "/api/health", m.Health)


def state() -> Call[m.StateResponse]:
    return _json("GET", "/api/state", m.StateResponse)


def move(pose: dict[str, float], relative: bool) -> Call[m.MoveResponse]:
    body: dict[str, Any] = pose_fields(pose)
    if relative:
        body["relative"] = True
    return _json("POST", "/api/stage/move", m.MoveResponse, body)


def halt() -> Call[m.Halted]:
    return _json("POST", "/api/stage/halt", m.Halted)


def capture_desired(**acquisition: Any) -> Call[m.DesiredInfo]:
    return _json("POST", "/api/desired", m.DesiredInfo, _given(**acquisition))


def start_run(target: str | None, servo: dict[str, Any]) -> Call[m.Created]:
    return _json("POST", "/api/runs", m.Created, _given(target=target, **servo))


def runs(**query: Any) -> Call[m.RunList]:
    return _json("GET", "/api/runs", m.RunList, params=_given(**query))


def run(run_id: int) -> Call[m.RunRecord]:
    return _json("GET", f"/api/runs/{int(run_id)}", m.RunRecord)


def stop_run(run_id: int) -> Call[m.Stopping]:
    return _json("POST", f"/api/runs/{int(run_id)}/stop", m.Stopping)


def telemetry(run_id: int) -> Call[m.TelemetryList]:
    return _json("GET", f"/api/runs/{int(run_id)}/telemetry.json", m.TelemetryList)


def telemetry_csv(run_id: int) -> Call[str]:
    return Call("GET", f"/api/runs/{int(run_id)}/telemetry.csv", kind="text")


def run_image(run_id: int, name: str) -> Call[bytes]:
    return Call("GET", f"/api/runs/{int(run_id)}/images/{name}.png", kind="bytes")


def live_image(name: str) -> Call[bytes]:
    return Call("GET", f"/api/images/{name}.png", kind="bytes")


def noise_map(frames: int | None) -> Call[m.NoiseSummary]:
    return _json("POST", "/api/noise-map", m.NoiseSummary, _given(frames=frames))


def calibrate(**request: Any) -> Call[m.CalibrationInfo]:
    return _json("POST", "/api/calibrate", m.CalibrationInfo, _given(**request))


def revert_calibration() -> Call[m.CalibrationRevert]:
    return _json("POST", "/api/calibration/revert", m.CalibrationRevert)


def create_target(name: str, replace: bool, acquisition: dict[str, Any]) -> Call[m.TargetInfo]:
    body = _given(name=name, **acquisition)
    if replace:
        body["replace"] = True
    return _json("POST", "/api/targets", m.TargetInfo, body)


def targets() -> Call[m.TargetList]:
    return _json("GET", "/api/targets", m.TargetList)


def target(name: str) -> Call[m.TargetInfo]:
    return _json("GET", f"/api/targets/{_segment(name)}", m.TargetInfo)


def delete_target(name: str) -> Call[m.Deleted]:
    return _json("DELETE", f"/api/targets/{_segment(name)}", m.Deleted)


def target_image(name: str) -> Call[bytes]:
    return Call("GET", f"/api/targets/{_segment(name)}/image.png", kind="bytes")


def start_plan(body: dict[str, Any]) -> Call[m.Created]:
    return _json("POST", "/api/plans", m.Created, _given(**body))


def plans(**query: Any) -> Call[m.PlanList]:
    return _json("GET", "/api/plans", m.PlanList, params=_given(**query))


def plan(plan_id: int) -> Call[m.PlanRecord]:
    return _json("GET", f"/api/plans/{int(plan_id)}", m.PlanRecord)


def stop_plan(plan_id: int) -> Call[m.Stopping]:
    return _json("POST", f"/api/plans/{int(plan_id)}/stop", m.Stopping)


def plan_summary(plan_id: int) -> Call[m.PlanSummary]:
    return _json("GET", f"/api/plans/{int(plan_id)}/summary", m.PlanSummary)


def plan_summary_csv(plan_id: int) -> Call[str]:
    return Call("GET", f"/api/plans/{int(plan_id)}/summary.csv", kind="text")


def _segment(name: str) -> str:
    """A target's name as one path segment (the server's names need no escaping; others are
    escaped so that the server answers 404 for them, not another route)."""
    return quote(name, safe="")


def ended(state: m.RunState | m.PlanState) -> bool:
    """Whether a run or a plan in this state has ended (every state but `running`)."""
    return state.value != "running"


def dumps(body: dict[str, Any] | None) -> bytes | None:
    return None if body is None else json.dumps(body).encode()
