#!/usr/bin/env python3
"""The features benchmark's table (README, "Other photometric features") from its CSVs.

    tests/studies/features/table.py DIR    (DIR: tests/output/features or features-real)

One row per axis and displacement, one column per method and one for each feature under the
default law (moments, pgm, tchebichef, krawtchouk, hahn): success rate and median iterations; "—" where a cell was not swept.
"""
import csv
import os
import sys

AXES = [("x_um", "x, µm"), ("z_um", "z, µm"), ("rx_deg", "θx, °"), ("rz_deg", "θz, °")]
METHODS = ["default", "seed", "visp", "visp-dct", "visp-pca", "pgm"]
# (file suffix, column): the default law on moments, on mixtures and on Tchebichef, Krawtchouk and
# Hahn moments, the mixtures' law on pixels.
VARIANTS = [
    ("moments", '`default`, `feature = "moments"`'),
    ("pgm", '`default`, `feature = "pgm"`'),
    ("tchebichef", '`default`, `feature = "tchebichef"`'),
    ("krawtchouk", '`default`, `feature = "krawtchouk"`'),
    ("hahn", '`default`, `feature = "hahn"`'),
    ("pgm-pixels", '`pgm`, `feature = "luminance"`'),
]


def read(path):
    """A sweep's rows, none when it was not run (VARIANTS chose others)."""
    return list(csv.DictReader(open(path))) if os.path.exists(path) else []


def cell(row):
    return f"{round(float(row['success_rate']) * 100)} %, {float(row['iterations_median']):g}"


def main(d):
    head = "| axis | d | " + " | ".join(f"`{m}`" for m in METHODS)
    head += "".join(f" | {label}" for _, label in VARIANTS) + " |"
    print(head)
    print("|" + "---|" * (2 + len(METHODS) + len(VARIANTS)))
    for axis, label in AXES:
        rows = read(f"{d}/{axis}.csv")
        by_feature = {f: read(f"{d}/{axis}-{f}.csv") for f, _ in VARIANTS}
        values = []
        for r in rows + [r for f in by_feature.values() for r in f]:
            if r[f"initial.{axis}"] not in values:
                values.append(r[f"initial.{axis}"])
        for v in values:
            cells = []
            for m in METHODS:
                hit = [r for r in rows if r["method"] == m and r[f"initial.{axis}"] == v]
                cells.append(cell(hit[0]) if hit else "—")
            for f, _ in VARIANTS:
                hit = [r for r in by_feature[f] if r[f"initial.{axis}"] == v]
                cells.append(cell(hit[0]) if hit else "—")
            print(f"| {label} | {v} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1])
