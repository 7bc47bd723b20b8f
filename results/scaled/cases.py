#!/usr/bin/env python3
"""Joins the `cases.csv` of every analysis under results/scaled into results/scaled/cases.csv.

Each family directory holds one analysis per averaging window (`window-*/cases.csv`, written
by `coupler analyze`). A family's spin-up is named by the directory's suffix: `el3-family-n7`
is spin-up A, `el3-family-n7-b` spin-up B; the case column reads `EL3e/A`, `EL3/B`, ….
EL1, EL2 and EL4 have beds and spin-ups of their own (`el1-n7`, `el2-n7`, `el4-n7`): their
case column is the case alone.
Usage: python3 results/scaled/cases.py
"""
import csv
import pathlib

here = pathlib.Path(__file__).resolve().parent
rows, header = [], None
families = [(f, f.name.removeprefix("el3-family-n7").lstrip("-").upper() or "A") for f in sorted(here.glob("el3-family-n7*"))]
families += [(here / f"el{k}-n7", None) for k in (1, 2, 4) if (here / f"el{k}-n7").is_dir()]
for family, spin_up in families:
    for window in sorted(family.glob("window-*/cases.csv")):
        with window.open() as f:
            r = csv.DictReader(f)
            header = header or r.fieldnames
            for row in r:
                if spin_up:
                    row["case"] = f"{row['case']}/{spin_up}"
                rows.append(row)
with (here / "cases.csv").open("w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=header)
    w.writeheader()
    w.writerows(rows)
print(f"{len(rows)} rows into {here / 'cases.csv'}")
