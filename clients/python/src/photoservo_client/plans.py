"""Bluesky plans on a `photoservo_client.ophyd.Hexapod`."""

from __future__ import annotations

from typing import Any

import bluesky.plan_stubs as bps
import bluesky.preprocessors as bpp
from bluesky.utils import MsgGenerator

from .errors import RunNotConverged
from .ophyd import Hexapod


def servo_to(hexapod: Hexapod, target: str | None = None, *, require_converged: bool = True,
             md: dict[str, Any] | None = None, **servo: Any) -> MsgGenerator[str]:
    """Servos the stage to the desired image (or the stored `target`), the server's settings
    overridden by `servo`, in one Bluesky run: one event (stream `primary`) with the run's id,
    state, iterations, final error and precision bound per axis. The plan
    fails (`RunNotConverged`) when the run did not converge, unless `require_converged=False`.
    Returns the run's state."""
    _md = {"plan_name": "servo_to", "plan_args": {"target": target, **servo}, "target": target or "", **(md or {})}

    ended: list[str] = []

    def inner() -> MsgGenerator[None]:
        yield from bps.prepare(hexapod.servo, {"target": target, **servo}, wait=True)
        # The servo alone: bluesky reads a device's child through its parent, and the servo is
        # not among the hexapod's readings.
        yield from bps.trigger_and_read([hexapod.servo])
        state: str = yield from bps.rd(hexapod.servo.state)
        if require_converged and state != "converged":
            run_id = yield from bps.rd(hexapod.servo.run_id)
            detail = yield from bps.rd(hexapod.servo.detail)
            raise RunNotConverged(int(run_id), state, str(detail))
        ended.append(str(state))

    # bluesky.preprocessors has no annotations (and its wrapper returns the run's uid).
    yield from bpp.run_wrapper(inner(), md=_md)  # type: ignore[no-untyped-call]
    return ended[0]


__all__ = ["servo_to"]
