"""Small synthetic seated-reach data for model tests (independent of stretch pivot code).

Arms are built by forward kinematics from segment directions interpolated
(slerp with a minimum-jerk profile) between a rest posture and a reach
posture that depends on the subject and target; link lengths scale with
stature, so the data follows the model's assumptions only loosely.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from motionreg import Motion, MotionDataset

MARKERS = ["STRN", "SJC", "EJC", "WJC", "FTP"]


def _slerp(a: np.ndarray, b: np.ndarray, s: np.ndarray) -> np.ndarray:
    dot = np.clip((a * b).sum(-1), -1.0, 1.0)
    om = np.arccos(dot)[..., None]
    so = np.sin(om)
    s = s[:, None]
    small = so < 1e-9
    out = np.where(small, (1 - s) * a + s * b,
                   (np.sin((1 - s) * om) * a + np.sin(s * om) * b) / np.where(small, 1, so))
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def make_arm_reaches(n_subjects: int = 8, n_targets: int = 5, n_reps: int = 2, *,
                     rate: float = 50.0, seed: int = 0, noise: float = 0.0) -> MotionDataset:
    """Right-arm reaches: markers STRN, SJC, EJC, WJC, FTP; columns task, hand, target."""
    rng = np.random.default_rng(seed)
    statures = rng.uniform(1.5, 1.95, n_subjects)
    subjects = pd.DataFrame({
        "subject": [f"S{i:02d}" for i in range(n_subjects)],
        "stature_m": statures,
        "age": rng.integers(20, 60, n_subjects),
        "sex": rng.choice(["F", "M"], n_subjects),
    })
    targets = np.column_stack([rng.uniform(-0.1, 0.35, n_targets), rng.uniform(0.35, 0.6,
                               n_targets), rng.uniform(-0.25, 0.1, n_targets)])
    motions, rows = [], []
    for i, st in enumerate(statures):
        lens = np.array([0.11, 0.186, 0.146, 0.108]) * st * rng.normal(1, 0.02, 4)
        style = rng.normal(0, 0.15, 3)
        for k, tgt in enumerate(targets):
            for r in range(n_reps):
                dur = 0.7 + 0.6 * np.linalg.norm(tgt) * st / 1.7 + rng.normal(0, 0.05)
                n = max(8, round(dur * rate) + 1)
                s = np.linspace(0, 1, n)
                mj = 10 * s**3 - 15 * s**4 + 6 * s**5
                strn = np.zeros((n, 3)) + np.array([0.0, 0.0, 0.0])
                strn[:, 1] += 0.03 * mj * tgt[1] / 0.5 + rng.normal(0, 0.002)
                sjc = strn + lens[0] * _unit(np.array([1.0, -0.1, 0.15]))
                reach = tgt * st / 1.7 - sjc[-1]
                u_rest = np.array([[0.05, 0.1, -1.0], [0.0, 0.9, -0.3], [0.0, 1.0, -0.2]])
                d = _unit(reach)
                bend = _unit(np.cross(d, [0, 0, 1.0]) + style + rng.normal(0, 0.05, 3))
                u_end = np.stack([_unit(d + 0.35 * bend - 0.2 * np.array([0, 0, 1.0])),
                                  _unit(d - 0.25 * bend), d])
                u = np.stack([_slerp(np.repeat(u_rest[j][None], n, 0) / np.linalg.norm(
                    u_rest[j]), np.repeat(u_end[j][None], n, 0), np.clip(
                        mj * (1 + 0.1 * j) - 0.1 * j * s, 0, 1)) for j in range(3)], 1)
                ejc = sjc + lens[1] * u[:, 0]
                wjc = ejc + lens[2] * u[:, 1]
                ftp = wjc + lens[3] * u[:, 2]
                pos = np.stack([strn, sjc, ejc, wjc, ftp], 1)
                if noise:
                    pos = pos + rng.normal(0, noise, pos.shape)
                name = f"S{i:02d}_T{k}_R{r}"
                motions.append(Motion(pos, MARKERS, rate=rate, name=name))
                rows.append({"trial": name, "subject": f"S{i:02d}", "task": "forward",
                             "hand": "R", "target": f"T{k}", "repetition": r + 1})
    return MotionDataset(motions, pd.DataFrame(rows), subjects)
