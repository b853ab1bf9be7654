"""bench entry / bench entry verify: an entry folder holds what a re-run needs, and the re-run lands inside the
stated intervals (bench.studies.entry, docs/entries.md)."""

from __future__ import annotations

import io
import json
import os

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


LB = """
id = "lbentry"
suites = ["paper"]
controllers = ["smc", "smc@tuned", "backstepping"]
cases = ["offset-line"]
disturbances = ["none", "constant"]
replicates = 2
seed = 5
chunk_size = 4
bootstrap = 200
[variants]
"smc@tuned" = "reports/tune/smc-offset-line.toml"
[simulation]
duration = 10.0
[initial_state]
sigma = [0.2, 0.2, 0.1, 0.0, 0.0, 0.0]
[metrics]
ss_window = 4.0
"""


@pytest.fixture(scope="module")
def board(tmp_path_factory):
    """A small leaderboard (one suite, one case, 2 replicates) with a variant, a tuned entry (a gains dir of its
    own) and the example policy, ranked and its entries packed from its runs (`--entries`)."""
    d = tmp_path_factory.mktemp("board")
    (d / "lb.toml").write_text(LB)
    (d / "g" / "paper").mkdir(parents=True)
    (d / "g" / "paper" / "backstepping.toml").write_text('controller = "backstepping"\n[gains]\nk_e = 0.9\n'
                                                         '[tuning]\nbudget = 3\nbest_score = 0.2\n')
    return d


@pytest.fixture(scope="module")
def packed(board):
    import contextlib

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        args = ["leaderboard", str(board / "lb.toml"), "--out", str(board / "out"), "--reports-dir",
                str(board / "r"), "--gains-dir", str(board / "g"), "--controller", "policy", "--gains",
                "examples/policy/transit.toml", "--entries", str(board / "entries"), "--workers", "1"]
        assert main(args) == 0
    return board, err.getvalue()


def test_leaderboard_entries_score_as_the_page_and_reuse_its_runs(packed):
    """Invariant: every entry packed from the leaderboard's runs states the page's mean and interval for that law,
    pooled and per case; none of its runs is computed again; the folder holds no runs, only their scores."""
    from bench.studies.leaderboard import Entry, load_leaderboard, write_leaderboard
    from bench.studies.leaderboard_page import _fmt

    d, err = packed
    names = {"smc", "smc@tuned", "backstepping", "backstepping@tuned", "policy"}
    assert {p.name for p in (d / "entries").iterdir()} == names
    lb = load_leaderboard(d / "lb.toml", entries=[Entry("policy", "examples/policy/transit.toml")],
                          gains_dir=d / "g")
    _, tables = write_leaderboard(lb, {"paper": d / "out" / "lbentry-paper" / "runs.parquet"}, None)
    t = tables["paper"]
    page = (d / "r" / "leaderboard.md").read_text()
    for name in names:
        assert f"entry {name}: suite paper: 4 runs reused, 0 computed" in err
        e = json.loads((d / "entries" / name / "entry.json").read_text())
        sc = e["suites"]["paper"]["scores"]["offset-line"]  # one case: the case's score is the pooled one
        row = t.pooled.set_index("controller").loc[name]
        assert (sc["mean"], sc["lo"], sc["hi"]) == pytest.approx((row.score, row.score_lo, row.score_hi), abs=1e-12)
        case = t.by_case["offset-line"].set_index("controller").loc[name]
        assert (sc["lo"], sc["hi"]) == pytest.approx((case.score_lo, case.score_hi), abs=1e-12)
        fmt = _fmt(sc["mean"], sc["lo"], sc["hi"])  # the page's figures, in that law's rows
        assert sum(f"`{name}`" in ln and fmt in ln for ln in page.splitlines() if ln.startswith("| ")) == 2
        assert not (d / "entries" / name / "runs").exists() and sc["n"] == 4
        scores = (d / "entries" / name / "scores.csv").read_text().splitlines()
        assert len(scores) == 1 + 4 and scores[0] == "suite,case,disturbance,replicate,status,score"
    tuned = json.loads((d / "entries" / "backstepping@tuned" / "entry.json").read_text())
    g = tuned["suites"]["paper"]["gains"]
    assert g["file"] == "gains/paper/backstepping.toml" and g["tuning"]["budget"] == 3
    assert (d / "entries" / "backstepping@tuned" / g["file"]).is_file()
    assert "gains" not in json.loads((d / "entries" / "smc" / "entry.json").read_text())["suites"]["paper"]
    pol = json.loads((d / "entries" / "policy" / "entry.json").read_text())
    assert pol["gains"]["files"]["file"]["file"] == "transit.npz"
    assert (d / "entries" / "policy" / "transit.npz").is_file()
    assert "`policy`" in page  # beside the classical laws


def test_verify_a_packed_tuned_entry_reruns_it_bit_for_bit(packed):
    d, _ = packed
    folder = d / "entries" / "backstepping@tuned"
    ok, rows, notes = verify_entry(folder, workers=1, progress=False, scratch=d)
    assert ok and [r["case"] for r in rows] == ["offset-line"]
    assert rows[0]["found"] == rows[0]["stated"]
    assert "paper: 4 of 4 runs score exactly as packed" in notes
    assert not any("fingerprint" in n for n in notes)  # the copied tuned file gives the leaderboard's fingerprint
    e = json.loads((folder / "entry.json").read_text())
    gains = folder / e["suites"]["paper"]["gains"]["file"]
    gains.write_text(gains.read_text().replace("k_e = 0.9", "k_e = 0.8"))
    with pytest.raises(InputError, match="backstepping.toml missing or its SHA-256 differs"):
        verify_entry(folder, progress=False)


def test_an_entry_packed_again_from_its_own_runs_computes_nothing(entry, capsys):
    d, path = entry
    again = pack_entry("policy", d / "again", d / "src" / "p.toml", suites=["remus"], cases=["transit"],
                       replicates=2, workers=1, runs=path.parent / "runs", keep_runs=False)
    assert "entry policy: suite remus: 6 runs reused, 0 computed" in capsys.readouterr().err
    a, b = (json.loads(p.read_text())["suites"]["remus"] for p in (path, again))
    assert a["scores"] == b["scores"] and a["fingerprint"] == b["fingerprint"]
    assert not (d / "again" / "runs").exists()
    assert (d / "again" / "scores.csv").read_text() == (path.parent / "scores.csv").read_text()


def test_output_folders_are_checked_before_anything_runs(tmp_path, capsys):
    """A file in the way of --out, --reports-dir, --entries (bench leaderboard) or --out (bench entry): one line
    naming the option and the path, exit 2, nothing written (a file, not chmod: root writes anywhere)."""
    (tmp_path / "lb.toml").write_text(LB)
    (tmp_path / "file").write_text("x")
    base = ["leaderboard", str(tmp_path / "lb.toml"), "--out", str(tmp_path / "o"), "--reports-dir",
            str(tmp_path / "r"), "--entries", str(tmp_path / "e"), "-q"]
    for opt in ("--out", "--reports-dir", "--entries"):
        args = list(base)
        args[args.index(opt) + 1] = str(tmp_path / "file" / "sub")
        assert main(args) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"option '{opt}': found '{tmp_path / 'file' / 'sub'}'" in err
        assert "expected a folder that can be created" in err
    assert main(["entry", "smc", "--leaderboard", str(tmp_path / "lb.toml"), "--out", str(tmp_path / "file"),
                 "-q"]) == 2
    assert "option '--out': found" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "lb.toml"]  # nothing written


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_a_read_only_out_folder_is_refused(tmp_path, capsys):
    (tmp_path / "lb.toml").write_text(LB)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert main(["leaderboard", str(tmp_path / "lb.toml"), "--out", str(ro / "o"), "--reports-dir",
                     str(tmp_path / "r"), "-q"]) == 2
        assert "option '--out'" in capsys.readouterr().err and not (tmp_path / "r").exists()
    finally:
        ro.chmod(0o700)


def test_entries_need_two_replicates_and_a_tuned_entry_needs_its_file(tmp_path, capsys):
    (tmp_path / "lb.toml").write_text(LB)
    assert main(["leaderboard", str(tmp_path / "lb.toml"), "--entries", str(tmp_path / "e"), "--replicates", "1",
                 "--out", str(tmp_path / "o"), "-q"]) == 2
    assert "option '--entries': found it with --replicates 1" in capsys.readouterr().err
    assert main(["leaderboard", str(tmp_path / "lb.toml"), "--controller", "policy", "--controller", "lqi",
                 "--gains", "examples/policy/transit.toml", "--out", str(tmp_path / "o"), "-q"]) == 2
    assert "found 1 gains files with 2 --controller entries, expected one per --controller" in capsys.readouterr().err
    with pytest.raises(InputError, match=r"found 'los@tuned', expected an entry of leaderboard 'lbentry'"):
        pack_entry("los@tuned", tmp_path / "x", leaderboard=tmp_path / "lb.toml", gains_dir=tmp_path)
    assert not (tmp_path / "x").exists() and not (tmp_path / "o").exists()
