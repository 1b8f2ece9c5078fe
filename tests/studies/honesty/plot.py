"""The honesty study as a figure (tests/studies/honesty/run): per specimen, the largest RMS and
the largest |mean| of error / bound over the six axes against the noise σ, one line per contrast
(colour) and vignetting (solid 0, dashed 0.3), with the goal of issue 28 (RMS 1.2, |mean| 0.3)
and the level a perfect bound stays under in 99 % of cells at the study's trials a cell (the
Bonferroni limits of table.py's test: the χ²(n) quantile of an axis's n·RMS², the normal
quantile of its mean). Cells whose trials did not all converge are drawn hollow.
    python3 tests/studies/honesty/plot.py DIR OUT.svg"""
import json, math, pathlib, sys

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from table import chi2_sf  # noqa: E402  (the study's test; table.py runs only as a script)

AXES = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"]
SPECIMENS = ["ihc", "retina", "brick", "klimt"]
COLOURS = {0.15: "#d62728", 0.35: "#ff7f0e", 1.0: "#1f77b4"}
W, H, LEFT, TOP, PW, PH, GAP = 980, 520, 60, 40, 200, 170, 36


def chi2_quantile(p, k):
    """The p quantile of χ²(k) by bisection on table.py's survival function."""
    lo, hi = 0.0, 10.0 * k + 100
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if chi2_sf(mid, k) > 1 - p else (lo, mid)
    return lo


def normal_quantile(p):
    lo, hi = 0.0, 10.0
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if 0.5 * math.erfc(mid / math.sqrt(2)) > 1 - p else (lo, mid)
    return lo


def read(path):
    v = json.loads(path.read_text())
    out = []
    for c in v["combinations"]:
        s, r = c["set"], c["report"]
        h = r.get("honesty") or {}
        rms = [h.get("rms_error_over_bound", {}).get(a) for a in AXES]
        mean = [h.get("mean_error_over_bound", {}).get(a) for a in AXES]
        if not h or any(x is None for x in rms + mean):
            continue
        key = (float(s["lab.sensor.noise_sigma"]), float(s["lab.texture_contrast"]), float(s["lab.optics.vignetting"]))
        out.append((*key,
                    max(rms), max(abs(m) for m in mean), r.get("converged_count") == r.get("trials"), r.get("trials")))
    return out


def main(d, dest):
    d = pathlib.Path(d)
    data = {s: read(d / f"{s}-true.json") for s in SPECIMENS if (d / f"{s}-true.json").exists()}
    n = max(c[6] for cs in data.values() for c in cs)
    alpha = 0.01 / 13
    rms_limit = math.sqrt(chi2_quantile(1 - alpha, n) / n)
    mean_limit = normal_quantile(1 - alpha / 2) / math.sqrt(n)
    sigmas = [0.5, 1.5, 2.5, 4.0]
    rows = [("RMS(error / bound), worst axis", 3, 1.2, rms_limit, 0.5, 12.0, True),
            ("|mean(error / bound)|, worst axis", 4, 0.3, mean_limit, 0.0, 2.0, False)]
    svg = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="11">',
           f'<rect width="{W}" height="{H}" fill="white"/>',
           f'<text x="{LEFT}" y="18" font-size="13">The precision bound on public specimens: {n} trials a cell '
           f'(grey: issue 28\'s goal; dotted: a perfect bound stays under it in 99 % of cells)</text>']
    for ri, (label, idx, goal, limit, lo, hi, log) in enumerate(rows):
        y0 = TOP + ri * (PH + 60)
        def ypos(v):
            v = min(max(v, lo if not log else lo), hi)
            f = (math.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo)) if log else (v - lo) / (hi - lo)
            return y0 + PH - f * PH
        for si, s in enumerate(data):
            x0 = LEFT + si * (PW + GAP)
            xpos = lambda sg: x0 + 10 + (PW - 20) * sigmas.index(sg) / (len(sigmas) - 1)
            svg.append(f'<rect x="{x0}" y="{y0}" width="{PW}" height="{PH}" fill="none" stroke="#888"/>')
            svg.append(f'<text x="{x0 + PW / 2}" y="{y0 - 6}" text-anchor="middle">{s}</text>')
            for v, style in [(goal, 'stroke="#999" stroke-width="2"'), (limit, 'stroke="#333" stroke-dasharray="2,3"')]:
                svg.append(f'<line x1="{x0}" x2="{x0 + PW}" y1="{ypos(v):.1f}" y2="{ypos(v):.1f}" {style}/>')
            ticks = [0.5, 1, 2, 5, 10] if log else [0, 0.5, 1, 1.5, 2]
            for t in ticks:
                svg.append(f'<text x="{x0 - 3}" y="{ypos(t) + 4:.1f}" text-anchor="end" font-size="9">{t:g}</text>')
            for sg in sigmas:
                svg.append(f'<text x="{xpos(sg):.1f}" y="{y0 + PH + 12}" text-anchor="middle" font-size="9">{sg:g}</text>')
            for (c, col) in COLOURS.items():
                for vig, dash in [(0.0, ""), (0.3, ' stroke-dasharray="5,3"')]:
                    pts = sorted((cell[0], cell[idx], cell[5]) for cell in data[s] if cell[1] == c and cell[2] == vig)
                    if len(pts) > 1:
                        path = " ".join(f"{xpos(p[0]):.1f},{ypos(p[1]):.1f}" for p in pts)
                        svg.append(f'<polyline points="{path}" fill="none" stroke="{col}" stroke-width="1.5"{dash}/>')
                    for p in pts:
                        fill = col if p[2] else "white"
                        svg.append(f'<circle cx="{xpos(p[0]):.1f}" cy="{ypos(p[1]):.1f}" r="3" fill="{fill}" stroke="{col}"/>')
        svg.append(f'<text x="16" y="{y0 + PH / 2}" transform="rotate(-90 16 {y0 + PH / 2})" text-anchor="middle">{label}</text>')
        svg.append(f'<text x="{LEFT + 2 * (PW + GAP) - GAP / 2}" y="{y0 + PH + 26}" text-anchor="middle">noise σ, grey levels per frame</text>')
    lx = LEFT
    for c, col in COLOURS.items():
        svg.append(f'<line x1="{lx}" x2="{lx + 20}" y1="{H - 12}" y2="{H - 12}" stroke="{col}" stroke-width="2"/>'
                   f'<text x="{lx + 24}" y="{H - 8}">contrast {c:g}</text>')
        lx += 110
    svg.append(f'<line x1="{lx}" x2="{lx + 20}" y1="{H - 12}" y2="{H - 12}" stroke="#555" stroke-dasharray="5,3"/>'
               f'<text x="{lx + 24}" y="{H - 8}">vignetting 0.3 (solid: 0); hollow: not every trial converged</text>')
    svg.append("</svg>")
    pathlib.Path(dest).write_text("\n".join(svg) + "\n")
    print(f"{dest}: {n} trials a cell, perfect-bound 99 % limits RMS {rms_limit:.2f}, |mean| {mean_limit:.2f}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
