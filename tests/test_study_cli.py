"""`tubejax study roots`: the `--cases C.npz --json OUT.json` interface and its errors."""

import json

import numpy as np
import pytest

from tubejax.cli import main
from tubejax.study import save_cases
from tubejax.study._cases import concat

from test_study_certified import one_interval_case, three_root_case, two_interval_case


@pytest.fixture
def case_file(tmp_path):
    path = tmp_path / "hand.npz"
    save_cases(path, concat([one_interval_case(), two_interval_case(), three_root_case()]))
    return path


def test_cases_json_interface(case_file, tmp_path, capsys):
    out = tmp_path / "out.json"
    assert main(["study", "roots", "--cases", str(case_file), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert list(doc) == ["cases"] and len(doc["cases"]) == 3
    for case in doc["cases"]:
        assert list(case) == ["intervals"]
        for iv in case["intervals"]:
            assert list(iv) == ["t0", "t1", "stationary_points"]
    one, two, three = doc["cases"]
    assert [(round(iv["t0"], 12), round(iv["t1"], 12), iv["stationary_points"]) for iv in one["intervals"]] == [(0.35, 0.85, 1)]
    assert [iv["stationary_points"] for iv in two["intervals"]] == [1, 1]
    assert [iv["stationary_points"] for iv in three["intervals"]] == [3]
    assert "3 cases, 4 intervals" in capsys.readouterr().out


def test_detail_lists_every_function(case_file, tmp_path):
    out = tmp_path / "detail.json"
    assert main(["study", "roots", "--cases", str(case_file), "--json", str(out), "--detail"]) == 0
    iv = json.loads(out.read_text())["cases"][2]["intervals"][0]
    assert iv["front1"] == 3 and iv["front1_kinds"] == ["rise", "fall", "rise"]
    assert {"front2", "front3", "back1", "back2", "open0", "open1"} <= set(iv)


def test_bad_case_files(tmp_path, capsys):
    out = str(tmp_path / "o.json")
    assert main(["study", "roots", "--cases", str(tmp_path / "missing.npz"), "--json", out]) == 2
    assert "no such case file" in capsys.readouterr().err
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    assert main(["study", "roots", "--cases", str(empty), "--json", out]) == 1
    assert "empty file" in capsys.readouterr().err
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    assert main(["study", "roots", "--cases", str(junk), "--json", out]) == 1
    assert "not an .npz archive" in capsys.readouterr().err
    partial = tmp_path / "partial.npz"
    np.savez(partial, control=np.zeros((1, 3, 3)), origin=np.zeros((1, 3)))
    assert main(["study", "roots", "--cases", str(partial), "--json", out]) == 1
    assert "missing key(s) control_radius, direction" in capsys.readouterr().err
    nan = tmp_path / "nan.npz"
    c = one_interval_case()
    np.savez(nan, control=c.control, control_radius=c.control_radius, origin=np.full((1, 3), np.nan), direction=c.direction)
    assert main(["study", "roots", "--cases", str(nan), "--json", out]) == 1
    assert "origin of case 0 is not finite" in capsys.readouterr().err
    shape = tmp_path / "shape.npz"
    np.savez(shape, control=np.zeros((2, 3, 3)), control_radius=np.ones((2, 3)), origin=np.zeros((2, 3)), direction=np.ones((1, 3)))
    assert main(["study", "roots", "--cases", str(shape), "--json", out]) == 1
    assert "direction must have shape (2, 3)" in capsys.readouterr().err
    assert main(["study", "roots", "--cases", str(nan)]) == 2
    assert "needs --json" in capsys.readouterr().err


def test_study_mode_needs_an_output_folder(capsys):
    assert main(["study", "roots", "--count", "10"]) == 2
    assert "--out DIR" in capsys.readouterr().err
    assert main(["study", "roots", "--count", "10", "--out", "x", "--distribution", "bogus"]) == 2
    assert "unknown distribution(s) bogus" in capsys.readouterr().err
