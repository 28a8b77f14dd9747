"""The composition tables: order conditions, the published coefficients, the composing
routine, and the observed order of every order-4 set."""

import itertools

import numpy as np
import pytest

from clebsch import integrators
from clebsch.integrators import MethodSpec, reference, tables
from clebsch.models import ClebschSystem, KirchhoffBody

ORDER4 = [name for name in tables.COMPOSITIONS if name.endswith("4")]
X0 = np.array([0.3, -0.5, 0.8, 0.7, 0.2, -0.4])


def conditions(alphas):
    """The order conditions up to order 3 of ``Phi(al_1 h) Phi*(al_2 h) ...`` for any
    ``Phi_h = exp(h Y1 + h^2 Y2 + h^3 Y3 + ...)`` (``Phi*``: the signs of the even
    powers flipped), from the Baker-Campbell-Hausdorff formula: the coefficients of
    ``Y1``, ``Y2``, ``Y3`` and ``[Y1, Y2]`` minus their values for the exact flow."""
    a = np.asarray(alphas, float)
    s = np.where(np.arange(len(a)) % 2 == 0, 1.0, -1.0)
    y1y2 = sum(a[i] * a[j] * (s[j] * a[j] - s[i] * a[i])
               for i, j in itertools.combinations(range(len(a)), 2))
    return np.array([a.sum() - 1.0, (s * a**2).sum(), (a**3).sum(), y1y2])


@pytest.mark.parametrize("name", ORDER4 + ["yoshida6", "suzuki6"])
def test_compositions_meet_the_order_conditions(name):
    """Palindromic with an even number of stages: the method is its own adjoint, so
    order 3 gives order 4."""
    a = np.array(tables.COMPOSITIONS[name])
    assert len(a) % 2 == 0 and np.allclose(a, a[::-1], rtol=0, atol=1e-15)
    assert np.max(np.abs(conditions(a))) < 1e-14


def test_strang_is_only_second_order():
    c = conditions(tables.COMPOSITIONS["strang"])
    assert np.max(np.abs(c[:2])) < 1e-15 and abs(c[2]) > 0.1


def test_mclachlan_root_is_the_published_value():
    """Hairer, Lubich and Wanner, Geometric Numerical Integration, sec. V.3.2 (p4 s5)."""
    g = tables.mclachlan5()
    assert g[0] == 0.28 and abs(g[1] - 0.62546642846767004501) < 1e-15


def test_blanes_moan_stages_reproduce_their_method():
    """Composing the two-piece Lie step by the table gives Blanes and Moan's S6 as
    published: A(a1) B(b1) A(a2) B(b2) A(a3) B(b3) A(a4) B(b3) ... A(a1)."""
    a = [0.0792036964311957, 0.353172906049774, -0.0420650803577195]
    b = [0.209515106613362, -0.143851773179818]
    a.append(1 - 2 * sum(a))
    b.append(0.5 - sum(b))
    seq = tables.compose(tables.strang(["A", "B"]), tables.COMPOSITIONS["blanes-moan4"])
    want = [("A", a[0]), ("B", b[0]), ("A", a[1]), ("B", b[1]), ("A", a[2]), ("B", b[2]),
            ("A", a[3]), ("B", b[2]), ("A", a[2]), ("B", b[1]), ("A", a[1]), ("B", b[0]),
            ("A", a[0])]
    assert [p for p, _ in seq] == [p for p, _ in want]
    assert np.allclose([w for _, w in seq], [w for _, w in want], rtol=0, atol=2e-16)


def test_symmetric_compositions_compose_the_strang_step():
    """For a composition of the symmetric step, the routine gives S(g1 h) ... S(gs h)
    with neighbouring sub-flows of one piece merged."""
    g = tables.suzuki_fractal(2)
    strang = tables.strang(["A", "B", "C"])
    direct = []
    for gi in g:
        for p, w in strang:
            if direct and direct[-1][0] == p:
                direct[-1] = (p, direct[-1][1] + gi * w)
            else:
                direct.append((p, gi * w))
    seq = tables.compose(strang, tables.COMPOSITIONS["suzuki4"])
    assert [p for p, _ in seq] == [p for p, _ in direct]
    assert np.allclose([w for _, w in seq], [w for _, w in direct], rtol=0, atol=1e-15)


SYSTEMS = [ClebschSystem(), KirchhoffBody([1.0, 2.0, 3.0], [4.0, 5.0, 7.0])]


@pytest.mark.parametrize("rational", [False, True], ids=["trig", "rational"])
@pytest.mark.parametrize("name", ORDER4)
@pytest.mark.parametrize("system", SYSTEMS, ids=["clebsch", "body"])
def test_order_four_of_every_set(name, system, rational):
    """The numpy reference of the Lie-Poisson splitting composed by each set, with exact
    or with rational rotations, against DOP853 at rtol = atol = 1e-13."""
    T, hs = 2.0, (0.1, 0.05)
    want = reference.dop853(system.X, X0[None], np.array([0.0, T]))[-1, 0]
    pieces, seq = integrators._splitting(system, MethodSpec("splitting", composition=name))
    err = []
    for h in hs:
        x = X0
        for _ in range(round(T / h)):
            x = reference.sequence_step(pieces, seq, x, h, rational)
        err.append(np.max(np.abs(x - want)))
    assert abs(np.log(err[0] / err[1]) / np.log(2) - 4) < 0.3, err


@pytest.mark.parametrize("rational", [False, True], ids=["trig", "rational"])
@pytest.mark.parametrize("name", ORDER4)
def test_native_sequence_matches_reference_for_every_set(name, rational):
    """The compiled sub-flows (shears fused, rotations by one exponential or by the
    rational Cayley form) against the numpy reference: 1e-13 over one step, 1e-10 over a
    thousand (a hundred for the rational kernel, one for every set; splitting4's runs a
    thousand in test_native_matches_reference)."""
    system = ClebschSystem()
    pieces, seq = integrators._splitting(system, MethodSpec("splitting", composition=name))
    blocks, ks, ws = integrators._native_sequence(pieces, seq)
    xb = np.array([X0, [0.1, 0.2, -0.3, 0.5, -0.6, 0.2]])
    for steps, h, tol in ((1, 0.3, 1e-13), (100 if rational else 1000, 0.01, 1e-10)):
        got = integrators._native.pieces_run(xb, blocks, ks, ws, h, steps, steps, 1,
                                             rational)[-1]
        x = xb
        for _ in range(steps):
            x = reference.sequence_step(pieces, seq, x, h, rational)
        assert np.max(np.abs(got - x)) / np.max(np.abs(x)) < tol


@pytest.mark.parametrize("method", ["splitting4-trig", "p2-splitting4", "splitting-trig",
                                    "splitting4"])
def test_large_sub_steps_match_reference(method):
    """Large steps take the trigonometric and hyperbolic closed forms of the native
    exponentials (the P2 pieces have both), and the rational rotations far from 0."""
    xb = np.array([X0, [0.1, 0.2, -0.3, 0.5, -0.6, 0.2]])
    for h in (0.5, -1.5):
        got = integrators.integrate(SYSTEMS[0], xb, h, 1, method)
        want = integrators.integrate(SYSTEMS[0], xb, h, 1, method, backend="numpy")
        assert np.max(np.abs(got - want)) / np.max(np.abs(want)) < 1e-13
