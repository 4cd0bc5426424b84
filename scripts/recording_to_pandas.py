#!/usr/bin/env python3
"""A fault-lab recording (.rrd) into numpy and pandas, with Rerun's own Python SDK
(`pip install rerun-sdk==0.36.3 pandas`): the start of your own analysis.

- `plate`: the plate signals (x, z, Lz [d], spring force [k_m d], μ_eff, p(t) [k_m/d], grain
  kinetic energy [k_m d²]) every 0.1, one DataFrame indexed by t [time units];
- `seismogram`: both plates' normal forces [k_m d] at full cadence (every 0.01);
- `spectrogram`: the live song's windows, a 2-D array (window centre t × bin, power in load²)
  with its ω axis in units of π rad/time;
- `c_hat`: each replica spectrum Ĉ(ω) (ω/π), and `knocks`: each knock's ω_ring/π, Q and ring;
- `grains_at(t)`: the grain positions [d] of the latest frame at or before t.

Time: the `t_milli` timeline is the simulated time in thousandths of a time unit (t =
t_milli / 1000, exact); `sim_time` is the same time as a duration of one second per time unit.

Usage: python scripts/recording_to_pandas.py session.rrd [--at T] [--out DIR]
prints a JSON summary of what it read; with --out, writes plate.csv, seismogram.csv,
spectrogram.csv (t then one column per bin, named by ω/π) and grains.csv (the frame at T, or
the last one).
"""

import argparse
import json
import sys

import numpy as np
import pandas as pd
from rerun.experimental import RrdReader

PLATE = [
    "plate/x",
    "plate/z",
    "plate/lz",
    "spring/force",
    "friction/mu_eff",
    "perturbation/pressure",
    "grains/kinetic_energy",
]
SEISMOGRAM = "seismogram/normal_forces"  # bottom plate, then top plate


def _time(batch):
    """Simulated time [time units] of each row of a chunk, from `t_milli`."""
    return np.asarray(batch.column("t_milli").to_numpy(zero_copy_only=False)) / 1000.0


def _tensor(value):
    """The numbers of a BarChart cell (a tensor: shape, buffer) as a float array."""
    cell = value[0] if isinstance(value, list) else value
    return np.asarray(cell["buffer"], dtype=float)


class Recording:
    """Everything of one recording, read once, chunk by chunk."""

    def __init__(self, path):
        reader = RrdReader(path)
        recordings = reader.recordings()
        if not recordings:
            raise SystemExit(f"{path}: no recording in it")
        scalars = {}
        bars = {}
        self._grains = []
        for chunk in reader.stream(store=recordings[0]):
            entity = str(chunk.entity_path).lstrip("/")
            batch = chunk.to_record_batch()
            names = batch.schema.names
            if "t_milli" not in names:
                continue  # static: styles, names, fixed geometry
            t = _time(batch)
            if "Scalars:scalars" in names:
                values = batch.column("Scalars:scalars").to_pylist()
                rows = [(ti, v) for ti, v in zip(t, values) if v]
                scalars.setdefault(entity, []).extend(rows)
            if "BarChart:values" in names:
                values = batch.column("BarChart:values").to_pylist()
                axes = (
                    batch.column("BarChart:abscissa").to_pylist()
                    if "BarChart:abscissa" in names
                    else [None] * len(values)
                )
                for ti, v, a in zip(t, values, axes):
                    if v:
                        x = _tensor(a) if a else None
                        bars.setdefault(entity, []).append((ti, _tensor(v), x))
            if entity == "grains" and "Points3D:positions" in names:
                column = batch.column("Points3D:positions")
                for ti, cell in zip(t, column):
                    if cell.is_valid:
                        xyz = np.asarray(cell.values.flatten().to_numpy(zero_copy_only=False))
                        self._grains.append((ti, xyz.reshape(-1, 3)))
        self._scalars = {e: sorted(rows) for e, rows in scalars.items()}
        self._bars = bars
        self._grains.sort(key=lambda f: f[0])

    def series(self, entity, k=0):
        """Instance k of a scalar series as a pandas Series indexed by t [time units]."""
        rows = [(t, v[k]) for t, v in self._scalars.get(entity, []) if len(v) > k]
        return pd.Series(
            [v for _, v in rows],
            index=pd.Index([t for t, _ in rows], name="t"),
            name=entity,
            dtype=float,
        )

    def frame(self, entities):
        """Several series side by side (rows where any has a value)."""
        return pd.concat([self.series(e) for e in entities], axis=1)

    def plate(self):
        return self.frame(PLATE)

    def seismogram(self):
        """Both plates' normal forces [k_m d], columns bottom_normal and top_normal."""
        return pd.concat(
            [
                self.series(SEISMOGRAM, 0).rename("bottom_normal"),
                self.series(SEISMOGRAM, 1).rename("top_normal"),
            ],
            axis=1,
        )

    def spectrogram(self):
        """(t of each window, ω/π of each bin, power [load²] as windows × bins)."""
        rows = self._bars.get("song/power", [])
        if not rows:
            return np.zeros(0), np.zeros(0), np.zeros((0, 0))
        t = np.array([r[0] for r in rows])
        omega = rows[-1][2] if rows[-1][2] is not None else np.arange(len(rows[-1][1]))
        power = np.vstack([r[1] for r in rows])
        return t, omega, power

    def c_hat(self):
        """Each replica spectrum: a list of (t, ω/π, Ĉ)."""
        return self._bars.get("spectrum/c_hat", [])

    def knocks(self):
        """Each knock as a dict: t, ω_ring/π, Q and its ring (in units of the load)."""
        omega = self.series("knock/omega_ring")
        q = self.series("knock/q")
        out = []
        for t, ring, since in self._bars.get("knock/ring", []):
            out.append(
                {
                    "t": t,
                    "omega_ring_over_pi": float(omega.get(t, np.nan)),
                    "q": float(q.get(t, np.nan)),
                    "ring": ring,
                    "since": since,
                }
            )
        return out

    def grains_at(self, t=None):
        """(t of the frame, positions [d] as n × 3) of the latest frame at or before t."""
        frames = [f for f in self._grains if t is None or f[0] <= t + 1e-9]
        if not frames:
            raise SystemExit(f"no grain frame at or before t = {t}")
        return frames[-1]


def main(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("rrd")
    p.add_argument("--at", type=float, default=None, help="time of the grain frame [time units]")
    p.add_argument("--out", default=None, help="folder for the CSV files")
    a = p.parse_args(argv)
    r = Recording(a.rrd)
    plate, seis = r.plate(), r.seismogram()
    t_win, omega, power = r.spectrogram()
    t_frame, xyz = r.grains_at(a.at)
    summary = {
        "plate": {
            "rows": int(len(plate)),
            "t": [float(plate.index.min()), float(plate.index.max())] if len(plate) else None,
            "mean_mu_eff": float(plate["friction/mu_eff"].mean()) if len(plate) else None,
        },
        "seismogram": {
            "rows": int(len(seis)),
            "every": float(np.median(np.diff(seis.index))) if len(seis) > 1 else None,
        },
        "spectrogram": {
            "windows": int(power.shape[0]),
            "bins": int(power.shape[1]) if power.ndim == 2 else 0,
            "omega_over_pi_max": float(omega.max()) if len(omega) else None,
        },
        "c_hat": len(r.c_hat()),
        "knocks": [
            {"t": k["t"], "omega_ring_over_pi": k["omega_ring_over_pi"], "q": k["q"]}
            for k in r.knocks()
        ],
        "grains": {"t": float(t_frame), "n": int(xyz.shape[0]),
                   "mean_z": float(xyz[:, 2].mean())},
    }
    if a.out:
        import os

        os.makedirs(a.out, exist_ok=True)
        plate.to_csv(os.path.join(a.out, "plate.csv"))
        seis.to_csv(os.path.join(a.out, "seismogram.csv"))
        cols = [f"{w:.4f}" for w in omega]
        pd.DataFrame(power, index=pd.Index(t_win, name="t"), columns=cols).to_csv(
            os.path.join(a.out, "spectrogram.csv")
        )
        pd.DataFrame(xyz, columns=["x", "y", "z"]).to_csv(
            os.path.join(a.out, "grains.csv"), index_label="grain"
        )
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
