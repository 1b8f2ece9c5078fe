"""`AsyncClient`: `Client`'s methods over asyncio (httpx's async client, websockets' asyncio
client), on the same `_api` calls."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator
from typing import Any, TypeVar

import httpx
from websockets.asyncio.client import ClientConnection, connect

from . import _api, _stream
from . import models as m
from .client import POLL_S

T = TypeVar("T")


class AsyncClient:
    """The lab server at `base_url`, from asyncio code (a Bluesky RunEngine's loop, a notebook)."""

    def __init__(self, base_url: str, token: str | None = None, timeout: float = 120.0) -> None:
        self.base_url = base_url.rstrip("/")
        self.token = token
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.AsyncClient(base_url=self.base_url, headers=headers, timeout=timeout)
        self.targets = AsyncTargets(self)
        self.plans = AsyncPlans(self)

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        await self._http.aclose()

    async def call(self, c: _api.Call[T]) -> T:
        r = await self._http.request(c.method, c.path, content=_api.dumps(c.body), params=c.params,
                                     headers={"Content-Type": "application/json"} if c.body is not None else None)
        return c.decode(r.status_code, r.content)

    async def connect_stream(self, topics: list[str]) -> ClientConnection:
        """A WebSocket on `/api/ws` subscribed to `topics`, returned once the server has said so."""
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else None
        ws = await connect(_stream.ws_url(self.base_url), additional_headers=headers, max_size=None)
        await ws.send(_stream.subscribe(topics))
        while not isinstance(_stream.message(await asyncio.wait_for(ws.recv(), 30)), m.SubscribedMessage):
            pass
        return ws

    async def health(self) -> m.Health:
        return await self.call(_api.health())

    async def state(self) -> m.StateResponse:
        return await self.call(_api.state())

    async def move(self, relative: bool = False, wait: bool = True, timeout: float = 120.0,
                   **pose: float) -> m.MoveResponse:
        reply = await self.call(_api.move(pose, relative))
        if wait:
            await self.wait_move(reply.move, timeout)
        return reply

    async def wait_move(self, number: int, timeout: float = 120.0) -> m.StateResponse:
        deadline = time.monotonic() + timeout
        while True:
            s = await self.state()
            if (s.moves or 0) >= number and (s.motion is None or s.motion.value not in ("moving", "settling")):
                return s
            if time.monotonic() > deadline:
                raise TimeoutError(f"move {number} did not end within {timeout} s")
            await asyncio.sleep(POLL_S)

    async def halt(self) -> m.Halted:
        return await self.call(_api.halt())

    async def capture_desired(self, frames: int | None = None, median_window: int | None = None,
                              gaussian_sigma: float | None = None,
                              accuracy: dict[str, float] | None = None) -> m.DesiredInfo:
        return await self.call(_api.capture_desired(frames=frames, median_window=median_window,
                                                    gaussian_sigma=gaussian_sigma, accuracy=accuracy))

    async def image(self, name: str) -> bytes:
        return await self.call(_api.live_image(name.removesuffix(".png")))

    async def noise_map(self, frames: int | None = None) -> m.NoiseSummary:
        return await self.call(_api.noise_map(frames))

    async def calibrate(self, box_um: float | None = None, box_deg: float | None = None,
                        frames: int | None = None, apply: bool | None = None,
                        flat_field: bool | None = None, flat_step_px: float | None = None) -> m.CalibrationInfo:
        return await self.call(_api.calibrate(box_um=box_um, box_deg=box_deg, frames=frames, apply=apply,
                                             flat_field=flat_field, flat_step_px=flat_step_px))

    async def revert_calibration(self) -> m.CalibrationRevert:
        return await self.call(_api.revert_calibration())

    async def start_run(self, target: str | None = None, **servo: Any) -> AsyncRun:
        if "lambda_" in servo:
            servo["lambda"] = servo.pop("lambda_")
        ws = await self.connect_stream(_stream.RUN_TOPICS)
        try:
            created = await self.call(_api.start_run(target, servo))
        except BaseException:
            await ws.close()
            raise
        return AsyncRun(self, created.id, ws)

    async def runs(self, limit: int | None = None, before: int | None = None, method: str | None = None,
                   state: str | None = None, since: float | None = None,
                   until: float | None = None) -> m.RunList:
        return await self.call(_api.runs(limit=limit, before=before, method=method, state=state, since=since,
                                         until=until))

    async def run(self, run_id: int) -> m.RunRecord:
        return await self.call(_api.run(run_id))

    async def stop_run(self, run_id: int) -> m.Stopping:
        return await self.call(_api.stop_run(run_id))

    async def telemetry(self, run_id: int) -> m.TelemetryList:
        return await self.call(_api.telemetry(run_id))

    async def telemetry_csv(self, run_id: int) -> str:
        return await self.call(_api.telemetry_csv(run_id))

    async def run_image(self, run_id: int, name: str) -> bytes:
        return await self.call(_api.run_image(run_id, name.removesuffix(".png")))


class AsyncRun:
    """A run started by `AsyncClient.start_run`."""

    def __init__(self, client: AsyncClient, run_id: int, ws: ClientConnection | None) -> None:
        self.client = client
        self.id = run_id
        self._ws = ws
        self._follower = _stream.RunFollower(run_id)

    @property
    def skipped(self) -> int:
        return self._follower.skipped

    async def stream(self, timeout: float | None = None) -> AsyncIterator[m.TelemetryMessage]:
        """The run's telemetry, every iteration from the first, until the run ends."""
        ws = self._ws
        if ws is None:
            return
        try:
            while not self._follower.ended:
                t = self._follower.feed(await asyncio.wait_for(ws.recv(), timeout))
                if t is not None:
                    yield t
        finally:
            if self._follower.ended:
                await self.aclose()

    async def wait(self, timeout: float | None = None) -> m.RunRecord:
        async def until_ended() -> m.RunRecord:
            async for _ in self.stream():
                pass
            while True:
                r = await self.client.run(self.id)
                if _api.ended(r.state):
                    return r
                await asyncio.sleep(POLL_S)

        return await asyncio.wait_for(until_ended(), timeout)

    async def record(self) -> m.RunRecord:
        return await self.client.run(self.id)

    async def stop(self) -> m.Stopping:
        return await self.client.stop_run(self.id)

    async def aclose(self) -> None:
        if self._ws is not None:
            ws, self._ws = self._ws, None
            await ws.close()


class AsyncTargets:
    def __init__(self, client: AsyncClient) -> None:
        self._c = client

    async def create(self, name: str, replace: bool = False, frames: int | None = None,
                     median_window: int | None = None, gaussian_sigma: float | None = None,
                     accuracy: dict[str, float] | None = None) -> m.TargetInfo:
        return await self._c.call(_api.create_target(name, replace, dict(
            frames=frames, median_window=median_window, gaussian_sigma=gaussian_sigma, accuracy=accuracy)))

    async def list(self) -> list[m.TargetInfo]:
        return (await self._c.call(_api.targets())).targets

    async def get(self, name: str) -> m.TargetInfo:
        return await self._c.call(_api.target(name))

    async def delete(self, name: str) -> m.Deleted:
        return await self._c.call(_api.delete_target(name))

    async def image(self, name: str) -> bytes:
        return await self._c.call(_api.target_image(name))


class AsyncPlans:
    def __init__(self, client: AsyncClient) -> None:
        self._c = client

    async def start(self, steps: list[dict[str, Any]], repeat: int | None = None,
                    on_failure: str | None = None, **rest: Any) -> AsyncPlan:
        created = await self._c.call(_api.start_plan(dict(steps=steps, repeat=repeat, on_failure=on_failure, **rest)))
        return AsyncPlan(self._c, created.id)

    async def list(self, limit: int | None = None, before: int | None = None) -> m.PlanList:
        return await self._c.call(_api.plans(limit=limit, before=before))

    async def get(self, plan_id: int) -> m.PlanRecord:
        return await self._c.call(_api.plan(plan_id))

    async def stop(self, plan_id: int) -> m.Stopping:
        return await self._c.call(_api.stop_plan(plan_id))

    async def summary(self, plan_id: int) -> m.PlanSummary:
        return await self._c.call(_api.plan_summary(plan_id))

    async def summary_csv(self, plan_id: int) -> str:
        return await self._c.call(_api.plan_summary_csv(plan_id))


class AsyncPlan:
    def __init__(self, client: AsyncClient, plan_id: int) -> None:
        self.client = client
        self.id = plan_id

    async def record(self) -> m.PlanRecord:
        return await self.client.plans.get(self.id)

    async def wait(self, timeout: float | None = None) -> m.PlanRecord:
        async def until_ended() -> m.PlanRecord:
            while True:
                p = await self.record()
                if _api.ended(p.progress.state):
                    return p
                await asyncio.sleep(0.25)

        return await asyncio.wait_for(until_ended(), timeout)

    async def summary(self) -> m.PlanSummary:
        return await self.client.plans.summary(self.id)

    async def stop(self) -> m.Stopping:
        return await self.client.plans.stop(self.id)


__all__ = ["AsyncClient", "AsyncRun", "AsyncTargets", "AsyncPlans", "AsyncPlan"]
