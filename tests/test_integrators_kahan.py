"""Kahan's maps: reversibility, the paper's Euler-top map (sec. 5.1: Jacobian n^2/d^4,
Darboux polynomials), the paper's phi_X and phi_Y, the polarised form, singular steps."""

import numpy as np
import pytest

from clebsch.integrators import integrate, kahan_step, reference
from clebsch.models import ClebschSystem, EulerTop

CL = ClebschSystem()
X0 = np.array([0.3, -0.5, 0.8, 0.7, 0.2, -0.4])
TOP = EulerTop(("1", "2", "4"))
b1, b2, b3 = TOP.b
Y0 = np.array([0.3, 0.4, 1.0])


@pytest.mark.parametrize("method", ["kahan", "kahan-y"])
@pytest.mark.parametrize("backend", ["native", "numpy"])
def test_forward_then_backward_returns(method, backend):
    steps = 1000 if backend == "native" else 100
    fwd = integrate(CL, X0, 0.05, steps, method, backend=backend)[-1]
    back = integrate(CL, fwd, -0.05, steps, method, backend=backend)[-1]
    assert np.max(np.abs(back - X0)) < 1e-11


def test_minus_h_is_the_inverse_map():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(50, 6))
    for field in ("X", "Y"):
        y = kahan_step(CL, x, 0.2, field)
        assert np.max(np.abs(kahan_step(CL, y, -0.2, field) - x)) < 1e-13
    y = kahan_step(TOP, Y0, 0.4)
    assert np.max(np.abs(kahan_step(TOP, y, -0.4) - Y0)) < 1e-14


# -- the paper's Euler-top map (sec. 5.1), written out from the paper --------------------


def paper_A(x, eps):
    x1, x2, x3 = x
    return np.array([[1, -eps * b1 * x3, -eps * b1 * x2],
                     [-eps * b2 * x3, 1, -eps * b2 * x1],
                     [-eps * b3 * x2, -eps * b3 * x1, 1]])


def paper_n(x, e):
    x1, x2, x3 = x
    return (1 - 2 * (b1 * b2 * x3**2 + b1 * b3 * x2**2 + b2 * b3 * x1**2) * e**2
            - 8 * b1 * b2 * b3 * x1 * x2 * x3 * e**3
            + (b1**2 * b2**2 * x3**4 - 2 * b1**2 * b2 * b3 * x2**2 * x3**2 + b1**2 * b3**2 * x2**4
               - 2 * b1 * b2**2 * b3 * x1**2 * x3**2 - 2 * b1 * b2 * b3**2 * x1**2 * x2**2
               + b2**2 * b3**2 * x1**4) * e**4)


def paper_d(x, e):
    x1, x2, x3 = x
    return (1 - (b1 * b2 * x3**2 + b1 * b3 * x2**2 + b2 * b3 * x1**2) * e**2
            - 2 * b1 * b2 * b3 * x1 * x2 * x3 * e**3)


def darboux(x, e, paper_d6=False):
    """D1..D6 of sec. 5.1; the printed D6 = b3 x1^2 - b1 x2^2 breaks the cyclic symmetry
    D4 -> D5 -> D6, which gives D6 = b3 x1^2 - b1 x3^2."""
    x1, x2, x3 = x
    D6 = b3 * x1**2 - b1 * (x2**2 if paper_d6 else x3**2)
    return np.array([b1 * (1 - e**2 * b2 * b3 * x1**2), b2 * (1 - e**2 * b3 * b1 * x2**2),
                     b3 * (1 - e**2 * b1 * b2 * x3**2),
                     b1 * x2**2 - b2 * x1**2, b2 * x3**2 - b3 * x2**2, D6])


POINTS = [Y0, np.array([-0.7, 0.2, 0.5]), np.array([1.1, -0.3, 0.4])]


@pytest.mark.parametrize("h", [0.1, 0.7])
def test_euler_top_map_is_the_papers(h):
    for x in POINTS:
        want = np.linalg.solve(paper_A(x, h / 2), x)
        assert np.max(np.abs(kahan_step(TOP, x, h) - want)) < 1e-15
        assert np.max(np.abs(integrate(TOP, x, h, 1, "kahan")[-1] - want)) < 1e-15
        assert abs(np.linalg.det(paper_A(x, h / 2)) - paper_d(x, h / 2)) < 1e-14


def kahan_jacobian(x, h):
    """d phi / dx exactly: A(x) phi = x with A = I - eps DX(x), DX linear in x, so
    A dphi = dx + eps DX(dx) phi."""
    eps = h / 2
    phi = kahan_step(TOP, x, h)
    A = np.eye(3) - eps * TOP.DX(x)
    cols = [np.linalg.solve(A, e + eps * TOP.DX(e) @ phi) for e in np.eye(3)]
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("h", [0.1, 0.7])
def test_euler_top_jacobian_is_n2_over_d4(h):
    e = h / 2
    for x in POINTS:
        J = np.linalg.det(kahan_jacobian(x, h))
        assert abs(J - paper_n(x, e) ** 2 / paper_d(x, e) ** 4) < 1e-13 * abs(J)
        d = 1e-6  # and by central differences, independently of the formula above
        fd = np.stack([(kahan_step(TOP, x + d * u, h) - kahan_step(TOP, x - d * u, h)) / (2 * d)
                       for u in np.eye(3)], axis=1)
        assert abs(np.linalg.det(fd) - J) < 1e-8 * abs(J)


def test_euler_top_darboux_polynomials_and_ratios():
    h, e = 0.3, 0.15
    x = integrate(TOP, Y0, h, 2000, "kahan")
    D = np.array([darboux(xi, e) for xi in x])
    # cofactor c = n/d^2 for every D_i
    c = np.array([paper_n(xi, e) / paper_d(xi, e) ** 2 for xi in x[:-1]])
    assert np.max(np.abs(D[1:] / D[:-1] / c[:, None] - 1)) < 1e-12
    ratios = D / D[:, :1]
    assert np.max(np.abs(ratios / ratios[0] - 1)) < 1e-11
    # the printed D6 is not a Darboux polynomial of the map
    printed = np.array([darboux(xi, e, paper_d6=True)[5] for xi in x[:3]])
    assert abs(printed[1] / printed[0] / c[0] - 1) > 0.1


# -- the paper's phi_X and phi_Y (eqs. x-dcl, y-dcl) ------------------------------------


def paper_phi_X_residual(x, y, eps, a):
    """Eq. (x-dcl) as printed, y = x~: zero when (x, y) satisfies it."""
    p, M, q, N = x[:3], x[3:], y[:3], y[3:]
    a1, a2, a3 = a
    return np.array([
        N[0] - M[0] - eps * (a3 - a2) * (N[1] * M[2] + M[1] * N[2])
        - eps * a1 * (a3 - a2) * (q[1] * p[2] + p[1] * q[2]),
        N[1] - M[1] - eps * (a1 - a3) * (N[2] * M[0] + M[2] * N[0])
        - eps * a2 * (a1 - a3) * (q[2] * p[0] + p[2] * q[0]),
        N[2] - M[2] - eps * (a2 - a1) * (N[0] * M[1] + M[0] * N[1])
        - eps * a3 * (a2 - a1) * (q[0] * p[1] + p[0] * q[1]),
        q[0] - p[0] - eps * a3 * (N[2] * p[1] + M[2] * q[1])
        + eps * a2 * (N[1] * p[2] + M[1] * q[2]),
        q[1] - p[1] - eps * a1 * (N[0] * p[2] + M[0] * q[2])
        + eps * a3 * (N[2] * p[0] + M[2] * q[0]),
        q[2] - p[2] - eps * a2 * (N[1] * p[0] + M[1] * q[0])
        + eps * a1 * (N[0] * p[1] + M[0] * q[1]),
    ])


def paper_phi_Y_residual(x, y, eps, a):
    p, M, q, N = x[:3], x[3:], y[:3], y[3:]
    a1, a2, a3 = a
    return np.array([
        N[0] - M[0] - eps * (a3 - a2) * (q[1] * p[2] + p[1] * q[2]),
        N[1] - M[1] - eps * (a1 - a3) * (q[2] * p[0] + p[2] * q[0]),
        N[2] - M[2] - eps * (a2 - a1) * (q[0] * p[1] + p[0] * q[1]),
        q[0] - p[0] - eps * (N[2] * p[1] + M[2] * q[1]) + eps * (N[1] * p[2] + M[1] * q[2]),
        q[1] - p[1] - eps * (N[0] * p[2] + M[0] * q[2]) + eps * (N[2] * p[0] + M[2] * q[0]),
        q[2] - p[2] - eps * (N[1] * p[0] + M[1] * q[0]) + eps * (N[0] * p[1] + M[0] * q[1]),
    ])


@pytest.mark.parametrize("field,residual", [("X", paper_phi_X_residual),
                                            ("Y", paper_phi_Y_residual)])
def test_papers_phi_maps_are_kahan_with_h_reversed(field, residual):
    """The printed systems carry the opposite sign of X and Y (eq. x-cl, y-cl) on every
    right-hand side: they are Kahan's map for -h, i.e. the inverse of phi_h."""
    h = 0.2
    forward = kahan_step(CL, X0, h, field)
    backward = kahan_step(CL, X0, -h, field)
    assert np.max(np.abs(residual(X0, backward, h / 2, CL.a))) < 1e-15
    assert np.max(np.abs(residual(X0, forward, h / 2, CL.a))) > 1e-3


# -- the polarised form for inhomogeneous quadratic fields ------------------------------


def test_polarised_kahan_commutes_with_translations():
    """Kahan's map is affine-covariant: for Z(y) = X(y + s) = Q(y) + B y + c,
    phi_Z(y) = phi_X(y + s) - s. Checks the inhomogeneous formula against the
    homogeneous closed form."""
    s = np.array([0.2, -0.1, 0.4, 0.3, -0.5, 0.1])

    def Z(y):
        return CL.X(y + s)

    def DZ(y):
        return CL.DX(y + s)

    affine = reference.affine_part(Z, DZ, 6)
    assert affine is not None
    y = X0 - s
    for h in (0.1, -0.3):
        got = reference.kahan_step(Z, DZ, y, h, affine)
        want = kahan_step(CL, y + s, h) - s
        assert np.max(np.abs(got - want)) < 1e-14


# -- singular steps ---------------------------------------------------------------------


@pytest.mark.parametrize("backend", ["native", "numpy"])
def test_singular_step_is_refused(backend):
    """At p = 0, M = (m, 0, 0), det(I - eps DX) = 1 - eps^2 b2 b3 m^2 (the Euler top's
    d(x)); with b2 b3 > 0 it vanishes at m = 1 / (eps sqrt(b2 b3))."""
    a1, a2, a3 = CL.a
    c2, c3 = a3 - a1, a1 - a2
    assert c2 * c3 > 0
    h = 0.5
    m = 1.0 / ((h / 2) * np.sqrt(c2 * c3))
    x0 = np.array([0, 0, 0, m, 0, 0.0])
    with pytest.raises(ValueError, match="^h:.*singular"):
        integrate(CL, x0, h, 3, "kahan", backend=backend)
    # x0 is an equilibrium: the midpoint rule's Newton matrix I - (h/2) DX is the same
    with pytest.raises(ValueError, match="^h:"):
        integrate(CL, x0, h, 3, "midpoint", backend=backend)


def test_singular_euler_top_map():
    """d(x) = 0 on the axis i where the product of the other two b's is positive."""
    eps = 0.25
    i, prod = next((i, b) for i, b in enumerate((b2 * b3, b1 * b3, b1 * b2)) if b > 0)
    x = np.zeros(3)
    x[i] = 1.0 / (eps * np.sqrt(prod))
    assert abs(paper_d(x, eps)) < 1e-12
    with pytest.raises(ValueError, match="^h:"):
        kahan_step(TOP, x, 2 * eps)
