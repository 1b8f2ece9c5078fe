"""Store two targets, run a 10-pass plan between them, print the repeatability table (and the
precision bound's repeatability and shared offset beside it).

    python3 repeatability.py [http://127.0.0.1:8080] [operator-token]
"""
import sys

from photoservo_client import Client

base = sys.argv[1] if len(sys.argv) > 1 else "http://127.0.0.1:8080"
token = sys.argv[2] if len(sys.argv) > 2 else None

with Client(base, token) as lab:
    lab.move(x_um=0, y_um=0, z_um=0, rx_deg=0, ry_deg=0, rz_deg=0)  # returns once the move has ended
    lab.targets.create("site-a", frames=8, replace=True)
    lab.move(x_um=40, rz_deg=0.3)
    lab.targets.create("site-b", frames=8, replace=True)

    plan = lab.plans.start([{"target": "site-a"}, {"target": "site-b"}], repeat=10, on_failure="continue",
                           name="repeatability")
    done = plan.wait(timeout=600)
    print(f"plan {plan.id} {done.progress.state.value}: {done.progress.detail}")

    axes = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"]
    print(f"{'target':8} {'visits':>6} {'conv':>4} {'iter':>5}" + "".join(f"{'std ' + a:>13}" for a in axes))
    for t in plan.summary().targets:
        std = t.repeatability_std
        print(f"{t.target:8} {len(t.visits):6} {t.converged:4} {t.median_iterations or 0:5.0f}"
              + "".join(f"{getattr(std, a) if std else float('nan'):13.5f}" for a in axes))
        # What the precision bound says of the same visits: how far they should scatter, and the
        # offset they all share (the target's own image noise, which no spread shows).
        if t.bound_parts:
            for name, part in [("bound", t.bound_parts.repeatability), ("offset", t.bound_parts.desired)]:
                print(f"{'  ' + name:26}" + "".join(f"{getattr(part, a) or float('nan'):13.5f}" for a in axes))
