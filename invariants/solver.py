"""Tensor invariants by undetermined coefficients: ``L_F T = 0`` for given flows.

The unknown tensor ``T`` has homogeneous polynomial entries of a given degree; each
unknown is one coefficient ``(component, monomial)``. The Lie derivative is linear
in ``T``, so applying it to every basis tensor gives the columns of an exact integer
matrix (the flows are first scaled to integer coefficients, which leaves the
kernel unchanged).

The flows are equivariant under the sign changes ``x -> D x`` (``D`` diagonal
``+-1``) found from their monomials; the Lie derivative then maps each character
of that group into itself, so the matrix splits into independent blocks. Each
block's kernel is computed modulo a 62-bit prime, lifted to Q by rational
reconstruction and verified exactly over Z. Since the rank modulo a prime never
exceeds the rank over Q, a verified lift of the full modular kernel *is* the
rational kernel: the dimension is exact, not a guess. A prime that fails (it
divides a minor, or the lift does not verify) is replaced by the next one, and
``fmpz_mat.nullspace`` is the last resort.
"""

from __future__ import annotations

import itertools
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import reduce

import flint

from invariants import poly
from invariants.tensor import Tensor, lie_derivative

#: tensor type -> (p, q, skew)
TENSOR_TYPES = {
    "scalar": (0, 0, False),
    "vector": (1, 0, False),
    "oneform": (0, 1, False),
    "bivector": (2, 0, True),
    "tensor20": (2, 0, False),
}

_PRIMES = (4611686018427387847, 4611686018427387817, 4611686018427387787,
           4611686018427387733, 4611686018427387709, 4611686018427387701)


@dataclass
class Solution:
    """The solution space of ``L_F T = 0`` in the chosen tensor space.

    ``basis`` is an exact basis (reduced echelon form over Q in the unknowns'
    order); ``unknowns`` counts the undetermined coefficients, ``equations`` the
    non-zero rows of the linear system (over all flows), ``blocks`` the independent
    blocks the sign symmetry split it into."""

    tensor: str
    degree: int
    n: int
    unknowns: int
    equations: int
    dimension: int
    basis: list[Tensor]
    blocks: int
    columns: list = field(repr=False, default_factory=list)

    def coordinates(self, T: Tensor) -> list | None:
        """``T`` as a coefficient vector over the unknowns (None if ``T`` is not in the
        tensor space: wrong type, degree, or symmetry)."""
        return _coordinates(self, T)


def slots(tensor: str, n: int) -> list[tuple[int, ...]]:
    """The independent components of the unknown tensor."""
    p, q, skew = _type(tensor)
    if skew:
        return [(i, j) for i in range(n) for j in range(i + 1, n)]
    return list(itertools.product(range(n), repeat=p + q))


def _type(tensor: str):
    if tensor not in TENSOR_TYPES:
        raise ValueError(f"tensor: unknown type {tensor!r}; known: {', '.join(TENSOR_TYPES)}")
    return TENSOR_TYPES[tensor]


def _basis_tensor(tensor: str, n: int, R, slot, exps) -> Tensor:
    p, q, skew = _type(tensor)
    m = poly.monomial(R, exps)
    comps = {slot: m}
    if skew:
        comps[(slot[1], slot[0])] = -m
    return Tensor(p, q, n, R, comps)


def _check_flows(flows) -> None:
    """A non-empty list of fields, each a list of polynomials on one ring, of one size."""
    if isinstance(flows, (str, bytes)) or not isinstance(flows, Sequence) or not flows:
        raise ValueError("flows: expected a non-empty list of fields (lists of fmpq_mpoly)")
    ring = None
    for i, F in enumerate(flows):
        if isinstance(F, (str, bytes)) or not isinstance(F, Sequence) or not F or not all(
                isinstance(f, flint.fmpq_mpoly) for f in F):
            raise ValueError(f"flows[{i}]: expected a list of fmpq_mpoly, got {F!r}"[:200])
        if len(F) != len(flows[0]):
            raise ValueError(f"flows[{i}]: {len(F)} components, but flows[0] has "
                             f"{len(flows[0])}")
        ring = F[0].context() if ring is None else ring
        if any(f.context() != ring for f in F):
            raise ValueError(f"flows[{i}]: polynomials on different rings")


def _integer_field(F: Sequence[poly.Poly]) -> list[poly.Poly]:
    """``c F`` with the smallest positive ``c`` making every coefficient an integer."""
    dens = [int(c.q) for f in F for c in f.coeffs()]
    c = reduce(math.lcm, dens, 1)
    return [f * c for f in F]


def sign_symmetries(flows: Sequence[Sequence[poly.Poly]], n: int) -> list[tuple[int, ...]]:
    """All ``D`` in ``{+1, -1}^n`` with ``F(D x) = D F(x)`` for every flow."""
    out = []
    for D in itertools.product((1, -1), repeat=n):
        if all(math.prod(D[k] ** e for k, e in enumerate(m[:n])) == D[i]
               for F in flows for i, f in enumerate(F) for m in f.monoms()):
            out.append(D)
    return out


def _character(group, key, exps) -> tuple[int, ...]:
    return tuple(math.prod(D[i] for i in key) * math.prod(D[k] ** e for k, e in enumerate(exps))
                 for D in group)


def solve(flows: Sequence[Sequence[poly.Poly]], tensor: str, degree: int,
          n: int | None = None) -> Solution:
    """Solve ``L_F T = 0`` for every flow ``F`` over tensors of type ``tensor`` whose
    entries are homogeneous polynomials of degree ``degree`` (flows: lists of
    ``fmpq_mpoly`` in ``n`` variables, over a ring with exactly ``n`` generators)."""
    _type(tensor)
    _check_flows(flows)
    if isinstance(degree, bool) or not isinstance(degree, numbers.Integral) or degree < 0:
        raise ValueError(f"degree: must be a non-negative integer, got {degree!r}")
    degree = int(degree)
    n = len(flows[0]) if n is None else n
    R = flows[0][0].context()
    if R.nvars() != n:
        raise ValueError(f"flows: ring has {R.nvars()} generators, expected {n} (fix parameters)")
    flows = [_integer_field(F) for F in flows]
    jacobians = [[[f.derivative(k) for k in range(n)] for f in F] for F in flows]
    group = sign_symmetries(flows, n)
    skew = TENSOR_TYPES[tensor][2]

    columns = [(s, m) for s in slots(tensor, n) for m in poly.monomials(n, degree)]
    # block label -> (column indices, {row key: row index}, {(row, col): value})
    blocks: dict = {}
    for c, (slot, exps) in enumerate(columns):
        label = _character(group, slot, exps)
        cols, rows, entries = blocks.setdefault(label, ([], {}, {}))
        local = len(cols)
        cols.append(c)
        B = _basis_tensor(tensor, n, R, slot, exps)
        for f_idx, (F, J) in enumerate(zip(flows, jacobians)):
            for key, v in lie_derivative(F, B, jacobian=J).comps.items():
                if skew and key[0] > key[1]:
                    continue  # the image is skew too: keep the upper triangle
                for m, coeff in zip(v.monoms(), v.coeffs()):
                    r = rows.setdefault((f_idx, key, m), len(rows))
                    entries[(r, local)] = entries.get((r, local), 0) + int(coeff)

    basis_vectors: list[dict[int, flint.fmpq]] = []
    equations = 0
    for cols, _rows, entries in blocks.values():
        nz_rows = sorted({r for (r, _), v in entries.items() if v})
        equations += len(nz_rows)
        index = {r: i for i, r in enumerate(nz_rows)}
        A = [[0] * len(cols) for _ in nz_rows]
        for (r, c), v in entries.items():
            if v:
                A[index[r]][c] = v
        for vec in _kernel(A, len(cols)):
            basis_vectors.append({cols[c]: x for c, x in enumerate(vec) if x})
    basis_vectors.sort(key=lambda v: min(v))
    p, q, _ = TENSOR_TYPES[tensor]
    basis = [_assemble(tensor, n, R, columns, v) for v in basis_vectors]
    return Solution(tensor=tensor, degree=degree, n=n, unknowns=len(columns),
                    equations=equations, dimension=len(basis), basis=basis,
                    blocks=len(blocks), columns=columns)


def _assemble(tensor, n, R, columns, vec: dict) -> Tensor:
    p, q, skew = TENSOR_TYPES[tensor]
    terms: dict = {}
    for c, x in vec.items():
        slot, exps = columns[c]
        terms.setdefault(slot, {})[exps] = x
    comps = {}
    for slot, d in terms.items():
        f = R.from_dict(d)
        comps[slot] = f
        if skew:
            comps[(slot[1], slot[0])] = -f
    return Tensor(p, q, n, R, comps)


# exact kernels ------------------------------------------------------------------------

def _kernel(A: list[list[int]], ncols: int) -> list[list[flint.fmpq]]:
    """A basis of ``{v in Q^ncols : A v = 0}`` in reduced echelon form (free columns
    carry the identity)."""
    if not A:
        return [[flint.fmpq(int(i == j)) for i in range(ncols)] for j in range(ncols)]
    Z = flint.fmpz_mat(A)
    residues, modulus, pivots = None, 1, None
    for prime in _PRIMES:
        R, rank = flint.nmod_mat(Z, prime).rref()
        piv = _pivots(R, rank, ncols)
        if pivots is None or len(piv) > len(pivots):  # a larger rank: the earlier prime was bad
            pivots, modulus = piv, 1
            residues = None
        elif piv != pivots:
            continue
        free = [j for j in range(ncols) if j not in set(pivots)]
        entries = [[int(R[i, j]) for j in free] for i in range(rank)]  # only these are needed
        residues = entries if residues is None else crt(residues, modulus, entries, prime)
        modulus *= prime
        vectors = _lift(residues, modulus, pivots, free, ncols)
        if vectors is not None and _verify(Z, vectors):
            return vectors
    return _kernel_over_z(Z, ncols)


def _pivots(R, rank: int, ncols: int) -> tuple[int, ...]:
    piv, j = [], 0
    for i in range(rank):
        while int(R[i, j]) == 0:
            j += 1
        piv.append(j)
        j += 1
    return tuple(piv)


def crt(old, m1: int, new, m2: int):
    """Rows of entries ``x`` with ``x = old mod m1`` and ``x = new mod m2``."""
    inv = pow(m1, -1, m2)
    return [[a + m1 * (((b - a) * inv) % m2) for a, b in zip(ra, rb)] for ra, rb in zip(old, new)]


def _rational(a: int, m: int) -> flint.fmpq | None:
    """Rational reconstruction: ``r/s = a mod m`` with ``|r|, |s| <= sqrt(m/2)``."""
    bound = math.isqrt(m // 2)
    r0, r1, s0, s1 = m, a % m, 0, 1
    while r1 > bound:
        qt = r0 // r1
        r0, r1, s0, s1 = r1, r0 - qt * r1, s1, s0 - qt * s1
    if s1 == 0 or abs(s1) > bound or math.gcd(r1, abs(s1)) != 1:
        return None
    return flint.fmpq(r1, s1) if s1 > 0 else flint.fmpq(-r1, -s1)


def _lift(residues, modulus, pivots, free, ncols) -> list[list[flint.fmpq]] | None:
    """The kernel vectors from the (reconstructed) free columns of the reduced echelon form."""
    vectors = []
    for k, f in enumerate(free):
        v = [flint.fmpq(0)] * ncols
        v[f] = flint.fmpq(1)
        for i, pc in enumerate(pivots):
            if residues[i][k]:
                q = _rational(residues[i][k], modulus)
                if q is None:
                    return None
                v[pc] = -q
        vectors.append(v)
    return vectors


def _verify(Z: flint.fmpz_mat, vectors) -> bool:
    """Exact check ``A v = 0`` over Z for every (denominator-cleared) vector."""
    if not vectors:
        return True
    cols = []
    for v in vectors:
        den = reduce(math.lcm, (int(x.q) for x in v), 1)
        cols.append([int(x.p) * (den // int(x.q)) for x in v])
    N = flint.fmpz_mat(cols).transpose()
    return (Z * N).is_zero()


def _kernel_over_z(Z: flint.fmpz_mat, ncols: int) -> list[list[flint.fmpq]]:
    N, nullity = Z.nullspace()
    if nullity == 0:
        return []
    M = flint.fmpq_mat(N.transpose().tolist()[:nullity])
    E, rank = M.rref()
    # order as the modular path does: reduced echelon form on the free columns
    return [[E[i, j] for j in range(ncols)] for i in range(rank)]


# span checks and repairs --------------------------------------------------------------

def _coordinates(sol: Solution, T: Tensor) -> list | None:
    p, q, skew = TENSOR_TYPES[sol.tensor]
    if (T.p, T.q, T.n) != (p, q, sol.n) or (skew and not T.is_skew()):
        return None
    index = {col: c for c, col in enumerate(sol.columns)}
    vec = [flint.fmpq(0)] * sol.unknowns
    allowed = set(slots(sol.tensor, sol.n))
    for key, v in T.comps.items():
        if key not in allowed:
            continue
        for m, coeff in zip(v.monoms(), v.coeffs()):
            c = index.get((key, tuple(m)))
            if c is None:
                return None  # a monomial of another degree
            vec[c] = coeff
    return vec


def _rank(rows) -> int:
    return flint.fmpq_mat(rows).rank() if rows else 0


def spans(sol: Solution, candidates: Sequence[Tensor]) -> bool:
    """Do the candidate tensors lie in the solution space and span it?"""
    coords = [sol.coordinates(T) for T in candidates]
    if any(c is None for c in coords):
        return False
    basis = [sol.coordinates(B) for B in sol.basis]
    return _rank(coords) == sol.dimension and _rank(basis + coords) == sol.dimension


def contains(sol: Solution, T: Tensor) -> bool:
    """Is ``T`` in the solution space?"""
    c = sol.coordinates(T)
    if c is None:
        return False
    basis = [sol.coordinates(B) for B in sol.basis]
    return _rank(basis + [c]) == sol.dimension


def repair(sol: Solution, T: Tensor, max_wrong: int = 3):
    """Find the fewest independent components of ``T`` that must change for ``T`` to lie
    in the solution space, keeping all other components exactly.

    Returns ``(wrong_slots, corrected)`` for the first size with a unique consistent
    choice, where ``corrected`` is the element of the solution space that agrees with
    ``T`` off ``wrong_slots``; None if more than ``max_wrong`` components would have to
    change, if the choice is ambiguous, or if ``T`` is not in the tensor space."""
    p, q, skew = TENSOR_TYPES[sol.tensor]
    if (T.p, T.q, T.n) != (p, q, sol.n) or (skew and not T.is_skew()) or not sol.basis:
        return None
    all_slots = slots(sol.tensor, sol.n)
    # a component with terms of another degree is wrong whatever else holds
    forced = {s for s, key in enumerate(all_slots)
              if any(sum(m[:sol.n]) != sol.degree for m in T[key].monoms())}
    T = Tensor(p, q, sol.n, T.ring, {k: v for k, v in T.comps.items()
                                    if all(sum(m[:sol.n]) == sol.degree for m in v.monoms())})
    target = sol.coordinates(T)
    basis = [sol.coordinates(B) for B in sol.basis]
    nm = sol.unknowns // len(all_slots)
    # each component's equations [basis coefficients | target], reduced to its row space
    reduced = []
    for s in range(len(all_slots)):
        rows = [[b[c] for b in basis] + [target[c]] for c in range(s * nm, (s + 1) * nm)]
        E, r = flint.fmpq_mat(rows).rref()
        reduced.append([[E[i, j] for j in range(sol.dimension + 1)] for i in range(r)])
    for size in range(len(forced), max_wrong + 1):
        found = []
        for extra in itertools.combinations(sorted(set(range(len(all_slots))) - forced),
                                            size - len(forced)):
            wrong = tuple(sorted(forced | set(extra)))
            aug = [row for s, rs in enumerate(reduced) if s not in wrong for row in rs]
            A = [row[:-1] for row in aug]
            if _rank(A) == sol.dimension and _rank(aug) == sol.dimension:
                found.append(wrong)
        if len(found) > 1:
            return None  # ambiguous at this size
        if found:
            aug = [row for s, rs in enumerate(reduced) if s not in found[0] for row in rs]
            E, _ = flint.fmpq_mat(aug).rref()
            coeffs = [E[i, sol.dimension] for i in range(sol.dimension)]
            corrected = reduce(lambda s, t: s + t, (B * c for B, c in zip(sol.basis, coeffs)),
                               Tensor(p, q, sol.n, T.ring))
            return [all_slots[w] for w in found[0]], corrected
    return None


