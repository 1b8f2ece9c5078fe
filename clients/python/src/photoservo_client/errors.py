"""What a failed request raises."""

from __future__ import annotations


class PhotoservoError(Exception):
    """The server refused or failed a request: its HTTP `status`, its `message`, and the request
    `field` it is about when there is one (a path into the body, such as `steps[2].dwell_s`)."""

    def __init__(self, status: int, message: str, field: str | None = None) -> None:
        super().__init__(f"{status}: {message}" + (f" (field {field})" if field else ""))
        self.status = status
        self.message = message
        self.field = field


class RunNotConverged(Exception):
    """A servo run ended without converging (see its record's `state` and `detail`)."""

    def __init__(self, run_id: int, state: str, detail: str | None) -> None:
        super().__init__(f"run {run_id} ended {state}: {detail or ''}".rstrip(": "))
        self.run_id = run_id
        self.state = state
        self.detail = detail
