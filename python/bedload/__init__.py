"""Read a bedload run into numpy arrays.

A run directory holds ``run.mcap`` (every stream, docs/design.md §4 and §6), ``summary.json``
and ``scene.toml``. ``Run`` opens it and returns, per stream and step:

- ``grid()``: the coupling grid's node coordinates ``x, y, z`` and quadrature weights;
- ``fields(step)``: the fluid's fields (``u``, ``grad_p``, ``omega``, ``du_dt``) or, with
  ``topic="particle/feedback"``, ``phi`` and ``f_pf``, shaped ``(nz, ny, nx)`` per component
  (vectors ``(3, nz, ny, nx)``);
- ``particles(step)``: ``x, y, z, vx, vy, vz, wx, wy, wz`` over the particles;
- ``bed(step)`` / ``bed_fluid(step)``: ``z_b, q_x, q_y, q_z`` / ``z_b, tau_xz, u_bed, w_bed``
  on the x-y nodes, shaped ``(ny, nx)``;
- ``diagnostics(role)``: each solver's per-step values by name, with the units its schema gives.

Only the Python ``mcap`` package and numpy are needed. Units are the scene's: lengths in H,
velocities in U_tau, times in H/U_tau.
"""

from __future__ import annotations

import json
import struct
import tomllib
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

__all__ = ["Run", "FIELDS", "STATE_LAYOUT", "BED_LAYOUT", "FLUID_BED_LAYOUT", "parse_sample"]

#: The fields of a sample's ``field_mask``, in bit order: (name, components).
FIELDS = [("u", 3), ("grad_p", 3), ("omega", 3), ("du_dt", 3), ("phi", 1), ("f_pf", 3)]
#: ``particle/state``: nine arrays over the particles.
STATE_LAYOUT = ["x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz"]
#: ``bed/stats`` (particle side) and ``bed/fluid`` (fluid side): four arrays over the x-y nodes.
BED_LAYOUT = ["z_b", "q_x", "q_y", "q_z"]
FLUID_BED_LAYOUT = ["z_b", "tau_xz", "u_bed", "w_bed"]

_HEADER = struct.Struct("<QdIIQ")  # step, time, schema_version, field_mask, n_nodes


def parse_sample(data: bytes) -> tuple[dict, np.ndarray]:
    """A ``bedload.fields.v1`` message: its 32-byte header as a dict and the f64 payload."""
    if len(data) < _HEADER.size or (len(data) - _HEADER.size) % 8:
        raise ValueError(f"not a bedload.fields.v1 sample: {len(data)} bytes")
    step, time, version, mask, n = _HEADER.unpack_from(data, 0)
    header = {"step": step, "time": time, "schema_version": version, "field_mask": mask, "n_nodes": n}
    return header, np.frombuffer(data, dtype="<f8", offset=_HEADER.size)


class Run:
    """A run: a directory with ``run.mcap`` (and ``summary.json``), or the ``.mcap`` itself."""

    def __init__(self, path: str | Path):
        path = Path(path)
        self.dir = path if path.is_dir() else path.parent
        self.mcap = path / "run.mcap" if path.is_dir() else path
        if not self.mcap.is_file():
            raise FileNotFoundError(f"{self.mcap}: no recording (a run directory holds run.mcap)")
        summary = self.dir / "summary.json"
        #: ``summary.json`` as a dict (``{}`` if the run has none).
        self.summary = json.loads(summary.read_text()) if summary.is_file() else {}
        with open(self.mcap, "rb") as f:
            meta = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
        if "bedload" not in meta:
            raise ValueError(f"{self.mcap}: no `bedload` metadata record (not a bedload recording)")
        #: The ``bedload`` metadata record: scene, scene_hash, schema_version, git_commit, ...
        self.metadata = meta["bedload"]
        #: The effective scene, parsed.
        self.scene = tomllib.loads(self.metadata["scene"])
        self._grid = None
        self._schemas = None

    def _messages(self, topic: str):
        with open(self.mcap, "rb") as f:
            for schema, channel, message in make_reader(f).iter_messages(topics=[topic]):
                yield schema, message

    def topics(self) -> list[str]:
        """The recorded topics."""
        with open(self.mcap, "rb") as f:
            summary = make_reader(f).get_summary()
        return sorted(c.topic for c in summary.channels.values())

    def steps(self, topic: str) -> np.ndarray:
        """The steps at which ``topic`` was recorded (field streams; JSON topics: their ``step``)."""
        steps = []
        for _, m in self._messages(topic):
            if m.data[:1] == b"{":
                steps.append(json.loads(m.data)["step"])
            else:
                steps.append(_HEADER.unpack_from(m.data, 0)[0])
        return np.array(steps, dtype=np.int64)

    def _sample(self, topic: str, step: int | None) -> tuple[dict, np.ndarray]:
        """The sample of ``topic`` at ``step`` (``None``: the last one)."""
        found = None
        for _, m in self._messages(topic):
            h, p = parse_sample(m.data)
            if step is None or h["step"] == step:
                found = (h, p)
                if step is not None:
                    break
        if found is None:
            have = self.steps(topic)
            span = f"steps {have.min()}..{have.max()} ({len(have)} samples)" if len(have) else "no samples"
            raise KeyError(f"{topic} has no sample at step {step}: it has {span}")
        return found

    def grid(self) -> dict:
        """The coupling grid: node coordinates ``x, y, z``, weights ``wx, wy, wz``, ``lx, ly``."""
        if self._grid is None:
            _, v = self._sample("fluid/grid", 0)
            nx, ny, nz = (int(c) for c in v[:3])
            g, at = {"lx": v[3], "ly": v[4], "shape": (nz, ny, nx)}, 5
            for name, n in (("x", nx), ("y", ny), ("z", nz), ("wx", nx), ("wy", ny), ("wz", nz)):
                g[name] = v[at : at + n].copy()
                at += n
            self._grid = g
        return self._grid

    def fields(self, step: int | None = None, topic: str = "fluid/fields") -> dict:
        """The fields of ``topic`` (``fluid/fields`` or ``particle/feedback``) at ``step``
        (``None``: the last recorded), each ``(nz, ny, nx)`` or ``(3, nz, ny, nx)``, plus
        ``step`` and ``time``."""
        h, p = self._sample(topic, step)
        shape = self.grid()["shape"]
        n = h["n_nodes"]
        if n != shape[0] * shape[1] * shape[2]:
            raise ValueError(f"{topic} step {h['step']}: {n} nodes, the grid has {shape}")
        out, at = {"step": h["step"], "time": h["time"]}, 0
        for bit, (name, comps) in enumerate(FIELDS):
            if h["field_mask"] & (1 << bit):
                a = p[at : at + comps * n].reshape((comps, *shape) if comps > 1 else shape)
                out[name] = a
                at += comps * n
        if at != len(p):
            raise ValueError(f"{topic} step {h['step']}: payload of {len(p)} values, the mask needs {at}")
        return out

    def particles(self, step: int | None = None) -> dict:
        """``particle/state`` at ``step``: positions, velocities and angular velocities."""
        h, p = self._sample("particle/state", step)
        n = h["n_nodes"]
        out = {name: p[k * n : (k + 1) * n] for k, name in enumerate(STATE_LAYOUT)}
        return {"step": h["step"], "time": h["time"], **out}

    def _bed(self, topic: str, layout: list[str], step: int | None) -> dict:
        h, p = self._sample(topic, step)
        _, ny, nx = self.grid()["shape"]
        m = nx * ny
        out = {name: p[k * m : (k + 1) * m].reshape(ny, nx) for k, name in enumerate(layout)}
        return {"step": h["step"], "time": h["time"], **out}

    def bed(self, step: int | None = None) -> dict:
        """``bed/stats`` at ``step``: bed elevation z_b and the flux q (eq. 45) on the x-y nodes."""
        return self._bed("bed/stats", BED_LAYOUT, step)

    def bed_fluid(self, step: int | None = None) -> dict:
        """``bed/fluid`` at ``step``: the fluid's z_b, tau_xz, u and w at the bed."""
        return self._bed("bed/fluid", FLUID_BED_LAYOUT, step)

    def bed_series(self, topic: str = "bed/stats") -> dict:
        """Every ``bed/stats`` (or ``bed/fluid``) sample: ``step`` and ``time`` arrays and each
        quantity's plane mean (weighted by the grid's x-y quadrature) over time."""
        g = self.grid()
        w = np.outer(g["wy"], g["wx"])
        w /= w.sum()
        layout = BED_LAYOUT if topic == "bed/stats" else FLUID_BED_LAYOUT
        rows = []
        for _, m in self._messages(topic):
            h, p = parse_sample(m.data)
            k = len(w.ravel())
            rows.append([h["step"], h["time"]] + [float((p[i * k : (i + 1) * k] * w.ravel()).sum()) for i in range(4)])
        a = np.array(rows).reshape(-1, 6)
        out = {"step": a[:, 0].astype(np.int64), "time": a[:, 1]}
        out.update({name: a[:, 2 + i] for i, name in enumerate(layout)})
        return out

    def schemas(self) -> dict:
        """The JSON Schema of each JSON channel (``control``, ``status/<role>``), as dicts."""
        if self._schemas is None:
            with open(self.mcap, "rb") as f:
                summary = make_reader(f).get_summary()
            self._schemas = {
                c.topic: json.loads(summary.schemas[c.schema_id].data)
                for c in summary.channels.values()
                if c.message_encoding == "json" and c.schema_id in summary.schemas
            }
        return self._schemas

    def units(self, role: str) -> dict:
        """Each diagnostic of ``role`` (``fluid``, ``particle``) with its description and unit,
        as the solver described them (empty for recordings made before the names)."""
        props = self.schemas().get(f"status/{role}", {}).get("properties", {})
        return {k: v.get("description", "") for k, v in props.get("diagnostics", {}).get("properties", {}).items()}

    def diagnostics(self, role: str) -> dict:
        """The diagnostics of ``role`` after every advance, by name: ``step`` and one array per
        diagnostic. Older recordings (values without names) give ``slot0`` ... ``slot7``."""
        rows = []
        for _, m in self._messages(f"status/{role}"):
            s = json.loads(m.data)
            d = s.get("diagnostics", {})
            if isinstance(d, list):
                d = {f"slot{i}": v for i, v in enumerate(d)}
            if s.get("kind") == "done" and any(v != 0 for v in d.values() if v is not None):
                rows.append((s["step"], d))
        names = list(rows[0][1]) if rows else []
        out = {"step": np.array([r[0] for r in rows], dtype=np.int64)}
        for name in names:
            out[name] = np.array([r[1].get(name, np.nan) for r in rows], dtype=float)
        return out
