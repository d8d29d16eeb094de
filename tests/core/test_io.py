"""Plain, atomic files: the CSV that grows a row a generation."""

import math

import numpy as np

from qdsega.io import CsvRows, csv_value, read_csv, write_csv


def test_rows_appended_one_at_a_time_write_the_file_of_all_rows(tmp_path):
    rows = [{"generation": g, "gain": g / 3, "phase": "before", "flag": np.int64(g % 2),
             "x": float("nan") if g == 2 else np.float32(g)} for g in range(1, 6)]
    write_csv(tmp_path / "whole.csv", rows)
    grown = CsvRows(tmp_path / "grown.csv", rows[:2])  # as a resumed run: rows read back
    for row in rows[2:]:
        grown.append(row)
        assert len(read_csv(tmp_path / "grown.csv")) == row["generation"]
    assert (tmp_path / "grown.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    # rows read back as text format as they were written
    again = CsvRows(tmp_path / "again.csv", read_csv(tmp_path / "whole.csv"))
    again.write()
    assert (tmp_path / "again.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    assert not list(tmp_path.glob("*.tmp"))
    # the bytes the files held before rows were formatted once (eca4c1e's write_csv)
    assert (tmp_path / "whole.csv").read_text().splitlines()[:3] == [
        "generation,gain,phase,flag,x", "1,0.3333333333333333,before,1,1.0",
        "2,0.6666666666666666,before,0,nan"]


def test_csv_values_read_back_as_written(tmp_path):
    row = {"preset": "centred", "seed": 12, "ratio": 0.1 + 0.2, "missing": float("nan")}
    write_csv(tmp_path / "a.csv", [row])
    back = {k: csv_value(v) for k, v in read_csv(tmp_path / "a.csv")[0].items()}
    assert back["preset"] == "centred" and back["seed"] == 12 and isinstance(back["seed"], int)
    assert back["ratio"] == 0.1 + 0.2  # the float's repr: bit for bit
    assert math.isnan(back["missing"])
