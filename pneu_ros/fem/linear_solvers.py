"""One small interface over sparse direct solvers for symmetric positive definite systems.

CHOLMOD (``sksparse.cholmod``) is used when it can be imported; otherwise scipy's SuperLU in
symmetric mode. :func:`backend_name` says which, so callers and ``pneu info`` can report it.
The symbolic analysis (fill-reducing ordering) is done once per sparsity pattern; each
:meth:`SparseSPDSolver.factorize` with the same pattern only refactorizes numerically.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..errors import ConvergenceError, InputError

BACKENDS = ("cholmod", "scipy")


class NotPositiveDefiniteError(ConvergenceError):
    """The matrix handed to :meth:`SparseSPDSolver.factorize` is not positive definite."""


def _cholmod_available() -> bool:
    try:
        import sksparse.cholmod  # noqa: F401
    except ImportError:
        return False
    return True


def backend_name() -> str:
    """``"cholmod"`` when sksparse.cholmod imports, else ``"scipy"``."""
    return "cholmod" if _cholmod_available() else "scipy"


class SparseSPDSolver:
    """Factorize ``K + shift * I`` (K sparse SPD, shape (N, N)) and solve with it.

    Args:
        backend: ``"cholmod"``, ``"scipy"`` or None for :func:`backend_name`. Asking for
            ``"cholmod"`` when it cannot be imported is an InputError, never a fallback.
    """

    def __init__(self, backend: str | None = None) -> None:
        name = backend_name() if backend is None else backend
        if name not in BACKENDS:
            raise InputError(f"sparse solver backend: {name!r} is not one of {', '.join(BACKENDS)}")
        if name == "cholmod" and not _cholmod_available():
            raise InputError("sparse solver backend: 'cholmod' requested but sksparse.cholmod cannot be imported")
        self.backend = name
        self._pattern: tuple[NDArray[np.int32], NDArray[np.int32]] | None = None
        self._factor: Any | None = None  # a sksparse.cholmod Factor (untyped), from the first analysis
        self._lu = None
        self._shape = (0, 0)
        self.n_analyses = 0
        self.n_factorizations = 0

    def factorize(self, matrix: sp.spmatrix, shift: float = 0.0) -> None:
        """Numerically factorize ``matrix + shift * I``.

        Only the lower triangle of ``matrix``'s CSC view is read, as CHOLMOD does: pass a
        full symmetric matrix, or a CSR matrix holding its upper triangle (whose CSC view,
        the transpose, is the lower triangle). The ordering is recomputed only when the
        sparsity pattern differs from the previous call's.

        Raises:
            NotPositiveDefiniteError: if the shifted matrix is not positive definite.
        """
        # K is symmetric, so the CSC view of a CSR matrix is its transpose and costs no copy.
        if sp.issparse(matrix) and matrix.format == "csr":
            csc = sp.csc_matrix(matrix.T)
        else:
            csc = sp.csc_matrix(matrix)
        if csc.shape[0] != csc.shape[1]:
            raise InputError(f"SparseSPDSolver.factorize: matrix must be square, got {csc.shape}")
        self._shape = csc.shape
        if self.backend == "cholmod":
            self._factorize_cholmod(csc, shift)
        else:
            self._factorize_scipy(csc, shift)
        self.n_factorizations += 1

    def _same_pattern(self, csc: sp.csc_matrix) -> bool:
        if self._pattern is None:
            return False
        indptr, indices = self._pattern
        return (indptr.shape == csc.indptr.shape and indices.shape == csc.indices.shape
                and np.array_equal(indptr, csc.indptr) and np.array_equal(indices, csc.indices))

    def _factorize_cholmod(self, csc: sp.csc_matrix, shift: float) -> None:
        from sksparse.cholmod import CholmodNotPositiveDefiniteError, analyze

        # The factor and the pattern are set together: without a factor the pattern is None as well.
        if self._factor is None or not self._same_pattern(csc):
            self._factor = analyze(csc, mode="supernodal")
            self._pattern = (csc.indptr.copy(), csc.indices.copy())
            self.n_analyses += 1
        try:
            self._factor.cholesky_inplace(csc, beta=shift)
        except CholmodNotPositiveDefiniteError:
            raise NotPositiveDefiniteError("matrix is not positive definite") from None

    def _factorize_scipy(self, csc: sp.csc_matrix, shift: float) -> None:
        from scipy.sparse.linalg import splu

        strictly_lower = sp.tril(csc, k=-1, format="csc")
        matrix = (strictly_lower + strictly_lower.T + sp.diags(csc.diagonal() + shift)).tocsc()
        if not self._same_pattern(csc):
            self._pattern = (csc.indptr.copy(), csc.indices.copy())
            self.n_analyses += 1
        try:
            # Symmetric mode without pivoting: U's diagonal holds the LDL^T pivots, all
            # positive exactly when the matrix is positive definite.
            lu = splu(matrix, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                      options={"SymmetricMode": True})
        except RuntimeError:
            raise NotPositiveDefiniteError("matrix is singular") from None
        if not np.all(lu.U.diagonal() > 0):
            raise NotPositiveDefiniteError("matrix is not positive definite")
        self._lu = lu

    def solve(self, rhs: NDArray[np.float64]) -> NDArray[np.float64]:
        """Solve for ``rhs`` of shape ``(N,)`` or a block ``(N, k)``; same shape out."""
        b = np.asarray(rhs, dtype=np.float64)
        if self.n_factorizations == 0:
            raise InputError("SparseSPDSolver.solve: factorize() has not been called")
        if b.shape[0] != self._shape[0]:
            raise InputError(f"SparseSPDSolver.solve: rhs has {b.shape[0]} rows, the matrix {self._shape[0]}")
        if self.backend == "cholmod":
            if self._factor is None:
                raise InputError("SparseSPDSolver.solve: factorize() has not been called")
            return np.asarray(self._factor(b)).reshape(b.shape)
        if self._lu is None:
            raise InputError("SparseSPDSolver.solve: factorize() has not been called")
        return np.asarray(self._lu.solve(b)).reshape(b.shape)
