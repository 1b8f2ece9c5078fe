"""The stage as an ophyd-async device (extra `[ophyd]`): `Hexapod`, with one movable child per
axis (`x`, `y`, `z` in µm; `rx`, `ry`, `rz` in degrees), a coordinated six-axis `set`, a `stop`
that halts the stage, the stored targets' names, and `servo`, the servo run as a triggerable
child (see `photoservo_client.plans.servo_to`).

Readings come from the server's WebSocket (the `stage` topic), not from polling. A move is one
`POST /api/stage/move`: the server's refusal (outside the travel, busy with a run) fails the
move's status before anything moves. A move is done when the server says it has ended
(`moves` has reached its number and the stage is neither moving nor settling), and succeeds
when every moved axis is within `atol` of its target: 1 nm for translations, 1 µrad for
rotations.
"""

from __future__ import annotations

import asyncio
import math
import weakref
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

from bluesky.protocols import Location
from ophyd_async.core import (
    DEFAULT_TIMEOUT,
    AsyncStatus,
    MovableLogic,
    StandardMovable,
    StandardReadable,
    TimeoutCalculator,
    soft_signal_r_and_setter,
    soft_signal_rw,
)
from ophyd_async.core import StandardReadableFormat as Format

from . import _api
from . import models as m
from .aio import AsyncClient
from .errors import PhotoservoError

#: Axis → (the wire's field, unit, tolerance in that unit).
AXES: dict[str, tuple[str, str, float]] = {
    "x": ("x_um", "um", 1e-3),
    "y": ("y_um", "um", 1e-3),
    "z": ("z_um", "um", 1e-3),
    "rx": ("rx_deg", "deg", math.degrees(1e-6)),
    "ry": ("ry_deg", "deg", math.degrees(1e-6)),
    "rz": ("rz_deg", "deg", math.degrees(1e-6)),
}


class MoveFailed(RuntimeError):
    """A move ended away from its target (halted, or stopped short by the stage)."""


@dataclass
class _Session:
    """What a connected `Hexapod` holds: the server's client, the stage stream's task, and the
    stage's last reported motion and move count."""

    client: AsyncClient
    moves: int = 0
    motion: str = "stopped"
    changed: asyncio.Condition = field(default_factory=asyncio.Condition)
    task: asyncio.Task[None] | None = None


@dataclass
class _AxisLogic(MovableLogic[float]):
    hexapod: Hexapod
    axis: str

    async def move(self, new_position: float, timeout: TimeoutCalculator) -> None:
        await self.setpoint.set(new_position)
        await asyncio.wait_for(self.hexapod._move({self.axis: new_position}), timeout())

    async def stop(self) -> None:
        await self.hexapod._stop_own()


class Axis(StandardReadable, StandardMovable[float]):
    """One axis of the hexapod: readable (its readback) and movable on its own."""

    def __init__(self, hexapod: Hexapod, axis: str, units: str, name: str = "") -> None:
        # Not a child: a device attribute that is a device becomes one.
        self._hexapod = weakref.ref(hexapod)
        self._axis = axis
        with self.add_children_as_readables(Format.HINTED_SIGNAL):
            self.readback, self._set_readback = soft_signal_r_and_setter(float, 0.0, units=units, precision=4)
        self.setpoint = soft_signal_rw(float, 0.0, units=units, precision=4)
        super().__init__(name=name)

    @cached_property
    def movable_logic(self) -> _AxisLogic:
        hexapod = self._hexapod()
        assert hexapod is not None, "an axis outlived its hexapod"
        return _AxisLogic(setpoint=self.setpoint, readback=self.readback, hexapod=hexapod, axis=self._axis)


class Servo(StandardReadable):
    """The servo run as a device: `prepare` it with the run's request (`{"target": name or None,
    **servo settings}`), `trigger` it to run the servo to the end; it then reads the run's id,
    state, stored target ("" for the desired image), iterations, final error and precision
    bound per axis."""

    def __init__(self, hexapod: Hexapod, name: str = "") -> None:
        self._hexapod = weakref.ref(hexapod)
        self._request: dict[str, Any] = {}
        with self.add_children_as_readables(Format.HINTED_SIGNAL):
            self.state, self._set_state = soft_signal_r_and_setter(str, "")
        with self.add_children_as_readables():
            self.run_id, self._set_run_id = soft_signal_r_and_setter(int, 0)
            self.target, self._set_target = soft_signal_r_and_setter(str, "")
            self.iterations, self._set_iterations = soft_signal_r_and_setter(int, 0)
            self.detail, self._set_detail = soft_signal_r_and_setter(str, "")
            # final_error_x, ..., bound_rz: the signals by axis, and their setters.
            self._set_error: dict[str, Callable[[float], None]] = {}
            self._set_bound: dict[str, Callable[[float], None]] = {}
            for axis, (_, units, _) in AXES.items():
                err, self._set_error[axis] = soft_signal_r_and_setter(float, math.nan, units=units, precision=4)
                bound, self._set_bound[axis] = soft_signal_r_and_setter(float, math.nan, units=units, precision=4)
                setattr(self, f"final_error_{axis}", err)
                setattr(self, f"bound_{axis}", bound)
        super().__init__(name=name)

    @AsyncStatus.wrap
    async def prepare(self, value: Mapping[str, Any]) -> None:
        """The next run's request: `target` (a stored target's name; absent: the desired image)
        and the servo settings that override the server's."""
        self._request = dict(value)

    @AsyncStatus.wrap
    async def trigger(self) -> None:
        """Runs the servo to its end and records the outcome (whatever it is: the plan judges)."""
        request = dict(self._request)
        target = request.pop("target", None)
        hexapod = self._hexapod()
        assert hexapod is not None, "the servo outlived its hexapod"
        run = await hexapod.session.client.start_run(target, **request)
        hexapod._in_flight += 1
        try:
            record = await run.wait()
        except asyncio.CancelledError:
            # The plan was aborted or timed out: the run must not go on without it.
            await run.stop()
            await run.aclose()
            raise
        finally:
            hexapod._in_flight -= 1
        self.record(record)

    def record(self, r: m.RunRecord) -> None:
        self._set_run_id(r.id)
        self._set_target(r.target or "")
        self._set_state(r.state.value)
        self._set_iterations(r.iterations)
        self._set_detail(r.detail or "")
        for axis, (wire, _, _) in AXES.items():
            bound = getattr(r.precision_bound, wire) if r.precision_bound else None
            self._set_error[axis](float(getattr(r.final_error, wire)) if r.final_error else math.nan)
            self._set_bound[axis](math.nan if bound is None else float(bound))


class Hexapod(StandardReadable):
    """The photoservo server's stage at `base_url` as an ophyd-async device."""

    def __init__(self, base_url: str, token: str | None = None, name: str = "") -> None:
        self.base_url = base_url
        self.token = token
        self._session: _Session | None = None
        # Moves and servo runs this device has under way (what its `stop` stops).
        self._in_flight = 0
        with self.add_children_as_readables():
            self.x = Axis(self, "x", "um")
            self.y = Axis(self, "y", "um")
            self.z = Axis(self, "z", "um")
            self.rx = Axis(self, "rx", "deg")
            self.ry = Axis(self, "ry", "deg")
            self.rz = Axis(self, "rz", "deg")
        with self.add_children_as_readables(Format.CONFIG_SIGNAL):
            self.targets, self._set_targets = soft_signal_r_and_setter(
                Sequence[str], []  # type: ignore[type-abstract]  # ophyd-async's own spelling of a list of str
            )
        self.servo = Servo(self)
        super().__init__(name=name)

    @property
    def axes(self) -> dict[str, Axis]:
        return {a: getattr(self, a) for a in AXES}

    @property
    def session(self) -> _Session:
        if self._session is None:
            raise RuntimeError(f"{self.name or 'the hexapod'} is not connected (await hexapod.connect())")
        return self._session

    async def connect(self, mock: bool | Any = False, timeout: float = DEFAULT_TIMEOUT,
                      force_reconnect: bool = False) -> None:
        """Connects the signals, then the server: the state read once, the stage stream opened."""
        await super().connect(mock=mock, timeout=timeout, force_reconnect=force_reconnect)
        if mock or (self._session is not None and not force_reconnect):
            return
        await self.disconnect()
        client = AsyncClient(self.base_url, self.token)
        session = _Session(client)
        # Subscribed first, read second: what changes in between is on the stream, in order.
        ws = await client.connect_stream(["stage", "runs"])
        state = await client.state()
        self._stage(state.pose, state.moves or 0, state.motion.value if state.motion else "stopped", session)
        for a in self.axes.values():
            await a.setpoint.set(await a.readback.get_value())
        self._set_targets(sorted(t.name for t in await client.targets.list()))
        session.task = asyncio.create_task(self._listen(ws, session))
        self._session = session

    async def disconnect(self) -> None:
        s, self._session = self._session, None
        if s is not None:
            if s.task is not None:
                s.task.cancel()
            await s.client.aclose()

    def _stage(self, pose: m.PoseUmDeg | None, moves: int, motion: str, s: _Session) -> None:
        if pose is not None:
            for axis, (wire, _, _) in AXES.items():
                self.axes[axis]._set_readback(float(getattr(pose, wire)))
        s.moves, s.motion = moves, motion

    async def _listen(self, ws: Any, s: _Session) -> None:
        from ._stream import message

        async for frame in ws:
            msg = message(frame)
            if isinstance(msg, m.StageMessage):
                async with s.changed:
                    self._stage(msg.pose, msg.moves, msg.motion.value if msg.motion else "stopped", s)
                    s.changed.notify_all()
            elif isinstance(msg, m.TargetMessage):
                names = [n for n in await self.targets.get_value() if n != msg.name]
                self._set_targets(sorted(names if msg.deleted else [*names, msg.name]))

    async def _move(self, pose: Mapping[str, float]) -> None:
        """One move of the named axes; returns when it has ended at its target."""
        s = self.session
        wire = {AXES[a][0]: float(v) for a, v in pose.items()}
        reply = await s.client.call(_api.move(wire, relative=False))
        self._in_flight += 1
        try:
            async with s.changed:
                await s.changed.wait_for(lambda: s.moves >= reply.move and s.motion not in ("moving", "settling"))
        finally:
            self._in_flight -= 1
        off = []
        for axis in pose:
            field_, units, atol = AXES[axis]
            target = float(getattr(reply.target, field_))
            now = await self.axes[axis].readback.get_value()
            if abs(now - target) > atol:
                off.append(f"{axis} at {now:.4f} {units}, not {target:.4f}")
        if off:
            raise MoveFailed(f"move {reply.move} ended away from its target ({s.motion}): " + "; ".join(off))

    async def halt(self) -> None:
        """Halts the stage whatever the lab is doing (a move, a run, a plan, from any client)."""
        await self.session.client.halt()

    async def _stop_own(self) -> None:
        """Halts the stage if this device has a move or a servo run under way; else nothing (a
        RunEngine stops every device a failed plan touched: a move the server refused must not
        halt a run someone else started)."""
        if self._in_flight:
            await self.halt()

    @AsyncStatus.wrap
    async def set(self, value: Mapping[str, float]) -> None:
        """One coordinated move of the axes named in `value` (`{"x": µm, ..., "rz": degrees}`;
        the others stay)."""
        unknown = [a for a in value if a not in AXES]
        if unknown:
            raise PhotoservoError(422, f"unknown axis {unknown[0]!r} (axes: {', '.join(AXES)})", unknown[0])
        for a, v in value.items():
            await self.axes[a].setpoint.set(float(v))
        await self._move(value)

    async def stop(self, success: bool = False) -> None:
        """Halts the stage when this device is moving it or servoing (`halt` halts it always)."""
        await self._stop_own()

    async def locate(self) -> Location[dict[str, float]]:
        setpoint = {a: await ax.setpoint.get_value() for a, ax in self.axes.items()}
        readback = {a: await ax.readback.get_value() for a, ax in self.axes.items()}
        return Location(setpoint=setpoint, readback=readback)

    async def target(self, name: str) -> m.TargetInfo:
        """A stored target: its pose, acquisition and precision bound."""
        return await self.session.client.targets.get(name)


__all__ = ["AXES", "Axis", "Hexapod", "MoveFailed", "Servo"]
