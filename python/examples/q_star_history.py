"""The dimensionless flux q* over time after the release, from a run's bed statistics: the
figure `coupler analyze` writes as q_star_time.svg, drawn with matplotlib.

    python3 python/examples/q_star_history.py runs/default [out.png]

q* = <q_x> sqrt(Theta) / d_p (the Einstein number in wall units, U_tau = 1), <q_x> the plane
mean of the flux of eq. 45 over the x-y nodes (quadrature weights of the coupling grid).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import bedload


def main(run_dir: str, out: str) -> None:
    run = bedload.Run(run_dir)
    p = run.scene.get("particles", {})
    theta = p.get("physics", {}).get("shields", 0.0914)
    d_p = p.get("physics", {}).get("d_p", 0.025)
    release = p.get("time", {}).get("release", 0.0)
    bed = run.bed_series()
    t = bed["time"] - release
    q_star = bed["q_x"] * np.sqrt(theta) / d_p
    after = t >= 0
    fig, ax = plt.subplots(figsize=(6, 3.5), constrained_layout=True)
    ax.plot(t[after], q_star[after], lw=1)
    ax.set_xlabel(r"$t - t_{release}$  [$H/U_\tau$]")
    ax.set_ylabel(r"$q^*$")
    ax.set_title(f"{Path(run_dir).name}: mean q* = {q_star[after].mean():.4g} over {after.sum()} samples")
    ax.grid(alpha=0.3)
    fig.savefig(out, dpi=150)
    print(f"{out}: {after.sum()} samples, mean q* = {q_star[after].mean():.6g}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "q_star_history.png")
