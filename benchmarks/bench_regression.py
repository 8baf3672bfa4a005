"""Benchmark of the functional regression engine (one table, one run).

Fit: n = 3000 motions, K = 80 response functions x 8 B-spline coefficients
(640 columns), p = 10 design columns, Huber (t = 1.345):

(a) motionreg.regression.huber_irls, vectorised across the 640 columns;
(b) a loop of statsmodels RLM(HuberT) over the 640 columns (same X, Y);
(c) scikit-fda 0.10 LinearRegression with a functional response. It is least
    squares only (no Huber) and one call takes one FDataBasis response, so it
    is timed for ONE response function and multiplied by 80 (a full loop would
    take tens of minutes); it is compared with our least squares.

Predict: one row, all 80 functions on a 50-point grid, via the fast design
path (dict of scalars), a ready design row, and the formulaic path (1-row
DataFrame); throughput for 100,000 rows (fast design path + chunked GEMM).

Run:  python benchmarks/bench_regression.py [--quick]
Medians over repeats; all competitors run in the same process.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd

from motionreg.basis import BSplineBasis
from motionreg.regression import FunctionalRegression, fit_least_squares, huber_irls

FORMULA = "stature + age + C(sex) + tx + ty + tz + I(tz**2) + stature:tz + age:tz"


def timeit(fn: Callable[[], Any], repeats: int, inner: int = 1) -> float:
    """Median seconds per call over ``repeats`` runs of ``inner`` calls."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner)
    return statistics.median(times)


def make_data(n: int, k: int, n_t: int, seed: int = 0) -> tuple[pd.DataFrame, np.ndarray]:
    rng = np.random.default_rng(seed)
    table = pd.DataFrame(
        {
            "stature": rng.normal(1.72, 0.09, n),
            "age": rng.uniform(20, 60, n),
            "sex": rng.choice(["F", "M"], n),
            "tx": rng.uniform(-0.5, 0.5, n),
            "ty": rng.uniform(0.2, 0.8, n),
            "tz": rng.uniform(0.5, 1.8, n),
        }
    )
    t = np.linspace(0, 1, n_t)
    basis = BSplineBasis(8)
    x = np.column_stack(
        [np.ones(n), table.stature, table.age / 40, table.sex == "M", table.tx, table.ty,
         table.tz, table.tz**2, table.stature * table.tz, table.age / 40 * table.tz]
    ).astype(float)
    b = rng.normal(size=(10, k * 8))
    coef = x @ b + rng.standard_t(4, size=(n, k * 8)) * 0.3
    bad = rng.choice(n, n // 50, replace=False)  # 2 % outlying motions
    coef[bad] += rng.normal(0, 5, (bad.size, k * 8))
    curves = basis.curves(coef.reshape(n, k, 8), t) + rng.normal(0, 0.01, (n, k, n_t))
    return table, curves


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer repeats (smoke run)")
    ap.add_argument("--threads", type=int, default=1,
                    help="BLAS threads for every competitor (default 1: the machine is shared)")
    args = ap.parse_args()
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(args.threads)
    except ImportError:  # pragma: no cover
        print("threadpoolctl missing: BLAS threads not limited", file=sys.stderr)
    rep_fast, rep_slow = (3, 1) if args.quick else (7, 3)
    n, k, n_t, n_grid = 3000, 80, 20, 50

    table, curves = make_data(n, k, n_t)
    t = np.linspace(0, 1, n_t)
    model = FunctionalRegression(FORMULA).fit(table, curves, t)
    x = model.design_.transform(table)
    y = np.concatenate([model.bases_[0].fit(t, curves)], axis=0).reshape(n, -1)
    assert x.shape == (n, 10) and y.shape == (n, 640)

    rows: list[tuple[str, str, str, str]] = []

    def note(msg: str) -> None:
        print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)

    note("timing our Huber fit")

    # --- fit ----------------------------------------------------------------
    ours = huber_irls(x, y)
    t_ours = timeit(lambda: huber_irls(x, y), rep_fast)
    t_full = timeit(lambda: FunctionalRegression(FORMULA).fit(table, curves, t), rep_fast)

    import statsmodels.api as sm

    def sm_loop() -> np.ndarray:
        out = np.empty((10, y.shape[1]))
        norm = sm.robust.norms.HuberT(t=1.345)
        for j in range(y.shape[1]):
            out[:, j] = sm.RLM(y[:, j], x, M=norm).fit(maxiter=100, tol=1e-8).params
        return out

    note("timing the statsmodels loop")
    sm_coef = sm_loop()
    t_sm = timeit(sm_loop, rep_slow)
    diff_sm = float(np.abs(sm_coef - ours.coef).max())
    rows.append(("fit Huber: ours huber_irls (640 cols, vectorised)", f"{t_ours * 1e3:.1f} ms",
                 "1.0", f"iters max {int(ours.n_iter.max())}"))
    rows.append(("fit Huber: statsmodels RLM loop x640", f"{t_sm * 1e3:.0f} ms",
                 f"{t_sm / t_ours:.1f}x slower", f"max|dB| = {diff_sm:.1e}"))
    rows.append(("fit Huber: ours FunctionalRegression.fit (all)", f"{t_full * 1e3:.1f} ms",
                 f"{t_full / t_ours:.2f}", "basis fits + design + IRLS + covs"))

    t_ls = timeit(lambda: fit_least_squares(x, y), rep_fast)
    rows.append(("fit LS: ours fit_least_squares (640 cols)", f"{t_ls * 1e3:.2f} ms", "1.0", ""))
    try:
        from skfda.ml.regression import LinearRegression
        from skfda.representation import FDataBasis
        from skfda.representation.basis import BSplineBasis as SkBasis

        sk_basis = SkBasis(domain_range=(0.0, 1.0), n_basis=8, order=4)
        xdf = pd.DataFrame(x, columns=[f"c{i}" for i in range(10)])
        fd = FDataBasis(sk_basis, y[:, :8])

        def sk_one() -> np.ndarray:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                lr = LinearRegression(fit_intercept=False, regularization=None).fit(xdf, fd)
            return np.vstack([c.coefficients[0] for c in lr.coef_])

        note("timing scikit-fda (one response function)")
        sk_coef = sk_one()
        t_sk1 = timeit(sk_one, 1)
        ls_coef = fit_least_squares(x, y[:, :8])
        rows.append(("fit LS: scikit-fda LinearRegression, 1 fn x80 (extrap.)",
                     f"{t_sk1 * 80:.0f} s", f"{t_sk1 * 80 / t_ls:.0f}x slower",
                     f"1 fn {t_sk1:.1f} s; max|dB| = {np.abs(sk_coef - ls_coef).max():.1e}"))
    except Exception as exc:  # pragma: no cover - optional dependency
        rows.append(("fit LS: scikit-fda", "n/a", "", f"failed: {exc!r}"[:60]))

    # --- predict --------------------------------------------------------------
    note("timing predictions")
    grid = np.linspace(0, 1, n_grid)
    row = {c: table[c].iloc[0] for c in model.design_.variables}
    row = {c: (v.item() if isinstance(v, np.generic) else v) for c, v in row.items()}
    df1 = table.iloc[[0]]
    x1 = model.design_.transform_rows(row)
    ref = model.predict(df1, grid)
    np.testing.assert_allclose(model.predict_rows(row, grid), ref, rtol=1e-12, atol=1e-12)
    model.predict_rows(row, grid)  # warm the grid cache
    t_rows = timeit(lambda: model.predict_rows(row, grid), rep_fast, inner=2000)
    t_x = timeit(lambda: model.predict_from_design(x1, grid), rep_fast, inner=2000)
    t_df = timeit(lambda: model.predict(df1, grid), rep_fast, inner=50)
    rows.append(("predict 1 row x 80 fns x 50 pts: fast design (dict)", f"{t_rows * 1e6:.1f} us",
                 "1.0", "target < 50 us"))
    rows.append(("predict 1 row: ready design row X0 (1, p)", f"{t_x * 1e6:.1f} us",
                 f"{t_x / t_rows:.2f}", ""))
    rows.append(("predict 1 row: formula path (1-row DataFrame)", f"{t_df * 1e6:.0f} us",
                 f"{t_df / t_rows:.0f}x slower", "formulaic materialisation"))

    n_big = 100_000
    rng = np.random.default_rng(1)
    big = {
        "stature": rng.normal(1.72, 0.09, n_big),
        "age": rng.uniform(20, 60, n_big),
        "sex": rng.choice(["F", "M"], n_big),
        "tx": rng.uniform(-0.5, 0.5, n_big),
        "ty": rng.uniform(0.2, 0.8, n_big),
        "tz": rng.uniform(0.5, 1.8, n_big),
    }
    chunk = 5000
    sink = np.empty((chunk, k, n_grid))

    def throughput() -> float:
        xb = model.design_.transform_rows(big)
        s = 0.0
        for i in range(0, n_big, chunk):
            sink[: min(chunk, n_big - i)] = model.predict_from_design(xb[i : i + chunk], grid)
            s += float(sink[0, 0, 0])
        return s

    t_big = timeit(throughput, rep_slow)
    rate = n_big * k / t_big
    rows.append((f"predict {n_big:,} rows (fast design + chunked GEMM)", f"{t_big:.2f} s",
                 "", f"{rate:.2e} curves/s ({rate * n_grid:.1e} points/s); target >= 1e6"))

    w = [max(len(r[i]) for r in rows) for i in range(4)]
    head = ("case", "median time", "ratio", "notes")
    w = [max(w[i], len(head[i])) for i in range(4)]
    print(" | ".join(h.ljust(w[i]) for i, h in enumerate(head)))
    print("-+-".join("-" * wi for wi in w))
    for r in rows:
        print(" | ".join(c.ljust(w[i]) for i, c in enumerate(r)))
    print(f"\nrepeats: {rep_fast} (fast cases), {rep_slow} (slow cases); n={n}, K={k}, "
          f"m=8, p=10, {n_t} samples/curve; BLAS threads {args.threads}; "
          f"numpy {np.__version__}")


if __name__ == "__main__":
    main()
