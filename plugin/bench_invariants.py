"""``clebsch bench`` section "invariants": exact solves of the paper's invariance systems."""

from __future__ import annotations

import time

from invariants import solver

#: (name, tensor, degree, flows); the cubic bivector systems are the paper's sec. 3
CASES = (
    ("bivector-3-XY", "bivector", 3, ("X", "Y")),
    ("bivector-3-X", "bivector", 3, ("X",)),
    ("bivector-3-Y", "bivector", 3, ("Y",)),
    ("tensor20-3-XY", "tensor20", 3, ("X", "Y")),
    ("bivector-4-XY", "bivector", 4, ("X", "Y")),
)
QUICK = ("bivector-3-XY",)


def run(args) -> dict:
    # the one upward import of this package: the bench needs the paper's fields, and
    # importing here keeps `import invariants` free of models
    from models import ClebschSystem

    system = ClebschSystem()
    flows = {"X": system.exact_X, "Y": system.exact_Y}
    quick = getattr(args, "quick", False)
    repeats = 1 if quick else 3
    out = {}
    for name, tensor, degree, names in CASES:
        if quick and name not in QUICK:
            continue
        best = float("inf")
        for _ in range(repeats):
            start = time.perf_counter()
            sol = solver.solve([flows[f] for f in names], tensor, degree)
            best = min(best, time.perf_counter() - start)
        out[name] = {"tensor": tensor, "degree": degree, "flows": list(names),
                     "unknowns": sol.unknowns, "equations": sol.equations,
                     "dimension": sol.dimension, "blocks": sol.blocks,
                     "seconds": round(best, 4)}
    return {"invariants": {"a": [str(v) for v in system.a_exact], "repeats": repeats,
                           "systems": out}}


def table(result) -> str:
    sec = result["invariants"]
    lines = [f"invariants (Clebsch, a = {', '.join(sec['a'])}; best of {sec['repeats']})",
             f"  {'system':<16}{'unknowns':>9}{'equations':>10}{'dim':>5}{'blocks':>7}"
             f"{'seconds':>9}"]
    for name, r in sec["systems"].items():
        lines.append(f"  {name:<16}{r['unknowns']:>9}{r['equations']:>10}{r['dimension']:>5}"
                     f"{r['blocks']:>7}{r['seconds']:>9.3f}")
    return "\n".join(lines)
