#!/usr/bin/env python3
"""Fig. 3 of the paper from every scaled case in results/scaled/cases.csv (one window).

The per-family analyses (`coupler analyze … --out DIR`) each draw their own
flux_vs_shields.svg; the recordings behind them do not survive between sessions here, so the
figure of all cases together is drawn from the joined table: q* with its block-average
standard error at the measured viscous ⟨θ_x⟩ − θ_cr, Wong & Parker (2006) 4.93 (θ − θ_cr)^1.6
with its factor-2 band, Meyer-Peter & Müller 8 (θ − 0.047)^1.5 and their 1948 flume data
(coupler/data/Meyer-Peter_Muller_1948_data.csv, which names its source).
Usage: python3 results/scaled/fig3.py [--from 0.2] [--to 1.2]   (writes results/scaled/fig3.png)
"""
import argparse
import csv
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

here = pathlib.Path(__file__).resolve().parent
repo = here.parent.parent
ap = argparse.ArgumentParser()
ap.add_argument("--from", dest="t_from", type=float, default=0.2)
ap.add_argument("--to", dest="t_to", type=float, default=1.2)
args = ap.parse_args()

rows = [
    r
    for r in csv.DictReader((here / "cases.csv").open())
    if abs(float(r["t_from"]) - args.t_from) < 1e-6 and abs(float(r["t_to"]) - args.t_to) < 1e-6
]
mpm = []
for line in (repo / "coupler/data/Meyer-Peter_Muller_1948_data.csv").open():
    f = line.strip().split(",")
    if line.startswith("#") or line.startswith("ID") or len(f) < 14:
        continue
    mpm.append((float(f[12]) - 0.047, float(f[13])))

fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=150)
th = np.logspace(-3, -0.3, 100)
ax.fill_between(th, 0.5 * 4.93 * th**1.6, 2 * 4.93 * th**1.6, color="#aec7e8", alpha=0.5, label="× 2 and ÷ 2")
ax.plot(th, 4.93 * th**1.6, color="#1f77b4", label="Wong & Parker 4.93 (θ − θ_cr)$^{1.6}$")
ax.plot(th, 8 * th**1.5, color="#7f7f7f", ls="--", label="MPM 8 (θ − 0.047)$^{1.5}$")
m = np.array([p for p in mpm if p[0] > 0])
ax.scatter(m[:, 0], m[:, 1], s=10, color="#bcbd22", label="MPM 1948 flume data")
# the EL3 family members crowd around EL3: marked by spin-up, only EL3 itself named
styles = {"A": ("o", "EL3 family, spin-up A"), "B": ("s", "EL3 family, spin-up B"), None: ("D", None)}
labelled = set()
for r in rows:
    x = float(r["theta_x_viscous"]) - float(r["theta_cr"])
    q, e = float(r["q_star"]), float(r["q_star_stderr"])
    case = r["case"]
    family = case.split("/")[1] if "/" in case else None
    marker, label = styles.get(family, ("^", family))
    ax.errorbar(x, q, yerr=e, fmt=marker, color="#d62728", ms=5, capsize=2, label=None if label in labelled else label)
    labelled.add(label)
    if family is None or case.startswith("EL3/"):
        ax.annotate(case.split("/")[0] if family is None else case, (x, q), textcoords="offset points", xytext=(5, -9), fontsize=7)
ax.set_xscale("log")
ax.set_yscale("log")
ax.set_xlim(1e-3, 0.5)
ax.set_ylim(1e-4, 2)
ax.set_xlabel("excess Shields stress ⟨θ_x⟩ − θ_cr (viscous, at the bed surface)")
ax.set_ylabel("q* = ⟨q_x⟩ √Θ / d_p")
ax.set_title(f"Scaled cases, order 7, t = {args.t_from}–{args.t_to} after release", fontsize=9)
ax.grid(True, which="both", lw=0.3, alpha=0.5)
ax.legend(fontsize=7, loc="upper left")
fig.tight_layout()
fig.savefig(here / "fig3.png")
print(f"{len(rows)} cases into {here / 'fig3.png'}")
