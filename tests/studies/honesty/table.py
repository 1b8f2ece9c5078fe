"""The honesty study's tables from its sweeps (tests/studies/honesty/run).

First a summary per specimen, before (servo.noise_model = false) and now: of the cells where
trials converged, how many meet the goal of issue 28 (every axis RMS(error / bound) <= 1.2,
|mean(error / bound)| <= 0.3, >= 95 % of trials within 3 bounds on all six axes), how many
are within twice it (RMS <= 2, |mean| <= 1), and the worst RMS. Then every cell: one row per
specimen, noise and contrast and vignetting; a cell gives the largest RMS and |mean| over the
six axes and the percentage within 3 bounds, or how many trials converged when not all did."""
import json, pathlib, sys

out = pathlib.Path(sys.argv[1])
AXES = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"]
SPECIMENS = ["ihc", "retina", "brick", "klimt"]


def cells(path):
    """(noise, contrast, vignetting) -> (rms, |mean|, within, converged, trials) or None."""
    v = json.loads(path.read_text())
    res = {}
    for c in v["combinations"]:
        s, r = c["set"], c["report"]
        key = (s["lab.sensor.noise_sigma"], s["lab.texture_contrast"], s["lab.optics.vignetting"])
        h = r.get("honesty") or {}
        rms = [h.get("rms_error_over_bound", {}).get(a) for a in AXES]
        mean = [h.get("mean_error_over_bound", {}).get(a) for a in AXES]
        n, k = r.get("trials", 0), r.get("converged_count", 0)
        if not h or any(x is None for x in rms + mean):
            res[key] = (None, None, None, k, n)
        else:
            res[key] = (max(rms), max(abs(m) for m in mean), h["within_3_bounds"], k, n)
    return res


def text(c):
    if c is None:
        return "—"
    rms, mean, within, k, n = c
    conv = "" if k == n else f" ({k}/{n} converged)"
    return f"{k}/{n} converged" if rms is None else f"{rms:.2f} / {mean:.2f} / {100 * within:.0f}%{conv}"


def summary(res):
    judged = [c for c in res.values() if c[0] is not None and c[3] == c[4]]
    goal = sum(1 for c in judged if c[0] <= 1.2 and c[1] <= 0.3 and c[2] >= 0.95)
    twice = sum(1 for c in judged if c[0] <= 2.0 and c[1] <= 1.0)
    worst = max((c[0] for c in judged), default=float("nan"))
    return f"{goal} / {twice} of {len(judged)}, worst {worst:.2f}"


tables = {s: (cells(out / f"{s}-false.json"), cells(out / f"{s}-true.json")) for s in SPECIMENS
          if (out / f"{s}-true.json").exists() and (out / f"{s}-false.json").exists()}
print("| specimen | before: cells at the goal / within twice it, of all converged | now |")
print("|---|---|---|")
for s, (b, n) in tables.items():
    print(f"| {s} | {summary(b)} | {summary(n)} |")
print()
print("| specimen | σ | contrast | vignetting | before: RMS / \\|mean\\| / within 3 | now: RMS / \\|mean\\| / within 3 |")
print("|---|---|---|---|---|---|")
for s, (b, n) in tables.items():
    for key in n:
        print(f"| {s} | {key[0]} | {key[1]} | {key[2]} | {text(b.get(key))} | {text(n[key])} |")
