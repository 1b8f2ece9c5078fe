"""`Hexapod` and `servo_to` under bluesky's own RunEngine, against the real server: moves on
an axis and on the device, refusals before anything moves, `count`, a servo run to a stored
target, a halt from another thread mid-run; the documents collected and checked."""

from __future__ import annotations

import threading
import time
from collections.abc import Coroutine, Iterator
from typing import Any, TypeVar

import bluesky.plan_stubs as bps
import bluesky.plans as bp
import pytest
from bluesky import RunEngine
from bluesky.run_engine import RunEngineResult, call_in_bluesky_event_loop
from bluesky.utils import FailedStatus
from ophyd_async.core import init_devices

from photoservo_client import Client, PhotoservoError, RunNotConverged
from photoservo_client.ophyd import Hexapod
from photoservo_client.plans import servo_to

from .conftest import at_rest

T = TypeVar("T")
Docs = list[tuple[str, dict[str, Any]]]


def run_in_loop(coro: Coroutine[Any, Any, T]) -> T:
    return call_in_bluesky_event_loop(coro)


def run(RE: RunEngine, plan: Any) -> RunEngineResult:
    """The plan run to its end, and the RunEngine's result (with call_returns_result)."""
    result = RE(plan)
    assert isinstance(result, RunEngineResult)
    return result


@pytest.fixture(scope="module")
def RE() -> RunEngine:
    return RunEngine(call_returns_result=True)


@pytest.fixture(scope="module")
def hexapod(RE: RunEngine, url: str, token: str | None) -> Iterator[Hexapod]:
    with init_devices():
        hexapod = Hexapod(url, token)
    yield hexapod
    run_in_loop(hexapod.disconnect())


@pytest.fixture()
def docs(RE: RunEngine) -> Iterator[Docs]:
    collected: Docs = []
    # bluesky's RunEngine has no annotations.
    token = RE.subscribe(lambda name, doc: collected.append((name, doc)))  # type: ignore[no-untyped-call]
    yield collected
    RE.unsubscribe(token)  # type: ignore[no-untyped-call]


def value(signal: Any) -> Any:
    return run_in_loop(signal.get_value())


def eventually(check: Any, what: str, timeout: float = 10.0) -> None:
    """Waits for `check()` to hold: what the stream brings arrives after the reply that caused it."""
    deadline = time.monotonic() + timeout
    while not check():
        assert time.monotonic() < deadline, what
        time.sleep(0.02)


def test_an_axis_moves_on_its_own_and_the_server_agrees(RE: RunEngine, hexapod: Hexapod, client: Client) -> None:
    at_rest(client)
    RE(bps.mv(hexapod.x, 25.0))
    assert abs(value(hexapod.x.readback) - 25.0) <= 1e-3
    pose = client.state().pose
    assert pose is not None and abs(pose.x_um - 25.0) <= 1e-3
    assert run(RE, bps.rd(hexapod.x)).plan_result == pytest.approx(25.0, abs=1e-3)


def test_the_device_moves_its_axes_together(RE: RunEngine, hexapod: Hexapod, client: Client) -> None:
    at_rest(client)
    moves = client.state().moves or 0
    RE(bps.mv(hexapod, {"x": -10.0, "y": 5.0, "rz": 0.05}))
    s = client.state()
    assert s.moves == moves + 1, "one coordinated move, not one per axis"
    assert s.pose is not None
    assert abs(s.pose.x_um + 10.0) <= 1e-3 and abs(s.pose.y_um - 5.0) <= 1e-3
    assert abs(value(hexapod.rz.readback) - 0.05) <= 6e-5  # 1 µrad


def test_readings_follow_the_stage_stream(hexapod: Hexapod, client: Client) -> None:
    """A move made by someone else reaches the device's readback from the WebSocket."""
    at_rest(client)
    client.move(z_um=7.0)
    eventually(lambda: abs(value(hexapod.z.readback) - 7.0) <= 1e-3, "the readback did not follow the stage")


def test_a_move_outside_the_travel_fails_before_anything_moves(RE: RunEngine, hexapod: Hexapod,
                                                               client: Client) -> None:
    at_rest(client)
    before = client.state()
    with pytest.raises(FailedStatus) as e:
        RE(bps.mv(hexapod.y, 1e9))
    cause = e.value.__cause__
    assert isinstance(cause, PhotoservoError) and (cause.status, cause.field) == (422, "y_um")
    after = client.state()
    assert after.moves == before.moves and after.pose == before.pose


def test_a_move_during_a_run_is_refused_as_busy(RE: RunEngine, hexapod: Hexapod, client: Client) -> None:
    at_rest(client)
    client.capture_desired()
    client.move(relative=True, x_um=40)
    run = client.start_run(lambda_=0.05, max_iterations=400)  # slow on purpose
    try:
        with pytest.raises(FailedStatus) as e:
            RE(bps.mv(hexapod.x, 0.0))
        cause = e.value.__cause__
        assert isinstance(cause, PhotoservoError) and cause.status == 409
        # Refused, and the run went on: the RunEngine's stop of the failed plan's device did not
        # halt a run it had not started.
        assert client.run(run.id).state.value == "running"
    finally:
        run.stop()
        run.wait(timeout=60)


def test_count_reads_the_six_axes(RE: RunEngine, hexapod: Hexapod, client: Client, docs: Docs) -> None:
    at_rest(client)
    RE(bp.count([hexapod], num=3))
    names = [n for n, _ in docs]
    assert names == ["start", "descriptor", "event", "event", "event", "stop"]
    keys = docs[1][1]["data_keys"]
    assert {k: keys[k]["units"] for k in ("hexapod-x", "hexapod-rz")} == {"hexapod-x": "um", "hexapod-rz": "deg"}
    pose = client.state().pose
    assert pose is not None
    assert docs[2][1]["data"]["hexapod-x"] == pytest.approx(pose.x_um, abs=1e-3)
    assert docs[-1][1]["exit_status"] == "success"


def test_servo_to_a_stored_target(RE: RunEngine, hexapod: Hexapod, client: Client, docs: Docs) -> None:
    at_rest(client)
    client.move(x_um=0, y_um=0, z_um=0, rx_deg=0, ry_deg=0, rz_deg=0)
    target = client.targets.create("bluesky-site", replace=True)
    eventually(lambda: "bluesky-site" in value(hexapod.targets), "the stored target did not reach the device")
    client.move(relative=True, x_um=35, y_um=-20, ry_deg=0.08)
    result = run(RE, servo_to(hexapod, target="bluesky-site"))
    assert result.plan_result == "converged" and result.exit_status == "success"
    events = [d for n, d in docs if n == "event"]
    assert len(events) == 1
    data = events[0]["data"]
    record = client.run(data["hexapod-servo-run_id"])
    assert record.target == "bluesky-site" and record.state.value == data["hexapod-servo-state"] == "converged"
    assert data["hexapod-servo-iterations"] == record.iterations
    assert record.final_error is not None and record.precision_bound is not None
    assert data["hexapod-servo-final_error_x"] == pytest.approx(record.final_error.x_um)
    assert data["hexapod-servo-bound_rz"] == pytest.approx(record.precision_bound.rz_deg)
    start = docs[0][1]
    assert start["plan_name"] == "servo_to" and start["target"] == "bluesky-site"
    # Back near the stored pose: within a few bounds of it.
    pose = client.state().pose
    assert pose is not None and abs(pose.x_um - target.pose.x_um) < 1.0


def test_a_halt_from_another_thread_fails_the_plan_and_keeps_the_record(RE: RunEngine, hexapod: Hexapod,
                                                                        client: Client, docs: Docs) -> None:
    at_rest(client)
    client.capture_desired()
    client.move(relative=True, x_um=40)
    halted = threading.Event()

    def halt_mid_run() -> None:
        """Watches the server; at the run's third iteration, stops the device from a task of
        its own on the RunEngine's loop (as a second plan or a GUI would)."""
        with Client(client.base_url, client.token) as other:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                run = other.state().run
                if run is not None and run.iteration >= 3:
                    run_in_loop(hexapod.stop())
                    halted.set()
                    return
                time.sleep(0.01)

    t = threading.Thread(target=halt_mid_run)
    t.start()
    with pytest.raises(RunNotConverged) as e:
        RE(servo_to(hexapod, lambda_=0.05, max_iterations=400))
    t.join()
    assert halted.is_set()
    record = client.run(e.value.run_id)
    assert record.state.value == e.value.state != "converged"
    stop = [d for n, d in docs if n == "stop"]
    assert len(stop) == 1 and stop[0]["exit_status"] == "fail"
    assert [d for n, d in docs if n == "event"][0]["data"]["hexapod-servo-state"] == record.state.value
    s = client.state()
    assert s.run is None and s.motion is not None and s.motion.value != "moving"


def test_not_converging_can_be_allowed(RE: RunEngine, hexapod: Hexapod, client: Client) -> None:
    at_rest(client)
    client.capture_desired()
    client.move(relative=True, x_um=40)
    result = run(RE, servo_to(hexapod, require_converged=False, lambda_=0.05, max_iterations=3))
    assert result.exit_status == "success" and result.plan_result == "max_iterations"
