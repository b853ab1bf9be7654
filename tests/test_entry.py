"""bench entry / bench entry verify: an entry folder holds what a re-run needs, and the re-run lands inside the
stated intervals (bench.studies.entry, docs/entries.md)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench.cli import main
from bench.errors import InputError
from bench.studies.entry import pack_entry, verify_entry
from bench.controllers.policy import file_sha256, save_npz


@pytest.fixture(scope="module")
def entry(tmp_path_factory):
    d = tmp_path_factory.mktemp("entry")
    src = d / "src"
    src.mkdir()
    rng = np.random.default_rng(0)
    save_npz(src / "p.npz", [rng.normal(0, 0.2, (2, 9))], [np.array([0.4, 0.0])], [10.0, 3.6],
             obs_scale=[5, 5, 1, 1, 1.5, 0.5, 0.2, 1.5, 0.1])
    (src / "p.toml").write_text('controller = "policy"\n\n[gains]\nfile = "p.npz"\n\n[tune]\nmethod = "by hand"\n')
    path = pack_entry("policy", d / "out", src / "p.toml", suites=["remus"], cases=["transit"], replicates=2,
                      workers=1, progress=False)
    return d, path


def test_the_folder_holds_what_a_rerun_needs(entry):
    d, path = entry
    e = json.loads(path.read_text())
    out = path.parent
    assert e["entry"] == "policy" and e["information"]["model"] == "none"
    assert e["gains"]["tune"] == {"method": "by hand"}
    pol = e["gains"]["files"]["file"]
    assert pol["file"] == "p.npz" and pol["sha256"] == file_sha256(out / "p.npz") == file_sha256(d / "src" / "p.npz")
    assert 'file = "p.npz"' in (out / "p.toml").read_text()  # the copy names the copy
    s = e["suites"]["remus"]
    assert s["replicates"] == 2 and s["cases"] == ["transit"] and s["seed"] == e["suites"]["remus"]["seed"]
    sc = s["scores"]["transit"]
    assert sc["n"] == 2 * len(s["disturbances"]) and sc["lo"] <= sc["mean"] <= sc["hi"]
    assert e["machine"]["versions"] and e["leaderboard"]["id"] == "leaderboard"


def test_verify_reruns_inside_and_says_when_outside(entry, capsys):
    d, path = entry
    ok, rows, notes = verify_entry(path.parent, workers=1, progress=False, scratch=d)
    assert ok and rows and all(r["found"] == pytest.approx(r["stated"], abs=1e-12) for r in rows)
    e = json.loads(path.read_text())
    sc = e["suites"]["remus"]["scores"]["transit"]
    sc["lo"], sc["hi"] = sc["mean"] + 0.5, sc["mean"] + 1.0  # an interval the re-run cannot meet
    bad = d / "bad"
    bad.mkdir()
    for f in path.parent.iterdir():
        if f.is_file():
            (bad / f.name).write_bytes(f.read_bytes())
    (bad / "entry.json").write_text(json.dumps(e))
    assert main(["entry", "verify", str(bad), "-q", "--workers", "1"]) == 1
    assert "OUTSIDE" in capsys.readouterr().out


def test_a_changed_policy_file_is_refused_before_running(entry, tmp_path):
    _, path = entry
    for f in path.parent.iterdir():
        if f.is_file():
            (tmp_path / f.name).write_bytes(f.read_bytes())
    (tmp_path / "p.npz").write_bytes((tmp_path / "p.npz").read_bytes() + b"x")
    with pytest.raises(InputError, match="p.npz missing or its SHA-256 differs"):
        verify_entry(tmp_path, progress=False)


def test_bad_input_is_one_line_and_status_2(tmp_path, capsys):
    assert main(["entry", "verify", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "entry.json missing" in err and err.count("\n") == 1
    assert main(["entry", "verify"]) == 2
    with pytest.raises(InputError, match="expected a whole number >= 2"):
        pack_entry("policy", tmp_path / "x", replicates=1)


def test_a_missing_policy_file_is_refused_before_writing(tmp_path):
    (tmp_path / "g.toml").write_text('controller = "policy"\n[gains]\nfile = "gone.npz"\n')
    with pytest.raises(InputError, match="gone.npz") as err:
        pack_entry("policy", tmp_path / "out", tmp_path / "g.toml", suites=["remus"], cases=["transit"],
                   replicates=2, progress=False)
    assert "\n" not in str(err.value) and not (tmp_path / "out").exists()
