"""Sparse patterns assembled once and refilled: scatter indices for element-local matrices.

A pattern is built from one or more element sets (tets with 4 nodes, triangles with 3),
each an ``(k, q) int64`` array of vertex ids. The node-level (3x3 block) pattern is found
once with ``np.unique`` over node pairs; the dof-level CSR positions follow arithmetically
from the block layout (CSR row ``3r+i`` starts at ``9*ptr[r] + 3*i*count[r]``), so building
costs one sort of ``k*q^2`` keys and refilling is one ``np.bincount``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray


def local_pairs(q: int, upper: bool) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Local node pairs ``(a, b)`` of a q-node element: all q*q in C order, or for ``upper``
    the q diagonal pairs followed by the q(q-1)/2 pairs with a < b."""
    if not upper:
        a, b = np.divmod(np.arange(q * q), q)
        return a, b
    off_a, off_b = np.triu_indices(q, k=1)
    return np.concatenate([np.arange(q), off_a]), np.concatenate([np.arange(q), off_b])


class SparsePattern:
    """CSR pattern of a ``(3n, 3n)`` matrix coupling the nodes within every element.

    With ``upper=True`` only the block upper triangle is stored (node row <= node column,
    diagonal 3x3 blocks in full): its CSC view is the lower triangle CHOLMOD reads, and each
    element needs only its q(q+1)/2 node-pair blocks, since block (b, a) is block (a, b)
    transposed.

    Attributes:
        indptr, indices: the CSR structure (int32 when it fits), column-sorted rows.
        nnz: number of stored entries.
        pairs: per element set, the local pairs ``(a, b)`` (see :func:`local_pairs`), or the
            explicit pairs given for it.
        scatter: per element set, ``(n_pairs*3*3*k,) int64`` data positions of element-local
            blocks ``(k, n_pairs, 3, 3)`` (element, pair, axis i, axis k) read with the element
            axis moved last, in C order.
    """

    def __init__(self, n_vertices: int, element_sets: Sequence[NDArray[np.int64]], upper: bool = False,
                 pairs: Sequence[tuple[NDArray[np.int64], NDArray[np.int64]] | None] | None = None) -> None:
        n = int(n_vertices)
        self.n_vertices = n
        self.upper = upper
        sets = [np.asarray(e, dtype=np.int64) for e in element_sets]
        # Explicit local pairs replace an element set's default ones; a set of node pairs
        # (k, 2) with pairs ([0], [1]) stores one block per row, as the nodal-pressure
        # element's two-ring coupling needs (see pneu_ros.fem.elastic).
        chosen = list(pairs) if pairs is not None else [None] * len(sets)
        if len(chosen) != len(sets):
            raise ValueError(f"SparsePattern: {len(chosen)} pair overrides for {len(sets)} element sets")
        self.pairs = [local_pairs(e.shape[1], upper) if c is None else (np.asarray(c[0]), np.asarray(c[1]))
                      for e, c in zip(sets, chosen, strict=True)]
        node_a = [e[:, a] for e, (a, _) in zip(sets, self.pairs, strict=True)]  # (k, n_pairs)
        node_b = [e[:, b] for e, (_, b) in zip(sets, self.pairs, strict=True)]
        if upper:
            rows = [np.minimum(a, b) for a, b in zip(node_a, node_b, strict=True)]
            cols = [np.maximum(a, b) for a, b in zip(node_a, node_b, strict=True)]
        else:
            rows, cols = node_a, node_b
        all_rows = np.concatenate([r.ravel() for r in rows] + [np.arange(n)])  # diagonal kept for shifts
        all_cols = np.concatenate([c.ravel() for c in cols] + [np.arange(n)])
        block_keys, block_of_pair = np.unique(all_rows * n + all_cols, return_inverse=True)
        block_of_pair = block_of_pair.ravel()
        block_row = block_keys // n
        block_col = block_keys % n
        counts = np.bincount(block_row, minlength=n)
        block_ptr = np.concatenate([[0], np.cumsum(counts)])
        n_blocks = len(block_keys)
        self.nnz = 9 * n_blocks
        row_start = 9 * block_ptr[:-1]
        block_rank = np.arange(n_blocks) - block_ptr[block_row]

        i3 = np.arange(3)
        index_type = np.int32 if self.nnz < 2**31 - 1 else np.int64
        indptr = (row_start[:, None] + 3 * i3[None, :] * counts[:, None]).ravel()
        self.indptr = np.append(indptr, self.nnz).astype(index_type)
        position = (row_start[block_row][:, None, None] + 3 * i3[None, :, None] * counts[block_row][:, None, None]
                    + 3 * block_rank[:, None, None] + i3[None, None, :])
        columns = np.empty(self.nnz, dtype=index_type)
        columns[position.ravel()] = np.broadcast_to(3 * block_col[:, None, None] + i3[None, None, :],
                                                    position.shape).ravel()
        self.indices = columns

        # Element-local (pair, i, k) -> data position; a block stored transposed (its node
        # row is the pair's b) takes (k, i) instead.
        self.scatter: list[NDArray[np.int64]] = []
        offset = 0
        for r, a_nodes, b_nodes in zip(rows, node_a, node_b, strict=True):
            k, n_pairs = r.shape
            pair_block = block_of_pair[offset: offset + k * n_pairs].reshape(k, n_pairs)
            offset += k * n_pairs
            base = row_start[r] + 3 * block_rank[pair_block]  # (k, n_pairs)
            stride = 3 * counts[r]  # (k, n_pairs)
            transposed = ((a_nodes > b_nodes) & upper)[:, :, None, None]
            straight = (base[:, :, None, None] + i3[None, None, :, None] * stride[:, :, None, None]
                        + i3[None, None, None, :])
            swapped = (base[:, :, None, None] + i3[None, None, None, :] * stride[:, :, None, None]
                       + i3[None, None, :, None])
            scatter = np.where(transposed, swapped, straight)
            # Stored element-last ("structure of arrays"): kernels vectorize best with the
            # element axis innermost, and assemble() reads local blocks in this order.
            self.scatter.append(np.ascontiguousarray(np.moveaxis(scatter, 0, -1)).reshape(-1))

    @property
    def shape(self) -> tuple[int, int]:
        return (3 * self.n_vertices, 3 * self.n_vertices)

    def assemble(self, local: Sequence[NDArray[np.float64] | None]) -> NDArray[np.float64]:
        """CSR data ``(nnz,)`` summed from element-local blocks ``(k, n_pairs, 3, 3)``, one per set
        (None skips a set). For a full pattern ``(k, q, q, 3, 3)`` works as well.

        Passing a transposed view of an element-last array avoids any copy.
        """
        data: NDArray[np.float64] | None = None
        for scatter, values in zip(self.scatter, local, strict=True):
            if values is None:
                continue
            values = np.asarray(values)
            values = values.reshape(values.shape[0], -1, 3, 3)
            weights = np.moveaxis(values, 0, -1).reshape(-1)
            # numpy's stub types bincount as intp, even with float weights.
            part: NDArray[np.float64] = np.bincount(  # type: ignore[assignment]
                scatter, weights=weights, minlength=self.nnz)
            data = part if data is None else data + part
        return np.zeros(self.nnz) if data is None else data

    def matrix(self, data: NDArray[np.float64]) -> sp.csr_matrix:
        """A CSR matrix over this pattern holding ``data`` (no copy, no sorting)."""
        matrix = sp.csr_matrix(self.shape)
        matrix.data = data
        matrix.indices = self.indices
        matrix.indptr = self.indptr
        matrix.has_sorted_indices = True
        return matrix

    def submatrix_map(self, keep_dofs: NDArray[np.int64]) -> tuple[NDArray[np.int64], sp.csr_matrix]:
        """Data gather and template for the block ``K[keep][:, keep]``.

        Returns ``(gather, template)`` with ``template.data = full_data[gather]`` giving the
        restricted matrix; computed once by slicing a matrix that stores entry numbers.
        """
        numbered = self.matrix(np.arange(1, self.nnz + 1, dtype=np.float64))
        sub = numbered[keep_dofs][:, keep_dofs].tocsr()
        sub.sort_indices()
        gather = (sub.data - 1).astype(np.int64)
        return gather, sub
