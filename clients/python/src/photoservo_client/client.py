"""`Client`: the REST API and the run stream over blocking connections (httpx, websockets'
sync client). Every method is one of `_api`'s calls; `AsyncClient` (in `aio`) has the same
methods over asyncio."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any, TypeVar

import httpx
from websockets.sync.client import ClientConnection, connect

from . import _api, _stream
from . import models as m
from .errors import PhotoservoError

T = TypeVar("T")

#: How often the waits without a stream ask the server (moves, plans, a run's last record).
POLL_S = 0.05


class Client:
    """The lab server at `base_url` (`http://127.0.0.1:8080`), with the operator's or the
    viewer's `token` when the server asks for one."""

    def __init__(self, base_url: str, token: str | None = None, timeout: float = 120.0) -> None:
        self.base_url = base_url.rstrip("/")
        self.token = token
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=self.base_url, headers=headers, timeout=timeout)
        self.targets = Targets(self)
        self.plans = Plans(self)

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def call(self, c: _api.Call[T]) -> T:
        """Executes one call: its reply, or `PhotoservoError`."""
        r = self._http.request(c.method, c.path, content=_api.dumps(c.body), params=c.params,
                               headers={"Content-Type": "application/json"} if c.body is not None else None)
        return c.decode(r.status_code, r.content)

    # The stage and the lab.
    def health(self) -> m.Health:
        return self.call(_api.health())

    def state(self) -> m.StateResponse:
        return self.call(_api.state())

    def move(self, relative: bool = False, wait: bool = True, timeout: float = 120.0,
             **pose: float) -> m.MoveResponse:
        """Moves the stage to `pose` (`x_um=`, ..., `rz_deg=`; absent axes stay), or by it with
        `relative`; with `wait`, returns once the move has ended."""
        reply = self.call(_api.move(pose, relative))
        if wait:
            self.wait_move(reply.move, timeout)
        return reply

    def wait_move(self, number: int, timeout: float = 120.0) -> m.StateResponse:
        """Waits until move `number` has ended (the state's `moves` has reached it and the stage
        is neither moving nor settling)."""
        deadline = time.monotonic() + timeout
        while True:
            s = self.state()
            if (s.moves or 0) >= number and (s.motion is None or s.motion.value not in ("moving", "settling")):
                return s
            if time.monotonic() > deadline:
                raise TimeoutError(f"move {number} did not end within {timeout} s")
            time.sleep(POLL_S)

    def halt(self) -> m.Halted:
        return self.call(_api.halt())

    def capture_desired(self, frames: int | None = None, median_window: int | None = None,
                        gaussian_sigma: float | None = None,
                        accuracy: dict[str, float] | None = None) -> m.DesiredInfo:
        """Captures the desired image; `accuracy` (e.g. `{"x_um": 0.005}`) asks how many frames
        bring its part of the bound within it (the reply's `frames_needed`)."""
        return self.call(_api.capture_desired(frames=frames, median_window=median_window,
                                              gaussian_sigma=gaussian_sigma, accuracy=accuracy))

    def image(self, name: str) -> bytes:
        """A live image: `desired`, `current`, `error` or `noise` (PNG)."""
        return self.call(_api.live_image(name.removesuffix(".png")))

    def noise_map(self, frames: int | None = None) -> m.NoiseSummary:
        return self.call(_api.noise_map(frames))

    def calibrate(self, box_um: float | None = None, box_deg: float | None = None,
                  frames: int | None = None, apply: bool | None = None,
                  flat_field: bool | None = None, flat_step_px: float | None = None) -> m.CalibrationInfo:
        return self.call(_api.calibrate(box_um=box_um, box_deg=box_deg, frames=frames, apply=apply,
                                             flat_field=flat_field, flat_step_px=flat_step_px))

    def revert_calibration(self) -> m.CalibrationRevert:
        return self.call(_api.revert_calibration())

    # Runs.
    def start_run(self, target: str | None = None, **servo: Any) -> Run:
        """Starts a servo run to the desired image (or the stored `target`), the server's
        settings overridden by `servo` (`method=`, `lambda_=` for `lambda`, ...). The stream is
        subscribed before the run starts, so `Run.stream()` has every iteration."""
        if "lambda_" in servo:
            servo["lambda"] = servo.pop("lambda_")
        ws = self._follow()
        try:
            created = self.call(_api.start_run(target, servo))
        except BaseException:
            ws.close()
            raise
        return Run(self, created.id, ws)

    def _follow(self) -> ClientConnection:
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else None
        # Entered as the context it is (websockets 17 asks so); `Run` closes it.
        ws = connect(_stream.ws_url(self.base_url), additional_headers=headers, max_size=None).__enter__()
        ws.send(_stream.subscribe(_stream.RUN_TOPICS))
        while not isinstance(_stream.message(ws.recv(timeout=30)), m.SubscribedMessage):
            pass
        return ws

    def runs(self, limit: int | None = None, before: int | None = None, method: str | None = None,
             state: str | None = None, since: float | None = None, until: float | None = None) -> m.RunList:
        return self.call(_api.runs(limit=limit, before=before, method=method, state=state, since=since,
                                   until=until))

    def run(self, run_id: int) -> m.RunRecord:
        return self.call(_api.run(run_id))

    def stop_run(self, run_id: int) -> m.Stopping:
        return self.call(_api.stop_run(run_id))

    def telemetry(self, run_id: int) -> m.TelemetryList:
        return self.call(_api.telemetry(run_id))

    def telemetry_csv(self, run_id: int) -> str:
        return self.call(_api.telemetry_csv(run_id))

    def run_image(self, run_id: int, name: str) -> bytes:
        """A run's `desired`, `initial` or `final` image (PNG)."""
        return self.call(_api.run_image(run_id, name.removesuffix(".png")))


class Run:
    """A run started by `Client.start_run`: its `id`, its telemetry as it comes (`stream`), its
    final record (`wait`)."""

    def __init__(self, client: Client, run_id: int, ws: ClientConnection | None) -> None:
        self.client = client
        self.id = run_id
        self._ws = ws
        self._follower = _stream.RunFollower(run_id)

    @property
    def skipped(self) -> int:
        """Messages the server dropped for this stream because it was read too slowly."""
        return self._follower.skipped

    def stream(self, timeout: float | None = None) -> Iterator[m.TelemetryMessage]:
        """The run's telemetry, every iteration from the first, until the run ends (then the
        stream closes). `timeout`: the longest wait for one message."""
        ws = self._ws
        if ws is None:
            return
        try:
            while not self._follower.ended:
                t = self._follower.feed(ws.recv(timeout=timeout))
                if t is not None:
                    yield t
        finally:
            if self._follower.ended:
                self._close()

    def wait(self, timeout: float | None = None) -> m.RunRecord:
        """Waits for the run to end and returns its final record."""
        deadline = None if timeout is None else time.monotonic() + timeout
        if self._ws is not None:
            for _ in self.stream(timeout=timeout):
                if deadline is not None and time.monotonic() > deadline:
                    raise TimeoutError(f"run {self.id} did not end within {timeout} s")
        # The record is written after the end is announced: ask until it says so.
        while True:
            r = self.client.run(self.id)
            if _api.ended(r.state):
                return r
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"run {self.id} did not end within {timeout} s")
            time.sleep(POLL_S)

    def record(self) -> m.RunRecord:
        return self.client.run(self.id)

    def stop(self) -> m.Stopping:
        return self.client.stop_run(self.id)

    def _close(self) -> None:
        if self._ws is not None:
            self._ws.close()
            self._ws = None

    def __del__(self) -> None:
        try:
            self._close()
        except Exception:
            pass


class Targets:
    """Stored targets: named desired images, kept by the server across restarts."""

    def __init__(self, client: Client) -> None:
        self._c = client

    def create(self, name: str, replace: bool = False, frames: int | None = None,
               median_window: int | None = None, gaussian_sigma: float | None = None,
               accuracy: dict[str, float] | None = None) -> m.TargetInfo:
        """Captures a desired image at the current pose and keeps it as `name` (`accuracy`: as
        for `capture_desired`)."""
        return self._c.call(_api.create_target(name, replace, dict(frames=frames, median_window=median_window,
                                                                   gaussian_sigma=gaussian_sigma, accuracy=accuracy)))

    def list(self) -> list[m.TargetInfo]:
        return self._c.call(_api.targets()).targets

    def get(self, name: str) -> m.TargetInfo:
        return self._c.call(_api.target(name))

    def delete(self, name: str) -> m.Deleted:
        return self._c.call(_api.delete_target(name))

    def image(self, name: str) -> bytes:
        return self._c.call(_api.target_image(name))


class Plans:
    """Plans: steps (target visits, moves, dwells) run in order, `repeat` times."""

    def __init__(self, client: Client) -> None:
        self._c = client

    def start(self, steps: list[dict[str, Any]], repeat: int | None = None, on_failure: str | None = None,
              **rest: Any) -> Plan:
        return Plan(self._c, self._c.call(_api.start_plan(dict(steps=steps, repeat=repeat, on_failure=on_failure,
                                                                **rest))).id)

    def list(self, limit: int | None = None, before: int | None = None) -> m.PlanList:
        return self._c.call(_api.plans(limit=limit, before=before))

    def get(self, plan_id: int) -> m.PlanRecord:
        return self._c.call(_api.plan(plan_id))

    def stop(self, plan_id: int) -> m.Stopping:
        return self._c.call(_api.stop_plan(plan_id))

    def summary(self, plan_id: int) -> m.PlanSummary:
        return self._c.call(_api.plan_summary(plan_id))

    def summary_csv(self, plan_id: int) -> str:
        return self._c.call(_api.plan_summary_csv(plan_id))


class Plan:
    """A plan started by `Plans.start`."""

    def __init__(self, client: Client, plan_id: int) -> None:
        self.client = client
        self.id = plan_id

    def record(self) -> m.PlanRecord:
        return self.client.plans.get(self.id)

    def wait(self, timeout: float | None = None) -> m.PlanRecord:
        """Waits for the plan to end; its final record."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            p = self.record()
            if _api.ended(p.progress.state):
                return p
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"plan {self.id} did not end within {timeout} s")
            time.sleep(0.25)

    def summary(self) -> m.PlanSummary:
        return self.client.plans.summary(self.id)

    def stop(self) -> m.Stopping:
        return self.client.plans.stop(self.id)


__all__ = ["Client", "Run", "Targets", "Plans", "Plan", "PhotoservoError"]
