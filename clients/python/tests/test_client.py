"""`Client` and `AsyncClient` against the real server: typed replies, refusals as
`PhotoservoError` naming the field, a run's telemetry streamed from its first iteration."""

from __future__ import annotations

import asyncio

import pytest

from photoservo_client import AsyncClient, Client, PhotoservoError
from photoservo_client import models as m

from .conftest import at_rest


def test_without_the_token_the_server_refuses_and_says_why(url: str, token: str | None) -> None:
    assert token, "the suite's server asks for a token"
    with Client(url) as anonymous:
        assert anonymous.health().status == "ok"  # needs no token
        with pytest.raises(PhotoservoError) as e:
            anonymous.state()
    assert e.value.status == 401 and e.value.message


def test_state_is_typed_and_says_the_callers_access(client: Client) -> None:
    s = client.state()
    assert isinstance(s, m.StateResponse)
    assert s.access == m.Access.operator
    assert s.limits is not None and s.limits.max.x_um > 0 > s.limits.min.x_um


def test_a_move_outside_the_travel_is_refused_naming_the_axis_and_nothing_moves(client: Client) -> None:
    at_rest(client)
    before = client.state()
    with pytest.raises(PhotoservoError) as e:
        client.move(x_um=1e9)
    assert (e.value.status, e.value.field) == (422, "x_um")
    after = client.state()
    assert after.moves == before.moves and after.pose == before.pose


def test_an_unknown_setting_is_refused_naming_it(client: Client) -> None:
    at_rest(client)
    with pytest.raises(PhotoservoError) as e:
        client.start_run(lamda=0.5)
    assert e.value.status == 422 and e.value.field == "lamda"


def test_a_relative_move_ends_where_the_reply_says(client: Client) -> None:
    at_rest(client)
    start = client.state().pose
    assert start is not None
    reply = client.move(relative=True, x_um=12.5, rz_deg=0.02)
    assert reply.target.x_um == pytest.approx(start.x_um + 12.5, abs=1e-9)
    s = client.state()
    assert s.moves is not None and s.moves >= reply.move
    assert s.pose is not None
    assert abs(s.pose.x_um - reply.target.x_um) <= 1e-3  # the stage's resolution, 1 nm
    client.move(relative=True, x_um=-12.5, rz_deg=-0.02)


def test_a_runs_stream_has_every_iteration_and_matches_its_record(client: Client) -> None:
    at_rest(client)
    client.move(x_um=0, y_um=0, z_um=0, rx_deg=0, ry_deg=0, rz_deg=0)
    client.capture_desired()
    client.move(relative=True, x_um=30, ry_deg=0.1)
    run = client.start_run()
    seen = [t.iteration for t in run.stream(timeout=60)]
    record = run.wait(timeout=60)
    assert record.state == m.RunState.converged, record.detail
    # Subscribed before the run started: nothing to skip, nothing missed.
    assert seen == list(range(1, record.iterations + 1)) and run.skipped == 0
    kept = client.telemetry(run.id)
    assert [t.root.iteration for t in kept.telemetry if isinstance(t.root, m.TelemetryMessage)] == seen
    assert client.telemetry_csv(run.id).count("\n") == record.iterations + 1
    assert client.run_image(run.id, "final")[:8] == b"\x89PNG\r\n\x1a\n"
    assert client.runs(limit=1).runs[0].id == run.id


def test_targets_round_trip(client: Client) -> None:
    at_rest(client)
    info = client.targets.create("py-roundtrip", replace=True, frames=2)
    assert isinstance(info, m.TargetInfo) and info.name == "py-roundtrip"
    assert "py-roundtrip" in [t.name for t in client.targets.list()]
    assert client.targets.get("py-roundtrip").pose == info.pose
    assert client.targets.image("py-roundtrip")[:4] == b"\x89PNG"
    with pytest.raises(PhotoservoError) as e:
        client.targets.create("py-roundtrip")
    assert e.value.status == 409
    assert client.targets.delete("py-roundtrip").deleted == "py-roundtrip"
    with pytest.raises(PhotoservoError) as e:
        client.targets.get("py-roundtrip")
    assert e.value.status == 404


def test_a_capture_says_its_bound_parts_and_the_frames_an_accuracy_needs(client: Client) -> None:
    at_rest(client)
    one = client.targets.create("py-accuracy", replace=True, frames=1)
    assert one.bound_parts is not None and one.frames_needed is not None
    part = one.bound_parts.desired.x_um
    assert part is not None and part > 0
    asked = client.targets.create("py-accuracy", replace=True, frames=1, accuracy={"x_um": part / 1.5})
    assert asked.frames_needed is not None and asked.frames_needed.asked
    n = asked.frames_needed.frames
    assert n is not None and n > 1
    enough = client.capture_desired(frames=n)
    assert enough.bound_parts is not None
    got = enough.bound_parts.desired.x_um
    assert got is not None and got <= part / 1.5
    with pytest.raises(PhotoservoError) as e:
        client.capture_desired(accuracy={"x_um": -1.0})
    assert (e.value.status, e.value.field) == (422, "accuracy.x_um")
    client.targets.delete("py-accuracy")


def test_a_plan_runs_and_summarises(client: Client) -> None:
    at_rest(client)
    client.targets.create("py-plan", replace=True)
    plan = client.plans.start([{"target": "py-plan"}, {"move": {"x_um": 20}, "dwell_s": 0.1}], repeat=2)
    done = plan.wait(timeout=180)
    assert done.progress.state == m.PlanState.completed, done.progress.detail
    assert done.progress.done == done.progress.total == 4 and len(done.runs) == 2
    summary = plan.summary()
    assert [t.target for t in summary.targets] == ["py-plan"]
    assert plan.client.plans.summary_csv(plan.id).count("\n") == 3  # a header and two visits
    with pytest.raises(PhotoservoError) as e:
        client.plans.start([{"dwell_s": -1}])
    assert e.value.status == 422 and e.value.field == "steps[0].dwell_s"


def test_noise_map_and_calibration_are_typed(client: Client) -> None:
    at_rest(client)
    noise = client.noise_map(frames=4)
    assert noise.frames == 4 and noise.mean_sigma > 0
    cal = client.calibrate(apply=False, frames=2)
    assert isinstance(cal, m.CalibrationInfo) and not cal.applied
    assert isinstance(client.revert_calibration(), m.CalibrationRevert)


def test_the_async_client_has_the_same_calls(url: str, token: str | None) -> None:
    async def main() -> None:
        async with AsyncClient(url, token) as c:
            s = await c.state()
            assert s.access == m.Access.operator
            await c.capture_desired()
            await c.move(relative=True, y_um=-20)
            run = await c.start_run()
            seen = [t.iteration async for t in run.stream(timeout=60)]
            record = await run.wait(timeout=60)
            assert record.state == m.RunState.converged
            assert seen == list(range(1, record.iterations + 1))
            with pytest.raises(PhotoservoError) as e:
                await c.move(z_um=1e9)
            assert e.value.field == "z_um"

    with Client(url, token) as c:
        at_rest(c)
    asyncio.run(main())
