"""Reproduction of the paper's invariants by computation (docs/paper-reproduction.md).

Expected figures are the paper's (dimensions, the 840 unknowns, the listed
identities) or follow from independent reasoning; where the paper is misprinted
the printed form is shown to fail and the corrected form to hold.
"""

import random

import pytest

from clebsch.invariants import poly, solver
from clebsch.invariants.tensor import (
    Tensor,
    divergence,
    hamiltonian,
    lie_bracket,
    lie_derivative,
    rank_at,
    schouten,
)
from clebsch.models import ClebschSystem, EulerTop
from clebsch.models import clebsch as cl
from clebsch.models.clebsch import _skew

S = cl.SYMBOLIC
p1, p2, p3, M1, M2, M3, a1, a2, a3 = cl.RING.gens()
f1, f2, f3, f4 = S.integrals
s1 = a1 + a2 + a3
MM = M1**2 + M2**2 + M3**2
Mp = p2 * p3 * M1 + p1 * p3 * M2 + p1 * p2 * M3

PAPER_P3HAT_F2_PART = {
    (1, 2): M3, (1, 3): -M2, (1, 5): (a1 + a3) * p3, (1, 6): -(a1 + a2) * p2,
    (2, 3): M1, (2, 4): -(a2 + a3) * p3, (2, 6): (a1 + a2) * p1,
    (3, 4): (a2 + a3) * p2, (3, 5): -(a1 + a3) * p1,
    (4, 5): 2 * a3 * M3, (4, 6): -2 * a2 * M2, (5, 6): 2 * a1 * M1,
}
PAPER_P3HAT_REST = {
    (1, 2): -p3 * MM, (1, 3): p2 * MM, (1, 4): (a3 - a2) * (Mp - 2 * p2 * p3 * M1),
    (1, 5): (a3 - a1) * (p2**2 + p3**2) * M3, (1, 6): (a1 - a2) * (p2**2 + p3**2) * M2,
    (2, 3): -p1 * MM, (2, 4): (a2 - a3) * (p1**2 + p3**2) * M3,
    (2, 5): (a1 - a3) * (Mp - 2 * p1 * p3 * M2), (2, 6): (a1 - a2) * (p1**2 + p3**2) * M1,
    (3, 4): (a2 - a3) * (p1**2 + p2**2) * M2, (3, 5): (a3 - a1) * (p1**2 + p2**2) * M1,
    (3, 6): (a2 - a1) * (Mp - 2 * p1 * p2 * M3),
    (4, 5): (a2 - a3) * (a3 - a1) * (p1**2 + p2**2) * p3,
    (4, 6): (a2 - a3) * (a2 - a1) * (p1**2 + p3**2) * p2,
    (5, 6): (a3 - a1) * (a1 - a2) * (p2**2 + p3**2) * p1,
}
PAPER_P3HAT = {k: f2 * PAPER_P3HAT_F2_PART.get(k, 0 * f2) + PAPER_P3HAT_REST.get(k, 0 * f2)
               for k in set(PAPER_P3HAT_F2_PART) | set(PAPER_P3HAT_REST)}

PAPER_P4HAT = {
    (1, 2): a3 * M3 * (f2 + p3 * M3) + p3 * (a1 * M1**2 + a2 * M2**2),
    (1, 3): -a2 * M2 * (f2 + p2 * M2) - p2 * (a1 * M1**2 + a3 * M3**2),
    (2, 3): a1 * M1 * (f2 + p1 * M1) + p1 * (a2 * M2**2 + a3 * M3**2),
    (1, 4): (a2 - a3) * (-a1 * M1 * p2 * p3 + a2 * M2 * p1 * p3 + a3 * M3 * p1 * p2 + M1 * M2 * M3),
    (2, 5): (a3 - a1) * (a1 * M1 * p2 * p3 - a2 * M2 * p1 * p3 + a3 * M3 * p1 * p2 + M1 * M2 * M3),
    (3, 6): (a1 - a2) * (a1 * M1 * p2 * p3 + a2 * M2 * p1 * p3 - a3 * M3 * p1 * p2 + M1 * M2 * M3),
    (1, 5): (-2 * M3 * a1 * a3 * p3**2 - p3 * (f2 - p3 * M3) * (a1 * a2 + 2 * a1 * a3 - a2 * a3)
             - M3 * (M1**2 - a3 * p2**2) * (a1 - a3)),
    (1, 6): (2 * M2 * a1 * a2 * p2**2 + p2 * (f2 - p2 * M2) * (2 * a1 * a2 + a1 * a3 - a2 * a3)
             + M2 * (M1**2 - a2 * p3**2) * (a1 - a2)),
    (2, 4): (2 * M3 * a3 * a2 * p3**2 + p3 * (f2 - p3 * M3) * (a1 * a2 - a1 * a3 + 2 * a2 * a3)
             + M3 * (M2**2 - a3 * p1**2 + M2**2) * (a2 - a3)),
    (2, 6): (-2 * a1 * M1 * a2 * p1**2 - p1 * (f2 - p1 * M1) * (2 * a1 * a2 - a1 * a3 + a2 * a3)
             + M1 * (M2**2 - a1 * p3**2) * (a1 - a2)),
    (3, 4): (-2 * a3 * M2 * a2 * p2**2 + p2 * (f2 - p2 * M2) * (a1 * a2 - a1 * a3 - 2 * a2 * a3)
             + M2 * (M3**2 - a2 * p1**2) * (a2 - a3)),
    (3, 5): (2 * a3 * M1 * a1 * p1**2 - p1 * (f2 - p1 * M1) * (a1 * a2 - 2 * a1 * a3 - a2 * a3)
             - M1 * (M3**2 - a1 * p2**2) * (a1 - a3)),
    (4, 5): (-2 * p3 * a3**2 * M3**2 + (a1 * a2 - a1 * a3 - a2 * a3 - a3**2) * (f2 - p3 * M3) * M3
             + p3 * (a1 * p2**2 + a2 * p1**2) * (a2 - a3) * (a1 - a3)),
    (4, 6): (2 * p2 * a2**2 * M2**2 + (a1 * a2 - a1 * a3 + a2**2 + a2 * a3) * (f2 - p2 * M2) * M2
             + p2 * (a1 * p3**2 + a3 * p1**2) * (a2 - a3) * (a1 - a2)),
    (5, 6): (-2 * p1 * a1**2 * M1**2 - (a1**2 + a1 * a2 + a1 * a3 - a2 * a3) * (f2 - p1 * M1) * M1
             + p1 * (a2 * p3**2 + a3 * p2**2) * (a1 - a3) * (a1 - a2)),
}

PAPER_P5HAT = {
    (1, 2): 2 * a3 * (f1 - p3**2) * M3 - 2 * (a1 * p1 * M1 + a2 * p2 * M2) * p3,
    (1, 3): -2 * a2 * (f1 - p2**2) * M2 + 2 * (a1 * p1 * M1 + a3 * p3 * M3) * p2,
    (2, 3): 2 * a1 * (f1 - p1**2) * M1 - 2 * (a2 * p2 * M2 + a3 * p3 * M3) * p1,
    (1, 4): 2 * (a2 - a3) * (a1 * p2 * p3 + M2 * M3) * p1 - 2 * M1 * (p3 * a2 * M2 - p2 * a3 * M3),
    (2, 5): -2 * (a1 - a3) * (a2 * p1 * p3 + M1 * M3) * p2 + 2 * M2 * (p3 * a1 * M1 - p1 * a3 * M3),
    (3, 6): 2 * (a1 - a2) * (a3 * p1 * p2 + M1 * M2) * p3 - 2 * M3 * (p2 * a1 * M1 - p1 * a2 * M2),
    (1, 5): (-2 * a2 * ((a1 - a3) * p1**2 + M2**2) * p3
             - 2 * M3 * ((a1 - a3) * p1 * M1 - a3 * p2 * M2)),
    (1, 6): (2 * a3 * ((a1 - a2) * p1**2 + M3**2) * p2
             + 2 * M2 * ((a1 - a2) * p1 * M1 - a2 * p3 * M3)),
    (2, 4): (2 * a1 * ((a2 - a3) * p2**2 + M1**2) * p3
             + 2 * M3 * ((a2 - a3) * p2 * M2 - a3 * p1 * M1)),
    (2, 6): (-2 * a3 * ((a2 - a1) * p2**2 + M3**2) * p1
             - 2 * M1 * ((a2 - a1) * p2 * M2 - a1 * p3 * M3)),
    (3, 4): (-2 * a1 * ((a3 - a2) * p3**2 + M1**2) * p2
             - 2 * M2 * ((a3 - a2) * p3 * M3 - a2 * p1 * M1 * p1)),
    (3, 5): (2 * a2 * ((a3 - a1) * p3**2 + M2**2) * p1
             + 2 * M1 * ((a3 - a1) * p3 * M3 - a1 * p2 * M2)),
    (4, 5): (2 * ((a3 - a1) * M1**2 + (a3 - a2) * M2**2) * M3
             - 2 * (a2 * (a1 - a3) * p1 * M1 + a1 * (a2 - a3) * p2 * M2) * p3),
    (4, 6): (2 * ((a1 - a2) * M1**2 + (a3 - a2) * M3**2) * M2
             + 2 * (a3 * (a1 - a2) * p1 * M1 + a1 * (a3 - a2) * p3 * M3) * p2),
    (5, 6): (2 * ((a1 - a2) * M2**2 + (a1 - a3) * M3**2) * M1
             + 2 * (a3 * (a1 - a2) * p2 * M2 + a2 * (a1 - a3) * p3 * M3) * p1),
}

PAPER_P6 = {
    (1, 2): 2 * (p3**2 - f1) * M3 + 2 * (f2 - p3 * M3) * p3,
    (1, 3): -2 * (f1 - p2**2) * M2 - 2 * (f2 - p2 * M2) * p2,
    (2, 3): 2 * (p1**2 - f1) * M1 + 2 * (f2 - p1 * M1) * p1,
    (1, 4): 2 * (p3 * M2 - p2 * M3) * M1 - 2 * (a2 - a3) * p1 * p2 * p3,
    (2, 5): -2 * (p3 * M1 - p1 * M3) * M2 + 2 * (a1 - a3) * p1 * p2 * p3,
    (3, 6): 2 * (p2 * M1 - p1 * M2) * M3 - 2 * (a1 - a2) * p1 * p2 * p3,
    (4, 5): 2 * ((a2 - a3) * p2 * M2 + (a1 - a3) * p1 * M1) * p3 - 2 * f4 * M3,
    (4, 6): 2 * ((a2 - a3) * p3 * M3 + (a2 - a1) * p1 * M1) * p2 + 2 * f4 * M2,
    (5, 6): 2 * ((a3 - a1) * p3 * M3 + (a2 - a1) * p2 * M2) * p1 - 2 * f4 * M1,
    (1, 5): (-a3 * p3**3 + (a1 * p1**2 - a2 * p2**2 - 2 * a3 * p1**2 - M1**2 + M2**2 - M3**2) * p3
             - 2 * M3 * M2 * p2),
    (1, 6): (a2 * p2**3 + (-a1 * p1**2 + 2 * a2 * p1**2 + a3 * p3**2 + M1**2 + M2**2 - M3**2) * p2
             + 2 * M3 * M2 * p3),
    (2, 4): (a3 * p3**3 + (a1 * p1**2 - a2 * p2**2 + 2 * a3 * p2**2 - M1**2 + M2**2 + M3**2) * p3
             + 2 * M3 * M1 * p1),
    (2, 6): (-a1 * p1**3 + (-2 * a1 * p2**2 + a2 * p2**2 - a3 * p3**2 - M1**2 - M2**2 + M3**2) * p1
             - 2 * M3 * M1 * p3),
    (3, 4): (-a2 * p2**3 + (-a1 * p1**2 - 2 * a2 * p3**2 + a3 * p3**2 + M1**2 - M2**2 - M3**2) * p2
             - 2 * M2 * M1 * p1),
    (3, 5): (a1 * p1**3 + (2 * a1 * p3**2 + a2 * p2**2 - a3 * p3**2 + M1**2 - M2**2 + M3**2) * p1
             + 2 * M2 * M1 * p2),
}
s2 = a1 * a2 + a1 * a3 + a2 * a3
s3 = a1 * a2 * a3
ONE = f1**0
ZERO = f1 - f1
X, Y = S.X, S.Y

SYSTEM = ClebschSystem()
sX, sY = SYSTEM.exact_X, SYSTEM.exact_Y


def biv(k):
    """``(numerator Tensor, denominator)`` of P_k over RING."""
    num, den = S.bivectors[k]
    return Tensor.bivector(num), den


def exact_biv(k):
    return Tensor.bivector(SYSTEM.exact(S.bivectors[k][0]))


def fk_times(P, state=True):
    fs = SYSTEM.exact_integrals if state else S.integrals
    return [P * f for f in fs]


@pytest.fixture(scope="module")
def cubic():
    return {flows: solver.solve([{"X": sX, "Y": sY}[f] for f in flows], "bivector", 3)
            for flows in ("XY", "X", "Y")}


# -- dimensions of the solution spaces (secs. 2, 3, 5.1) --------------------------------

def test_quadratic_integrals_of_X_are_f1_to_f4():
    sol = solver.solve([sX], "scalar", 2)
    assert sol.dimension == 4
    assert solver.spans(sol, [Tensor.scalar(f, 6) for f in SYSTEM.exact_integrals])


def test_quadratic_integrals_of_the_euler_top_are_f1_f2():
    top = EulerTop()
    sol = solver.solve([top.exact_X], "scalar", 2)
    assert sol.dimension == 2
    assert solver.spans(sol, [Tensor.scalar(f, 3) for f in top.exact_integrals])
    # the paper's P_k = E df_k are invariant bivectors of the top
    lin = solver.solve([top.exact_X], "bivector", 1)
    assert all(solver.contains(lin, Tensor.bivector(top.exact_bivector(k))) for k in (1, 2))


def test_quadratic_fields_commuting_with_X_are_X_and_Y():
    sol = solver.solve([sX], "vector", 2)
    assert sol.dimension == 2
    assert solver.spans(sol, [Tensor.vector(sX), Tensor.vector(sY)])


def test_linear_and_quadratic_bivectors():
    lin = solver.solve([sX, sY], "bivector", 1)
    assert lin.dimension == 2
    assert solver.spans(lin, [exact_biv(1), exact_biv(2)])
    assert solver.solve([sX, sY], "bivector", 2).dimension == 0


def test_cubic_bivectors_under_X_and_Y(cubic):
    sol = cubic["XY"]
    assert sol.unknowns == 840  # 15 entries x 56 cubic monomials
    assert sol.dimension == 10
    P1, P2 = exact_biv(1), exact_biv(2)
    cands = fk_times(P1) + fk_times(P2) + [exact_biv(3), exact_biv(4)]
    assert solver.spans(sol, cands)


def test_cubic_bivectors_under_X_alone_add_P5(cubic):
    sol = cubic["X"]
    assert sol.dimension == 11
    cands = fk_times(exact_biv(1)) + fk_times(exact_biv(2)) + [exact_biv(k) for k in (3, 4, 5)]
    assert solver.spans(sol, cands)


def test_cubic_bivectors_under_Y_alone_add_P6(cubic):
    sol = cubic["Y"]
    assert sol.dimension == 11
    cands = fk_times(exact_biv(1)) + fk_times(exact_biv(2)) + [exact_biv(k) for k in (3, 4, 6)]
    assert solver.spans(sol, cands)


@pytest.mark.parametrize("degree, flows, dim", [
    (1, "XY", 2), (2, "XY", 0), (3, "XY", 10), (3, "X", 11), (3, "Y", 11)])
def test_no_symmetric_solutions(degree, flows, dim):
    """With no symmetry imposed the space is the same: L_F keeps the symmetric and skew
    parts apart, so equal dimensions and a skew basis mean no symmetric invariants."""
    sol = solver.solve([{"X": sX, "Y": sY}[f] for f in flows], "tensor20", degree)
    assert sol.unknowns == 36 * len(poly.monomials(6, degree))
    assert sol.dimension == dim
    assert all(B.is_skew() for B in sol.basis)


# -- the misprints, found and corrected by the solver -----------------------------------

def _paper(upper):
    return Tensor.bivector(SYSTEM.exact(_skew(upper)))


def _paper_p5():
    P2 = S.bivectors[2][0]
    hat = _skew(PAPER_P5HAT)
    return Tensor.bivector(SYSTEM.exact(
        [[hat[i][j] + (2 * f4 - s1 * f1) * P2[i][j] for j in range(6)] for i in range(6)]))


def test_printed_P3hat_is_an_invariant(cubic):
    assert solver.contains(cubic["XY"], _paper(PAPER_P3HAT))
    assert _paper(PAPER_P3HAT) == exact_biv(3)


@pytest.mark.parametrize("name, space, entry", [
    ("P4hat", "XY", (2, 4)),   # M3 (M2^2 - a3 p1^2 + M2^2): the second M2^2 is spurious
    ("P5", "X", (3, 4)),       # a2 p1 M1 p1 (degree 4) for a2 p1 M1
    ("P6", "Y", (1, 3)),       # -2 (f1 - p2^2) M2 for +2 (f1 - p2^2) M2
])
def test_printed_bivector_has_one_wrong_entry(cubic, name, space, entry):
    printed = {"P4hat": lambda: _paper(PAPER_P4HAT), "P5": _paper_p5,
               "P6": lambda: _paper(PAPER_P6)}[name]()
    k = {"P4hat": 4, "P5": 5, "P6": 6}[name]
    sol = cubic[space]
    assert not solver.contains(sol, printed)
    wrong, fixed = solver.repair(sol, printed, max_wrong=2)
    i, j = entry
    assert wrong == [(i - 1, j - 1)]       # the only entry that has to change
    assert fixed == exact_biv(k)           # and the model's corrected form is the fix
    diff = printed - exact_biv(k)
    assert set(diff.comps) == {(i - 1, j - 1), (j - 1, i - 1)}


# -- identities symbolic in a (secs. 2, 3) ----------------------------------------------

def test_integrals_and_divergence():
    assert divergence(X).is_zero() and divergence(Y).is_zero()
    for f in S.integrals:
        assert lie_derivative(X, Tensor.scalar(f, 6)).is_zero()


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_P1_to_P4_invariant_under_X_and_Y(k):
    # P3, P4 = Phat / f2 with L f2 = 0, so L(Phat/f2) = (L Phat)/f2: an identity on numerators
    P, den = biv(k)
    assert lie_derivative(X, Tensor.scalar(den, 6)).is_zero()
    assert lie_derivative(Y, Tensor.scalar(den, 6)).is_zero()
    assert lie_derivative(X, P).is_zero() and lie_derivative(Y, P).is_zero()


def test_P5_P6_and_P_f():
    P5, P6, Pf = biv(5)[0], biv(6)[0], Tensor.bivector(S.P_f)
    assert lie_derivative(X, P5).is_zero()
    assert lie_derivative(Y, P5) == Pf
    assert lie_derivative(Y, P6).is_zero()
    assert lie_derivative(X, P6) == Pf
    assert lie_derivative(X, Pf).is_zero() and lie_derivative(Y, Pf).is_zero()


def test_P_f_is_a_constant_multiple_of_X_wedge_Y():
    """P_f df_j = 0 for all j leaves only span{X, Y} for its image; degrees match."""
    Pf = Tensor.bivector(S.P_f)
    XY = [[X[i] * Y[j] - Y[i] * X[j] for j in range(6)] for i in range(6)]
    ratio = S.P_f[0][1] / XY[0][1]
    assert ratio.is_constant() and Pf == Tensor.bivector(XY) * ratio
    for f in S.integrals:
        assert all(c.is_zero() for c in hamiltonian(Pf, f))


def _jacobi(A, B):
    return schouten(A[0], B[0], A[1], B[1])[0].is_zero()


@pytest.mark.parametrize("k", range(1, 7))
def test_jacobi(k):
    assert _jacobi(biv(k), biv(k))


def test_compatibilities():
    B = {k: biv(k) for k in range(1, 7)}
    assert _jacobi(B[1], B[2])
    assert _jacobi(B[1], B[3])
    assert _jacobi(B[2], B[4]) and _jacobi(B[2], (B[4][0], ONE))
    assert _jacobi((B[2][0] * f2, ONE), B[5]) and _jacobi((B[2][0] * f3, ONE), B[5])
    assert _jacobi((B[1][0] * f1, ONE), B[6]) and _jacobi((B[1][0] * f2, ONE), B[6])


def test_printed_jacobi_of_P4hat_is_a_misprint():
    """The paper writes [[P4hat, P4hat]] = 0; it is the rational P4 that is Poisson."""
    hat = (biv(4)[0], ONE)
    assert not _jacobi(hat, hat)
    assert _jacobi(biv(4), biv(4))


# P_k df_j = (alpha X + beta Y) / den: (alpha, beta, den) as computed; the paper's
# misprinted ones are listed in PRINTED below.
RELATIONS = {
    1: {1: (ZERO, ZERO, ONE), 2: (ZERO, ZERO, ONE), 3: (ONE, ZERO, ONE), 4: (ZERO, ONE, ONE)},
    2: {1: (ZERO, -2 * ONE, ONE), 2: (ZERO, ZERO, ONE), 3: (ZERO, ZERO, ONE),
        4: (ONE, -s1, ONE)},
    3: {1: (ZERO, -2 * ONE, ONE), 2: (-2 * f1, s1 * f1 - 2 * f4, f2), 3: (ZERO, s2, ONE),
        4: (-2 * ONE, s1, ONE)},
    4: {1: (-2 * ONE, ZERO, ONE), 2: (s1 * f1 - 2 * f4, 4 * f3, f2), 3: (s2, -4 * s3, ONE),
        4: (s1, -2 * s2, ONE)},
    5: {1: (-4 * f1, 2 * (s1 * f1 - 2 * f4), ONE), 2: (-4 * f2, ZERO, ONE),
        3: (-4 * f3, ZERO, ONE), 4: (-(s1 * f1 + 2 * f4), s1 * (s1 * f1 - 2 * f4), ONE)},
    6: {1: (ZERO, 4 * f1, ONE), 2: (ZERO, 4 * f2, ONE), 3: (-2 * f4, 4 * f3, ONE),
        4: (ZERO, 2 * f4, ONE)},
}
PRINTED = {
    (3, 2): (-f1, s1 * f1 - 2 * f4, f2),
    (3, 3): (ZERO, 2 * s2, ONE),
    (3, 4): (-ONE, s1, ONE),
    (4, 2): (s1 * f1 - 2 * f3, 4 * f3, f2),
    (4, 4): (s1, 2 * s2, ONE),
}


def _relation_holds(k, j, rel):
    alpha, beta, rden = rel
    P, den = S.bivectors[k]
    lhs = [w * rden for w in hamiltonian(P, S.integrals[j - 1], 6)]
    return lhs == [den * (alpha * x + beta * y) for x, y in zip(X, Y)]


@pytest.mark.parametrize("k, j", [(k, j) for k in range(1, 7) for j in range(1, 5)])
def test_contractions_with_df(k, j):
    assert _relation_holds(k, j, RELATIONS[k][j])
    if (k, j) in PRINTED:
        assert not _relation_holds(k, j, PRINTED[(k, j)])


@pytest.mark.parametrize("k", range(1, 7))
def test_casimirs(k):
    """P_k d(n/d) = (d P_k dn - n P_k dd) / d^2: zero as an identity on numerators."""
    P = S.bivectors[k][0]
    for num, den in S.casimirs[k]:
        v = [h * den - g * num for h, g in zip(hamiltonian(P, num, 6), hamiltonian(P, den, 6))]
        assert all(c.is_zero() for c in v)


def test_printed_first_casimir_of_P3_is_a_misprint():
    P = S.bivectors[3][0]
    assert not all(c.is_zero() for c in hamiltonian(P, s2 * f1 + f3, 6))  # as printed
    assert all(c.is_zero() for c in hamiltonian(P, s2 * f1 + 2 * f3, 6))


def test_proposition_1():
    Vn, d = S.V  # V = Vn / d with d = 2 a1 a2 a3 a constant: L_V P2 = (L_Vn P2) / d
    P1, P2 = biv(1)[0], biv(2)[0]
    assert lie_derivative(Vn, P2) == P1 * d
    assert not all(c.is_zero() for c in lie_bracket(X, Vn))
    assert not all(c.is_zero() for c in lie_bracket(Y, Vn))
    # the proof's equations: L_[X,V] P2 = L_[Y,V] P2 = 0
    assert lie_derivative(lie_bracket(X, Vn), P2).is_zero()
    assert lie_derivative(lie_bracket(Y, Vn), P2).is_zero()


def test_ranks_at_generic_points():
    """Exact ranks at 20 random rational points (a = 3/7, -5/11, 13/17)."""
    rng = random.Random(7)
    mats = {k: (SYSTEM.exact(S.bivectors[k][0]), SYSTEM.exact(S.bivectors[k][1]))
            for k in range(1, 7)}
    Pf = SYSTEM.exact(S.P_f)
    for _ in range(20):
        pt = [poly.rational(f"{rng.randint(-20, 20)}/{rng.randint(1, 9)}") for _ in range(6)]
        for k, (num, den) in mats.items():
            assert rank_at(num, pt, den=den) == 4, k
        assert rank_at(Pf, pt) == 2


def test_numeric_bivectors_match_exact_values():
    rng = random.Random(3)
    for _ in range(5):
        pt = [rng.randint(-9, 9) for _ in range(6)]
        q = [poly.rational(v) for v in pt]
        for k in range(1, 7):
            num, den = SYSTEM.exact_bivector(k)
            want = [[float(poly.to_fraction(e(*q) / den(*q))) for e in row] for row in num]
            got = SYSTEM.bivector(k, pt)
            assert all(abs(g - w) <= 1e-12 * (1 + abs(w))
                       for gr, wr in zip(got, want) for g, w in zip(gr, wr))
        for k in range(1, 7):
            cas = SYSTEM.casimirs(k, pt)
            for c, (n_, d_) in zip(cas, SYSTEM.exact_casimirs(k)):
                assert abs(c - float(poly.to_fraction(n_(*q) / d_(*q)))) <= 1e-9 * (1 + abs(c))
