"""Populations for design studies: stature percentiles by sex and age group, or given rows.

The built-in table (:data:`BUILTIN_STATURE`) gives, per sex and 10-year age
group, the mean and standard deviation of adult stature; a percentile is
``mean + sd * Phi^-1(p / 100)`` (stature is close to normal within a sex
and age group). It is derived from the published table
:data:`NHANES_2021_2023_HEIGHT_CM`: Fryar CD, Gu Q, Afful J, Carroll MD,
Ogden CL. *Anthropometric reference data for children and adults: United
States, August 2021-August 2023*. Vital Health Stat 3(50), NCHS, June 2025,
Table 7 ("Height in centimeters for adults age 20 and older ... by sex and
age"; public domain; doi:10.15620/cdc/174595). The mean is the published
weighted mean; the SD is ``(p95 - p5) / (2 * 1.6449)`` from the published 5th
and 95th percentiles (80 and older, whose 95th is not published:
``(p90 - p10) / (2 * 1.2816)``); the representative age is the group's
middle (85 for 80 and older). The normal model reproduces the published 5th,
50th and 95th percentiles within 1.3 cm (tested; the worst is the 5th of men
aged 20-29, 163.3 against the published 162.0 cm: stature is slightly skewed).
Replace it with the table of the workforce studied: a CSV with columns ``sex, age_group, age,
stature_mean_m, stature_sd_m`` (``table = "file.csv"`` in the study spec).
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

__all__ = ["BUILTIN_STATURE", "NHANES_2021_2023_HEIGHT_CM", "percentile_population",
           "stature_table"]

_NAN = float("nan")

#: Fryar et al. (2025), Table 7, as published (cm): sex, age group, examined people,
#: mean, standard error of the mean, then the 5th, 10th, 15th, 25th, 50th, 75th, 85th,
#: 90th and 95th percentiles (NaN: not published)
NHANES_2021_2023_HEIGHT_CM: tuple[tuple[str, str, int, float, float, tuple[float, ...]], ...] = (
    ("M", "20-29", 287, 176.3, 0.6,
     (162.0, 167.7, 169.3, 171.3, 176.1, 181.0, 184.7, 185.9, 188.1)),
    ("M", "30-39", 385, 176.1, 0.4,
     (163.6, 166.6, 168.0, 171.3, 176.4, 180.9, 183.4, 185.1, 187.1)),
    ("M", "40-49", 348, 176.4, 0.6,
     (162.3, 166.9, 169.5, 171.1, 176.2, 182.6, 185.0, 186.8, 189.9)),
    ("M", "50-59", 417, 174.3, 0.4,
     (163.0, 164.7, 167.2, 169.0, 174.5, 179.0, 181.3, 183.6, 185.6)),
    ("M", "60-69", 652, 174.7, 0.5,
     (161.8, 165.2, 167.0, 169.7, 175.0, 179.8, 182.5, 184.1, 186.6)),
    ("M", "70-79", 446, 172.4, 0.4,
     (159.5, 162.6, 164.6, 167.5, 172.7, 176.9, 179.8, 181.6, 184.1)),
    ("M", "80+", 155, 170.5, 0.7,
     (158.3, 160.1, 162.8, 166.1, 169.9, 175.0, 177.9, 179.3, _NAN)),
    ("F", "20-29", 357, 163.5, 0.4,
     (153.2, 155.1, 156.1, 158.4, 163.3, 168.2, 170.8, 171.9, 174.6)),
    ("F", "30-39", 511, 162.5, 0.4,
     (150.1, 152.8, 154.8, 158.2, 162.8, 167.4, 169.5, 170.8, 172.9)),
    ("F", "40-49", 444, 161.7, 0.3,
     (149.8, 152.3, 153.7, 157.2, 162.0, 166.3, 169.0, 170.4, 172.1)),
    ("F", "50-59", 507, 161.2, 0.3,
     (150.4, 152.6, 154.4, 156.4, 160.8, 166.2, 168.4, 170.4, 172.4)),
    ("F", "60-69", 816, 160.5, 0.3,
     (149.6, 151.6, 153.4, 155.6, 160.4, 165.1, 167.6, 169.4, 171.2)),
    ("F", "70-79", 496, 158.3, 0.4,
     (148.6, 150.7, 152.2, 154.4, 157.9, 162.3, 164.4, 166.2, 168.2)),
    ("F", "80+", 176, 156.8, 0.4,
     (143.7, 145.9, 149.6, 151.2, 156.9, 161.9, 164.6, 165.5, _NAN)),
)
#: the percentiles of :data:`NHANES_2021_2023_HEIGHT_CM`
NHANES_PERCENTILES = (5.0, 10.0, 15.0, 25.0, 50.0, 75.0, 85.0, 90.0, 95.0)


def _builtin() -> tuple[tuple[str, str, float, float, float], ...]:
    rows = []
    for sex, group, _n, mean, _se, pct in NHANES_2021_2023_HEIGHT_CM:
        p = dict(zip(NHANES_PERCENTILES, pct, strict=True))
        if np.isfinite(p[95.0]):
            sd = (p[95.0] - p[5.0]) / (2 * float(stats.norm.ppf(0.95)))
        else:
            sd = (p[90.0] - p[10.0]) / (2 * float(stats.norm.ppf(0.90)))
        age = 85.0 if group == "80+" else float(group.split("-")[0]) + 5.0
        rows.append((sex, group, age, round(mean / 100, 4), round(sd / 100, 5)))
    return tuple(rows)


#: sex, age group, representative age (years), stature mean and SD (m); see the module
BUILTIN_STATURE: tuple[tuple[str, str, float, float, float], ...] = _builtin()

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
    {'F': 1.606, 'M': 1.744}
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
    >>> pop = percentile_population(stature_table(), sexes=["M"], age_groups=["20-29"],
    ...                             percentiles=[50, 95])
    >>> pop[["sex", "percentile", "stature_m"]].round(3).values.tolist()
    [['M', 50.0, 1.763], ['M', 95.0, 1.894]]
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
