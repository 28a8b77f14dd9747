"""Exact multivariate polynomials (python-flint ``fmpq_mpoly``) and the numpy
evaluators derived from them.

A field, integral or tensor is written once as exact polynomials; everything
numeric is generated from those polynomials here, never typed again.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from fractions import Fraction
from numbers import Rational, Real

import flint
import numpy as np

STATE = ("p1", "p2", "p3", "M1", "M2", "M3")
PARAMS = ("a1", "a2", "a3")

Poly = flint.fmpq_mpoly
Ring = flint.fmpq_mpoly_ctx


def ring(names: Sequence[str]) -> Ring:
    """The polynomial ring over Q with generators ``names`` (cached by flint)."""
    return flint.fmpq_mpoly_ctx.get(tuple(names), "degrevlex")


def rational(value) -> flint.fmpq:
    """An exact rational from an int, Fraction, fmpq, decimal string such as
    ``"3/7"`` or ``"0.25"``, or a float (taken at its exact binary value)."""
    if isinstance(value, flint.fmpq):
        return value
    if isinstance(value, flint.fmpz):
        return flint.fmpq(value)
    if isinstance(value, bool):
        raise TypeError(f"not a number: {value!r}")
    if isinstance(value, (int, Rational, np.integer)):
        f = Fraction(int(value)) if isinstance(value, np.integer) else Fraction(value)
        return flint.fmpq(int(f.numerator), int(f.denominator))
    if isinstance(value, str):
        f = Fraction(value.strip())
        return flint.fmpq(f.numerator, f.denominator)
    if isinstance(value, (Real, np.floating, np.integer)):
        v = float(value)
        if not np.isfinite(v):
            raise ValueError(f"not a finite number: {value!r}")
        f = Fraction(v)
        return flint.fmpq(f.numerator, f.denominator)
    raise TypeError(f"not a number: {value!r}")


def to_fraction(q: flint.fmpq) -> Fraction:
    return Fraction(int(q.p), int(q.q))


def project(p: Poly, target: Ring, values: dict[str, object] | None = None) -> Poly:
    """Substitute rational ``values`` for some generators, then move ``p`` into
    ``target`` (generators matched by name; all remaining ones must exist there)."""
    if values:
        p = p.subs({k: rational(v) for k, v in values.items()})
    src = p.context()
    missing = [src.names()[i] for i in _used_gens(p) if src.names()[i] not in target.names()]
    if missing:
        raise ValueError(f"polynomial still depends on {missing} not in {target.names()}")
    return p.project_to_context(target)


def _used_gens(p: Poly) -> list[int]:
    used = set()
    for m in p.monoms():
        used.update(i for i, e in enumerate(m) if e)
    return sorted(used)


def project_all(obj, target: Ring, values: dict[str, object] | None = None):
    """``project`` applied through nested lists/tuples of polynomials."""
    if isinstance(obj, (list, tuple)):
        return type(obj)(project_all(o, target, values) for o in obj)
    return project(obj, target, values)


def gradient(p: Poly, nvars: int | None = None) -> list[Poly]:
    n = p.context().nvars() if nvars is None else nvars
    return [p.derivative(i) for i in range(n)]


def jacobian(field: Sequence[Poly], nvars: int | None = None) -> list[list[Poly]]:
    """``J[i][k] = d field_i / d x_k``."""
    return [gradient(f, nvars) for f in field]


def degree(p: Poly) -> int:
    return -1 if p.is_zero() else max(sum(m) for m in p.monoms())


def monomials(nvars: int, deg: int) -> list[tuple[int, ...]]:
    """Exponent vectors of all monomials of total degree ``deg`` in ``nvars``
    variables, in a fixed (lexicographically decreasing) order."""
    if nvars == 0:
        return [()] if deg == 0 else []
    out = []
    for e in range(deg, -1, -1):
        for rest in monomials(nvars - 1, deg - e):
            out.append((e, *rest))
    return out


def monomial(R: Ring, exps: Iterable[int]) -> Poly:
    return R.term(exp_vec=tuple(exps), coeff=1)


# -- numpy evaluators -----------------------------------------------------------------


def _term_source(coeff: float, exps: Sequence[int]) -> str:
    factors = []
    for i, e in enumerate(exps):
        if e == 1:
            factors.append(f"x{i}")
        elif e > 1:
            factors.append(f"x{i}**{e}")
    body = "*".join(factors)
    c = repr(float(coeff))
    if not body:
        return f"({c})*one"
    if float(coeff) == 1.0:
        return body
    if float(coeff) == -1.0:
        return f"-{body}"
    return f"({c})*{body}"


def _poly_source(p: Poly) -> str:
    if p.is_zero():
        return "zero"
    terms = [_term_source(float(to_fraction(c)), m) for m, c in zip(p.monoms(), p.coeffs())]
    return " + ".join(terms)


def _flatten(obj) -> tuple[list[Poly], tuple[int, ...]]:
    if isinstance(obj, (list, tuple)):
        parts = [_flatten(o) for o in obj]
        shapes = {s for _, s in parts}
        if len(shapes) != 1:
            raise ValueError("ragged polynomial array")
        (inner,) = shapes
        return [p for ps, _ in parts for p in ps], (len(obj), *inner)
    return [obj], ()


def evaluator(obj, nvars: int) -> Callable[[np.ndarray], np.ndarray]:
    """Compile a (nested list of) polynomial(s) in ``nvars`` variables into a numpy
    function ``f(x)`` with ``x`` of shape ``(..., nvars)`` and result of shape
    ``(..., *shape)``, where ``shape`` is the nesting shape of ``obj``."""
    polys, shape = _flatten(obj)
    for p in polys:
        if p.context().nvars() != nvars:
            raise ValueError(f"polynomial has {p.context().nvars()} generators, expected {nvars}")
    lines = ["def f(x):", "    x = np.asarray(x, dtype=float)"]
    lines.append(f"    if x.shape[-1] != {nvars}: raise ValueError("
                 f"f'x: last axis has length {{x.shape[-1]}}, expected {nvars}')")
    for i in range(nvars):
        lines.append(f"    x{i} = x[..., {i}]")
    lines.append("    zero = np.zeros(x.shape[:-1]); one = np.ones(x.shape[:-1])")
    entries = ", ".join(f"({_poly_source(p)}) + zero" for p in polys)
    lines.append(f"    out = np.stack([{entries}], axis=-1)")
    lines.append(f"    return out.reshape(x.shape[:-1] + {shape!r})")
    namespace: dict = {"np": np}
    exec("\n".join(lines), namespace)  # noqa: S102 - source generated from exact polynomials
    return namespace["f"]
