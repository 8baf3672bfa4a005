"""The revised NIOSH lifting equation (Waters, Putz-Anderson, Garg and Fine 1993).

``RWL = LC x HM x VM x DM x AM x FM x CM`` and the lifting index
``LI = load / RWL``, as given in the *Applications Manual for the Revised
NIOSH Lifting Equation* (Waters, Putz-Anderson and Garg, NIOSH 1994, DHHS
(NIOSH) Publication 94-110; section 1.3, Tables 1-7):

=====================  =====================  ======================
term                   metric (cm, kg)        US customary (in, lb)
=====================  =====================  ======================
LC load constant       23 kg                  51 lb
HM horizontal          25 / H                 10 / H
VM vertical            1 - 0.003 |V - 75|     1 - 0.0075 |V - 30|
DM distance            0.82 + 4.5 / D         0.82 + 1.8 / D
AM asymmetry           1 - 0.0032 A           1 - 0.0032 A
FM frequency           Table 5                Table 5
CM coupling            Table 7                Table 7
=====================  =====================  ======================

The equation's domain, applied as the manual says (section 1.3):
H below 25 cm (10 in) counts as 25 (HM = 1); **H above 63 cm (25 in): HM = 0**.
**V above 175 cm (70 in): VM = 0**; V below 0 is an error. D below 25 cm
(10 in) counts as 25; **D above 175 cm (70 in): DM = 0**. **A above 135
degrees: AM = 0**. F below 0.2 lifts/min counts as 0.2; F between rows of
Table 5 is interpolated linearly (manual p. 7); **F beyond the last
non-zero entry of its column: FM = 0**. Each of the bold cases gives the
documented RWL of 0 and a :class:`NioshDomainWarning`, never a silent
number. FM's column uses V at the origin (p. 15); CM's uses V at the point
evaluated (Example 4's worksheet). Durations: ``"short"`` (up to 1 h),
``"moderate"`` (1 to 2 h), ``"long"`` (2 to 8 h), or hours; over 8 h is an
error (no limits are given).

``rounding="worksheet"`` reproduces the manual's worksheets: HM, VM, DM and
AM are read from its printed US Tables 1-4 when the value is a row of the
table and otherwise computed and rounded to two decimals (half up), as the
worked examples do (Table 1 prints .44 for H = 23 in, where 10/23 = 0.4348).
The default ``rounding=None`` uses the formulas unrounded, as the manual
recommends ("Each multiplier should be computed from the appropriate
formula", p. 7).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
import pandas as pd

from ..errors import PredictorError, UnknownMarkerError
from ..motion import Motion

__all__ = [
    "FREQUENCY_TABLE",
    "NioshDomainWarning",
    "NioshResult",
    "coupling_multiplier",
    "frequency_multiplier",
    "lift_geometry",
    "lifting_index",
    "motion_lifting_index",
    "multipliers",
]

Units = Literal["metric", "us"]


class NioshDomainWarning(UserWarning):
    """A lifting-equation input outside the equation's domain: its multiplier is 0.

    Examples
    --------
    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as w:
    ...     warnings.simplefilter("always")
    ...     (o, _) = lifting_index(10, h=(70, 25), v=(75, 75), d=25, frequency=0.2,
    ...                            duration="short", coupling="good")
    >>> o.HM, issubclass(w[0].category, NioshDomainWarning)  # H over 63 cm: multiplier 0
    (0.0, True)
    """


#: Table 5 of the manual: frequency (lifts/min) -> FM for work durations
#: (<= 1 h, <= 2 h, <= 8 h) x (V < 75 cm, V >= 75 cm).
FREQUENCY_TABLE: dict[float, tuple[float, float, float, float, float, float]] = {
    0.2: (1.00, 1.00, 0.95, 0.95, 0.85, 0.85),
    0.5: (0.97, 0.97, 0.92, 0.92, 0.81, 0.81),
    1: (0.94, 0.94, 0.88, 0.88, 0.75, 0.75),
    2: (0.91, 0.91, 0.84, 0.84, 0.65, 0.65),
    3: (0.88, 0.88, 0.79, 0.79, 0.55, 0.55),
    4: (0.84, 0.84, 0.72, 0.72, 0.45, 0.45),
    5: (0.80, 0.80, 0.60, 0.60, 0.35, 0.35),
    6: (0.75, 0.75, 0.50, 0.50, 0.27, 0.27),
    7: (0.70, 0.70, 0.42, 0.42, 0.22, 0.22),
    8: (0.60, 0.60, 0.35, 0.35, 0.18, 0.18),
    9: (0.52, 0.52, 0.30, 0.30, 0.00, 0.15),
    10: (0.45, 0.45, 0.26, 0.26, 0.00, 0.13),
    11: (0.41, 0.41, 0.00, 0.23, 0.00, 0.00),
    12: (0.37, 0.37, 0.00, 0.21, 0.00, 0.00),
    13: (0.00, 0.34, 0.00, 0.00, 0.00, 0.00),
    14: (0.00, 0.31, 0.00, 0.00, 0.00, 0.00),
    15: (0.00, 0.28, 0.00, 0.00, 0.00, 0.00),
}

# Table 7: coupling -> (V < 75 cm, V >= 75 cm)
_COUPLING = {"good": (1.00, 1.00), "fair": (0.95, 1.00), "poor": (0.90, 0.90)}

# The manual's printed US Tables 1-4 (value -> multiplier), for rounding="worksheet"
_US_TABLES: dict[str, dict[float, float]] = {
    "HM": {10: 1.00, 11: .91, 12: .83, 13: .77, 14: .71, 15: .67, 16: .63, 17: .59, 18: .56,
           19: .53, 20: .50, 21: .48, 22: .46, 23: .44, 24: .42, 25: .40},
    "VM": {0: .78, 5: .81, 10: .85, 15: .89, 20: .93, 25: .96, 30: 1.00, 35: .96, 40: .93,
           45: .89, 50: .85, 55: .81, 60: .78, 65: .74, 70: .70},
    "DM": {10: 1.00, 15: .94, 20: .91, 25: .89, 30: .88, 35: .87, 40: .87, 45: .86, 50: .86,
           55: .85, 60: .85, 70: .85},
    "AM": {0: 1.00, 15: .95, 30: .90, 45: .86, 60: .81, 75: .76, 90: .71, 105: .66, 120: .62,
           135: .57},
}

_CM_PER_IN = 2.54


def _duration_column(duration: str | float) -> int:
    if isinstance(duration, str):
        key = duration.strip().lower()
        cols = {"short": 0, "moderate": 1, "long": 2}
        if key not in cols:
            raise PredictorError(f"duration must be 'short' (<= 1 h), 'moderate' (<= 2 h), "
                                 f"'long' (<= 8 h) or hours, got {duration!r}")
        return cols[key]
    h = float(duration)
    if not (h > 0 and math.isfinite(h)):
        raise PredictorError(f"duration must be a positive number of hours, got {duration!r}")
    if h > 8:
        raise PredictorError(f"duration {h:g} h is over 8 h: the lifting equation gives no "
                             "limits for more than 8 hours of lifting (manual p. 14)")
    return 0 if h <= 1 else 1 if h <= 2 else 2


def frequency_multiplier(frequency: float, duration: str | float, v_origin_cm: float) -> float:
    """FM from Table 5, interpolated linearly between rows (lifts/min, duration, V cm).

    Frequencies below 0.2 lifts/min count as 0.2; beyond the column's last
    non-zero row FM is 0 with a :class:`NioshDomainWarning`.

    Examples
    --------
    >>> frequency_multiplier(2.4, "short", 80.0)    # between 2 (0.91) and 3 (0.88)
    0.898
    >>> frequency_multiplier(0.1, "long", 50.0)
    0.85
    """
    f = float(frequency)
    if not (f >= 0 and math.isfinite(f)):
        raise PredictorError(f"frequency must be a non-negative number of lifts/min, "
                             f"got {frequency!r}")
    col = 2 * _duration_column(duration) + (1 if v_origin_cm >= 75.0 else 0)
    rows = [(k, v[col]) for k, v in FREQUENCY_TABLE.items()]
    last = max(k for k, v in rows if v > 0)
    f = max(f, 0.2)
    if f > last:
        warnings.warn(f"lifting frequency {f:g} lifts/min is beyond the frequency table for "
                      f"this duration and height (last entry {last:g}): FM = 0, RWL = 0",
                      NioshDomainWarning, stacklevel=2)
        return 0.0
    ks = np.array([k for k, _ in rows if k <= last])
    vs = np.array([v for k, v in rows if k <= last])
    return round(float(np.interp(f, ks, vs)), 10)


def coupling_multiplier(coupling: str, v_cm: float) -> float:
    """CM from Table 7 ("good", "fair", "poor"; V in cm).

    Examples
    --------
    >>> coupling_multiplier("fair", 50.0), coupling_multiplier("fair", 80.0)
    (0.95, 1.0)
    """
    key = str(coupling).strip().lower()
    if key not in _COUPLING:
        raise PredictorError(f"coupling must be 'good', 'fair' or 'poor', got {coupling!r}")
    return _COUPLING[key][0 if v_cm < 75.0 else 1]


def _round2(x: float) -> float:
    return math.floor(x * 100.0 + 0.5 + 1e-9) / 100.0


def _table_or_round(name: str, x_us: float, value: float, rounding: str | None) -> float:
    if rounding is None or value == 0.0:
        return value
    table = _US_TABLES[name]
    for k, v in table.items():
        if abs(k - x_us) < 1e-9:
            return v
    return _round2(value)


def multipliers(h: float, v: float, d: float, a: float, *, units: Units = "metric",
                rounding: Literal["worksheet"] | None = None, where: str = ""
                ) -> dict[str, float]:
    """HM, VM, DM and AM (lengths in cm, or inches with ``units="us"``; A in degrees).

    Examples
    --------
    >>> m = multipliers(23, 15, 48, 0, units="us", rounding="worksheet")
    >>> m["HM"], m["VM"], m["DM"], m["AM"]
    (0.44, 0.89, 0.86, 1.0)
    """
    if units not in ("metric", "us"):
        raise PredictorError(f"units must be 'metric' or 'us', got {units!r}")
    for name, x in (("H", h), ("V", v), ("D", d), ("A", a)):
        if not math.isfinite(float(x)) or float(x) < 0:
            raise PredictorError(f"{name} must be a non-negative finite number, got {x!r}"
                                 f"{' at the ' + where if where else ''}")
    us = units == "us"
    k = 1.0 if us else _CM_PER_IN  # cm per unit of the formula's own lengths
    hmin, hmax, vmax, dmin, dmax = (10, 25, 70, 10, 70) if us else (25, 63, 175, 25, 175)
    unit = "in" if us else "cm"
    at = f" at the {where}" if where else ""

    def warn(msg: str) -> None:
        warnings.warn(msg + at, NioshDomainWarning, stacklevel=3)

    hh = max(float(h), hmin)
    if float(h) > hmax:
        warn(f"H = {h:g} {unit} is over {hmax} {unit}, beyond the equation's reach: HM = 0")
        hm = 0.0
    else:
        hm = (10.0 if us else 25.0) / hh
    if float(v) > vmax:
        warn(f"V = {v:g} {unit} is over {vmax} {unit}, above the reach of lifting: VM = 0")
        vm = 0.0
    else:
        vm = 1 - 0.0075 * abs(float(v) - 30) if us else 1 - 0.003 * abs(float(v) - 75)
    dd = max(float(d), dmin)
    if float(d) > dmax:
        warn(f"D = {d:g} {unit} is over {dmax} {unit}: DM = 0")
        dm = 0.0
    else:
        dm = 0.82 + (1.8 if us else 4.5) / dd
    if float(a) > 135:
        warn(f"A = {a:g} degrees is over 135 degrees: AM = 0")
        am = 0.0
    else:
        am = 1 - 0.0032 * float(a)
    del k
    to_us = 1.0 if us else 1.0 / _CM_PER_IN
    return {
        "HM": _table_or_round("HM", hh * to_us, hm, rounding),
        "VM": _table_or_round("VM", float(v) * to_us, vm, rounding),
        "DM": _table_or_round("DM", dd * to_us, dm, rounding),
        "AM": _table_or_round("AM", float(a), am, rounding),
    }


@dataclass(frozen=True)
class NioshResult:
    """RWL and LI at one end of a lift, with every multiplier and input.

    Examples
    --------
    >>> (o, d) = lifting_index(10, h=(25, 25), v=(75, 75), d=25, frequency=0.2,
    ...                        duration="short", coupling="good")
    >>> o.where, o.RWL, o.LI  # the ideal lift: RWL is the load constant, 23 kg
    ('origin', 23.0, 0.43)
    """

    where: str
    H: float
    V: float
    D: float
    A: float
    LC: float
    HM: float
    VM: float
    DM: float
    AM: float
    FM: float
    CM: float
    RWL: float
    LI: float
    units: str

    def to_dict(self) -> dict[str, float | str]:
        """A plain dict (a CSV row).

        Examples
        --------
        >>> (o, _) = lifting_index(10, h=(25, 25), v=(75, 75), d=25, frequency=0.2,
        ...                        duration="short", coupling="good")
        >>> o.to_dict()["RWL"], o.to_dict()["where"]
        (23.0, 'origin')
        """
        return asdict(self)


def lifting_index(load: float, *, h: tuple[float, float], v: tuple[float, float],
                  a: tuple[float, float] = (0.0, 0.0), d: float | None = None,
                  frequency: float, duration: str | float, coupling: str,
                  units: Units = "metric", rounding: Literal["worksheet"] | None = None
                  ) -> list[NioshResult]:
    """RWL and lifting index at the origin and the destination of one lift.

    Parameters
    ----------
    load : float
        Load weight (kg, or lb with ``units="us"``).
    h, v, a : pairs (origin, destination)
        Horizontal and vertical hand location (cm or in) and asymmetry (deg).
    d : float, optional
        Vertical travel (default ``|V_dest - V_origin|``).
    frequency : float
        Lifts per minute.
    duration : {"short", "moderate", "long"} or float hours
    coupling : {"good", "fair", "poor"}
    units : {"metric", "us"}
    rounding : {None, "worksheet"}

    Returns
    -------
    list of NioshResult
        Origin, then destination.

    Examples
    --------
    Example 1 of the Applications Manual (loading punch press stock):

    >>> o, dst = lifting_index(44, h=(23, 23), v=(15, 63), frequency=0.1, duration="short",
    ...                        coupling="fair", units="us", rounding="worksheet")
    >>> round(o.RWL, 1), round(o.LI, 1), round(dst.RWL, 1), round(dst.LI, 1)
    (16.3, 2.7, 14.5, 3.0)
    """
    us = units == "us"
    lf = float(load)
    if not (lf >= 0 and math.isfinite(lf)):
        raise PredictorError(f"load must be a non-negative weight, got {load!r}")
    dist = abs(float(v[1]) - float(v[0])) if d is None else float(d)
    to_cm = _CM_PER_IN if us else 1.0
    fm = frequency_multiplier(frequency, duration, float(v[0]) * to_cm)
    lc = 51.0 if us else 23.0
    out = []
    for i, where in enumerate(("origin", "destination")):
        m = multipliers(h[i], v[i], dist, a[i], units=units, rounding=rounding, where=where)
        cm = coupling_multiplier(coupling, float(v[i]) * to_cm)
        rwl = lc * m["HM"] * m["VM"] * m["DM"] * m["AM"] * fm * cm
        li = lf / rwl if rwl > 0 else math.inf
        out.append(NioshResult(where, float(h[i]), float(v[i]), dist, float(a[i]), lc,
                               m["HM"], m["VM"], m["DM"], m["AM"], fm, cm, rwl, li,
                               "lb, in" if us else "kg, cm"))
    return out


def lift_geometry(motion: Motion, frame: int, *, floor_z: float = 0.0,
                  up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> dict[str, float]:
    """H, V (cm) and A (deg) of the hands at one frame of a motion.

    H: horizontal distance from the midpoint of the ankles (LANKLE, RANKLE,
    standing in for the inner ankle bones) to the midpoint of the grips
    (LGRIP, RGRIP); V: height of the grips' midpoint above ``floor_z``; A:
    angle between the asymmetry line (ankles to grips, horizontal) and the
    mid-sagittal line, taken as the pelvis's forward direction (horizontal,
    normal to LHIP -> RHIP), in degrees 0 to 180.

    Examples
    --------
    >>> mk = ["LANKLE", "RANKLE", "LHIP", "RHIP", "LGRIP", "RGRIP"]
    >>> p = np.array([[-.1, 0, .08], [.1, 0, .08], [-.1, 0, .9], [.1, 0, .9],
    ...               [-.15, .4, .7], [.15, .4, .7]])
    >>> g = lift_geometry(Motion(p[None], mk, rate=1.0), 0)
    >>> round(g["H"], 6), round(g["V"], 6), round(g["A"], 6)
    (40.0, 70.0, 0.0)
    """
    from .angles import resolve

    need = ["LANKLE", "RANKLE", "LHIP", "RHIP", "LGRIP", "RGRIP"]
    names = {m: i for i, m in enumerate(motion.markers)}
    cols = {m: resolve(m, names) for m in need}
    missing = [m for m, i in cols.items() if i is None]
    if missing:
        raise UnknownMarkerError(f"the lifting equation's hand locations need {missing}; "
                                 f"the motion has {list(motion.markers)}")
    if not 0 <= frame < motion.n_frames:
        raise PredictorError(f"frame {frame} is out of range for {motion.n_frames} frames")
    u = np.asarray(up, dtype=float) / np.linalg.norm(up)
    p = {m: motion.positions[frame, int(i)] for m, i in cols.items() if i is not None}
    feet = 0.5 * (p["LANKLE"] + p["RANKLE"])
    hands = 0.5 * (p["LGRIP"] + p["RGRIP"])
    dv = hands - feet
    horiz = dv - np.dot(dv, u) * u
    lat = p["RHIP"] - p["LHIP"]
    fwd = np.cross(u, lat)
    fwd = fwd - np.dot(fwd, u) * u
    fwd /= np.linalg.norm(fwd)
    hn = float(np.linalg.norm(horiz))
    a = 0.0 if hn < 1e-9 else math.degrees(math.acos(np.clip(np.dot(horiz, fwd) / hn, -1, 1)))
    return {"H": 100.0 * hn, "V": 100.0 * (float(np.dot(hands, u)) - floor_z), "A": a}


def motion_lifting_index(motion: Motion, *, load_kg: float, frequency: float,
                         duration: str | float, coupling: str, origin_frame: int = 0,
                         destination_frame: int = -1, floor_z: float = 0.0,
                         rounding: Literal["worksheet"] | None = None) -> pd.DataFrame:
    """The lifting equation for a recorded or predicted lift, from its frames.

    H, V and A at ``origin_frame`` and ``destination_frame`` from
    :func:`lift_geometry`, D from the two V; frequency, duration and
    coupling from the user. Metric units.

    Returns
    -------
    DataFrame
        One row each for the origin and the destination: inputs (cm, deg),
        every multiplier, RWL (kg) and LI.

    Examples
    --------
    >>> mk = ["LANKLE", "RANKLE", "LHIP", "RHIP", "LGRIP", "RGRIP"]
    >>> a = np.array([[-.1, 0, .08], [.1, 0, .08], [-.1, 0, .9], [.1, 0, .9],
    ...               [-.15, .3, .3], [.15, .3, .3]])
    >>> b = a.copy(); b[4:, 2] = 1.2
    >>> r = motion_lifting_index(Motion(np.stack([a, b]), mk, rate=1.0), load_kg=10,
    ...                          frequency=1, duration="short", coupling="good")
    >>> r[["where", "H", "V", "RWL", "LI"]].round(2).values.tolist()
    [['origin', 30.0, 30.0, 13.56, 0.74], ['destination', 30.0, 120.0, 13.56, 0.74]]
    """
    n = motion.n_frames
    fo = origin_frame % n if origin_frame < 0 else origin_frame
    fd = destination_frame % n if destination_frame < 0 else destination_frame
    go = lift_geometry(motion, fo, floor_z=floor_z)
    gd = lift_geometry(motion, fd, floor_z=floor_z)
    if go["V"] < 0 or gd["V"] < 0:
        raise PredictorError(f"the hands are below the floor (V = {min(go['V'], gd['V']):.1f} cm "
                             f"with floor_z = {floor_z:g} m); is floor_z right?")
    res = lifting_index(load_kg, h=(go["H"], gd["H"]), v=(go["V"], gd["V"]),
                        a=(go["A"], gd["A"]), frequency=frequency, duration=duration,
                        coupling=coupling, rounding=rounding)
    df = pd.DataFrame([r.to_dict() for r in res])
    df.insert(1, "frame", [fo, fd])
    return df
