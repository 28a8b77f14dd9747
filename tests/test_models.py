"""The model layer: exact definitions, their numpy evaluators, the physical map."""

import numpy as np
import pytest

from clebsch.invariants import poly
from clebsch.models import ClebschSystem, EulerTop, KirchhoffBody
from clebsch.models import clebsch as cl
from clebsch.models.kirchhoff import clebsch_parameters


def lie(field, f):
    """L_F f = sum_k F^k d_k f, for exact polynomials."""
    return sum((fk * f.derivative(k) for k, fk in enumerate(field)), f - f)


def contract(P, f, n):
    """(P df)^i = sum_j P^{ij} d_j f."""
    return [sum((P[i][j] * f.derivative(j) for j in range(n)), f - f) for i in range(n)]


def bracket(F, G, n):
    """[F, G]^i = F^k d_k G^i - G^k d_k F^i."""
    return [lie(F, G[i]) - lie(G, F[i]) for i in range(n)]


S = cl.SYMBOLIC
a1, a2, a3 = cl.RING.gens()[6:]


def test_integrals_of_X_and_Y_symbolically():
    for f in S.integrals:
        assert lie(S.X, f).is_zero()
        assert lie(S.Y, f).is_zero()


def test_X_and_Y_commute_symbolically():
    assert all(c.is_zero() for c in bracket(S.X, S.Y, 6))


def test_P1_P2_contractions_from_the_paper():
    P1, _ = S.bivectors[1]
    P2, _ = S.bivectors[2]
    f1, f2, f3, f4 = S.integrals
    zero = [f1 - f1] * 6
    assert contract(P1, f1, 6) == zero and contract(P1, f2, 6) == zero
    assert contract(P1, f3, 6) == S.X
    assert contract(P1, f4, 6) == S.Y
    assert contract(P2, f1, 6) == [-2 * y for y in S.Y]
    assert contract(P2, f2, 6) == zero and contract(P2, f3, 6) == zero
    assert contract(P2, f4, 6) == [x - (a1 + a2 + a3) * y for x, y in zip(S.X, S.Y)]


def test_numpy_evaluators_agree_with_exact_values():
    system = ClebschSystem(("3/7", "-5/11", "13/17"))
    rng = np.random.default_rng(0)
    pts = rng.integers(-9, 10, size=(20, 6))
    exact_X = system.exact_X
    want = np.array([[float(poly.to_fraction(f(*[poly.rational(int(v)) for v in pt])))
                      for f in exact_X] for pt in pts])
    np.testing.assert_allclose(system.X(pts.astype(float)), want, rtol=1e-14, atol=1e-12)
    # batch shapes
    assert system.X(np.zeros((2, 3, 6))).shape == (2, 3, 6)
    assert system.integrals(np.zeros(6)).shape == (4,)
    assert system.bivector(2, np.zeros((5, 6))).shape == (5, 6, 6)
    assert system.DX(np.zeros(6)).shape == (6, 6)


def test_clebsch_X_by_hand_at_a_point():
    # The field written out from eq. (x-cl) at a = (1, 2, 3), x = (1, 2, 3, 4, 5, 6).
    s = ClebschSystem((1, 2, 3))
    p1, p2, p3, M1, M2, M3 = 1, 2, 3, 4, 5, 6
    want = [2 * 5 * 3 - 3 * 6 * 2, 3 * 6 * 1 - 1 * 4 * 3, 1 * 4 * 2 - 2 * 5 * 1,
            (2 - 3) * (1 * 2 * 3 + 5 * 6), (3 - 1) * (2 * 1 * 3 + 4 * 6),
            (1 - 2) * (3 * 1 * 2 + 4 * 5)]
    np.testing.assert_array_equal(s.X(np.array([p1, p2, p3, M1, M2, M3], float)), want)


def test_bad_a_is_refused():
    with pytest.raises(ValueError, match="a:"):
        ClebschSystem((1, 2))
    with pytest.raises(ValueError, match="a:"):
        ClebschSystem((1, 2, "x"))
    with pytest.raises(ValueError, match="k:"):
        ClebschSystem().bivector(9, np.zeros(6))


def test_clebsch_X_is_reversed_kirchhoff_flow():
    # X = -(Kirchhoff field with A = a, B_i = -a_j a_k), as an identity in a.
    from clebsch.models.kirchhoff import RING as KR
    from clebsch.models.kirchhoff import SYMBOLIC_FIELD
    values = {"A1": "3/7", "A2": "-5/11", "A3": "13/17"}
    a = [poly.rational(values[k]) for k in ("A1", "A2", "A3")]
    values.update(B1=-a[1] * a[2], B2=-a[0] * a[2], B3=-a[0] * a[1])
    kf = poly.project_all(SYMBOLIC_FIELD, cl.STATE_RING, values)
    assert KR.nvars() == 12
    system = ClebschSystem(("3/7", "-5/11", "13/17"))
    assert [-f for f in kf] == list(system.exact_X)


def test_kirchhoff_integrals_conserved_exactly():
    body = KirchhoffBody(J=(0.7, 1.1, 1.9), m=(2.0, 3.0, 5.0))
    for f in body.exact_integrals:
        assert lie(body.exact_field, f).is_zero()
    assert body.clebsch is None and body.integral_names == ("p_sq", "p_dot_M", "energy")


@pytest.mark.parametrize("mu", [-0.3, 0.3])
def test_clebsch_body_round_trip_and_flow_map(mu):
    a = np.array([1 / 0.7, 1 / 1.1, 1 / 1.9])
    body = KirchhoffBody.from_normal_form(a, mu=mu, lam=0.9)
    params = clebsch_parameters(body.J, body.m)
    assert params is not None
    assert params.mu == pytest.approx(mu, rel=1e-12) and params.lam == pytest.approx(0.9)
    assert body.integral_names[-1] == "clebsch_F4"
    nf = body.normal_form()
    # mu < 0: z = -(s p, M) onto X(a); mu > 0: z = (s p, M) onto X(-a)
    assert nf.sign == (-1.0 if mu < 0 else 1.0)
    np.testing.assert_allclose(nf.system.a, a if mu < 0 else -a, rtol=1e-15)
    rng = np.random.default_rng(1)
    x = rng.normal(size=(10, 6))
    np.testing.assert_allclose(nf.from_paper(nf.to_paper(x)), x, rtol=1e-15)
    # the map carries the physical flow onto X: dz/dt = L dx/dt = X(z)
    np.testing.assert_allclose(nf.to_paper(body.X(x)), nf.system.X(nf.to_paper(x)),
                               rtol=1e-12, atol=1e-12)
    s = np.sqrt(abs(mu))
    z = nf.to_paper(x)
    f = nf.system.integrals(z)
    phys = body.integrals(x)
    np.testing.assert_allclose(f[:, 0], s**2 * phys[:, 0], rtol=1e-12)
    np.testing.assert_allclose(f[:, 1], s * phys[:, 1], rtol=1e-12)
    np.testing.assert_allclose(f[:, 3], phys[:, 3], rtol=1e-12)
    np.testing.assert_allclose(-nf.sign * f[:, 2] + 0.9 * phys[:, 0] / 2, phys[:, 2], rtol=1e-12)


def test_non_clebsch_body_has_no_normal_form():
    body = KirchhoffBody(J=(1.0, 2.0, 3.0), m=(1.0, 5.0, 2.0))
    with pytest.raises(ValueError, match="Clebsch"):
        body.normal_form()
    with pytest.raises(ValueError, match="J:"):
        KirchhoffBody(J=(1.0, -2.0, 3.0), m=(1, 1, 1))


def test_euler_top():
    top = EulerTop((1, 2, 4))
    for f in top.exact_integrals:
        assert lie(top.exact_X, f).is_zero()
    P1, P2 = top.exact_bivector(1), top.exact_bivector(2)
    f1, f2 = top.exact_integrals
    # X = P2 df1 = -P1 df2 (E df1 df2 with the two orders)
    assert contract(P2, f1, 3) == list(top.exact_X)
    assert contract(P1, f2, 3) == [-x for x in top.exact_X]
    np.testing.assert_allclose(top.bivector(1, np.array([1.0, 2.0, 3.0]))[0, 1], 4 * 3)


# -- the general body: a full 6x6 mass matrix --------------------------------------------

from clebsch.models import kirchhoff as kb  # noqa: E402


def coupled_mass_matrix(m=1.5, com=(0.05, -0.03, -0.1), added=(2.0, 3.0, 4.5),
                        inertia=((0.5, 0.02, 0.0), (0.02, 0.8, -0.01), (0.0, -0.01, 1.3))):
    """Body mass ``m`` with its centre of mass at ``com`` and a non-diagonal inertia about
    it, plus a diagonal added mass: ``[[m I + mu, -m [c]x], [m [c]x, I_c - m [c]x^2]]``."""
    c = np.asarray(com, float)
    cx = np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
    G = np.block([[m * np.eye(3), -m * cx], [m * cx, np.asarray(inertia) - m * cx @ cx]])
    return G + np.diag([*added, 0.0, 0.0, 0.0])


def test_general_field_reduces_to_the_diagonal_one_symbolically():
    # K_ij -> 0 off the diagonal, K_ii -> B_i (p) and A_i (M): an identity in A, B
    gens = dict(zip(kb.RING.names(), kb.RING.gens()))
    diag = {"K11": "B1", "K22": "B2", "K33": "B3", "K44": "A1", "K55": "A2", "K66": "A3"}
    zero = gens["A1"] - gens["A1"]
    images = [gens[n] for n in poly.STATE] + [gens[diag[k]] if k in diag else zero
                                              for k in kb.GENERAL_COEFFS]
    reduced = [f.compose(*images, ctx=kb.RING) for f in kb.SYMBOLIC_GENERAL_FIELD]
    assert reduced == list(kb.SYMBOLIC_FIELD)
    ints = [f.compose(*images, ctx=kb.RING) for f in kb.SYMBOLIC_GENERAL_INTEGRALS]
    assert ints == list(kb.SYMBOLIC_INTEGRALS)


def test_general_integrals_are_exact_for_every_mass_matrix():
    # identically in the 21 entries of K
    for f in kb.SYMBOLIC_GENERAL_INTEGRALS:
        assert lie(kb.SYMBOLIC_GENERAL_FIELD, f).is_zero()
    body = KirchhoffBody.from_mass_matrix(coupled_mass_matrix())
    assert body.coupled and body.integral_names == ("p_sq", "p_dot_M", "energy")
    for f in body.exact_integrals:
        assert lie(body.exact_field, f).is_zero()


def test_coupled_body_numbers_against_kirchhoff_written_out():
    G = coupled_mass_matrix()
    body = KirchhoffBody.from_mass_matrix(G)
    x = np.random.default_rng(2).normal(size=(7, 6))
    nu = np.linalg.solve(G, x.T).T            # (v, w) = G^-1 (p, M)
    p, M, v, w = x[:, :3], x[:, 3:], nu[:, :3], nu[:, 3:]
    want = np.concatenate([np.cross(p, w), np.cross(M, w) + np.cross(p, v)], axis=1)
    np.testing.assert_allclose(body.X(x), want, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(body.velocity(x), nu, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(body.integrals(x)[:, 2], 0.5 * np.sum(x * nu, axis=1),
                               rtol=1e-13)
    np.testing.assert_array_equal(body.mass_matrix, 0.5 * (G + G.T))  # symmetrised
    # DX is the Jacobian of X: central differences
    e, d = 1e-6, np.eye(6)
    fd = np.stack([(body.X(x[0] + e * d[k]) - body.X(x[0] - e * d[k])) / (2 * e)
                   for k in range(6)], axis=1)
    np.testing.assert_allclose(body.DX(x[0]), fd, rtol=1e-8, atol=1e-9)


def test_diagonal_mass_matrix_is_the_diagonal_body():
    body = KirchhoffBody.from_mass_matrix(np.diag([2.0, 3.0, 5.0, 0.7, 1.1, 1.9]))
    assert not body.coupled and body.J.tolist() == [0.7, 1.1, 1.9]
    assert body.exact_field == KirchhoffBody((0.7, 1.1, 1.9), (2.0, 3.0, 5.0)).exact_field
    np.testing.assert_array_equal(body.mass_matrix, np.diag([2.0, 3.0, 5.0, 0.7, 1.1, 1.9]))


def test_coupled_body_has_no_diagonal_coefficients_and_bad_matrices_are_refused():
    body = KirchhoffBody.from_mass_matrix(coupled_mass_matrix())
    with pytest.raises(ValueError, match="^body: the mass matrix is not diagonal"):
        _ = body.kirchhoff_coefficients
    with pytest.raises(ValueError, match="^body: .*no Clebsch normal form"):
        body.normal_form()
    G = coupled_mass_matrix()
    asym = G.copy()
    asym[0, 4] += 1e-3
    indefinite = G.copy()
    indefinite[5, 5] = -1.0
    for bad, what in ((np.eye(5), "6x6"), (asym, "not symmetric"),
                      (indefinite, "not positive definite"), ("x", "not an array"),
                      (np.full((6, 6), np.nan), "finite")):
        with pytest.raises(ValueError, match=f"^mass_matrix: .*{what}"):
            KirchhoffBody.from_mass_matrix(bad)


@pytest.mark.parametrize("a", ["123", 5, None, (1, 2)])
def test_clebsch_parameters_must_be_three_numbers(a):
    with pytest.raises(ValueError, match="^a:"):
        ClebschSystem(a=a)


def test_clebsch_parameters_from_a_numpy_array():
    same = ClebschSystem(a=(1, 2, 3)).a
    assert np.array_equal(ClebschSystem(a=np.array([1, 2, 3])).a, same)


@pytest.mark.parametrize("J", [[1e-320, 2, 3], ["a", 2, 3]])
def test_body_inertias_with_no_finite_inverse_are_refused(J):
    with pytest.raises(ValueError, match="^J:"):
        KirchhoffBody(J=J, m=[1, 2, 3])


@pytest.mark.parametrize("mu, lam, name", [(float("nan"), 0.6, "mu"), (-0.2, float("inf"), "lam"),
                                           ("x", 0.6, "mu")])
def test_normal_form_parameters_are_named(mu, lam, name):
    with pytest.raises(ValueError, match=f"^{name}:"):
        KirchhoffBody.from_normal_form([2.0, 1.25, 0.77], mu=mu, lam=lam)
