"""The honesty study's table from its sweeps (tests/studies/honesty/run): one row per specimen,
noise and contrast (the vignetting's two values side by side in each cell), before (the noise
model off) and now. A cell: max over the axes of RMS(error / bound), max |mean(error / bound)|,
and the percentage of trials within 3 bounds on all six axes."""
import json, pathlib, sys

out = pathlib.Path(sys.argv[1])
AXES = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"]


def cells(path):
    v = json.loads(path.read_text())
    for c in v["combinations"]:
        s, r = c["set"], c["report"]
        h = r.get("honesty") or {}
        rms = [h.get("rms_error_over_bound", {}).get(a) for a in AXES]
        mean = [h.get("mean_error_over_bound", {}).get(a) for a in AXES]
        key = (s["lab.sensor.noise_sigma"], s["lab.texture_contrast"], s["lab.optics.vignetting"])
        if not h or any(x is None for x in rms + mean):
            yield key, f"{r.get('converged_count', 0)}/{r.get('trials', '?')} converged"
            continue
        yield key, f"{max(rms):.2f} / {max(abs(m) for m in mean):.2f} / {100 * h['within_3_bounds']:.0f}%"


print("| specimen | σ | contrast | vignetting | before: RMS / \\|mean\\| / within 3 | now: RMS / \\|mean\\| / within 3 |")
print("|---|---|---|---|---|---|")
for spec in ["ihc", "retina", "brick", "klimt"]:
    now, before = out / f"{spec}-true.json", out / f"{spec}-false.json"
    if not now.exists():
        continue
    b = dict(cells(before)) if before.exists() else {}
    for key, cell in cells(now):
        print(f"| {spec} | {key[0]} | {key[1]} | {key[2]} | {b.get(key, '—')} | {cell} |")
