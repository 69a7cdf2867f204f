"""Grouping the 2D detections of one frame into people, across views, by multi-view geometry.

Method (ours; the ideas come from Pose2Sim's ray-affinity association, MVPose's cycle-consistent matching and
4D Association's per-view exclusivity):

1. **Affinity.** For every pair of candidates seen by two different cameras, the symmetric epipolar distance of
   each joint (pixels, on undistorted points: the mean of the point-to-epipolar-line distances in both images),
   averaged over the joints confident in both, weighted by the smaller of the two confidences. Fewer than
   ``min_joints`` shared joints gives no edge (inf).
2. **Clustering.** Edges below ``max_px`` are taken cheapest first (Kruskal-like agglomeration). Two groups merge
   only if they share no camera (at most one candidate per view per person) and the mean affinity of *all* their
   cross pairs is below ``max_px`` (cycle consistency: every pair of views must agree, not just the edge taken).
3. **Triangulation check.** Each group of >= 2 views is triangulated (weighted DLT); while a group has >= 3 views
   and the view that the other views explain worst (its median held-out reprojection error) is further than
   ``reject_px`` (or, with >= 4 views, than ``max_px`` and ``outlier_ratio`` times the median held-out error of
   the other views among themselves, without it), that view is dropped. Pairs whose fit is worse than
   ``reject_px``, and groups whose 3D joints are not of a person's size (``max_extent_m``), are dissolved.
4. **Re-attachment and re-joining.** A candidate left alone (or in a pair, to a group of >= 3 views) is given, one
   view at a time by optimal assignment, to the group not yet seen in its view whose 3D joints project onto it
   within ``max_px`` (mean over its joints); two groups
   with disjoint views whose cross pairs agree are joined (a person split by step 3); then step 3 again, so a
   re-attached candidate or a joined group passes the same held-out checks as the groups first formed.

Nothing assumes that every camera sees every person, nor the number of people. A person seen by one camera only
cannot be placed in 3D and is not returned.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from adafuse.errors import AdafuseError, ShapeError
from adafuse.geometry.camera import Cameras
from adafuse.geometry.epipolar import fundamental_matrices
from adafuse.geometry.triangulation import triangulate


@dataclass(frozen=True)
class Person:
    """One person of one frame.

    Attributes:
        indices: (V,) int64 candidate index in each view, -1 where not seen.
        score: ``n_views + (1 - mean reprojection error / reject_px)``: views first, then fit (higher is better).
        joints: (K, 3) triangulated joints, world metres (NaN where fewer than two views had the joint).
        reprojection_error: (V,) median pixel error of each used view (NaN where not seen).
    """

    indices: np.ndarray
    score: float
    joints: np.ndarray
    reprojection_error: np.ndarray

    @property
    def n_views(self) -> int:
        return int((self.indices >= 0).sum())


class Associator:
    """The association of one camera rig, with its geometry computed once (use one per trial, call per frame).

    Args:
        cams: cameras (V,) of the full images (V >= 2).
        min_confidence: keypoints at or below it are ignored.
        max_px: largest mean symmetric epipolar distance (pixels) of two views of one person; None: 3 % of the
            mean image width (e.g. 30 px at 1000 px wide).
        reject_px: largest median reprojection error (pixels) of a view of a person after triangulation; None:
            twice ``max_px``.
        min_joints: two candidates must share at least this many confident joints to be compared.
        min_views: people seen by fewer views are not returned (2 is the least that gives 3D).
        max_extent_m: a group whose triangulated joints span more than this (twice the 90th percentile of their
            distances to their median point, metres; a standing adult's is about 1.5 m, 1.8 m lying, 2.4-2.5 m
            with the arms raised and BlazePose's hand landmarks, measured on Pose2Sim's demo) is not a
            person: false detections that agree by chance, e.g. passers-by close to cameras that look at one
            point, triangulate as a giant. None: no check.
        outlier_ratio: in a group of >= 4 views, the view the others explain worst is dropped even under
            ``reject_px`` when its held-out error exceeds ``max_px`` and this many times the median held-out error
            of the other views among themselves (without it): a false detection that fits far worse than the
            person's true views. None: ``reject_px`` only.
    """

    def __init__(self, cams: Cameras, min_confidence: float = 0.3, max_px: float | None = None,
                 reject_px: float | None = None, min_joints: int = 3, min_views: int = 2,
                 max_extent_m: float | None = 3.0, outlier_ratio: float | None = 6.0):
        if cams.K.dim() != 3:
            raise ShapeError(f"cams must have shape (V,), got {tuple(cams.shape)}")
        if cams.shape[0] < 2:
            raise AdafuseError(f"association needs at least 2 cameras, got {cams.shape[0]}")
        self.max_px = 0.03 * float(cams.size[:, 0].mean()) if max_px is None else float(max_px)
        self.reject_px = 2.0 * self.max_px if reject_px is None else float(reject_px)
        if self.max_px <= 0 or self.reject_px <= 0 or min_views < 2 or min_joints < 1:
            raise AdafuseError(f"need max_px > 0, reject_px > 0, min_views >= 2, min_joints >= 1; got "
                               f"{self.max_px}, {self.reject_px}, {min_views}, {min_joints}")
        self.min_confidence, self.min_joints, self.min_views = float(min_confidence), int(min_joints), int(min_views)
        self.max_extent_m = None if max_extent_m is None else float(max_extent_m)
        self.outlier_ratio = np.inf if outlier_ratio is None else float(outlier_ratio)
        if not self.outlier_ratio > 1:
            raise AdafuseError(f"need outlier_ratio > 1 (or None), got {outlier_ratio}")
        self.cams = cams.to(dtype=torch.float64)
        # points are undistorted once per frame; triangulation then uses the same cameras without distortion
        self.linear = self.cams.without_distortion()
        F, valid = fundamental_matrices(self.cams)
        self.F, self.F_valid = F.numpy(), valid.numpy()
        self.V = cams.shape[0]
        self.K, self.dist = self.cams.K.numpy(), self.cams.dist.numpy()
        self.distorted = (self.dist != 0).any(-1)

    # ---- inputs ---------------------------------------------------------------------------------------------
    def _check(self, candidates: Sequence[np.ndarray]) -> int:
        """Validate the candidates; returns K (the joint count, 0 when nobody is detected)."""
        if len(candidates) != self.V:
            raise ShapeError(f"candidates has {len(candidates)} views, cams has {self.V}")
        ks = set()
        for v, c in enumerate(candidates):
            c = np.asarray(c)
            if c.ndim != 3 or c.shape[-1] != 3:
                raise ShapeError(f"candidates[{v}] must have shape (P, K, 3), got {c.shape}")
            if c.shape[0]:
                ks.add(c.shape[1])
        if len(ks) > 1:
            raise ShapeError(f"candidates have different joint counts {sorted(ks)}")
        return ks.pop() if ks else 0

    def _nodes(self, candidates: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All candidates stacked: undistorted points (N, K, 2) (NaN where not confident), conf (N, K) (0 there),
        view (N,)."""
        arr = [np.asarray(c, np.float64) for c in candidates if len(c)]
        allc = np.concatenate(arr)
        view = np.concatenate([np.full(len(c), v) for v, c in enumerate(candidates)]).astype(np.int64)
        conf = np.nan_to_num(allc[..., 2], nan=0.0)
        ok = (conf > self.min_confidence) & np.isfinite(allc[..., :2]).all(-1)
        pts = np.where(ok[..., None], allc[..., :2], np.nan)
        return self._undistort(pts, view), np.where(ok, conf, 0.0), view

    def _undistort(self, pts: np.ndarray, view: np.ndarray) -> np.ndarray:
        """(N, K, 2) distorted pixels of nodes in views ``view`` -> undistorted pixels (same K)."""
        import cv2

        out = pts.copy()
        for v in np.unique(view):  # OpenCV's iterative undistortion: ~100x faster than the torch Newton solver
            if not self.distorted[v]:
                continue
            m = view == v
            p = pts[m].reshape(-1, 1, 2)
            und = cv2.undistortPoints(np.nan_to_num(p), self.K[v], self.dist[v], None, None, self.K[v],
                                          (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-6))
            out[m] = np.where(np.isfinite(p), und, np.nan).reshape(-1, pts.shape[1], 2)
        return out

    # ---- steps ----------------------------------------------------------------------------------------------
    def cost(self, pts: np.ndarray, conf: np.ndarray, view: np.ndarray) -> np.ndarray:
        """(N, N) confidence-weighted mean symmetric epipolar distance (pixels) of undistorted nodes; inf on the
        diagonal, within a view, for degenerate camera pairs and for fewer than ``min_joints`` shared joints."""
        x = np.concatenate([pts, np.ones_like(pts[..., :1])], -1)  # (N, K, 3) homogeneous
        # epipolar line in every view v of every node m: F[v, view[m]] x_m (V x N lines, not N x N)
        lines = np.einsum("vmab,mkb->vmka", self.F[:, view], x)  # (V, N, K, 3)
        with np.errstate(invalid="ignore", divide="ignore"):
            lines = lines / np.linalg.norm(lines[..., :2], axis=-1, keepdims=True)
            ln = lines[view]  # (N, N, K, 3): line of node m in node n's image
            d_n = np.abs((ln * x[:, None]).sum(-1))  # distance of x_n to the line of x_m
        d = 0.5 * (d_n + d_n.transpose(1, 0, 2))  # symmetric: both images
        w = np.minimum(conf[:, None], conf[None, :])
        use = (w > 0) & np.isfinite(d)
        w = np.where(use, w, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            cost = (w * np.where(use, d, 0.0)).sum(-1) / w.sum(-1)
        ok = (use.sum(-1) >= self.min_joints) & self.F_valid[view[:, None], view[None, :]]
        return np.where(ok, cost, np.inf)

    def _fit(self, pts, conf, view, groups: list[list[int]], held: list[int | None] | None = None):
        """Triangulate every group at once: joints (G, K, 3), per-view median error (G, V) (NaN where unseen).

        ``held[g]``, a member of group g, is left out of its fit (weight 0) and its error is the held-out one: how
        far the other views' 3D joints project from its points.
        """
        G, K = len(groups), pts.shape[1]
        P = np.full((G, self.V, K, 2), np.nan)
        W = np.zeros((G, self.V, K))
        for g, mem in enumerate(groups):
            P[g, view[mem]] = pts[mem]
            W[g, view[mem]] = conf[mem]
            if held is not None and held[g] is not None:
                W[g, view[held[g]]] = 0.0
        tri = triangulate(self.linear, torch.from_numpy(P), torch.from_numpy(W))
        seen = np.isfinite(P).all(-1) & tri.valid.numpy()[:, None, :]  # points are finite where confident
        return tri.points.numpy(), nan_median(np.where(seen, tri.reprojection_error.numpy(), np.nan))

    def _prune(self, pts, conf, view, groups):
        """Drop the view of each group (of >= 3 views) that the others explain worst, while its held-out error
        exceeds ``reject_px`` (or, in a group of >= 4 views, ``max_px`` and ``outlier_ratio`` times the held-out
        errors of the other views among themselves: ``_outliers``); a pair whose fit is worse than ``reject_px``
        is dissolved (its candidates go back to the pool).

        Each round triangulates the groups and every group with one view held out, in one call; the fit without
        the dropped view is then at hand (usually one round for the whole frame). The held-out error is what makes
        a wrong view stand out: inside the fit it pulls the 3D joints towards itself and hides part of its error.
        """
        kept: list[tuple[list[int], np.ndarray, np.ndarray]] = []
        todo = [list(m) for m in groups]
        for _ in range(self.V):
            if not todo:
                break
            variants: list[list[int]] = []
            held: list[int | None] = []
            for mem in todo:
                variants.append(mem)
                held.append(None)
                if len(mem) >= 3:
                    variants += [mem] * len(mem)
                    held += mem
            X, med = self._fit(pts, conf, view, variants, held)
            plausible = self._plausible(X)
            worst, drop, suspects, pos = {}, {}, [], 0
            for g, mem in enumerate(todo):
                if len(mem) >= 3:
                    out = np.nan_to_num(np.array([med[pos + 1 + k, view[n]] for k, n in enumerate(mem)]), nan=np.inf)
                    w = int(np.argmax(out))
                    worst[g], drop[g] = (w, out[w]), out[w] > self.reject_px
                    if not drop[g] and len(mem) >= 4 and out[w] > self.max_px:
                        suspects.append(g)
                pos += 1 + len(mem) if len(mem) >= 3 else 1
            for g, d in zip(suspects, self._outliers(pts, conf, view, [todo[g] for g in suspects],
                                                     [worst[g] for g in suspects])):
                drop[g] = d
            nxt, pos = [], 0
            for g, mem in enumerate(todo):
                if len(mem) >= 3:
                    if not drop[g]:
                        if plausible[pos]:
                            kept.append((mem, X[pos], med[pos]))
                    else:
                        w = worst[g][0]
                        k = pos + 1 + w
                        sub = mem[:w] + mem[w + 1:]
                        if len(sub) >= 3:
                            nxt.append(sub)
                        elif np.nan_to_num(med[k, view[sub]], nan=np.inf).max() <= self.reject_px and plausible[k]:
                            err = med[k].copy()
                            err[view[mem[w]]] = np.nan
                            kept.append((sub, X[k], err))
                    pos += 1 + len(mem)
                else:
                    if np.nan_to_num(med[pos, view[mem]], nan=np.inf).max() <= self.reject_px and plausible[pos]:
                        kept.append((mem, X[pos], med[pos]))
                    pos += 1
            todo = nxt
        if not kept:
            return [], np.zeros((0, pts.shape[1], 3)), np.zeros((0, self.V))
        return [k[0] for k in kept], np.stack([k[1] for k in kept]), np.stack([k[2] for k in kept])

    def _outliers(self, pts, conf, view, groups: list[list[int]], worst: list[tuple[int, float]]) -> list[bool]:
        """Whether the worst view of each group (>= 4 views), (its position, its held-out error), is an outlier:
        its held-out error is more than ``outlier_ratio`` times the median held-out error of the group's other
        views, each held out from the fit of the rest without the worst one.

        A false detection can agree by chance with a person along the epipolar lines of every view (a passer-by
        close to one camera, on the person's rays) and stay under ``reject_px`` while the person's true views
        explain each other far better. The reference leaves the suspect out, so it does not pull the other views'
        errors up; it scales with the rig's own errors (calibration, detector noise), so a camera that is
        somewhat worse than the others for everyone (cam03 of Pose2Sim's trials: up to 2.9 times, 35-44 px) is
        kept.
        """
        if not groups or not np.isfinite(self.outlier_ratio):
            return [False] * len(groups)
        subs = [mem[:w] + mem[w + 1:] for mem, (w, _) in zip(groups, worst)]
        variants = [s for s in subs for _ in s]
        _, med = self._fit(pts, conf, view, variants, [n for s in subs for n in s])
        out, pos = [], 0
        for s, (_, err) in zip(subs, worst):
            ref = np.array([med[pos + k, view[n]] for k, n in enumerate(s)])
            pos += len(s)
            ref = ref[np.isfinite(ref)]
            out.append(bool(len(ref)) and err > self.outlier_ratio * float(np.median(ref)))
        return out

    def _plausible(self, X: np.ndarray) -> np.ndarray:
        """(G,) bool: the triangulated joints X (G, K, 3) have a person's size (``max_extent_m``)."""
        if self.max_extent_m is None or not len(X):
            return np.ones(len(X), bool)
        fin = np.isfinite(X).all(-1, keepdims=True)
        centre = nan_median(np.where(fin, X, np.nan).transpose(0, 2, 1))  # (G, 3)
        d = np.linalg.norm(X - centre[:, None], axis=-1)  # (G, K), NaN where missing
        s = np.sort(d, axis=-1)
        n = np.isfinite(s).sum(-1)
        p90 = np.take_along_axis(s, np.clip(np.ceil(0.9 * n).astype(int) - 1, 0, None)[:, None], -1)[:, 0]
        return ~(2 * p90 > self.max_extent_m)

    def _reattach(self, pts, conf, view, groups, X, pairs: bool = False) -> tuple[list[list[int]], bool]:
        """Give free candidates to groups not seen in their view whose projection fits (one assignment per view).

        With ``pairs``, a candidate of a pair may also go to a group of >= 3 views it fits (the pair is then
        dissolved; done after re-joining, so a person split into a group and a pair is joined first): two views
        always agree along their epipolar lines, so a true view that paired with a false detection first (the
        cheapest edge) and was kept from its person by it (one candidate per view) is given back to the person
        that more views see.
        """
        taken = {n for mem in groups for n in mem}
        pair_of = {n: g for g, mem in enumerate(groups) if pairs and len(mem) == 2 for n in mem}
        loose = np.array([n for n in range(len(view)) if n not in taken or n in pair_of], np.int64)
        if not len(loose) or not groups:
            return groups, False
        proj = self.linear.project(torch.from_numpy(X)[:, None]).numpy()  # (G, V, K, 2) undistorted pixels
        size = np.array([len(m) for m in groups])
        changed = False
        groups = [list(m) for m in groups]
        for v in np.unique(view[loose]):
            fv = loose[view[loose] == v]
            gv = [g for g, mem in enumerate(groups) if mem and v not in view[mem]]
            if not gv:
                continue
            d = np.linalg.norm(proj[gv, v][:, None] - pts[fv][None], axis=-1)  # (g, f, K)
            w = np.where(np.isfinite(d), conf[fv][None], 0.0)
            with np.errstate(invalid="ignore", divide="ignore"):
                c = (w * np.nan_to_num(d)).sum(-1) / w.sum(-1)
            c = np.where((w > 0).sum(-1) >= self.min_joints, c, np.inf)
            paired = np.array([n in pair_of for n in fv.tolist()])
            c = np.where(paired[None] & (size[gv] < 3)[:, None], np.inf, c)  # a pair's view only to a larger group
            rows, cols = linear_sum_assignment(np.where(np.isfinite(c), c, 1e12))
            for r, k in zip(rows, cols):
                if c[r, k] < self.max_px:
                    n = int(fv[k])
                    if n in pair_of:
                        groups[pair_of[n]] = []  # dissolved: its other candidate is free
                    groups[gv[r]].append(n)
                    changed = True
        return [m for m in groups if m], changed

    # ---- the frame ------------------------------------------------------------------------------------------
    def __call__(self, candidates: Sequence[np.ndarray]) -> list[Person]:
        """Group the candidates of one frame into people.

        Args:
            candidates: V arrays (P_v, K, 3) of (x, y, confidence) in image pixels with distortion (P_v may be 0).

        Returns:
            People, best score first (see ``Person``); empty when nobody is seen by two cameras.
        """
        K = self._check(candidates)
        if K == 0:
            return []
        pts, conf, view = self._nodes(candidates)
        cost = self.cost(pts, conf, view)
        groups = [g for g in cluster(cost, view, self.max_px) if len(g) >= 2]
        groups, X, med = self._prune(pts, conf, view, groups)
        groups, changed = self._reattach(pts, conf, view, groups, X)
        groups, merged = merge_groups(groups, cost, view, self.max_px)
        if changed or merged:
            groups, X, med = self._prune(pts, conf, view, groups)
        groups, stolen = self._reattach(pts, conf, view, groups, X, pairs=True)
        if stolen:
            groups, X, med = self._prune(pts, conf, view, groups)
        offsets = np.concatenate([[0], np.cumsum([len(c) for c in candidates])])
        people = []
        for g, mem in enumerate(groups):
            if len(mem) < self.min_views:
                continue
            idx = np.full(self.V, -1, np.int64)
            idx[view[mem]] = np.asarray(mem) - offsets[view[mem]]
            err = np.full(self.V, np.nan)
            err[view[mem]] = med[g, view[mem]]
            fit = 1.0 - min(float(np.nanmean(err)), self.reject_px) / self.reject_px
            people.append(Person(idx, float(len(mem) + fit), X[g], err))
        people.sort(key=lambda p: -p.score)
        return people


def cluster(cost: np.ndarray, view: np.ndarray, max_px: float) -> list[list[int]]:
    """Agglomerate nodes along edges below ``max_px``, cheapest first.

    Two groups merge only if they share no view (one candidate per view per person) and the mean cost over every
    cross pair that can be measured stays below ``max_px`` (every pair of views must agree, not just the edge).
    Group-to-group sums and counts of the finite costs are kept up to date, so each test is O(1).

    Args:
        cost: (N, N) symmetric pairwise costs (inf = no edge).
        view: (N,) view of each node.

    Returns:
        Groups (lists of node indices), singletons included.
    """
    N = len(view)
    finite = np.isfinite(cost)
    S = np.where(finite, cost, 0.0)
    C = finite.astype(np.float64)
    views = np.zeros((N, int(view.max()) + 1 if N else 0), bool)
    views[np.arange(N), view] = True
    label = np.arange(N)
    iu, ju = np.triu_indices(N, 1)
    c = cost[iu, ju]
    keep = c < max_px
    order = np.argsort(c[keep], kind="stable")
    for a, b in zip(iu[keep][order].tolist(), ju[keep][order].tolist()):
        ga, gb = label[a], label[b]
        if ga == gb or (views[ga] & views[gb]).any():
            continue
        if S[ga, gb] >= max_px * C[ga, gb]:  # (a, b) itself is finite, so C > 0
            continue
        S[ga] += S[gb]
        S[:, ga] += S[:, gb]
        C[ga] += C[gb]
        C[:, ga] += C[:, gb]
        views[ga] |= views[gb]
        label[label == gb] = ga
    return [np.flatnonzero(label == g).tolist() for g in np.unique(label)]


def merge_groups(groups: list[list[int]], cost: np.ndarray, view: np.ndarray, max_px: float
                 ) -> tuple[list[list[int]], bool]:
    """Join groups seen by disjoint views whose cross pairs agree (mean finite cost below ``max_px``), best first.

    A person whose candidates in some views were first grouped with someone else's (people on the same epipolar
    lines in those views) comes out of the triangulation check in two parts; this puts them back together.

    Returns:
        the groups and whether any were joined.
    """
    groups = [list(g) for g in groups]
    merged = False
    while len(groups) > 1:
        best, pair = max_px, None
        for i in range(len(groups)):
            vi = set(view[groups[i]].tolist())
            for j in range(i + 1, len(groups)):
                if vi & set(view[groups[j]].tolist()):
                    continue
                cross = cost[np.ix_(groups[i], groups[j])]
                fin = np.isfinite(cross)
                if fin.any() and cross[fin].mean() < best:
                    best, pair = float(cross[fin].mean()), (i, j)
        if pair is None:
            break
        i, j = pair
        groups[i] = groups[i] + groups.pop(j)
        merged = True
    return groups, merged


def nan_median(x: np.ndarray) -> np.ndarray:
    """Median over the last axis ignoring NaN (NaN where all are NaN), without ``np.nanmedian``'s overhead.

    Args:
        x: (..., N) array.

    Returns:
        (...) medians.
    """
    s = np.sort(x, axis=-1)  # NaN last
    n = np.isfinite(s).sum(-1)
    lo = np.take_along_axis(s, np.maximum((n - 1) // 2, 0)[..., None], -1)[..., 0]
    hi = np.take_along_axis(s, np.maximum(n // 2, 0).clip(max=x.shape[-1] - 1)[..., None], -1)[..., 0]
    return np.where(n > 0, 0.5 * (lo + hi), np.nan)


def associate(candidates: Sequence[np.ndarray], cams: Cameras, **options) -> list[Person]:
    """Group the candidates of one frame into people: ``Associator(cams, **options)(candidates)``.

    Args:
        candidates: V arrays (P_v, K, 3) of (x, y, confidence), image pixels with distortion (P_v may be 0).
        cams: cameras (V,).
        options: ``Associator``'s thresholds.

    Returns:
        People, best score first. For many frames of one rig, build one ``Associator`` and call it per frame.
    """
    return Associator(cams, **options)(candidates)


def affinity_matrix(candidates: Sequence[np.ndarray], cams: Cameras, **options) -> tuple[np.ndarray, np.ndarray]:
    """Pairwise geometric distance between all candidates of one frame.

    Args:
        candidates: V arrays (P_v, K, 3); cams: cameras (V,); options: ``Associator``'s.

    Returns:
        cost: (N, N) confidence-weighted mean symmetric epipolar distance in pixels (N = sum of P_v, candidates in
        view order); inf on the diagonal, within a view, for degenerate pairs and too few shared joints.
        view: (N,) the view of each candidate.
    """
    a = Associator(cams, **options)
    if a._check(candidates) == 0:
        return np.zeros((0, 0)), np.zeros(0, np.int64)
    pts, conf, view = a._nodes(candidates)
    return a.cost(pts, conf, view), view
