"""``clebsch invariants``: tensor invariants of a system from its vector field alone."""

from __future__ import annotations

import argparse
import time

from invariants import poly, solver
from models import ClebschSystem, EulerTop
from models.clebsch import DEFAULT_A
from plugin.output import check_writable, write_json

SYSTEMS = {"clebsch": ClebschSystem, "euler": EulerTop}
MAX_DEGREE = 8

EXAMPLE = """\
examples:
  clebsch invariants --system clebsch --tensor bivector --degree 3 --flows X,Y
  clebsch invariants --system clebsch --tensor scalar --degree 2 --flows X --a 1,2,5
  clebsch invariants --system euler --tensor bivector --degree 1 --flows X --json out.json
"""


def register(sub):
    p = sub.add_parser(
        "invariants", help="solve L_F T = 0 for polynomial tensor invariants",
        description="Build the linear system L_F T = 0 on the undetermined coefficients of a "
                    "tensor with homogeneous polynomial entries, for every chosen flow F, and "
                    "solve it exactly: the number of unknowns and of non-zero equations, and "
                    "the dimension of the space of invariants.",
        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--system", required=True, metavar="{clebsch,euler}",
                   help="the system whose flows are used")
    p.add_argument("--tensor", required=True, metavar="{" + ",".join(solver.TENSOR_TYPES) + "}",
                   help="scalar, vector field, one-form, skew bivector, or (2,0) tensor with "
                        "no symmetry imposed")
    p.add_argument("--degree", required=True, metavar="D",
                   help=f"homogeneous degree of the entries (0..{MAX_DEGREE})")
    p.add_argument("--flows", required=True, metavar="FLOWS",
                   help="flows the tensor must be invariant under: X, Y or X,Y")
    p.add_argument("--a", default=",".join(DEFAULT_A), metavar="A1,A2,A3",
                   help=f"three rationals (default {','.join(DEFAULT_A)})")
    p.add_argument("--json", default=None, metavar="PATH", help="write the result as JSON")
    p.set_defaults(func=run)


def parse_degree(text: str) -> int:
    try:
        d = int(str(text).strip())
    except ValueError:
        raise ValueError(f"--degree: not an integer: {text!r}") from None
    if not 0 <= d <= MAX_DEGREE:
        raise ValueError(f"--degree: must be between 0 and {MAX_DEGREE}, got {d}")
    return d


def parse_a(text: str) -> tuple:
    parts = [t.strip() for t in str(text).split(",")]
    try:
        if len(parts) != 3:
            raise ValueError
        return tuple(poly.rational(t) for t in parts)
    except (ValueError, ZeroDivisionError, TypeError):
        raise ValueError(f"--a: expected three rationals A1,A2,A3 (e.g. 3/7,-5/11,13/17), "
                         f"got {text!r}") from None


def system_flows(system) -> dict:
    if isinstance(system, ClebschSystem):
        return {"X": system.exact_X, "Y": system.exact_Y}
    return {"X": system.exact_X}


def parse_flows(text: str, available) -> list[str]:
    names = [t.strip() for t in str(text).split(",")]
    for name in names:
        if name not in available:
            raise ValueError(f"--flows: the system has no flow {name!r} "
                             f"(it has {', '.join(available)}); got {text!r}")
        if names.count(name) > 1:
            raise ValueError(f"--flows: {name!r} is given twice in {text!r}")
    return names


def run(args) -> int:
    if args.system not in SYSTEMS:
        raise ValueError(f"--system: unknown system {args.system!r}; "
                         f"known: {', '.join(SYSTEMS)}")
    if args.tensor not in solver.TENSOR_TYPES:
        raise ValueError(f"--tensor: unknown tensor type {args.tensor!r}; "
                         f"known: {', '.join(solver.TENSOR_TYPES)}")
    degree = parse_degree(args.degree)
    a = parse_a(args.a)
    system = SYSTEMS[args.system](a)
    available = system_flows(system)
    flows = parse_flows(args.flows, available)
    if args.json:
        check_writable(args.json, "--json")

    start = time.perf_counter()
    sol = solver.solve([available[f] for f in flows], args.tensor, degree)
    seconds = time.perf_counter() - start

    result = {
        "system": args.system,
        "tensor": args.tensor,
        "degree": degree,
        "flows": flows,
        "a": [str(v) for v in a],
        "unknowns": sol.unknowns,
        "equations": sol.equations,
        "dimension": sol.dimension,
        "seconds": round(seconds, 4),
    }
    print(f"{args.tensor} invariants of degree {degree} under {','.join(flows)} "
          f"({args.system}, a = {', '.join(result['a'])})")
    print(f"{'unknowns':>10} {'equations':>10} {'dimension':>10} {'seconds':>10}")
    print(f"{sol.unknowns:>10} {sol.equations:>10} {sol.dimension:>10} {seconds:>10.3f}")
    if args.json:
        write_json(args.json, result)
    return 0
