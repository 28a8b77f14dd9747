"""Exact kernels of sparse integer matrices by sparse elimination modulo primes
(the elimination is native: ``invariants/native/eliminate.cpp``).

The Lie-derivative equations have a handful of entries per row and eliminate with
little fill-in when the pivots are chosen by Markowitz's rule (the shortest row of
the column with the fewest entries). One elimination modulo a prime gives its rank,
which is at most the rank over Q: when it is full the kernel is zero, proven.
Otherwise back-substitution gives a kernel basis modulo the prime with the identity on
the columns left without a pivot; replaying the same pivots modulo further primes and
combining by the Chinese remainder theorem, the basis is lifted to Q by rational
reconstruction and verified exactly over Z. As the dimension found is at least the
true one and every vector is verified, the kernel is exact.
"""

from __future__ import annotations

import math
from functools import reduce

import flint
import numpy as np

from clebsch.invariants import _native  # required: a missing build fails here, loudly
from clebsch.invariants.poly import crt, rational_reconstruction

#: the first elimination drops the rows that grow longer than these, in turn (fewer
#: rows can only lower the rank mod p: a full rank still proves the kernel zero, and a
#: kernel mod p that misses a row is computed again with longer rows kept; 0: all rows)
MAX_ROWS = (96, 384, 0)


def kernel(A, primes) -> list[list[flint.fmpq]] | None:
    """A basis of the kernel over Q of the sparse integer matrix ``A`` (scipy, int64), in
    reduced echelon form read from the right (each vector's last non-zero entry is 1, at
    a column where the others vanish) -- the basis the dense echelon form gives. None
    if the ``primes`` do not lift to a verified kernel (the caller has another way)."""
    A = A.tocsr()
    csr = (A.indptr.astype(np.int64), A.indices.astype(np.int64), A.data.astype(np.int64))
    n = A.shape[1]
    for max_row in MAX_ROWS:
        pivots, free, vectors, complete = _native.kernel_mod_p(*csr, n, primes[0], None,
                                                               max_row)
        if len(free) == 0:
            return []
        if complete:  # with every row (max_row 0) it always is
            break
    order, residues, modulus = pivots, None, 1
    for k, prime in enumerate(primes):
        if k:
            pivots, free, vectors, complete = _native.kernel_mod_p(*csr, n, prime, order)
            if not complete:
                continue  # a pivot vanishes, or a row is missed, modulo this prime
        vectors = vectors.tolist()
        residues = vectors if residues is None else crt(residues, modulus, vectors, prime)
        modulus *= prime
        lifted = _lift(residues, modulus)
        if lifted is not None and _verify(A, lifted):
            return _echelon_from_right(lifted, n)
    return None


def _lift(residues, modulus: int):
    out = []
    for vec in residues:
        row = []
        for a in vec:
            q = rational_reconstruction(a, modulus) if a else flint.fmpq(0)
            if q is None:
                return None
            row.append(q)
        out.append(row)
    return out


def _verify(A, vectors) -> bool:
    """``A v = 0`` exactly over Z (denominators cleared, Python integers)."""
    A = A.tocsc()
    for v in vectors:
        den = reduce(math.lcm, (int(x.q) for x in v), 1)
        acc: dict = {}
        for j, x in enumerate(v):
            if x == 0:
                continue
            xi = int(x.p) * (den // int(x.q))
            lo, hi = A.indptr[j], A.indptr[j + 1]
            for i, a in zip(A.indices[lo:hi].tolist(), A.data[lo:hi].tolist()):
                acc[i] = acc.get(i, 0) + a * xi
        if any(acc.values()):
            return False
    return True


def _echelon_from_right(vectors, n: int) -> list[list[flint.fmpq]]:
    """The reduced echelon form with the columns read from the right."""
    E, rank = flint.fmpq_mat([v[::-1] for v in vectors]).rref()
    # by their last non-zero column, increasing
    return [[E[i, j] for j in range(n)][::-1] for i in reversed(range(rank))]


