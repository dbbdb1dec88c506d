"""``python -m planner show`` draws a map's LRCG; bad input is one line and exit code 2."""
from __future__ import annotations

import cv2

from planner.cli import main
from planner.maps.mapgen import bundled_map_path


def test_show_writes_a_picture(tmp_path, capsys):
    out = tmp_path / "lrcg.png"
    assert main(["show", str(bundled_map_path("scenario1")), "--out", str(out), "--refine-all", "3"]) == 0
    image = cv2.imread(str(out))
    assert image is not None and image.shape[0] >= 300
    assert "edges refined into 3" in capsys.readouterr().out


def test_show_of_a_missing_map_is_a_clear_error(tmp_path, capsys):
    assert main(["show", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "nope.yaml" in err and "Traceback" not in err
    assert not (tmp_path / "x.png").exists()
