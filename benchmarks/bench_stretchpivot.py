"""Stretch pivot decoding vs FABRIK vs SLSQP closest posture, on the same targets.

Scenario (the paper's): a 10-link chain (left ball of foot to right grip) whose
segment directions are predicted with error; the prediction is built by
forward kinematics from the fixed foot, and must be corrected so the grip
reaches its target exactly with the subject's link lengths.

* stretch pivot: the prediction's stretch pivot parameters are decoded with
  the exact endpoints, by the vectorised numpy implementation and by the
  compiled numba kernel (``backend="numpy"`` / ``"numba"``; compiled and
  warmed up before timing);
* FABRIK (Aristidou & Lasenby 2011), 1 mm tolerance, started from the
  prediction, vectorised over frames (converged frames leave the work set);
* SLSQP closest posture (Faraway, Zhang & Chaffin 1999) per frame on a
  subsample, timed per frame.

Endpoint error is measured the same way for all: the grip rebuilt by forward
kinematics from the method's link directions and the nominal lengths, minus
the target (so it catches wrong link lengths as well as a missed endpoint).

A second table times small batches, as a prediction decodes them: 4 rows x 50
frames with one set of link lengths per row, for the chain sizes of the
box-lift body (10, 4, 4, 2, 2 links), numpy vs numba.

Run: ``python benchmarks/bench_stretchpivot.py [--frames 10000] [--repeats 7]``
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from functools import partial

import numpy as np

from motionreg.baselines import (
    ClosestResult,
    FabrikResult,
    closest_constrained,
    fabrik,
    forward_kinematics,
)
from motionreg.stretchpivot import Chain, numba_available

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

    t_sp, X_sp = timed(
        lambda: chain.decode(params, proximal, target, LENGTHS, backend="numpy"), args.repeats
    )
    assert isinstance(X_sp, np.ndarray)
    nb_rows = []
    if numba_available():
        chain.decode(params[:2], proximal[:2], target[:2], LENGTHS, backend="numba")  # compile
        t_nb, X_nb = timed(
            lambda: chain.decode(params, proximal, target, LENGTHS, backend="numba"),
            args.repeats,
        )
        assert isinstance(X_nb, np.ndarray)
        nb_rows.append(("stretch pivot (numba)", t_nb, X_nb, target, n))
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
        ("stretch pivot (numpy)", t_sp, X_sp, target, n),
        *nb_rows,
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
    if not nb_rows:
        print("numba is not importable: the numba row is missing")
    hdr = f"{'method':24s} {'us/frame':>11s} {'/ np dec':>9s} {'median err m':>13s} "
    hdr += f"{'max err m':>10s} {'max |len err| m':>16s}"
    print(hdr)
    for name, tpf, med, mx, le in rows:
        print(f"{name:24s} {tpf * 1e6:11.3f} {tpf / sp_t:9.2f} {med:13.3g} {mx:10.3g} {le:16.3g}")


def run_latency(args: argparse.Namespace) -> None:
    """Small batches as a prediction decodes them: 4 rows x 50 frames, lengths per row."""
    if not numba_available():
        print("\nnumba is not importable: no latency comparison")
        return
    rng = np.random.default_rng(args.seed)
    rows, frames = 4, 50
    print(
        f"\n== latency: {rows} rows x {frames} frames, lengths per row, median of "
        f"{args.latency_repeats} calls (after warm-up)"
    )
    print(f"{'chain':>10s} {'numpy us':>10s} {'numba us':>10s} {'numpy/numba':>12s}")
    tot = {"numpy": 0.0, "numba": 0.0}
    for n_links in (10, 4, 4, 2, 2):
        if n_links == 10:
            chain, base = Chain(BODY, PIVOTS), LENGTHS
        else:
            chain = Chain([f"M{i}" for i in range(n_links + 1)])
            base = rng.uniform(0.2, 0.4, size=n_links)
        lens = base * rng.uniform(0.9, 1.1, size=(rows, 1, 1))
        Q = rng.normal(size=(rows, frames, chain.n_params))
        Q[..., chain.stretch_mask] = rng.uniform(size=(rows, frames, int(chain.stretch_mask.sum())))
        P = rng.normal(size=(rows, frames, 3))
        u = rng.normal(size=(rows, frames, 3))
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        D = P + 0.8 * lens.sum(-1, keepdims=True) * u
        t = {}
        for be in ("numpy", "numba"):
            call = partial(chain.decode_full, Q, P, D, lens, on_unreachable="clamp", backend=be)
            call()  # warm up (compilation, caches)
            t[be], _ = timed(call, args.latency_repeats)
            tot[be] += t[be]
        print(
            f"{n_links:>4d} links {t['numpy'] * 1e6:10.1f} {t['numba'] * 1e6:10.1f} "
            f"{t['numpy'] / t['numba']:12.1f}"
        )
    print(
        f"{'all five':>10s} {tot['numpy'] * 1e6:10.1f} {tot['numba'] * 1e6:10.1f} "
        f"{tot['numpy'] / tot['numba']:12.1f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--slsqp-frames", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--noise", type=float, default=0.15, help="direction noise (rad, approx.)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--latency-repeats", type=int, default=200)
    args = ap.parse_args()
    run(args, 1.5, "upright postures")
    run(args, 8.0, "near full reach")
    run_latency(args)


if __name__ == "__main__":
    main()
