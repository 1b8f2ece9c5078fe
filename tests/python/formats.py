"""The server's documents read by parsers we did not write.

- /api/openapi.json by openapi-spec-validator (the OpenAPI 3.1 meta-schema and its references),
  and its request schemas by jsonschema: requests the server refuses are refused by the document
  too (an odd median window, an absolute move past the configured travel, an empty plan step,
  a calibration box too small to measure); and the replies of a lab that has run (state, runs,
  a record, its telemetry, targets, a plan, its summary) by jsonschema against the schemas the
  document gives their routes;
- /metrics by the Prometheus project's Python client: its Prometheus text parser and its strict
  OpenMetrics parser, after a run watched on the WebSocket, so that both histograms hold
  observations.

    python formats.py http://127.0.0.1:8080
"""
import json
import sys
import time
import urllib.error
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


def status(method, path, body):
    try:
        call(method, path, body)
        return 200
    except urllib.error.HTTPError as e:
        return e.code


# The document refuses what the server refuses (schemathesis found it accepting these), read by
# jsonschema (Draft 2020-12, OpenAPI 3.1's dialect) with the document's own references; each
# case is also sent to the server, which must refuse it (4xx) and accept the valid twin.
from jsonschema import Draft202012Validator  # noqa: E402
from referencing import Registry, Resource  # noqa: E402
from referencing.jsonschema import DRAFT202012  # noqa: E402

spec = json.loads(doc)
registry = Registry().with_resource("urn:photoservo", Resource.from_contents(spec, default_specification=DRAFT202012))


def valid(schema_name, body):
    schema = {"$ref": f"urn:photoservo#/components/schemas/{schema_name}"}
    return Draft202012Validator(schema, registry=registry).is_valid(body)


cases = [
    ("DesiredRequest", "/api/desired", {"median_window": 8}, {"median_window": 7}),
    ("MoveRequest", "/api/stage/move", {"z_um": 5999}, {"z_um": 2999}),
    ("MoveRequest", "/api/stage/move", {"z_um": 6001, "relative": True}, {"z_um": -100, "relative": True}),
    ("PlanRequest", "/api/plans", {"steps": [{"target": None, "move": None, "dwell_s": None}]}, {"steps": [{"dwell_s": 0.1}]}),
    ("PlanRequest", "/api/plans", {"steps": [{"move": {"relative": True}}]}, {"steps": [{"move": {"x_um": 1}}]}),
    ("CalibrateRequest", "/api/calibrate", {"box_um": 5e-324}, {"box_um": 50}),
]
for schema_name, path, bad, good in cases:
    assert not valid(schema_name, bad), f"the document accepts {bad} for {path}"
    assert valid(schema_name, good), f"the document refuses {good} for {path}"
    got = status("POST", path, bad)
    assert 400 <= got < 500, f"the server answered {got} to {bad} on {path}"
    print(f"openapi: {path} {json.dumps(bad)} refused by the document and by the server ({got})")
assert "507" in spec["paths"]["/api/calibrate"]["post"]["responses"], "calibrate documents its 507"
# The valid twins that do not move or take long: the server accepts them.
assert status("POST", "/api/desired", {"median_window": 7, "frames": 1}) == 200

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

# Every JSON reply of a lab that has run, checked against the schema the document gives its
# route (read from the document's paths, not named here) by jsonschema, a validator we did not
# write: the state, the run lists and record, its telemetry, the targets, a plan, its summary.
call("POST", "/api/targets", {"name": "formats-site", "frames": 2})
_, plan = call("POST", "/api/plans", {"steps": [{"target": "formats-site"}]})
plan_id = json.loads(plan)["id"]
while json.loads(call("GET", f"/api/plans/{plan_id}")[1])["progress"]["state"] == "running":
    time.sleep(0.1)
replies = 0
for path, concrete in [("/api/health", None), ("/api/state", None), ("/api/runs", None), ("/api/runs/{id}", run_id),
                       ("/api/runs/{id}/{file}", (run_id, "telemetry.json")), ("/api/targets", None),
                       ("/api/targets/{name}", "formats-site"), ("/api/plans", None), ("/api/plans/{id}", plan_id),
                       ("/api/plans/{id}/summary", plan_id)]:
    url = path
    if isinstance(concrete, tuple):
        url = path.replace("{id}", str(concrete[0])).replace("{file}", concrete[1])
    elif concrete is not None:
        url = path.replace("{id}", str(concrete)).replace("{name}", str(concrete))
    ok = spec["paths"][path]["get"]["responses"]["200"]
    ref = ok["content"]["application/json"]["schema"]["$ref"].rsplit("/", 1)[-1]
    ctype, body = call("GET", url)
    assert ctype.startswith("application/json"), (url, ctype)
    errors = list(Draft202012Validator({"$ref": f"urn:photoservo#/components/schemas/{ref}"},
                                       registry=registry).iter_errors(json.loads(body)))
    assert not errors, f"GET {url}: the reply is not a {ref}: " + "; ".join(
        f"{'/'.join(map(str, e.absolute_path))}: {e.message}" for e in errors[:5])
    replies += 1
print(f"openapi: {replies} replies valid against their documented schemas")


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
    # Each phase of the iterations (servo_loop::Timing) is its own labelled histogram, one
    # observation per iteration, and the phases' sums add up to no more than the iterations'.
    phases = by_name["photoservo_iteration_phase_seconds"]
    assert phases.type == "histogram", phases.type
    counts = {s.labels["phase"]: s.value for s in phases.samples if s.name.endswith("_count")}
    sums = {s.labels["phase"]: s.value for s in phases.samples if s.name.endswith("_sum")}
    assert set(counts) == {"pose", "acquire", "compute", "command", "motion"}, counts
    its = next(s.value for s in by_name["photoservo_iteration_seconds"].samples if s.name.endswith("_count"))
    assert all(c == its for c in counts.values()), (counts, its)
    whole = next(s.value for s in by_name["photoservo_iteration_seconds"].samples if s.name.endswith("_sum"))
    assert sum(sums.values()) <= whole * (1 + 1e-9) + 1e-6, (sums, whole)
    print(f"{fmt}: photoservo_iteration_phase_seconds: " + ", ".join(f"{p} {1e3 * sums[p] / its:.2f} ms" for p in counts))
    assert by_name["photoservo_runs"].type == "counter"


ctype, text = call("GET", "/metrics")
assert ctype.startswith("text/plain; version=0.0.4"), ctype
check(list(prometheus_families(text)), "prometheus text")
ctype, text = call("GET", "/metrics", accept="application/openmetrics-text; version=1.0.0,text/plain;q=0.5")
assert ctype.startswith("application/openmetrics-text; version=1.0.0"), ctype
check(list(openmetrics_families(text)), "openmetrics")
print("formats: all parsed")
