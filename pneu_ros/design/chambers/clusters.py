"""Chamber candidates of paper Sec. 4.2: volume-change descriptors, components, merging."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.sparse import csgraph


def volume_descriptors(volume_changes: NDArray[np.float64], rest_volumes: NDArray[np.float64] | None = None,
                       margin: float = 0.0) -> NDArray[np.int8]:
    """Descriptors ``D (m, K) int8`` in {1, 0, -1} from volume changes ``(m, K)`` (m^3).

    Entry k is 1 when the tet's volume increase is largest at target k (and positive), -1
    when its volume decreases towards target k, and 0 otherwise (paper Sec. 4.2).

    With ``margin > 0`` (relative to the tet's rest volume ``(m,)`` m^3), "largest" must be
    decisive: the increase exceeds ``margin`` and beats every other target's by ``margin``;
    otherwise the tet has no 1 entry. Without it, tets whose increases are nearly equal in
    all targets (in the soft-material simulation, the dilatation spreads into regions whose
    surface does not move) get a 1 at a random target and shatter into noise clusters.
    """
    changes = np.asarray(volume_changes, dtype=np.float64)
    descriptor = np.zeros(changes.shape, dtype=np.int8)
    descriptor[changes < 0] = -1
    relative = changes if rest_volumes is None else changes / np.asarray(rest_volumes)[:, None]
    rows = np.arange(len(changes))
    largest = np.argmax(relative, axis=1)
    top = relative[rows, largest]
    if changes.shape[1] > 1:
        runner_up = np.partition(relative, -2, axis=1)[:, -2]
    else:
        runner_up = np.full(len(changes), -np.inf)
    decisive = (top > margin) & (top - runner_up > margin) if margin > 0 else top > 0
    descriptor[rows[decisive], largest[decisive]] = 1
    return descriptor


def descriptor_components(descriptor: NDArray[np.int8], pairs: NDArray[np.int64],
                          active: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Connected components of equal descriptors over the ``active`` tets.

    Args:
        descriptor: ``(m, K)``.
        pairs: ``(p, 2)`` face-adjacent tet pairs.
        active: ``(m,)`` tets taking part (not always-rigid).

    Returns:
        ``(m,) int64`` cluster per tet, -1 for inactive tets.
    """
    m, k = descriptor.shape
    code = ((descriptor.astype(np.int64) + 1) * (3 ** np.arange(k))[None, :]).sum(axis=1)
    keep = active[pairs[:, 0]] & active[pairs[:, 1]] & (code[pairs[:, 0]] == code[pairs[:, 1]])
    edges = pairs[keep]
    graph = sparse.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(m, m))
    _, component = csgraph.connected_components(graph, directed=False)
    labels = np.full(m, -1, dtype=np.int64)
    _, labels[active] = np.unique(component[active], return_inverse=True)
    return labels


def merge_small_clusters(labels: NDArray[np.int64], rest_volumes: NDArray[np.float64], pairs: NDArray[np.int64],
                         ratio_threshold: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Merge clusters with V_r < ``ratio_threshold`` into their largest neighbour.

    V_r is the cluster's rest volume over the total volume of the clustered (non-rigid)
    tets. Small clusters are visited in descending order of V_r and each is merged into the
    neighbouring cluster of largest current volume; passes repeat until no cluster can merge
    (a small cluster with no neighbour stays). The loop runs over clusters, not tets.

    Returns:
        ``(m,) int64`` relabelled 0..c-1 (-1 kept for unclustered tets), and per new cluster
        ``(c,)`` the input cluster it grew from (whose descriptor it keeps).
    """
    active = labels >= 0
    n_clusters = int(labels.max()) + 1 if active.any() else 0
    if n_clusters == 0:
        return labels.copy(), np.zeros(0, dtype=np.int64)
    volume = np.bincount(labels[active], weights=rest_volumes[active], minlength=n_clusters)
    total = float(volume.sum())
    a, b = labels[pairs[:, 0]], labels[pairs[:, 1]]
    between = (a >= 0) & (b >= 0) & (a != b)
    edge_keys = np.unique(np.sort(np.column_stack([a[between], b[between]]), axis=1), axis=0)
    neighbours: list[set[int]] = [set() for _ in range(n_clusters)]
    for i, j in edge_keys.tolist():
        neighbours[i].add(j)
        neighbours[j].add(i)
    parent = np.arange(n_clusters)
    alive = np.ones(n_clusters, dtype=bool)
    changed = True
    while changed:
        changed = False
        small = np.flatnonzero(alive & (volume / total < ratio_threshold))
        for cluster in small[np.argsort(-volume[small], kind="stable")].tolist():
            if not alive[cluster] or volume[cluster] / total >= ratio_threshold or not neighbours[cluster]:
                continue
            target = max(neighbours[cluster], key=lambda c: (volume[c], -c))
            parent[cluster] = target
            alive[cluster] = False
            volume[target] += volume[cluster]
            volume[cluster] = 0.0
            for other in neighbours[cluster]:
                neighbours[other].discard(cluster)
                if other != target:
                    neighbours[other].add(target)
                    neighbours[target].add(other)
            neighbours[target].discard(target)
            neighbours[cluster] = set()
            changed = True
    # Resolve merge chains (a merged into b merged into c).
    root = parent.copy()
    while True:
        nxt = root[root]
        if np.array_equal(nxt, root):
            break
        root = nxt
    roots, compact = np.unique(root, return_inverse=True)
    out = np.full_like(labels, -1)
    out[active] = compact[labels[active]]
    return out, roots.astype(np.int64)


def cluster_volume_changes(labels: NDArray[np.int64], rest_volumes: NDArray[np.float64],
                           volume_changes: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per cluster: rest volume ``(c,)`` m^3 and volume change per target ``(c, K)`` m^3."""
    active = labels >= 0
    n_clusters = int(labels.max()) + 1 if active.any() else 0
    volume = np.bincount(labels[active], weights=rest_volumes[active], minlength=n_clusters)
    change = np.stack([np.bincount(labels[active], weights=volume_changes[active, k], minlength=n_clusters)
                       for k in range(volume_changes.shape[1])], axis=1) if n_clusters else \
        np.zeros((0, volume_changes.shape[1]))
    # numpy's stub types bincount as intp, even with float weights.
    return volume, change  # type: ignore[return-value]
