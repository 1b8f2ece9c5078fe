"""The server's documents read by parsers we did not write.

- /api/openapi.json by openapi-spec-validator (the OpenAPI 3.1 meta-schema and its references);
- /metrics by the Prometheus project's Python client: its Prometheus text parser and its strict
  OpenMetrics parser, after a run watched on the WebSocket, so that both histograms hold
  observations.

    python formats.py http://127.0.0.1:8080
"""
import json
import sys
import time
import urllib.request

from openapi_spec_validator import validate
from prometheus_client.openmetrics.parser import text_string_to_metric_families as openmetrics_families
from prometheus_client.parser import text_string_to_metric_families as prometheus_families
from websockets.sync.client import connect

base = sys.argv[1].rstrip("/")


def call(method, path, body=None, accept=None):
    data = json.dumps(body).encode() if body is not None else None
    req = urllib.request.Request(base + path, data=data, method=method)
    if data is not None:
        req.add_header("Content-Type", "application/json")
    if accept:
        req.add_header("Accept", accept)
    with urllib.request.urlopen(req, timeout=120) as r:
        return r.headers.get("Content-Type", ""), r.read().decode()


_, doc = call("GET", "/api/openapi.json")
validate(json.loads(doc))
print("openapi: valid OpenAPI", json.loads(doc)["openapi"])

call("POST", "/api/desired", {"frames": 2})
call("POST", "/api/stage/move", {"x_um": 15.0, "rz_deg": 0.1})
time.sleep(1.0)
with connect(base.replace("http", "ws", 1) + "/api/ws") as ws:
    ws.send(json.dumps({"subscribe": ["telemetry", "runs"]}))
    _, run = call("POST", "/api/runs", {})
    run_id = json.loads(run)["id"]
    telemetry = 0
    for frame in ws:
        if isinstance(frame, bytes):
            continue
        m = json.loads(frame)
        if m["type"] == "telemetry" and m["run_id"] == run_id:
            telemetry += 1
        if m["type"] == "run" and m["run_id"] == run_id and m["state"] != "running":
            print(f"run {run_id} {m['state']} after {telemetry} telemetry messages")
            break


def check(families, fmt):
    by_name = {f.name: f for f in families}
    assert by_name["photoservo_iterations"].type == "counter", by_name.keys()
    for name in ["photoservo_iteration_seconds", "photoservo_telemetry_latency_seconds"]:
        h = by_name[name]
        assert h.type == "histogram", (name, h.type)
        buckets = [(float(s.labels["le"]), s.value) for s in h.samples if s.name.endswith("_bucket")]
        count = next(s.value for s in h.samples if s.name.endswith("_count"))
        assert buckets == sorted(buckets) and buckets[-1] == (float("inf"), count), (name, buckets)
        assert count > 0, f"{name}: no observation"
        total = next(s.value for s in h.samples if s.name.endswith("_sum"))
        print(f"{fmt}: {name}: {int(count)} observations, {len(buckets)} buckets, mean {1e3 * total / count:.2f} ms")
    assert by_name["photoservo_runs"].type == "counter"


ctype, text = call("GET", "/metrics")
assert ctype.startswith("text/plain; version=0.0.4"), ctype
check(list(prometheus_families(text)), "prometheus text")
ctype, text = call("GET", "/metrics", accept="application/openmetrics-text; version=1.0.0,text/plain;q=0.5")
assert ctype.startswith("application/openmetrics-text; version=1.0.0"), ctype
check(list(openmetrics_families(text)), "openmetrics")
print("formats: all parsed")
