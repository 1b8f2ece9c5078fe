"""The WebSocket stream without I/O: its address, the subscription, and a run's messages told
apart (its telemetry, its end) from the rest of the stream."""

from __future__ import annotations

import json
from dataclasses import dataclass

from . import models as m

#: The topics a run's follower subscribes to: its telemetry and its lifecycle, no images.
RUN_TOPICS = ["telemetry", "runs"]


def ws_url(base_url: str) -> str:
    """`http://host:port` → `ws://host:port/api/ws` (https → wss)."""
    base = base_url.rstrip("/")
    if base.startswith("https://"):
        return "wss://" + base[len("https://"):] + "/api/ws"
    if base.startswith("http://"):
        return "ws://" + base[len("http://"):] + "/api/ws"
    raise ValueError(f"base_url must start with http:// or https:// (got {base_url!r})")


def subscribe(topics: list[str]) -> str:
    return json.dumps({"subscribe": topics})


def message(text: str | bytes) -> m.HelloMessage | m.TelemetryMessage | m.RunMessage | m.StageMessage | \
        m.LaggedMessage | m.PlanMessage | m.TargetMessage | m.ErrorMessage | m.SubscribedMessage | None:
    """A text frame as its typed message (None for a binary frame: an image)."""
    if isinstance(text, bytes):
        return None
    return m.ServerMessage.model_validate_json(text).root


@dataclass
class RunFollower:
    """One run's messages out of the stream: `feed` each frame; it returns the run's telemetry,
    and sets `ended` (with `state` and `detail`) at the run's end event. `skipped` counts the
    messages the server dropped because this client fell behind."""

    run_id: int | None = None
    ended: bool = False
    state: str | None = None
    detail: str | None = None
    skipped: int = 0

    def feed(self, frame: str | bytes) -> m.TelemetryMessage | None:
        msg = message(frame)
        if isinstance(msg, m.TelemetryMessage) and msg.run_id == self.run_id:
            return msg
        if isinstance(msg, m.RunMessage) and msg.run_id == self.run_id:
            self.state = msg.state.value
            self.detail = msg.detail
            self.ended = self.state != "running"
        if isinstance(msg, m.LaggedMessage):
            self.skipped += msg.skipped
        return None
