"""legged_references end to end on a small search: the table, the return's optimum, and
refusals that write nothing."""

import pytest

from experiments import legged_references as exp
from qdsega.io import read_csv, read_json
from qdsega.tasks.legged.physics import LeggedPhysics
from qdsega.tasks.legged.presets import PRESETS

SMALL = ["--override", "physics.reference_search_physics=8",
         "--override", "physics.reference_search_continuous=2",
         "--override", "physics.reference_climb_iterations=1",
         "--override", "physics.reference_climb_continuous=2"]


def test_the_table_holds_each_bodys_reference_and_the_returns_optimum(tmp_path, capsys,
                                                                      monkeypatch):
    out = tmp_path / "refs"
    assert exp.main(["--bodies", "1,3", *SMALL, "--return-optimum", "--out", str(out)]) == 0
    assert "[1/1] legs 1,3 broken:" in capsys.readouterr().err  # progress, a line a body
    (row,) = read_csv(out / "references.csv")
    table = read_json(out / "references.json")
    assert row["broken_legs"] == "1,3" and table["gamma"] == 0.9
    assert table["physics"]["reference_climb_iterations"] == 1
    assert table["preset"].startswith("paper+physics.")
    (body,) = table["bodies"]
    assert body["broken_legs"] == [1, 3] and len(body["period"]) == 12
    assert row["read_back"] == "0"  # measured: nothing was stored
    # a second table on this machine reads the reference back, and says so
    assert exp.main(["--bodies", "1,3", *SMALL, "--out", str(tmp_path / "again")]) == 0
    (again,) = read_csv(tmp_path / "again" / "references.csv")
    assert again["read_back"] == "1" and again["distance_per_step"] == row["distance_per_step"]
    # the row is the measurement the runs divide by: measured again from nothing (not from
    # the process's memo), the same settings give the same number
    import dataclasses

    import qdsega.tasks.legged.physics as physics_module
    from qdsega.tasks.legged.reference import REFERENCES_DIR_ENV

    monkeypatch.setattr(physics_module, "_REFERENCES", {})
    monkeypatch.setenv(REFERENCES_DIR_ENV, str(tmp_path / "nothing stored"))  # nor on disk
    physics = dataclasses.replace(
        PRESETS["paper"].physics, reference_search_physics=8, reference_search_continuous=2,
        reference_climb_iterations=1, reference_climb_continuous=2)
    ref = LeggedPhysics(PRESETS["paper"].legged, (1, 3), physics,
                        evaluation_steps=30).reference()
    assert float(row["distance_per_step"]) == pytest.approx(ref["distance_per_step"],
                                                            rel=1e-12)
    assert float(row["minimal_bound"]) == pytest.approx(0.04)
    assert row["climb_from"] in ("search", "intact minimal optimum")
    # the return's optimum walks, and its return is what its score says
    best = body["return_optimum"]
    assert float(row["return_optimum_return"]) == pytest.approx(best["score"])
    assert float(row["return_optimum_distance_per_step"]) > 0
    assert float(row["reference_return"]) > 0


@pytest.mark.parametrize("argv, message", [
    (["--bodies", "13"], "no such leg 13"),
    (["--bodies", "1,3", "3,1"], "named twice"),
    (["--override", "physics.nope=1"], "nope"),
    (["--return-optimum", "--gamma", "1.5"], "--gamma must be in"),
    (["--gamma", "0.5"], "give both"),
])
def test_bad_input_is_refused_in_a_line_and_writes_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "refs"
    with pytest.raises(SystemExit) as err:
        exp.main([*argv, "--out", str(out)])
    assert err.value.code == 2
    line = capsys.readouterr().err.strip()
    assert message in line and "\n" not in line
    assert not out.exists()


@pytest.mark.parametrize("name", ["references.json", "references.csv"])
def test_a_table_is_not_overwritten(tmp_path, capsys, name):
    out = tmp_path / "refs"
    out.mkdir()
    (out / name).write_text("{}")
    with pytest.raises(SystemExit):
        exp.main(["--bodies", "none", "--out", str(out)])
    assert "holds a table of references already" in capsys.readouterr().err
    assert (out / name).read_text() == "{}" and len(list(out.iterdir())) == 1


def test_an_out_that_is_a_file_is_refused_before_measuring(tmp_path, capsys):
    out = tmp_path / "refs"
    out.write_text("x")
    with pytest.raises(SystemExit):
        exp.main(["--bodies", "none", "--out", str(out)])
    assert "is a file, not a directory" in capsys.readouterr().err
