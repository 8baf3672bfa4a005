"""Figures of docs/analysis.md: the joint-angle conventions (a sagittal sketch) and
the viewer with its curve panel (a headless Chromium screenshot, when chromium is on
PATH).

    python examples/analysis_figures.py [OUT_DIR]    # default docs/figures
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Arc


def _unit(deg: float) -> np.ndarray:
    """Unit vector in the sagittal plane (Y forward, Z up) at ``deg`` from +Z toward +Y."""
    t = np.radians(deg)
    return np.array([np.sin(t), np.cos(t)])


def conventions(path: Path) -> None:
    fig = Figure(figsize=(7.5, 6), dpi=110)
    ax = fig.add_subplot(111)
    l5 = np.array([0.0, 1.0])
    trunk, hip_thigh, knee, elev, elbow, neck = 40.0, 75.0, 35.0, 60.0, 50.0, 20.0
    c7 = l5 + 0.5 * _unit(trunk)
    tr = c7 + 0.15 * _unit(trunk + neck)
    # thigh: from -T (180 + trunk) rotated back by the hip flexion
    thigh_dir = _unit(180 + trunk - hip_thigh)
    kn = l5 + 0.45 * thigh_dir
    an = kn + 0.42 * _unit(180 + trunk - hip_thigh + knee)
    ball = an + 0.15 * _unit(180 + trunk - hip_thigh + knee - 90 - 20)
    el = c7 + 0.3 * _unit(180 + trunk - elev)
    wr = el + 0.27 * _unit(180 + trunk - elev - elbow)
    pts = {"L5S1": l5, "C7T1": c7, "TRAGION": tr, "KNEE": kn, "ANKLE": an, "BALL": ball,
           "SHOULDER/ELBOW": el, "WRIST": wr}
    for a, b in [(l5, c7), (c7, tr), (l5, kn), (kn, an), (an, ball), (c7, el), (el, wr)]:
        ax.plot(*zip(a, b, strict=True), "-", color="#1f77b4", lw=3)
    for name, p in pts.items():
        ax.plot(*p, "o", color="#1f77b4")
        ax.annotate(name, p, textcoords="offset points", xytext=(6, -10), fontsize=7,
                    color="#555")

    def arc(center: np.ndarray, r: float, a_from: float, a_to: float, label: str,
            color: str = "#d62728") -> None:
        # angles given as sagittal "from +Z toward +Y"; matplotlib counts from +X (here Y)
        m0, m1 = 90 - a_from, 90 - a_to
        ax.add_patch(Arc(tuple(center), 2 * r, 2 * r, angle=0, theta1=min(m0, m1),
                         theta2=max(m0, m1), color=color, lw=1.5))
        mid = center + 1.25 * r * _unit(0.5 * (a_from + a_to))
        ax.text(*mid, label, fontsize=8, color=color, ha="center", va="center")

    ax.plot(*zip(l5, l5 + np.array([0.0, 0.35]), strict=True), ":", color="#888")
    arc(l5, 0.18, 0, trunk, "trunk_flexion")
    ax.plot(*zip(l5, l5 - 0.3 * _unit(trunk), strict=True), ":", color="#888")
    arc(l5, 0.12, 180 + trunk, 180 + trunk - hip_thigh, "hip_flexion\n(trunk-thigh)",
        "#2ca02c")
    ax.plot(*zip(kn, kn + 0.2 * thigh_dir, strict=True), ":", color="#888")
    arc(kn, 0.1, 180 + trunk - hip_thigh, 180 + trunk - hip_thigh + knee, "knee_flexion",
        "#9467bd")
    ax.plot(*zip(c7, c7 - 0.3 * _unit(trunk), strict=True), ":", color="#888")
    arc(c7, 0.1, 180 + trunk, 180 + trunk - elev, "shoulder_elevation\n(from -T)", "#ff7f0e")
    arc(el, 0.08, 180 + trunk - elev, 180 + trunk - elev - elbow, "elbow_flexion", "#8c564b")
    ax.plot(*zip(c7, c7 + 0.2 * _unit(trunk), strict=True), ":", color="#888")
    arc(c7, 0.07, trunk, trunk + neck, "neck_flexion", "#e377c2")
    ax.text(an[0] + 0.05, an[1] - 0.05, "ankle_dorsiflexion =\n90 - angle(shank, ankle->ball)",
            fontsize=7, color="#17becf")
    ax.set_aspect("equal")
    ax.set_xlabel("Y forward (m)")
    ax.set_ylabel("Z up (m)")
    ax.set_title("Joint-angle conventions (sagittal view, right side; T = L5S1 -> C7T1)",
                 fontsize=9)
    ax.grid(alpha=0.2)
    fig.tight_layout()
    fig.savefig(path)


def viewer_shot(path: Path) -> bool:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        return False
    from motionreg.analysis.report import analyze
    from motionreg.model import MotionModel
    from motionreg.synth import make_box_lifts

    ds = make_box_lifts(n_subjects=6, n_targets=4, seed=1, progress=False)
    model = MotionModel("box-lift-23").fit(ds, progress=False)
    (lift,) = model.predict(stature_m=1.62, phase="to_shelf", box_width_m=0.3,
                            anchor=(0, 0, 0), start=(0.25, 0.35, 0.3),
                            target=(0.2, 0.5, 1.3))
    with tempfile.TemporaryDirectory() as tmp:
        out = analyze(lift, Path(tmp) / "rep", load_kg=8.0, title="predicted lift, 8 kg box",
                      exports=False)
        subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu",
                        "--hide-scrollbars", f"--user-data-dir={tmp}/profile",
                        "--window-size=900,620", f"--screenshot={path}",
                        out["viewer"].resolve().as_uri() + "#t=0.45&paused&hover=RGRIP"],
                       check=True, capture_output=True, timeout=120)
    return True


def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "docs/figures")
    out.mkdir(exist_ok=True)
    conventions(out / "analysis_angles.png")
    print(f"wrote {out / 'analysis_angles.png'}")
    if viewer_shot(out / "viewer_analysis.png"):
        print(f"wrote {out / 'viewer_analysis.png'}")


if __name__ == "__main__":
    main()
