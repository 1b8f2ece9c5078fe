"""A Bluesky plan over stored targets: visit each of them `passes` times with `servo_to`, then
the repeatability table from the documents alone (the events' run states and final errors).

    python3 bluesky_repeatability.py [http://127.0.0.1:8080] [operator-token] [passes]
"""
import statistics
import sys

from bluesky import RunEngine
from ophyd_async.core import init_devices

from photoservo_client import Client
from photoservo_client.ophyd import Hexapod
from photoservo_client.plans import servo_to

base = sys.argv[1] if len(sys.argv) > 1 else "http://127.0.0.1:8080"
token = sys.argv[2] if len(sys.argv) > 2 else None
passes = int(sys.argv[3]) if len(sys.argv) > 3 else 5

with Client(base, token) as lab:  # two stored targets to visit
    lab.move(x_um=0, y_um=0, z_um=0, rx_deg=0, ry_deg=0, rz_deg=0)
    lab.targets.create("site-a", frames=8, replace=True)
    lab.move(x_um=40, rz_deg=0.3)
    lab.targets.create("site-b", frames=8, replace=True)

RE = RunEngine()
events: list[dict] = []
RE.subscribe(lambda name, doc: events.append(doc["data"]) if name == "event" else None)
with init_devices():
    hexapod = Hexapod(base, token)


def visits(targets, passes):
    """Each target in turn, `passes` times; a visit that does not converge is kept, not fatal."""
    for _ in range(passes):
        for target in targets:
            yield from servo_to(hexapod, target=target, require_converged=False)


RE(visits(["site-a", "site-b"], passes))

# From the events alone: per target, the visits, how many converged, and the spread (sample
# standard deviation) of the converged visits' final errors, which for one target's fixed desired
# pose is the spread of the final poses.
axes = ["x", "y", "z", "rx", "ry", "rz"]
print(f"{'target':8} {'visits':>6} {'conv':>4}" + "".join(f"{'std ' + a:>11}" for a in axes))
for target in ["site-a", "site-b"]:
    mine = [e for e in events if e["hexapod-servo-target"] == target]
    ok = [e for e in mine if e["hexapod-servo-state"] == "converged"]
    spread = [statistics.stdev(e[f"hexapod-servo-final_error_{a}"] for e in ok) if len(ok) > 1 else float("nan")
              for a in axes]
    print(f"{target:8} {len(mine):6} {len(ok):4}" + "".join(f"{s:11.5f}" for s in spread))
