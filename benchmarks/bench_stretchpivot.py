"""Stretch pivot decoding vs FABRIK vs SLSQP closest posture, on the same targets.

Scenario (the paper's): a 10-link chain (left ball of foot to right grip) whose
segment directions are predicted with error; the prediction is built by
forward kinematics from the fixed foot, and must be corrected so the grip
reaches its target exactly with the subject's link lengths.

* stretch pivot: the prediction's stretch pivot parameters are decoded with
  the exact endpoints (vectorised over all frames);
* FABRIK (Aristidou & Lasenby 2011), 1 mm tolerance, started from the
  prediction, vectorised over frames (converged frames leave the work set);
* SLSQP closest posture (Faraway, Zhang & Chaffin 1999) per frame on a
  subsample, timed per frame.

Endpoint error is measured the same way for all: the grip rebuilt by forward
kinematics from the method's link directions and the nominal lengths, minus
the target (so it catches wrong link lengths as well as a missed endpoint).

Run: ``python benchmarks/bench_stretchpivot.py [--frames 10000] [--repeats 7]``
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from motionreg.baselines import (
    ClosestResult,
    FabrikResult,
    closest_constrained,
    fabrik,
    forward_kinematics,
)
from motionreg.stretchpivot import Chain

BODY = ["LBALL", "LANK", "LKNEE", "LHIP", "L5S1", "C7T1", "SS", "RSHO", "RELB", "RWRI", "RGRIP"]
PIVOTS = ["C7T1", "LHIP", "RSHO", "RELB", "LKNEE"]
LENGTHS = np.array([0.15, 0.42, 0.45, 0.12, 0.50, 0.20, 0.18, 0.30, 0.27, 0.08])


def timed(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def endpoint_error(X: np.ndarray, target: np.ndarray) -> np.ndarray:
    rebuilt = forward_kinematics(X[..., 0, :], np.diff(X, axis=-2), LENGTHS)
    return np.asarray(np.linalg.norm(rebuilt[..., -1, :] - target, axis=-1))


def run(args: argparse.Namespace, upright: float, label: str) -> None:
    rng = np.random.default_rng(args.seed)
    n = args.frames
    chain = Chain(BODY, PIVOTS)

    # true postures: random directions biased upwards, foot at the origin
    d = rng.normal(size=(n, 10, 3))
    d[..., 2] += upright
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    truth = forward_kinematics(np.zeros(3), d, LENGTHS)
    proximal, target = truth[:, 0], truth[:, -1]
    reach = np.linalg.norm(target - proximal, axis=-1) / LENGTHS.sum()
    # predicted directions (with error) -> forward kinematics prediction
    pred_dirs = d + args.noise * rng.normal(size=d.shape)
    t_fk, fk = timed(lambda: forward_kinematics(proximal, pred_dirs, LENGTHS), args.repeats)
    assert isinstance(fk, np.ndarray)
    params = chain.encode(fk, LENGTHS).params

    t_sp, X_sp = timed(lambda: chain.decode(params, proximal, target, LENGTHS), args.repeats)
    assert isinstance(X_sp, np.ndarray)
    t_fab, fab = timed(lambda: fabrik(fk, LENGTHS, target, tol=1e-3, max_iter=100), args.repeats)
    t_fab9, fab9 = timed(
        lambda: fabrik(fk, LENGTHS, target, tol=1e-9, max_iter=1000), max(1, args.repeats // 2)
    )
    m = args.slsqp_frames
    sub = np.linspace(0, n - 1, m).astype(int)
    t_sq, sq = timed(
        lambda: closest_constrained(fk[sub], LENGTHS, proximal[sub], target[sub]),
        max(1, args.repeats // 3),
    )
    assert isinstance(fab, FabrikResult) and isinstance(fab9, FabrikResult)
    assert isinstance(sq, ClosestResult)

    rows = []
    for name, t, X, tgt, nf in [
        ("forward kinematics", t_fk, fk, target, n),
        ("stretch pivot decode", t_sp, X_sp, target, n),
        ("FABRIK tol 1 mm", t_fab, fab.positions, target, n),
        ("FABRIK tol 1e-9 m", t_fab9, fab9.positions, target, n),
        ("SLSQP closest posture", t_sq, sq.positions, target[sub], m),
    ]:
        err = endpoint_error(X, tgt)
        len_err = np.abs(np.linalg.norm(np.diff(X, axis=-2), axis=-1) - LENGTHS).max()
        rows.append((name, t / nf, float(np.median(err)), float(err.max()), float(len_err)))

    sp_t = rows[1][1]
    print(
        f"\n== {label}: 10-link chain, {n} frames (SLSQP on {m}), median of {args.repeats} runs;"
        f" target distance / full reach: median {np.median(reach):.2f}, max {reach.max():.3f}"
    )
    for nm, r in (("1 mm", fab), ("1e-9 m", fab9)):
        print(
            f"FABRIK {nm}: iterations median {np.median(r.n_iter):.0f}, max {r.n_iter.max()}, "
            f"converged {r.converged.mean():.1%}"
        )
    print(f"SLSQP success: {sq.success.mean():.0%}, iterations median {np.median(sq.n_iter):.0f}")
    hdr = f"{'method':24s} {'us/frame':>11s} {'/ decode':>9s} {'median err m':>13s} "
    hdr += f"{'max err m':>10s} {'max |len err| m':>16s}"
    print(hdr)
    for name, tpf, med, mx, le in rows:
        print(f"{name:24s} {tpf * 1e6:11.3f} {tpf / sp_t:9.2f} {med:13.3g} {mx:10.3g} {le:16.3g}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--slsqp-frames", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--noise", type=float, default=0.15, help="direction noise (rad, approx.)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    run(args, 1.5, "upright postures")
    run(args, 8.0, "near full reach")


if __name__ == "__main__":
    main()
