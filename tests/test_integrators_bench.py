"""``clebsch bench --only steppers --quick``: the JSON contract of the steppers section."""

import json

import pytest

import integrators
from integrators import METHODS
from plugin.cli import main

pytestmark = pytest.mark.skipif(integrators._native is None, reason="native module not built")


def test_bench_steppers_section(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--only", "steppers", "--quick", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert set(data["steppers"]) == set(METHODS)
    for row in data["steppers"].values():
        assert row["steps_per_s"] > 0 and row["batch_steps_per_s"] > 0
    rows = data["work_precision"]
    assert {r["method"] for r in rows} == set(METHODS) - {"mpmath"}  # mpmath is the reference
    for r in rows:
        assert set(r) >= {"method", "h", "wall_s", "traj_err", "drift"}
        assert set(r["drift"]) == {"f1", "f2", "f3", "f4"}
        if r["method"] in ("splitting", "splitting4"):
            assert r["drift"]["f1"] < 1e-12 and r["drift"]["f2"] < 1e-12
        if r["method"].startswith("p2"):
            assert r["drift"]["f2"] < 1e-12 and r["drift"]["f3"] < 1e-12
    printed = capsys.readouterr().out
    assert all(m in printed for m in METHODS) and "work-precision" in printed


def test_bench_refuses_an_unwritable_json_path(tmp_path, capsys):
    assert main(["bench", "--only", "steppers", "--quick", "--json",
                 str(tmp_path / "missing" / "b.json")]) == 2
    assert "--json" in capsys.readouterr().err
