"""Time to position over REST, as a new user measures it (issue 32): runs from the seed's Fig. 5
start (500, 500, -1000 um, 2, -2, -2 deg) to a desired image captured at zero, each timed from
the record's created_at to its ended_at.

    python3 fig5_rest.py http://127.0.0.1:8080 [runs]
"""
import sys, statistics
from photoservo_client import Client
base = sys.argv[1]
with Client(base, None) as lab:
    lab.move(x_um=0, y_um=0, z_um=0, rx_deg=0, ry_deg=0, rz_deg=0)
    lab.capture_desired(frames=8)
    secs, its = [], []
    for _ in range(int(sys.argv[2]) if len(sys.argv) > 2 else 7):
        lab.move(x_um=500, y_um=500, z_um=-1000, rx_deg=2, ry_deg=-2, rz_deg=-2)
        rec = lab.start_run().wait(timeout=60)
        secs.append(rec.ended_at - rec.created_at)
        its.append(rec.iterations)
        assert rec.state.value == "converged", rec.state
    print(f"{len(secs)} runs: median {statistics.median(secs):.3f} s ({', '.join(f'{s:.2f}' for s in secs)}), iterations {its}")
