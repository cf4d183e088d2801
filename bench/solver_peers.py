"""Our Schur-complement Levenberg-Marquardt against pyceres on the same self-calibration problem (issue 30).

    pip install pyceres==2.6   # not a dependency of the package; this benchmark only
    python bench/solver_peers.py [--drive 0] [--points 80]

The problem is the one `refine.selfcal` solves on a rendered turning drive of `bench/selfcal.py` (drive
``--drive``, its 24 frames; SIFT stereo features, the frame pairs `select_pairs` chooses, at most ``--points``
points a pair): free fx, u0, v0 and the disparity offset (square pixels), one motion per frame pair, three
parameters per point, Huber loss at 2 px, priors off. Both solvers start from the same vector (fx 5 % high,
motions by PnP) with at most 200 iterations, and both solutions are scored by the same cost (ours: Huber per
coordinate; Ceres minimises Huber on each point's residual norm, a slightly different loss). pyceres gets one
residual block of eight coordinates per point with a Python cost function (analytic Jacobians are not available
to it without a compiled extension, so central differences in Python, as our own Jacobians are) and Ceres'
SPARSE_SCHUR solver. Reported: wall time, final cost and fx. pycolmap's bundle adjuster is not in the table: it
has no residual for a rectified pair's disparity and cannot tie the two cameras of a rig to one set of
intrinsics. Written to ``bench/results/solver_peers/results.md``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image

from stereocalib.atomic import atomic_write_text
from stereocalib.io import cityscapes
from stereocalib.refine import adjustment, selfcal

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "bench" / "work" / "data" / "drives"
FRAMES = 24
HUBER_PX = 2.0


def build(drive: int, points: int):
    """(problem, start vector, truth rig) of one rendered drive."""
    ids = [f"{i:06d}" for i in range(drive * FRAMES, (drive + 1) * FRAMES)]
    truth = cityscapes.read(DATA / "camera" / f"{ids[0]}.json")
    frames = [selfcal.stereo_features(*(np.array(Image.open(DATA / side / f"{i}.png").convert("RGB"))
                                        for side in ("left", "right"))) for i in ids]  # fmt: skip
    start = (truth.fx * 1.05, 1.0, truth.u0, truth.v0, 0.0)
    pairs, _ = selfcal.select_pairs(frames, start)
    for p in pairs:
        p.subset(np.arange(min(points, len(p.first))))
    problem = selfcal._problem(pairs, ["fx", "u0", "v0", "doffs"], {"aspect": 1.0}, {})
    return problem, selfcal._initial_vector(problem, pairs, start), truth


def ours(problem, x0):
    t0 = time.perf_counter()
    x, _, _ = adjustment.adjust(problem, x0.copy(), 1.0, iterations=200)
    return {"seconds": time.perf_counter() - t0, "x": x}


class PointCost:
    """One point's eight coordinates [px] as a pyceres cost: blocks intrinsics (4), its pair's motion (6), point (3)."""

    def __init__(self, observed: np.ndarray):
        self.observed = observed

    def residuals(self, intrinsics, motion, point):
        fx, u0, v0, doffs = intrinsics
        values = (fx, 1.0, u0, v0, doffs)
        first, second = adjustment.RECTIFIED.project(values, motion[None], point[None], np.zeros(1, int))
        return np.concatenate([first[0], second[0]]) - self.observed


def peer(problem, x0):
    import pyceres

    class Cost(pyceres.CostFunction):
        def __init__(self, point_cost):
            super().__init__()
            self.point_cost = point_cost
            self.set_num_residuals(8)
            self.set_parameter_block_sizes([4, 6, 3])

        def Evaluate(self, parameters, residuals, jacobians):
            blocks = [np.array(b, dtype=np.float64) for b in parameters]
            residuals[:] = self.point_cost.residuals(*blocks)
            if jacobians is not None:
                for b, block in enumerate(blocks):
                    if jacobians[b] is None:
                        continue
                    J = np.empty((8, len(block)))
                    for c in range(len(block)):
                        h = 1e-5 * max(abs(block[c]), 1.0)
                        up, down = [x.copy() for x in blocks], [x.copy() for x in blocks]
                        up[b][c] += h
                        down[b][c] -= h
                        J[:, c] = (self.point_cost.residuals(*up) - self.point_cost.residuals(*down)) / (2 * h)
                    jacobians[b][:] = J.ravel()
            return True

    k, P = problem.k, problem.n_pairs
    intrinsics = x0[:k].copy()
    motions = x0[k : k + 6 * P].reshape(P, 6).copy()
    points = x0[k + 6 * P :].reshape(-1, 3).copy()
    ceres = pyceres.Problem()
    costs = []
    for n in range(len(points)):
        cost = Cost(PointCost(np.concatenate([problem.first[n], problem.second[n]])))
        costs.append(cost)
        ceres.add_residual_block(cost, pyceres.HuberLoss(HUBER_PX), [intrinsics, motions[problem.pair_index[n]],
                                                                      points[n]])  # fmt: skip
    options = pyceres.SolverOptions()
    options.linear_solver_type = pyceres.LinearSolverType.SPARSE_SCHUR
    options.max_num_iterations = 200
    options.num_threads = 1
    summary = pyceres.SolverSummary()
    t0 = time.perf_counter()
    pyceres.solve(options, ceres, summary)
    x = np.concatenate([intrinsics, motions.ravel(), points.ravel()])
    return {"seconds": time.perf_counter() - t0, "x": x}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--drive", type=int, default=0)
    p.add_argument("--points", type=int, default=80)
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "solver_peers")
    args = p.parse_args()
    problem, x0, truth = build(args.drive, args.points)
    rows = {"ours (Schur LM, numpy)": ours(problem, x0), "pyceres 2.6 (SPARSE_SCHUR, Python costs)": peer(problem, x0)}
    for r in rows.values():  # both solutions under one cost: ours, Huber at 2 px per coordinate (Ceres' is per block)
        r["cost"], r["fx"] = adjustment.robust(problem.residuals(r["x"]), "huber")[0], r["x"][0]
    lines = [
        f"Command: `python bench/solver_peers.py --drive {args.drive} --points {args.points}`; rendered drive "
        f"{args.drive} ({problem.n_pairs} frame pairs, {len(problem.first)} points, {x0.size} unknowns), one thread, "
        f"the project's 2-core machine with other work running. fx truth {truth.fx:.2f} px, start {x0[0]:.2f}.",
        "",
        "| solver | seconds | final cost | fx [px] | fx error [%] |",
        "|---|---|---|---|---|",
        *(f"| {name} | {r['seconds']:.2f} | {r['cost']:.2f} | {r['fx']:.2f} | {100 * (r['fx'] / truth.fx - 1):+.3f} |"
          for name, r in rows.items()),
    ]  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "results.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0 if all(math.isfinite(r["cost"]) for r in rows.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
