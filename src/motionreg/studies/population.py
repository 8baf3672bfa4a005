"""Populations for design studies: stature percentiles by sex and age group, or given rows.

The built-in table (:data:`BUILTIN_STATURE`) gives, per sex and age group, the
mean and standard deviation of adult stature; a percentile is
``mean + sd * Phi^-1(p / 100)`` (stature is close to normal within a sex
and age group). The values are **approximate** adult figures of the order of
those published for the United States civilian population (NHANES
2015-2018 anthropometric reference data); they are rounded, meant for
examples and tests, and should be replaced by the table of the workforce
studied: a CSV with columns ``sex, age_group, age, stature_mean_m,
stature_sd_m`` (``table = "file.csv"`` in the study spec).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from ..analysis.backload import default_body_mass
from ..errors import SpecError

__all__ = ["BUILTIN_STATURE", "percentile_population", "stature_table"]

#: sex, age group, representative age (years), stature mean and SD (m); see the module
BUILTIN_STATURE: tuple[tuple[str, str, float, float, float], ...] = (
    ("F", "20-39", 30.0, 1.630, 0.069),
    ("F", "40-59", 50.0, 1.620, 0.068),
    ("F", "60-79", 70.0, 1.595, 0.067),
    ("M", "20-39", 30.0, 1.764, 0.075),
    ("M", "40-59", 50.0, 1.758, 0.074),
    ("M", "60-79", 70.0, 1.735, 0.072),
)

_TABLE_COLUMNS = ("sex", "age_group", "age", "stature_mean_m", "stature_sd_m")


def stature_table(source: str | os.PathLike[str] = "builtin") -> pd.DataFrame:
    """The stature table: the built-in one or a CSV (columns ``sex, age_group, age,
    stature_mean_m, stature_sd_m``).

    Raises
    ------
    SpecError
        A missing file or column, a value that is not a plausible stature (m).

    Examples
    --------
    >>> stature_table().groupby("sex")["stature_mean_m"].mean().round(3).to_dict()
    {'F': 1.615, 'M': 1.752}
    """
    if str(source) == "builtin":
        tab = pd.DataFrame(list(BUILTIN_STATURE), columns=list(_TABLE_COLUMNS))
    else:
        path = Path(source)
        if not path.is_file():
            raise SpecError(f"population table {path} does not exist (expected a CSV with "
                            f"columns {list(_TABLE_COLUMNS)}, or 'builtin')")
        tab = pd.read_csv(path)
        miss = [c for c in _TABLE_COLUMNS if c not in tab.columns]
        if miss:
            raise SpecError(f"population table {path} lacks column(s) {miss}; expected "
                            f"{list(_TABLE_COLUMNS)}, found {list(tab.columns)}")
        tab = tab[list(_TABLE_COLUMNS)].copy()
        tab["sex"] = tab["sex"].astype(str)
        tab["age_group"] = tab["age_group"].astype(str)
    mean = tab["stature_mean_m"].to_numpy(dtype=float)
    sd = tab["stature_sd_m"].to_numpy(dtype=float)
    if not (np.all((mean > 0.5) & (mean < 2.5)) and np.all((sd > 0) & (sd < 0.3))):
        raise SpecError(f"population table {source}: stature means must be 0.5-2.5 m and "
                        "SDs 0-0.3 m (metres, not cm?)")
    return tab


def percentile_population(table: pd.DataFrame, *, sexes: Sequence[str] | None = None,
                          age_groups: Sequence[str] | None = None,
                          percentiles: Sequence[float] = (5, 50, 95)) -> pd.DataFrame:
    """One person per (sex, age group, percentile): stature, age, body mass.

    Parameters
    ----------
    table : DataFrame
        From :func:`stature_table`.
    sexes, age_groups : sequence of str, optional
        Default: all of the table's.
    percentiles : sequence of float
        Stature percentiles, strictly between 0 and 100.

    Returns
    -------
    DataFrame
        Columns ``person, sex, age_group, age, percentile, stature_m,
        body_mass_kg`` (body mass at BMI 24:
        :func:`~motionreg.analysis.backload.default_body_mass`).

    Examples
    --------
    >>> pop = percentile_population(stature_table(), sexes=["M"], age_groups=["20-39"],
    ...                             percentiles=[50, 95])
    >>> pop[["sex", "percentile", "stature_m"]].round(3).values.tolist()
    [['M', 50.0, 1.764], ['M', 95.0, 1.887]]
    """
    out = []
    known_s = list(pd.unique(table["sex"]))
    known_a = list(pd.unique(table["age_group"]))
    for what, want, known in (("sex", sexes, known_s), ("age group", age_groups, known_a)):
        bad = [w for w in (want or []) if w not in known]
        if bad:
            raise SpecError(f"population {what}(s) {bad} are not in the stature table; it "
                            f"has {known}")
    ps = [float(p) for p in percentiles]
    if not ps or not all(0 < p < 100 for p in ps):
        raise SpecError(f"percentiles must be numbers strictly between 0 and 100, got "
                        f"{list(percentiles)}")
    for s in (sexes or known_s):
        for a in (age_groups or known_a):
            row = table[(table["sex"] == s) & (table["age_group"] == a)]
            if row.empty:
                raise SpecError(f"the stature table has no row for sex {s!r}, age group {a!r}")
            r = row.iloc[0]
            for p in ps:
                st = float(r["stature_mean_m"] + r["stature_sd_m"] * stats.norm.ppf(p / 100))
                out.append({"sex": s, "age_group": a, "age": float(r["age"]),
                            "percentile": p, "stature_m": st})
    pop = pd.DataFrame(out)
    pop["body_mass_kg"] = default_body_mass(pop["stature_m"].to_numpy())
    pop.insert(0, "person", np.arange(len(pop)))
    return pop
