"""Reads a run's outputs with real Parquet readers (pyarrow, polars), as users load them, and
checks the columns, the units in the field metadata and the values against summary.json.

Usage: python check_outputs.py DIR   (DIR: the --out of `ecap-ecs scene ...`)
Run by .ci/run after a short coarse run; prints one line per check and "N passed, M failed".
"""

import json
import math
import sys
from pathlib import Path

import polars as pl
import pyarrow.parquet as pq

FRAME_UNITS = {
    "id": "1", "body": "1", "material": "1", "x": "m", "y": "m", "vx": "m/s", "vy": "m/s",
    "rho": "kg/m^3", "pressure": "Pa", "sxx": "Pa", "syy": "Pa", "szz": "Pa", "sxy": "Pa",
    "tau_xx": "Pa", "tau_yy": "Pa", "tau_zz": "Pa", "tau_xy": "Pa", "seq": "Pa",
    "eq_strain": "1", "damage": "1", "energy": "J/kg", "valid": "1", "debris_r0": "m",
}
SERIES_UNITS = {
    "time": "s", "step": "1", "dt": "s", "kinetic_energy": "J/m", "internal_energy": "J/m",
    "elastic_energy": "J/m",
}
BOUNDARY_UNITS = {"boundary": "1", "x": "m", "y": "m", "nx": "1", "ny": "1"}

passed, failed = 0, 0


def check(name, ok, detail=""):
    global passed, failed
    if ok:
        passed += 1
        print(f"ok   {name}")
    else:
        failed += 1
        print(f"FAIL {name}: {detail}")


def close(a, b, rel=1e-9, abs_=1e-300):
    return a is not None and b is not None and abs(a - b) <= max(rel * max(abs(a), abs(b)), abs_)


def units(schema):
    return {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in schema}


def main(d):
    d = Path(d)
    summary = json.loads((d / "summary.json").read_text())
    scene = json.loads((d / "scene.json").read_text())
    frames = sorted((d / "frames").glob("frame_*.parquet"))
    check("frames written as counted in summary.json", len(frames) == summary["frames"],
          f"{len(frames)} files, summary {summary['frames']}")

    # Every frame: columns in order, units, schema metadata; times increase.
    times = []
    bad = []
    for p in frames:
        s = pq.read_schema(p)
        meta = {k.decode(): v.decode() for k, v in (s.metadata or {}).items()}
        if s.names != list(FRAME_UNITS) or units(s) != FRAME_UNITS:
            bad.append(f"{p.name}: columns and units {s.names} {units(s)}")
        if meta.get("scene") != summary["scene"] or "time_s" not in meta or "step" not in meta:
            bad.append(f"{p.name}: schema metadata {meta}")
        times.append(float(meta.get("time_s", "nan")))
    check("frame columns, units (README table) and metadata in every frame", not bad, "; ".join(bad))
    check("frame times increase", all(a < b for a, b in zip(times, times[1:])), str(times))

    last = pl.read_parquet(frames[-1])
    last_meta = {k.decode(): v.decode() for k, v in pq.read_schema(frames[-1]).metadata.items()}
    check("last frame at final_time", close(float(last_meta["time_s"]), summary["final_time"], 1e-12),
          f"{last_meta['time_s']} vs {summary['final_time']}")
    check("last frame at the final step", int(last_meta["step"]) == summary["steps"])
    check("particles", last.height == summary["particles"], f"{last.height}")
    check("ids are 0..n-1 in order", last["id"].to_list() == list(range(last.height)))

    # Bodies: counts, invalid, maxima, by polars group-by.
    g = last.group_by("body").agg(
        pl.len().alias("n"),
        (~pl.col("valid")).sum().alias("invalid"),
        pl.col("damage").max().alias("max_damage"),
        pl.col("eq_strain").max().alias("max_eq_strain"),
    )
    for row in g.iter_rows(named=True):
        b = summary["bodies"][row["body"]]
        check(f"body {row['body']}: particles", row["n"] == b["particles"], f"{row['n']} vs {b['particles']}")
        check(f"body {row['body']}: invalid", row["invalid"] == b["invalid"], f"{row['invalid']} vs {b['invalid']}")
        check(f"body {row['body']}: max_damage", close(row["max_damage"], b["max_damage"], 1e-12, 1e-300)
              or (row["max_damage"] == 0 and b["max_damage"] == 0), f"{row['max_damage']} vs {b['max_damage']}")
        check(f"body {row['body']}: max_eq_strain", close(row["max_eq_strain"], b["max_eq_strain"], 1e-12)
              or (row["max_eq_strain"] == 0 and b["max_eq_strain"] == 0))
    check("every body of the summary is in the frame", set(g["body"].to_list()) == set(summary["bodies"]))

    # Probes: the mean of the valid particles of the probe body within the radius.
    probes = scene.get("probes")
    if probes and summary.get("probes"):
        sel = last.filter((pl.col("body") == probes["body"]) & pl.col("valid"))
        vals = []
        for p in summary["probes"]:
            near = sel.filter(((pl.col("x") - p["x"]) ** 2 + (pl.col("y") - p["y"]) ** 2).sqrt() <= probes["radius"])
            ok = near.height == p["particles"]
            if near.height > 0:
                e, dm = near["eq_strain"].mean(), near["damage"].mean()
                ok = ok and close(e, p["eq_strain"], 1e-9) and (close(dm, p["damage"], 1e-9) or dm == p["damage"] == 0)
                vals.append(e)
            else:
                ok = ok and p["eq_strain"] is None
            check(f"probe {p['name']} recomputed from the last frame", ok,
                  f"{near.height} particles, {p}")
        mean = sum(vals) / len(vals) if vals else None
        check("mean_probe_eq_strain", (mean is None and summary["mean_probe_eq_strain"] is None)
              or close(mean, summary["mean_probe_eq_strain"], 1e-9), f"{mean}")

    # Series: columns and units, the end, peak punch force, KE/IE after the ramp.
    ss = pq.read_schema(d / "series.parquet")
    su = units(ss)
    check("series units", all(su.get(k) == v for k, v in SERIES_UNITS.items()), str(su))
    check("series per-body and per-boundary units",
          all(su[f"{b}_kinetic_energy"] == "J/m" and su[f"{b}_max_eq_strain"] == "1" for b in summary["bodies"])
          and all(v == "N/m" for k, v in su.items() if k.endswith("_fx") or k.endswith("_fy")))
    series = pl.read_parquet(d / "series.parquet")
    check("series ends at final_time", close(series["time"][-1], summary["final_time"], 1e-12))
    check("series time increases", bool((series["time"].diff().drop_nulls() > 0).all()))
    if "punch_fy" in series.columns and summary.get("peak_punch_force_n_per_m") is not None:
        peak = series["punch_fy"].abs().max()
        check("peak_punch_force_n_per_m = max |punch_fy|", close(peak, summary["peak_punch_force_n_per_m"], 1e-12),
              f"{peak} vs {summary['peak_punch_force_n_per_m']}")
        ramp = scene["punch"]["ramp_time"]
        after = series.filter((pl.col("time") > ramp) & (pl.col("internal_energy") > 0))
        r = (after["kinetic_energy"] / after["internal_energy"]).max() if after.height else 0.0
        check("max_ke_ie_ratio", close(r, summary["max_ke_ie_ratio"], 1e-12) or r == summary["max_ke_ie_ratio"] == 0,
              f"{r} vs {summary['max_ke_ie_ratio']}")
    mx = series.select([pl.col(f"{b}_max_eq_strain").last() for b in summary["bodies"]]).row(0)
    check("series' last max_eq_strain per body = summary",
          all(close(v, summary["bodies"][b]["max_eq_strain"], 1e-12) or v == 0
              for v, b in zip(mx, summary["bodies"])))

    bs = pq.read_schema(d / "boundaries.parquet")
    check("boundaries columns and units", units(bs) == BOUNDARY_UNITS, str(units(bs)))

    pvd = d / "vtk" / "frames.pvd"
    if pvd.exists():
        text = pvd.read_text()
        check("frames.pvd lists every frame", text.count("<DataSet") == len(frames))
        for p, t in zip(frames, times):
            name = p.name.replace(".parquet", ".vtp")
            check(f"{name} in the pvd at its time", f'file="{name}"' in text
                  and any(math.isclose(float(x.split('"')[0]), t, rel_tol=1e-12)
                          for x in text.split('timestep="')[1:] if name in x.split("\n")[0]))

    print(f"{passed} passed, {failed} failed")
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print(__doc__)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
