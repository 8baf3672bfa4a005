# ruff: noqa: F811  (pytest fixtures imported from hostile_helpers and used as arguments)
"""Cases found by using the merged tool as a new user would (fresh clone, README
commands, wrong files): each was a traceback, a silent wrong result or a lost file."""

from __future__ import annotations

import contextlib
import io
import warnings
from pathlib import Path

import numpy as np
import pytest
from hostile_helpers import lift_dir, lift_model, one_error_line, run, unchanged  # noqa: F401

from motionreg import Motion, read_motion, write_motion
from motionreg.cli import main
from motionreg.errors import FileFormatError

POINT = ["--set", "stature_m=1.6", "--set", "phase=to_shelf", "--set", "box_width_m=0.3",
         "--anchor", "0", "0", "0", "--start", "0.25", "0.3", "0.9",
         "--target", "0.2", "0.5", "1.4"]

#: a three-joint figure 170 units tall (foot, hips, head): centimetres, unsaid as in BVH
BVH = """HIERARCHY
ROOT Hips
{
OFFSET 0 0 0
CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
JOINT Foot
{
OFFSET 0 -90 0
CHANNELS 3 Zrotation Xrotation Yrotation
End Site
{
OFFSET 0 0 10
}
}
JOINT Head
{
OFFSET 0 80 0
CHANNELS 3 Zrotation Xrotation Yrotation
End Site
{
OFFSET 0 10 0
}
}
}
MOTION
Frames: 2
Frame Time: 0.1
0 90 0 0 0 0 0 0 0 0 0 0
0 90 1 0 0 0 0 0 0 0 0 0
"""


def _refused(tmp_path: Path, *argv: str, match: str) -> None:
    with unchanged(tmp_path):
        code, err = run(*argv)
    assert code == 2, err
    assert match in one_error_line(err)


@pytest.mark.parametrize("name", ["c.txt", "fignoext"])
def test_plot_to_a_non_image_name_is_refused_before_loading(tmp_path: Path, name: str) -> None:
    """A traceback (ValueError from matplotlib) after loading the data, for all three plots;
    the inputs named here do not exist, so the refusal must come before any loading."""
    out = str(tmp_path / name)
    missing = str(tmp_path / "none")
    for argv in (("plot", "curves", missing, "-o", out),
                 ("plot", "beta", missing + ".model", "--param", "stature_m", "-o", out),
                 ("plot", "mean", missing + ".model", *POINT, "-o", out)):
        _refused(tmp_path, *argv, match="expected an image extension")


def test_plot_options_after_the_plot_type(lift_dir: Path, tmp_path: Path) -> None:
    """`plot curves -q DATA` was 'unrecognized arguments: -q'; --debug likewise."""
    out = tmp_path / "c.png"
    code, err = run("plot", "curves", "-q", "--debug", str(lift_dir), "--select", "target=1",
                    "-o", str(out))
    assert code == 0, err
    assert out.stat().st_size > 0


def test_evaluate_report_onto_a_file_is_refused_before_the_run(tmp_path: Path) -> None:
    """The whole evaluation ran, then FileExistsError (a traceback)."""
    report = tmp_path / "notes.md"
    report.write_text("mine")
    _refused(tmp_path, "evaluate", str(tmp_path / "no-such-data"), "--report", str(report),
             match="is a file; expected a folder")
    _refused(tmp_path, "evaluate", str(tmp_path / "no-such-data"), "--jobs", "0",
             match="--jobs")


def test_view_writes_html_only_under_an_html_name(tmp_path: Path) -> None:
    """`view a.trc -o v.png` wrote an HTML page named .png."""
    trc = tmp_path / "a.trc"
    write_motion(Motion(np.zeros((3, 2, 3)), ["A", "B"], rate=10.0), trc)
    _refused(tmp_path, "view", str(trc), "-o", str(tmp_path / "v.png"), match="HTML page")


def test_a_format_against_the_extension_is_refused(tmp_path: Path) -> None:
    """`predict --format c3d -o e7.trc` wrote a binary C3D named .trc."""
    m = Motion(np.zeros((3, 2, 3)), ["A", "B"], rate=10.0)
    with unchanged(tmp_path), pytest.raises(FileFormatError, match=r"name it \*\.c3d"):
        write_motion(m, tmp_path / "e7.trc", format="c3d")
    write_motion(m, tmp_path / "e7.csv", format="vicon")  # .csv is vicon's too
    assert read_motion(tmp_path / "e7.csv").n_frames == 3


def test_a_bvh_in_an_unknown_unit_is_refused_by_view_and_flagged_by_info(
        tmp_path: Path) -> None:
    """`view x.bvh` drew a 90 m figure silently, `info` said nothing; convert refused."""
    bvh = tmp_path / "x.bvh"
    bvh.write_text(BVH)
    for argv in (("view", str(bvh), "-o", str(tmp_path / "v.html")),
                 ("convert", str(bvh), str(tmp_path / "x.trc"))):
        _refused(tmp_path, *argv, match="--length-unit cm (1.70 m)")
    with contextlib.redirect_stdout(io.StringIO()) as shown:
        assert main(["info", str(bvh)]) == 0
    assert "warning" in shown.getvalue() and "not a person" in shown.getvalue()
    # a unit given that still makes no person: done as asked, with a warning
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, err = run("convert", str(bvh), str(tmp_path / "x.trc"), "--length-unit", "mm")
    assert code == 0 and "not a person" in err + " ".join(str(w.message) for w in caught)
    assert read_motion(tmp_path / "x.trc").n_frames == 2


def test_synth_never_replaces_a_dataset_it_did_not_write(tmp_path: Path) -> None:
    """synth silently replaced a folder of real recordings (subjects.csv, motions/)."""
    out = tmp_path / "mydata"
    (out / "motions").mkdir(parents=True)
    (out / "subjects.csv").write_text("subject,stature_m\nS1,1.7\n")
    (out / "motions" / "real_trial.c3d").write_bytes(b"precious")
    _refused(tmp_path, "synth", str(out), "--subjects", "1", "--targets", "1",
             match="did not write")
    code, err = run("-q", "synth", str(out), "--subjects", "1", "--targets", "1", "--force")
    assert code == 0, err
    assert not (out / "motions" / "real_trial.c3d").exists()
    # written by synth, the folder may be replaced by the next synth without --force
    code, err = run("-q", "synth", str(out), "--subjects", "1", "--targets", "2")
    assert code == 0, err


def test_earlier_predictions_in_the_output_folder_are_pointed_out(lift_model: Path,
                                                                  tmp_path: Path) -> None:
    """Three rows then one row into the same folder: the two earlier files stayed beside
    the new one, looking like results of the second run."""
    out = tmp_path / "rows_out"
    header = ("stature_m,phase,box_width_m,anchor_x,anchor_y,anchor_z,start_x,start_y,"
              "start_z,target_x,target_y,target_z\n")
    row = "1.6,to_shelf,0.3,0,0,0,0.25,0.3,0.9,0.2,0.5,1.4\n"
    rows3, rows1 = tmp_path / "r3.csv", tmp_path / "r1.csv"
    rows3.write_text(header + row * 3)
    rows1.write_text(header + row)
    code, err = run("predict", str(lift_model), "--rows", str(rows3), "-o", str(out))
    assert code == 0, err
    assert "earlier prediction" not in err
    code, err = run("predict", str(lift_model), "--rows", str(rows1), "-o", str(out))
    assert code == 0, err
    assert "2 file(s) of an earlier prediction" in err
    assert len(list(out.iterdir())) == 3  # nothing deleted
