"""The package's tests run against a real photoservo server (the simulated lab), started by
tests/python-client, which passes its address and operator token in PHOTOSERVO_URL and
PHOTOSERVO_TOKEN."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from photoservo_client import Client


@pytest.fixture(scope="session")
def url() -> str:
    u = os.environ.get("PHOTOSERVO_URL")
    if not u:
        pytest.fail("PHOTOSERVO_URL is not set: run the tests through tests/python-client")
    return u


@pytest.fixture(scope="session")
def token() -> str | None:
    return os.environ.get("PHOTOSERVO_TOKEN") or None


@pytest.fixture()
def client(url: str, token: str | None) -> Iterator[Client]:
    with Client(url, token) as c:
        yield c


def at_rest(c: Client) -> None:
    """Waits until no run or plan holds the lab (a test's left-overs end before the next)."""
    import time

    deadline = time.monotonic() + 60
    while True:
        s = c.state()
        if s.run is None and (s.plan is None) and s.busy is None:
            return
        if time.monotonic() > deadline:
            raise TimeoutError("the lab did not come to rest")
        time.sleep(0.05)
