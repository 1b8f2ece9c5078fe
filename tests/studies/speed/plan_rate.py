"""Visits per minute of a 2-target, 10-pass plan (the README's repeatability example's plan,
issue 32), timed from the plan's start to its end on the caller's monotonic clock.

    python3 plan_rate.py http://127.0.0.1:8080
"""
import sys, time
from photoservo_client import Client
base = sys.argv[1]
with Client(base, None) as lab:
    lab.move(x_um=0, y_um=0, z_um=0, rx_deg=0, ry_deg=0, rz_deg=0)
    lab.targets.create("site-a", frames=8, replace=True)
    lab.move(x_um=40, rz_deg=0.3)
    lab.targets.create("site-b", frames=8, replace=True)
    t0 = time.monotonic()
    plan = lab.plans.start([{"target": "site-a"}, {"target": "site-b"}], repeat=10, on_failure="continue", name="speed")
    done = plan.wait(timeout=600)
    dt = time.monotonic() - t0
    s = plan.summary()
    visits = sum(len(t.visits) for t in s.targets)
    conv = sum(t.converged for t in s.targets)
    its = [t.median_iterations for t in s.targets]
    med = [t.median_duration_s for t in s.targets]
    print(f"{done.progress.state.value}: {visits} visits ({conv} converged) in {dt:.1f} s = {60*visits/dt:.1f} visits/min; median iterations {its}, median duration {med}")
