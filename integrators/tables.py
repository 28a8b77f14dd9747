"""Methods as data: composition coefficients, Runge-Kutta tableaus, and the one
routine that composes a symmetric basic step into a higher-order one.

A *sequence* is a list of ``(piece, weight)`` pairs: the step of size ``h`` applies
the exact flow of each piece for time ``weight * h`` in order.
"""

from __future__ import annotations

from collections.abc import Sequence


def triple_jump(order: int) -> tuple[float, float, float]:
    """Yoshida's triple jump: raises a symmetric method of order ``order`` to
    ``order + 2`` (H. Yoshida, Phys. Lett. A 150, 1990)."""
    g = 1.0 / (2.0 - 2.0 ** (1.0 / (order + 1)))
    return (g, 1.0 - 2.0 * g, g)


def suzuki_fractal(order: int) -> tuple[float, ...]:
    """Suzuki's five-stage fractal: order ``order`` to ``order + 2`` with smaller
    error constants than the triple jump (M. Suzuki, Phys. Lett. A 146, 1990)."""
    p = 1.0 / (4.0 - 4.0 ** (1.0 / (order + 1)))
    return (p, p, 1.0 - 4.0 * p, p, p)


def nest(outer: Sequence[float], inner: Sequence[float]) -> tuple[float, ...]:
    """The composition of compositions: each stage of ``outer`` run as ``inner``."""
    return tuple(o * i for o in outer for i in inner)


#: Step-size fractions of symmetric compositions of a symmetric second-order step.
COMPOSITIONS = {
    "strang": (1.0,),
    "yoshida4": triple_jump(2),
    "suzuki4": suzuki_fractal(2),
    "yoshida6": nest(triple_jump(2), triple_jump(4)),
    "suzuki6": nest(suzuki_fractal(2), suzuki_fractal(4)),
}

#: The composition behind each ``...4`` method.
ORDER4 = "suzuki4"


def strang(pieces: Sequence) -> list[tuple[object, float]]:
    """The symmetric (Strang) sequence of ``pieces``: all but the last for ``h/2``,
    the last for ``h``, then back. Second order for any splitting."""
    pieces = list(pieces)
    if not pieces:
        return []
    half = [(p, 0.5) for p in pieces[:-1]]
    return half + [(pieces[-1], 1.0)] + half[::-1]


def compose(sequence: Sequence[tuple[object, float]], gammas: Sequence[float]
            ) -> list[tuple[object, float]]:
    """The sequence of ``S(gamma_1 h) ... S(gamma_s h)``; neighbouring sub-flows of the
    same piece are merged (their flows commute), so a symmetric ``S`` costs one piece
    less per extra stage."""
    out: list[tuple[object, float]] = []
    for g in gammas:
        for piece, w in sequence:
            if out and out[-1][0] == piece:
                out[-1] = (piece, out[-1][1] + g * w)
            else:
                out.append((piece, g * w))
    return out


#: Butcher tableaus ``(A, b, c)`` of explicit Runge-Kutta methods.
TABLEAUS = {
    "rk4": (
        ((0.0, 0.0, 0.0, 0.0),
         (0.5, 0.0, 0.0, 0.0),
         (0.0, 0.5, 0.0, 0.0),
         (0.0, 0.0, 1.0, 0.0)),
        (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0),
        (0.0, 0.5, 0.5, 1.0),
    ),
}
