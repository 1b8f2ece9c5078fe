"""Store two targets, run a 10-pass plan between them, print the repeatability table.

    python3 repeatability.py [http://127.0.0.1:8080] [operator-token]
"""
import json
import sys
import time

import requests
from websockets.sync.client import connect

base = sys.argv[1] if len(sys.argv) > 1 else "http://127.0.0.1:8080"
token = sys.argv[2] if len(sys.argv) > 2 else None
http = requests.Session()
if token:
    http.headers["Authorization"] = f"Bearer {token}"


def call(method, path, **body):
    r = http.request(method, base + path, json=body or None, timeout=300)
    if r.status_code >= 400:
        sys.exit(f"{method} {path}: {r.status_code} {r.json()}")
    return r.json()


def move(**pose):
    """Moves the stage and waits for that move's end (its number in the state)."""
    n = call("POST", "/api/stage/move", **pose)["move"]
    while True:
        state = call("GET", "/api/state")
        if state["moves"] >= n and state["motion"] != "moving":
            return
        time.sleep(0.05)


move(x_um=0, y_um=0, z_um=0, rx_deg=0, ry_deg=0, rz_deg=0)
call("POST", "/api/targets", name="site-a", frames=8, replace=True)
move(x_um=40, rz_deg=0.3)
call("POST", "/api/targets", name="site-b", frames=8, replace=True)

ws_url = "ws" + base[len("http"):] + "/api/ws"
with connect(ws_url, subprotocols=[f"bearer.{token}"] if token else None) as ws:
    ws.send(json.dumps({"subscribe": ["runs"]}))
    plan = call("POST", "/api/plans", name="repeatability", repeat=10, on_failure="continue",
                steps=[{"target": "site-a"}, {"target": "site-b"}])
    shown = None
    for frame in ws:
        if isinstance(frame, bytes):
            continue  # an image sent before the subscription took effect
        m = json.loads(frame)
        if m["type"] == "plan" and m["id"] == plan["id"]:
            if m["state"] != "running":
                print(f"plan {m['id']} {m['state']}: {m['detail']}")
                break
            if m["done"] != shown:
                shown = m["done"]
                print(f"plan {m['id']}: {m['done']}/{m['total']} steps, {m['failed']} failed")

summary = call("GET", f"/api/plans/{plan['id']}/summary")
axes = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"]
print(f"{'target':8} {'visits':>6} {'conv':>4} {'iter':>5}" + "".join(f"{'std ' + a:>13}" for a in axes))
for t in summary["targets"]:
    std = t["repeatability_std"] or {}
    print(f"{t['target']:8} {len(t['visits']):6} {t['converged']:4} {t['median_iterations'] or 0:5.0f}"
          + "".join(f"{std.get(a, float('nan')):13.5f}" for a in axes))
