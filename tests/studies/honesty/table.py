"""The honesty study's tables from its sweeps (tests/studies/honesty/run).

First a summary per specimen, before (servo.noise_model = false, when it was swept) and now: of
the cells where trials converged, how many meet the goal of issue 28 (every axis
RMS(error / bound) <= 1.2, |mean(error / bound)| <= 0.3, >= 95 % of trials within 3 bounds on
all six axes), how many are within twice it (RMS <= 2, |mean| <= 1), the worst RMS, and how
many are *consistent with an honest bound* (below).

Why the last column: the goal is a statement about the bound, but a cell measures it from n
trials. Were every trial's error exactly normal with the bound as its standard deviation on
every axis (a perfect bound), the goal's three sample statistics would still miss it by
chance: `null_goal_rate` below draws that perfect estimator and counts. At 20 trials a cell it
meets the goal in about 19 % of cells (the worst axis's RMS has a median of 1.18, its |mean|
0.36); at 50 trials in about 69 %. So the count at the goal is read against that expectation,
and each cell is also tested: under a perfect bound n·RMS² of an axis is χ²(n) and its mean is
normal with variance 1/n, whatever the axes' correlation, and a trial leaves 3 bounds on some
axis with probability at most 1 − (1 − 0.0027)⁶. A cell is *inconsistent* when the smallest
one-sided p-value of those 13 tests (six RMS, six |mean|, the count beyond 3 bounds), times 13
(Bonferroni, valid under any dependence), is under 1 %: its bound is optimistic beyond what
n trials can show by chance. Then every cell: one row per specimen, noise and contrast and
vignetting; a cell gives the largest RMS and |mean| over the six axes, the percentage within 3
bounds, and the test's p-value, or how many trials converged when not all did."""
import json, math, pathlib, random, sys

AXES = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"]
SPECIMENS = ["ihc", "retina", "brick", "klimt"]
LEVEL = 0.01
TAIL = 1 - (1 - 0.0027) ** 6  # a perfect bound's chance of a trial beyond 3 bounds on some axis


def chi2_sf(x, k):
    """P(χ²(k) > x): the regularised upper incomplete gamma Q(k/2, x/2), by its series (small
    x) or its continued fraction (Numerical Recipes' gser / gcf)."""
    a, x = k / 2.0, x / 2.0
    if x <= 0:
        return 1.0
    ln_front = -x + a * math.log(x) - math.lgamma(a)
    if x < a + 1:
        term = total = 1.0 / a
        n = a
        while abs(term) > 1e-15 * abs(total):
            n += 1
            term *= x / n
            total += term
        return 1.0 - total * math.exp(ln_front)
    b, c, d = x + 1 - a, 1e300, 1 / (x + 1 - a)
    h = d
    for i in range(1, 1000):
        an = -i * (i - a)
        b += 2
        d = an * d + b
        d = 1e-300 if abs(d) < 1e-300 else d
        c = b + an / c
        c = 1e-300 if abs(c) < 1e-300 else c
        d = 1 / d
        h *= d * c
        if abs(d * c - 1) < 1e-15:
            break
    return math.exp(ln_front) * h


def binom_sf(k, n, p):
    """P(X >= k), X ~ Binomial(n, p)."""
    return sum(math.comb(n, j) * p**j * (1 - p) ** (n - j) for j in range(k, n + 1))


def p_value(rms, mean, within, n):
    """The Bonferroni p-value of the cell's 13 one-sided tests against a perfect bound."""
    ps = [chi2_sf(n * r * r, n) for r in rms]
    ps += [math.erfc(abs(m) * math.sqrt(n) / math.sqrt(2)) for m in mean]
    beyond = round((1 - within) * n)
    ps.append(binom_sf(beyond, n, TAIL) if beyond > 0 else 1.0)
    return min(1.0, 13 * min(ps))


def null_goal_rate(n, draws=4000, seed=28):
    """How often a perfect bound meets the goal from n trials (six independent unit normals a
    trial; correlated axes would meet it a little more often)."""
    rng = random.Random(seed)
    hits = 0
    for _ in range(draws):
        z = [[rng.gauss(0, 1) for _ in AXES] for _ in range(n)]
        rms = max(math.sqrt(sum(t[a] ** 2 for t in z) / n) for a in range(6))
        mean = max(abs(sum(t[a] for t in z) / n) for a in range(6))
        within = sum(all(abs(v) <= 3 for v in t) for t in z) / n
        hits += rms <= 1.2 and mean <= 0.3 and within >= 0.95
    return hits / draws


def cells(path):
    """(noise, contrast, vignetting) -> (rms, |mean|, within, converged, trials, p) or None."""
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
            res[key] = (None, None, None, k, n, None)
        else:
            within = h["within_3_bounds"]
            res[key] = (max(rms), max(abs(m) for m in mean), within, k, n, p_value(rms, mean, within, k))
    return res


def text(c):
    if c is None:
        return "—"
    rms, mean, within, k, n, p = c
    conv = "" if k == n else f" ({k}/{n} converged)"
    if rms is None:
        return f"{k}/{n} converged"
    flag = " **inconsistent**" if p < LEVEL else ""
    return f"{rms:.2f} / {mean:.2f} / {100 * within:.0f}% / p {p:.2g}{flag}{conv}"


def summary(res):
    judged = [c for c in res.values() if c[0] is not None and c[3] == c[4]]
    goal = sum(1 for c in judged if c[0] <= 1.2 and c[1] <= 0.3 and c[2] >= 0.95)
    twice = sum(1 for c in judged if c[0] <= 2.0 and c[1] <= 1.0)
    honest = sum(1 for c in judged if c[5] >= LEVEL)
    worst = max((c[0] for c in judged), default=float("nan"))
    return f"{goal} / {twice} / {honest} of {len(judged)}, worst {worst:.2f}"


def main(out):
    tables = {}
    for s in SPECIMENS:
        now, before = out / f"{s}-true.json", out / f"{s}-false.json"
        if now.exists():
            tables[s] = (cells(before) if before.exists() else {}, cells(now))
    trials = sorted({c[4] for _, n in tables.values() for c in n.values()})
    for n in trials:
        print(f"A perfect bound meets the goal in {100 * null_goal_rate(n):.0f} % of cells at {n} trials a cell.")
    print()
    print("| specimen | before: cells at the goal / within twice it / consistent with an honest bound (p ≥ 0.01), of all converged | now |")
    print("|---|---|---|")
    for s, (b, n) in tables.items():
        print(f"| {s} | {summary(b) if b else '—'} | {summary(n)} |")
    print()
    print("| specimen | σ | contrast | vignetting | before: RMS / \\|mean\\| / within 3 / p | now: RMS / \\|mean\\| / within 3 / p |")
    print("|---|---|---|---|---|---|")
    for s, (b, n) in tables.items():
        for key in n:
            print(f"| {s} | {key[0]} | {key[1]} | {key[2]} | {text(b.get(key))} | {text(n[key])} |")


if __name__ == "__main__":
    main(pathlib.Path(sys.argv[1]))
