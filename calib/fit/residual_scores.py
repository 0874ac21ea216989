"""The outlier rejection's neighbour scores (calib.fit.robust, `--rejection neighbours`): how
much each row disagrees with its neighbours in joint space under the residual regression of
calib.fit.residual, exact (dense) up to EXACT_UP_TO configurations and from each
configuration's NEIGHBOURS nearest beyond (the dense form costs the cube of the
configurations)."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from calib.fit.residual import (
    LENGTHS,
    MIN_GAIN,
    RHOS,
    Choice,
    Rows,
    _block_loo,
    _nearest,
    _row_errors,
    _Whitened,
    choose,
    taper,
)

# the rejection's scores (`neighbour_scores`): dense and exact up to EXACT_UP_TO configurations
# (O(M^3): 1 s at 250, 12 s at 1,000), beyond from each configuration's NEIGHBOURS nearest
# (`_Local`), l and rho chosen on CHOICE_SAMPLE held-out configurations (a fixed seed)
EXACT_UP_TO = 500
NEIGHBOURS = 48
CHOICE_SAMPLE = 250
LOCAL_BATCH = 1000  # held-out configurations per batch of local systems (memory)
# configurations of several rows (`_LocalBlocks`): the nearest configurations whose whole
# measurements make at most this many (16 configurations of 3 SMRs), at least 2; batches of
# LOCAL_BLOCK_BATCH systems (each LOCAL_MEASUREMENTS^2 doubles, 166 KB)
LOCAL_MEASUREMENTS = 144
LOCAL_BLOCK_BATCH = 200


# --- scores for the outlier rejection ---------------------------------------------------------


def neighbour_scores(
    rows: Rows, local: bool | None = None
) -> tuple[np.ndarray, np.ndarray, Choice]:
    """How much each row disagrees with the others (calib.fit.robust): per row, the larger of two
    Mahalanobis scores under the regression chosen robustly (median, `choose`): the row against
    its configuration's other targets (leave that row out) and its configuration against the
    other configurations (leave the configuration out), each converted to the row's dof by its
    tail probability. Returns s2 (N,), the dof of each row (3 or 6), the choice. A misfit that
    grows smoothly along a sweep is predicted by its neighbours or, at a sweep's end, uncertain;
    a blunder among close neighbours is neither.

    local: each configuration's scores from its nearest configurations instead of all, l and
    rho chosen on CHOICE_SAMPLE of them: when each configuration is one row measuring each
    component once, its NEIGHBOURS nearest, each component alone (`_Local`); otherwise (several
    rows of one configuration: SMRs, whose lever arms couple the components; repeated
    configurations) the whole measurements of as many nearest configurations as make
    LOCAL_MEASUREMENTS (`_LocalBlocks`). Default: beyond EXACT_UP_TO configurations (the dense
    form costs the cube of the configurations). Otherwise exact."""
    w = _Whitened(rows)
    k_row = np.zeros(w.n_rows, dtype=int)
    np.add.at(k_row, w.row, 1)
    one_row = w.separable and len(w.centres) == w.n_rows
    if local is None:
        local = len(w.centres) > EXACT_UP_TO
    if local:
        return _local_scores(w, k_row) if one_row else _block_scores(w, k_row)
    best, _ = choose(w, robust=True)
    if best.length is None:  # no smooth part: the raw residuals
        return _raw_scores(w), k_row, best
    assert best.rho is not None
    lam, U = w.eig(best.length)
    t_self = taper(_nearest(w.centres, w.centres, skip_self=True) / best.length)
    _, hinv = _block_loo(w, U, lam, best.rho, t_self)
    inv = 1.0 / (lam + best.rho)
    alpha = U @ (inv * (U.T @ w.z))
    return _mahalanobis(w, alpha, hinv), k_row, best


def _mahalanobis(
    w: _Whitened, alpha: np.ndarray, hinv: list[np.ndarray], one_row: bool = False
) -> np.ndarray:
    """(N_rows,) each row's score from alpha = H^-1 z and each block's [H^-1]_BB (a diagonal
    when separable): the larger of the row left out of its configuration and its whole
    configuration left out (converted to the row's dof by its tail probability). one_row:
    every configuration one row, its [H^-1]_BB diagonal (both scores are then sum a^2 / h,
    summed at once: the local form's many configurations)."""
    import scipy.special

    tau2 = float(w.z @ alpha) / len(w.z)
    s2 = np.zeros(w.n_rows)
    if one_row:
        h = np.empty_like(alpha)
        for B, d in zip(w.blocks, hinv, strict=True):
            h[B] = d
        np.add.at(s2, w.row, alpha**2 / h / tau2)
        return s2
    for k, B in enumerate(w.blocks):
        HB = hinv[k] if hinv[k].ndim == 2 else np.diag(hinv[k])  # separable: the diagonal
        aB = alpha[B]
        # the whole configuration out: e = HB^-1 a, cov tau^2 HB^-1: e^T cov^-1 e = a^T HB^-1 a
        sb = float(aB @ np.linalg.solve(HB, aB)) / tau2
        pb = float(scipy.special.chdtrc(len(B), sb))
        for r in np.unique(w.row[B]):
            m = w.row[B] == r
            kr = int(m.sum())
            sr = float(aB[m] @ np.linalg.solve(HB[np.ix_(m, m)], aB[m])) / tau2
            from_block = float(scipy.special.chdtri(kr, max(pb, 1e-300)))
            s2[r] = max(sr, from_block)
    return s2


# --- the local form, for many configurations -----------------------------------------------------


def _embedding(q: np.ndarray) -> np.ndarray:
    """(..., 2n) [cos q, sin q]: its Euclidean distance is the chord distance (`chord`)."""
    return np.concatenate([np.cos(q), np.sin(q)], axis=-1)


class _Local:
    """Each configuration's leave-one-out from its `neighbours` nearest configurations (itself
    included) among those measuring the same component: the dense form's held-out prediction
    with the rest of the campaign dropped. The kernel of a configuration 3 l away is 0.011 of
    its own and the regression's weights decay faster (its neighbours screen it), so when the
    neighbours span a few l the prediction is the dense one's. Separable rows only (each
    configuration one row measuring each component at most once: the rows of identify())."""

    def __init__(self, w: _Whitened, neighbours: int = NEIGHBOURS) -> None:
        self.w = w
        n_cfg = len(w.centres)
        self.meas = np.full((n_cfg, 6), -1)
        self.meas[w.g, w.comp] = np.arange(len(w.z))
        self.X = _embedding(w.centres)
        # the rejection scores the same configurations every round: their neighbourhoods once
        key = (w.centres.tobytes(), (self.meas >= 0).tobytes(), neighbours)
        last = _NEIGHBOURHOODS[0]  # one read, one write: safe across threads
        if last is None or last[0] != key:
            last = (key, _neighbourhoods(self.X, self.meas >= 0, neighbours))
            _NEIGHBOURHOODS[0] = last
        self.nearest, self.groups = last[1]

    def loo(
        self, held: np.ndarray, length: float, rhos: tuple[float, ...]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For the measurements of the configurations `held`: their indices m, alpha (m, R) and
        h (m, R), the local [H^-1 z]_0 and [H^-1]_00 of each (R: one per rho), so that the
        held-out error is alpha / h (the dense `_block_loo`'s, from the neighbourhood)."""
        out_m: list[np.ndarray] = []
        out_a: list[np.ndarray] = []
        out_h: list[np.ndarray] = []
        w = self.w
        for cfg, nb, comps in self.groups:
            where = np.full(len(w.centres), -1)
            where[cfg] = np.arange(len(cfg))
            pos = where[held]
            pos = pos[pos >= 0]
            for start in range(0, len(pos), LOCAL_BATCH):
                idx = nb[pos[start : start + LOCAL_BATCH]]  # (b, k) positions in cfg
                X = self.X[cfg[idx]]
                d2 = np.maximum(2.0 * w.centres.shape[1] - 2.0 * X @ X.transpose(0, 2, 1), 0.0)
                Kc = np.exp(-d2 / (2 * length**2))
                # components of equal weights share one system
                by_p: dict[bytes, list[int]] = {}
                for c in comps:
                    by_p.setdefault(w.P[self.meas[cfg[idx], c], c].tobytes(), []).append(c)
                eig: tuple[np.ndarray, np.ndarray] | None = None  # of Kc, when weights are equal
                for cs in by_p.values():
                    ms = [self.meas[cfg[idx], c] for c in cs]  # (b, k) each
                    p = w.P[ms[0], cs[0]]
                    out_m.extend(m[:, 0] for m in ms)
                    if len(rhos) == 1:  # one system: solve it for the z and the unit vector
                        H = Kc * p[:, :, None] * p[:, None, :] + rhos[0] * np.eye(Kc.shape[1])
                        rhs = np.stack([w.z[m] for m in ms] + [np.zeros_like(p)], axis=2)
                        rhs[:, 0, -1] = 1.0
                        x = np.linalg.solve(H, rhs)[:, 0, :]  # (b, len(cs) + 1)
                        out_a.extend(x[:, [i]] for i in range(len(cs)))
                        out_h.extend(x[:, [-1]] for _ in cs)
                        continue
                    if np.all(p == p.flat[0]):  # K = p^2 Kc: Kc's eigenvectors
                        if eig is None:
                            lk, Uk = np.linalg.eigh(Kc)
                            eig = (np.maximum(lk, 0.0), Uk)
                        lam, U = eig[0] * p.flat[0] ** 2, eig[1]
                    else:
                        lam, U = np.linalg.eigh(Kc * p[:, :, None] * p[:, None, :])
                        lam = np.maximum(lam, 0.0)
                    u0 = U[:, 0, :]  # (b, k): the held-out configuration's row of U
                    inv = 1.0 / (lam[:, :, None] + np.asarray(rhos)[None, None, :])  # (b, k, R)
                    h = np.einsum("bj,bjr->br", u0 * u0, inv)
                    for m in ms:
                        uz = np.einsum("bkj,bk->bj", U, w.z[m])
                        out_a.append(np.einsum("bj,bjr->br", u0 * uz, inv))
                        out_h.append(h)
        if not out_m:
            return np.zeros(0, dtype=int), np.zeros((0, len(rhos))), np.zeros((0, len(rhos)))
        return np.concatenate(out_m), np.vstack(out_a), np.vstack(out_h)


_Groups = list[tuple[np.ndarray, np.ndarray, list[int]]]
# the last configurations' neighbourhoods (`_Local`): (key, (nearest, groups))
_NEIGHBOURHOODS: list[tuple[tuple[bytes, bytes, int], tuple[np.ndarray, _Groups]] | None] = [None]


def _neighbourhoods(
    X: np.ndarray, has: np.ndarray, neighbours: int
) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray, list[int]]]]:
    """The chord distance (n_cfg,) of each configuration (embedded, X) to its nearest other,
    and per group of components measured on the same configurations (has: (n_cfg, 6)) those
    configurations, each one's `neighbours` nearest among them (itself first), the group's
    components."""
    from scipy.spatial import cKDTree

    n_cfg = X.shape[0]
    k_all = min(max(neighbours, 2), n_cfg)
    d, nb_all = cKDTree(X).query(X, k=k_all)
    d, nb_all = np.asarray(d).reshape(n_cfg, k_all), np.asarray(nb_all).reshape(n_cfg, k_all)
    nearest = d[:, 1] if n_cfg > 1 else np.full(n_cfg, np.inf)
    groups: list[tuple[np.ndarray, np.ndarray, list[int]]] = []
    by_mask: dict[bytes, int] = {}
    for c in range(6):
        if not has[:, c].any():
            continue
        key = has[:, c].tobytes()
        if key not in by_mask:
            cfg = np.flatnonzero(has[:, c])
            k = min(neighbours, len(cfg))
            if len(cfg) == n_cfg:  # every configuration: the tree's answer above
                nb = nb_all[:, :k]
            else:
                _, nb = cKDTree(X[cfg]).query(X[cfg], k=k)
                nb = np.asarray(nb).reshape(len(cfg), k)
            by_mask[key] = len(groups)
            groups.append((cfg, _self_first(nb), []))
        groups[by_mask[key]][2].append(c)
    return nearest, groups


def _self_first(nb: np.ndarray) -> np.ndarray:
    """Neighbour lists (N, k) with each configuration first (a tie at distance 0 may order
    another before it): itself, then the others in order."""
    me = np.arange(nb.shape[0])[:, None]
    if np.array_equal(nb[:, 0], me[:, 0]):
        return nb
    out = np.empty_like(nb)
    for i, row in enumerate(nb):
        others = row[row != i][: nb.shape[1] - 1]
        out[i] = np.concatenate([[i], others])
    return out


def _raw_scores(w: _Whitened) -> np.ndarray:
    """Each row's sum of its squared whitened residuals: the scores without a smooth part."""
    s2 = np.zeros(w.n_rows)
    np.add.at(s2, w.row, w.z**2)
    return s2


def _held_sample(w: _Whitened, seed: int) -> tuple[np.ndarray, Callable[[np.ndarray], float]]:
    """The configurations a local choice holds out (CHOICE_SAMPLE drawn with a fixed seed, all
    when fewer) and the median row error of their rows for a held-out error e (measurements)."""
    n_cfg = len(w.centres)
    held = np.arange(n_cfg)
    if n_cfg > CHOICE_SAMPLE:
        held = np.sort(np.random.default_rng(seed).choice(n_cfg, CHOICE_SAMPLE, replace=False))
    in_held = np.isin(w.g, held)
    rows = np.unique(w.row[in_held])

    def median_row_error(e: np.ndarray) -> float:
        return float(np.median(_row_errors(w, np.where(in_held, e, 0.0))[rows]))

    return held, median_row_error


def _choose_local(w: _Whitened, local: _Local, seed: int = 0) -> Choice:
    """`choose` (robust: the median) on the local leave-one-out of CHOICE_SAMPLE configurations
    drawn with a fixed seed (all when fewer): the same candidates, MIN_GAIN rule."""
    held, median_row_error = _held_sample(w, seed)
    none = Choice(None, None, median_row_error(w.z))
    best = none
    for length in LENGTHS:
        m, a, h = local.loo(held, length, RHOS)
        t = taper(local.nearest[w.g[m]] / length)
        for r, rho in enumerate(RHOS):
            e = np.zeros_like(w.z)
            zm = w.z[m]
            e[m] = zm - t * (zm - a[:, r] / h[:, r])
            score = median_row_error(e)
            if score < best.score:
                best = Choice(length, rho, score)
    return none if best.score > (1.0 - MIN_GAIN) * none.score else best


def _local_scores(w: _Whitened, k_row: np.ndarray) -> tuple[np.ndarray, np.ndarray, Choice]:
    """`neighbour_scores` in the local form (`_Local`)."""
    local = _Local(w)
    best = _choose_local(w, local)
    if best.length is None:  # no smooth part: the raw residuals
        return _raw_scores(w), k_row, best
    assert best.rho is not None
    m, a, h = local.loo(np.arange(len(w.centres)), best.length, (best.rho,))
    alpha = np.zeros_like(w.z)
    hh = np.ones_like(w.z)
    alpha[m], hh[m] = a[:, 0], h[:, 0]
    return _mahalanobis(w, alpha, [hh[B] for B in w.blocks], one_row=True), k_row, best


# --- the local form for configurations of several rows ------------------------------------------


class _LocalBlocks:
    """Each configuration held out of the regression on its nearest configurations (itself
    first; as many as keep the local system within LOCAL_MEASUREMENTS whitened measurements),
    every measurement of each: the dense form's [H^-1]_BB and (H^-1 z)_B of the held-out block
    B, with H the local kernel plus rho. For rows whose components are coupled (SMRs: their
    lever arms turn the correction's rotation into positions) or repeated in a configuration,
    where `_Local`'s component-by-component systems do not apply."""

    def __init__(self, w: _Whitened) -> None:
        from scipy.spatial import cKDTree

        self.w = w
        self.X = _embedding(w.centres)
        self.sizes = np.array([len(b) for b in w.blocks])
        n_cfg = len(self.X)
        k = int(min(n_cfg, max(2, min(NEIGHBOURS, LOCAL_MEASUREMENTS // int(self.sizes.max())))))
        d, nb = cKDTree(self.X).query(self.X, k=k)
        d, nb = np.asarray(d).reshape(n_cfg, k), np.asarray(nb).reshape(n_cfg, k)
        self.nearest = d[:, 1] if k > 1 else np.full(n_cfg, np.inf)
        self.nb = _self_first(nb)

    def systems(
        self, held: np.ndarray, length: float
    ) -> Iterator[tuple[np.ndarray, int, np.ndarray, np.ndarray]]:
        """Batches of the configurations `held` whose blocks have one size s: those
        configurations (b,), s, the measurements of each local system idx (b, L) (the held
        block first, -1 padding) and its kernel K (b, L, L) (zero at the padding)."""
        w = self.w
        for s in np.unique(self.sizes[held]):
            of_size = held[self.sizes[held] == s]
            for start in range(0, len(of_size), LOCAL_BLOCK_BATCH):
                cfg = of_size[start : start + LOCAL_BLOCK_BATCH]
                parts = [np.concatenate([w.blocks[c] for c in row]) for row in self.nb[cfg]]
                idx = np.full((len(cfg), max(len(p) for p in parts)), -1)
                for i, p in enumerate(parts):
                    idx[i, : len(p)] = p
                valid = idx >= 0
                safe = np.where(valid, idx, 0)
                Xg = self.X[w.g[safe]]
                d2 = np.maximum(2.0 * w.centres.shape[1] - 2.0 * Xg @ Xg.transpose(0, 2, 1), 0.0)
                Pm = w.P[safe] * valid[..., None]
                K = np.exp(-d2 / (2 * length**2)) * (Pm @ Pm.transpose(0, 2, 1))
                yield cfg, int(s), idx, K


def _choose_blocks(w: _Whitened, local: _LocalBlocks, seed: int = 0) -> Choice:
    """`_choose_local` for configurations of several rows (`_LocalBlocks`): the median held-out
    row error of CHOICE_SAMPLE configurations (a fixed seed), each candidate's from one
    eigendecomposition per local system and length, the MIN_GAIN rule."""
    held, median_row_error = _held_sample(w, seed)
    none = Choice(None, None, median_row_error(w.z))
    best = none
    for length in LENGTHS:
        t = taper(local.nearest / length)
        e = np.zeros((len(RHOS), len(w.z)))
        for cfg, s, idx, K in local.systems(held, length):
            lam, U = np.linalg.eigh(K)
            lam = np.maximum(lam, 0.0)
            Uz = np.einsum("blj,bl->bj", U, np.where(idx >= 0, w.z[idx], 0.0))
            UB = U[:, :s, :]
            zB = w.z[idx[:, :s]]
            for r, rho in enumerate(RHOS):
                inv = 1.0 / (lam + rho)
                aB = np.einsum("bsj,bj->bs", UB, inv * Uz)
                HB = (UB * inv[:, None, :]) @ UB.transpose(0, 2, 1)
                eB = np.linalg.solve(HB, aB[..., None])[..., 0]
                e[r, idx[:, :s]] = zB - t[cfg][:, None] * (zB - eB)
        for r, rho in enumerate(RHOS):
            score = median_row_error(e[r])
            if score < best.score:
                best = Choice(length, rho, score)
    return none if best.score > (1.0 - MIN_GAIN) * none.score else best


def _block_scores(w: _Whitened, k_row: np.ndarray) -> tuple[np.ndarray, np.ndarray, Choice]:
    """`neighbour_scores` in the local form of configurations of several rows (`_LocalBlocks`):
    each block's (H^-1 z)_B and [H^-1]_BB from its local system, scored as the dense form's
    (`_mahalanobis`)."""
    local = _LocalBlocks(w)
    best = _choose_blocks(w, local)
    if best.length is None or best.rho is None:  # no smooth part: the raw residuals
        return _raw_scores(w), k_row, best
    alpha = np.zeros_like(w.z)
    hinv: list[np.ndarray] = [np.empty((0, 0))] * len(w.centres)
    for cfg, s, idx, K in local.systems(np.arange(len(w.centres)), best.length):
        H = K + best.rho * np.eye(K.shape[1])
        rhs = np.zeros((len(cfg), K.shape[1], s + 1))
        rhs[:, :, 0] = np.where(idx >= 0, w.z[idx], 0.0)
        rhs[:, np.arange(s), np.arange(s) + 1] = 1.0
        x = np.linalg.solve(H, rhs)
        alpha[idx[:, :s]] = x[:, :s, 0]
        for j, c in enumerate(cfg):
            hinv[c] = 0.5 * (x[j, :s, 1:] + x[j, :s, 1:].T)
    return _mahalanobis(w, alpha, hinv), k_row, best
