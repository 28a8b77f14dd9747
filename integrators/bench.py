"""``clebsch bench --only steppers``: stepper speed and a work-precision table.

Speed: steps per second of each method for one trajectory and trajectory-steps per
second for a batch (native loops on both cores; DOP853 and mpmath run in Python and
count output intervals of size ``h``, on smaller batches). Work-precision: the Clebsch
system over ``T`` at several ``h``: wall time, the final error against the mpmath
reference (of ``Y`` for the Y flows), the largest relative drift of f1..f4.
"""

from __future__ import annotations

import time

import numpy as np

from integrators import METHODS, SPECS, integrate, reference, structure
from models.clebsch import ClebschSystem

X0 = np.array([0.3, -0.5, 0.8, 0.7, 0.2, -0.4])
H = 0.01
#: batch sizes of the methods that run in Python
PY_BATCH = {"dop853": 100, "mpmath": 2}


def _best_time(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _speed(system, method: str, quick: bool) -> dict:
    if method == "mpmath":
        steps, bsteps = (20, 10) if quick else (200, 50)
    elif method == "dop853":
        steps, bsteps = (2000, 200) if quick else (20000, 1000)
    else:
        steps, bsteps = (200000, 50) if quick else (2000000, 1000)
    batch = PY_BATCH.get(method, 1000 if quick else 10000)
    rng = np.random.default_rng(0)
    xb = X0 + 0.05 * rng.normal(size=(batch, 6))
    repeats = 1 if method in PY_BATCH else 3
    single = _best_time(lambda: integrate(system, X0, H, steps, method, record_every=steps),
                        repeats)
    many = _best_time(lambda: integrate(system, xb, H, bsteps, method, record_every=bsteps),
                      repeats)
    return {"steps_per_s": steps / single, "batch_steps_per_s": batch * bsteps / many,
            "batch": batch}


def _reference(system, field: str, T: float) -> np.ndarray:
    terms = structure.quadratic_terms(structure.exact_field(system, field))
    return np.array([float(v) for v in reference.taylor_reference(terms, X0, [0.0, T])[-1]])


def _drift(f: np.ndarray) -> dict:
    d = np.max(np.abs(f - f[0]), axis=0) / np.abs(f[0])
    return {name: float(v) for name, v in zip(("f1", "f2", "f3", "f4"), d)}


def _work_precision(system, quick: bool) -> tuple[list, dict]:
    T = 10.0 if quick else 100.0
    hs = (0.1, 0.05) if quick else (0.2, 0.1, 0.05, 0.02, 0.01)
    exact = {f: _reference(system, f, T) for f in ("X", "Y")}
    rows = []
    for method in METHODS:
        if method == "mpmath":  # the reference itself
            continue
        spec = SPECS[method]
        for h in (hs[0],) if method == "dop853" else hs:
            steps = round(T / h)
            every = max(1, steps // 1000)
            out = {}

            def run(h=h, steps=steps, every=every, method=method, out=out):
                out["x"] = integrate(system, X0, h, steps, method, record_every=every)

            wall = _best_time(run, 1 if method == "dop853" else 3)
            x = out["x"]
            rows.append({"method": method, "h": h, "wall_s": wall,
                         "traj_err": float(np.max(np.abs(x[-1] - exact[spec.field]))),
                         "drift": _drift(system.integrals(x))})
    return rows, _targets(rows)


def _at_equal_time(rows, method, other, key="f3"):
    """The largest ratio drift(method)/drift(other) at equal wall time, ``other``
    interpolated log-log between its measured points (inside its range only)."""
    a = sorted((r["wall_s"], r["drift"][key]) for r in rows if r["method"] == method)
    b = sorted((r["wall_s"], r["drift"][key]) for r in rows if r["method"] == other)
    bt, be = np.log([t for t, _ in b]), np.log([max(e, 1e-300) for _, e in b])
    ratios = [e / np.exp(np.interp(np.log(t), bt, be))
              for t, e in a if bt[0] <= np.log(t) <= bt[-1]]
    return max(ratios) if ratios else None


def _targets(rows) -> dict:
    # Pareto front of (wall time, worst drift of f1..f4)
    pts = [(r["wall_s"], max(r["drift"].values()), r["method"], r["h"]) for r in rows]
    front = [(m, h) for t, e, m, h in pts
             if not any(t2 <= t and e2 < e or t2 < t and e2 <= e for t2, e2, *_ in pts)]
    return {"splitting4_over_rk4_energy_at_equal_time": _at_equal_time(rows, "splitting4", "rk4"),
            "pareto_front": [{"method": m, "h": h} for m, h in front]}


LONG_METHODS = {"splitting4": (0.2, 0.1, 0.05), "rk4": (0.1, 0.05, 0.02, 0.01),
                "p2-splitting4": (0.2, 0.1), "p2-splitting": (0.2,), "midpoint": (0.2,)}


def _long_span(system, quick: bool) -> dict:
    """Energy (f3) drift against wall time over a long span (no reference needed)."""
    T = 1000.0 if quick else 10000.0
    rows = []
    for method, hs in LONG_METHODS.items():
        for h in hs:
            steps = round(T / h)
            out = {}

            def run(h=h, steps=steps, method=method, out=out):
                out["x"] = integrate(system, X0, h, steps, method,
                                     record_every=max(1, steps // 2000))

            wall = _best_time(run, 1)
            rows.append({"method": method, "h": h, "wall_s": wall,
                         "drift": _drift(system.integrals(out["x"]))})
    return {"T": T, "rows": rows,
            "splitting4_over_rk4_energy_at_equal_time": _at_equal_time(rows, "splitting4", "rk4")}


def run(args) -> dict:
    quick = bool(getattr(args, "quick", False))
    system = ClebschSystem()
    steppers = {m: _speed(system, m, quick) for m in METHODS}
    wp, targets = _work_precision(system, quick)
    targets["long_span"] = _long_span(system, quick)
    return {"steppers": steppers, "work_precision": wp, "steppers_targets": targets}


def table(result) -> str:
    lines = ["steppers: one trajectory (steps/s) and a batch (trajectory-steps/s), h = 0.01",
             f"  {'method':<15}{'steps/s':>12}{'batch steps/s':>16}{'batch':>8}"]
    for m, r in result["steppers"].items():
        lines.append(f"  {m:<15}{r['steps_per_s']:>12.3g}{r['batch_steps_per_s']:>16.3g}"
                     f"{r.get('batch', ''):>8}")
    lines.append("work-precision (Clebsch system; error against the mpmath reference; "
                 "max relative drift)")
    lines.append(f"  {'method':<15}{'h':>6}{'wall_s':>10}{'traj_err':>10}"
                 + "".join(f"{k:>10}" for k in ("f1", "f2", "f3", "f4")))
    for r in result["work_precision"]:
        lines.append(f"  {r['method']:<15}{r['h']:>6g}{r['wall_s']:>10.2e}{r['traj_err']:>10.1e}"
                     + "".join(f"{r['drift'][k]:>10.1e}" for k in ("f1", "f2", "f3", "f4")))
    t = result.get("steppers_targets", {})
    ratio = t.get("splitting4_over_rk4_energy_at_equal_time")
    lines.append("  splitting4 / rk4 energy (f3) error at equal wall time: "
                 + ("n/a (no overlap of wall times)" if ratio is None else f"{ratio:.3g}"))
    front = ", ".join(f"{p['method']}@{p['h']:g}" for p in t.get("pareto_front", []))
    lines.append(f"  Pareto front (wall time vs worst drift of f1..f4): {front}")
    long = t.get("long_span")
    if long:
        lines.append(f"long span T = {long['T']:g}: energy (f3) drift against wall time")
        lines.append("  " + "; ".join(f"{r['method']}@{r['h']:g}: {r['wall_s']:.2g} s "
                                      f"{r['drift']['f3']:.1e}" for r in long["rows"]))
        ratio = long["splitting4_over_rk4_energy_at_equal_time"]
        lines.append("  splitting4 / rk4 energy error at equal wall time: "
                     + ("n/a" if ratio is None else f"{ratio:.3g}"))
    return "\n".join(lines)
