"""photoservo-client: the photoservo lab server from Python.

- `Client` (blocking) and `AsyncClient` (asyncio): the REST API with typed replies (`models`,
  pydantic models generated from the server's OpenAPI document) and a run's telemetry streamed
  from the WebSocket; a refusal raises `PhotoservoError` (`.status`, `.field`, `.message`).
- `photoservo_client.ophyd` (extra `[ophyd]`): the stage as an ophyd-async device, `Hexapod`.
- `photoservo_client.plans`: Bluesky plans, `servo_to`.
"""

from . import models
from .aio import AsyncClient, AsyncPlan, AsyncRun
from .client import Client, Plan, Run
from .errors import PhotoservoError, RunNotConverged

__all__ = ["AsyncClient", "AsyncPlan", "AsyncRun", "Client", "Plan", "PhotoservoError", "Run", "RunNotConverged",
           "models"]
