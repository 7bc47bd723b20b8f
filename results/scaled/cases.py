#!/usr/bin/env python3
"""Joins the `cases.csv` of every analysis under results/scaled into results/scaled/cases.csv.

Each family directory holds one analysis per averaging window (`window-*/cases.csv`, written
by `coupler analyze`). A family's spin-up is named by the directory's suffix: `el3-family-n7`
is spin-up A, `el3-family-n7-b` spin-up B; the case column reads `EL3e/A`, `EL3/B`, ….
Usage: python3 results/scaled/cases.py
"""
import csv
import pathlib

here = pathlib.Path(__file__).resolve().parent
rows, header = [], None
for family in sorted(here.glob("el3-family-n7*")):
    spin_up = family.name.removeprefix("el3-family-n7").lstrip("-").upper() or "A"
    for window in sorted(family.glob("window-*/cases.csv")):
        with window.open() as f:
            r = csv.DictReader(f)
            header = header or r.fieldnames
            for row in r:
                row["case"] = f"{row['case']}/{spin_up}"
                rows.append(row)
with (here / "cases.csv").open("w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=header)
    w.writeheader()
    w.writerows(rows)
print(f"{len(rows)} rows into {here / 'cases.csv'}")
