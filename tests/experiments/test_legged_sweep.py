"""The legged sweep: runs on a pool equal runs done by hand; its diagnosis and table."""

import csv

import numpy as np
import pytest

from experiments import legged_leg_failure, legged_sweep

SMALL = ["--generations-before", "3", "--generations-after", "2", "--trials", "150"]


def _columns(path, drop=("wall_s",)):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return [{k: v for k, v in r.items() if k not in drop} for r in rows]


def test_a_sweep_on_two_workers_equals_the_runs_by_hand(tmp_path):
    out = tmp_path / "sweep"
    assert legged_sweep.main(["--out", str(out), "--seeds", "0-1", "--jobs", "2",
                              *SMALL]) == 0
    for seed in (0, 1):
        by_hand = tmp_path / f"seed{seed}"
        legged_leg_failure.main(["--seed", str(seed), "--preset", "selective", "--out",
                                 str(by_hand), "--quiet", *SMALL])
        assert _columns(out / "selective" / f"seed{seed}" / "metrics.csv") == \
            _columns(by_hand / "metrics.csv")
    assert "| selective | 2 |" in (out / "sweep.md").read_text()
    assert (out / "sweep.png").stat().st_size > 0
    (out / "sweep.md").unlink()  # --table rebuilds it from the runs' files alone
    assert legged_sweep.main(["--out", str(out), "--seeds", "0-1", "--table", "selective"]) == 0
    assert "| selective | 2 |" in (out / "sweep.md").read_text()
    with pytest.raises(SystemExit):
        legged_sweep.main(["--out", str(out), "--seeds", "0-2", "--table", "selective"])
    rows = _columns(out / "sweep.csv", drop=())
    assert len(rows) == 2 and {r["meets_bar"] for r in rows} <= {"0", "1"}
    # the optimal policy of the last action set (a kept Q-table saves it)
    assert all(np.isfinite(float(r["policy_5"])) and float(r["policy_5"]) > 0 for r in rows)


def test_a_run_without_a_kept_table_tabulates_without_the_optimal_policy(tmp_path):
    out = tmp_path / "sweep"  # paper: keep_q off, so the checkpoint holds no action set
    assert legged_sweep.main(["--out", str(out), "--presets", "paper", "--seeds", "0",
                              "--jobs", "1", *SMALL]) == 0
    (row,) = _columns(out / "sweep.csv", drop=())
    assert row["policy_5"] == "nan" and row["policy_drift_5"] == "nan"
    assert np.isfinite(float(row["ratio_4_5"]))


def test_diagnosis_and_planting_add_columns_but_change_no_learning(tmp_path):
    plain, diag = tmp_path / "plain", tmp_path / "diag"
    legged_sweep.main(["--out", str(plain), "--seeds", "2", "--jobs", "1", *SMALL])
    legged_sweep.main(["--out", str(diag), "--seeds", "2", "--jobs", "1", "--diagnose", "2",
                       *SMALL])
    a = _columns(plain / "selective" / "seed2" / "metrics.csv")
    b = _columns(diag / "selective" / "seed2" / "metrics.csv",
                 drop=("wall_s", "ceiling_ratio", "family_copies", "family_uses"))
    assert a == b
    rows = _columns(diag / "selective" / "seed2" / "metrics.csv")
    ceilings = {int(r["generation"]): r["ceiling_ratio"] for r in rows}
    assert ceilings[1] == "" and {2, 3, 4, 5} <= {g for g, c in ceilings.items() if c}
    # the ceiling bounds what the greedy trial walked (both over the same bound)
    for r in rows:
        if r["ceiling_ratio"]:
            ratio = float(r["distance_per_step"]) / float(r["optimal_distance_per_step"])
            assert ratio <= float(r["ceiling_ratio"]) + 1e-12
    planted = tmp_path / "planted"
    legged_sweep.main(["--out", str(planted), "--seeds", "2", "--jobs", "1", "--diagnose", "1",
                       "--plant", "4", *SMALL])
    first = _columns(planted / "selective" / "seed2" / "metrics.csv")[0]
    assert int(first["family_copies"]) >= 12  # 4 copies of each of the gait's 3 actions
    assert float(first["ceiling_ratio"]) > 0.95


def test_overrides_make_a_named_preset_and_bad_ones_are_refused(tmp_path, capsys):
    out = tmp_path / "o"
    legged_sweep.main(["--out", str(out), "--seeds", "0", "--jobs", "1", "--override",
                       "ga.mutation_prob=0.01", "--override", "ga.elite=5", "--tag", "x",
                       *SMALL])
    import json
    config = json.loads((out / "selective-x" / "seed0" / "config.json").read_text())
    assert config["ga"]["mutation_prob"] == 0.01 and config["ga"]["elite"] == 5
    assert config["preset"]["name"] == "selective+ga.mutation_prob=0.01+ga.elite=5"
    with pytest.raises(SystemExit):
        legged_sweep.main(["--out", str(out), "--override", "ga.elite=5"])  # no --tag
    assert "--override and --tag go together" in capsys.readouterr().err


def test_the_two_baselines_freeze_the_population_or_play_at_random(tmp_path):
    """ga.evolve=false keeps the first population (the same action set every generation);
    qdsega.temperature=inf makes every choice of the trials uniform (random play; Q (1) is
    still estimated off-policy and scores the actions)."""
    out = tmp_path / "b"
    legged_sweep.main(["--out", str(out), "--seeds", "0", "--jobs", "1", "--override",
                       "ga.evolve=false", "--tag", "fixed", *SMALL])
    legged_sweep.main(["--out", str(out), "--seeds", "0", "--jobs", "1", "--override",
                       "qdsega.temperature=inf", "--tag", "random", *SMALL])
    fixed = _columns(out / "selective-fixed" / "seed0" / "metrics.csv")
    assert len({r["n_actions"] for r in fixed}) == 1
    random_play = _columns(out / "selective-random" / "seed0" / "metrics.csv")
    assert len({r["n_actions"] for r in random_play}) > 1  # the GA still evolves
    import json
    config = json.loads((out / "selective-random" / "seed0" / "config.json").read_text())
    assert config["qdsega"]["temperature"] == float("inf")
    # at T = inf every Boltzmann weight is 1: the choice is uniform whatever Q says
    from qdsega.qlearning import boltzmann_choice
    rng = np.random.default_rng(0)
    row = np.array([0.0, -50.0, 3.0])
    picks = [boltzmann_choice(row, float("inf"), rng) for _ in range(3000)]
    assert abs(np.bincount(picks, minlength=3) / 3000 - 1 / 3).max() < 0.03


def test_planted_individuals_the_population_cannot_hold_are_refused_before_any_file(tmp_path):
    cfg = legged_leg_failure.LeggedExperimentConfig(generations_before=1, generations_after=0,
                                                   trials=10)
    run = legged_leg_failure.build_run(cfg, tmp_path / "p")
    run.planted = np.full((2, 12), 4)  # leg states are genes 0-3
    with pytest.raises(ValueError, match="planted individuals"):
        run.run(quiet=True)
    assert not (tmp_path / "p").exists()


def test_a_finished_run_of_other_settings_is_refused_not_reused(tmp_path, capsys):
    out = tmp_path / "s"
    legged_sweep.main(["--out", str(out), "--seeds", "0", "--jobs", "1", *SMALL])
    other = [*SMALL[:-1], "151"]  # another number of trials
    with pytest.raises(SystemExit):
        legged_sweep.main(["--out", str(out), "--seeds", "0", "--jobs", "1", *other])
    assert "holds a finished run of other settings" in capsys.readouterr().err


def test_a_second_sweep_into_one_out_adds_to_the_first_ones_files(tmp_path):
    """sweep.csv / sweep.md summarise every invocation's runs in --out: a second sweep (or
    --table) keeps an earlier one's rows as written, a run summarised again replaces its
    row, and a row whose run is gone is dropped."""
    out = tmp_path / "o"
    legged_sweep.main(["--out", str(out), "--seeds", "0", "--jobs", "1", *SMALL])
    first = _columns(out / "sweep.csv", drop=())
    legged_sweep.main(["--out", str(out), "--seeds", "0", "--jobs", "1", "--override",
                       "ga.elite=5", "--tag", "e5", *SMALL])
    rows = _columns(out / "sweep.csv", drop=())
    assert [(r["preset"], r["seed"]) for r in rows] == [("selective", "0"),
                                                         ("selective-e5", "0")]
    assert {k: v for k, v in rows[0].items() if k in first[0]} == first[0]  # as written
    table = (out / "sweep.md").read_text()
    assert "| selective | 1 |" in table and "| selective-e5 | 1 |" in table
    assert legged_sweep.main(["--out", str(out), "--seeds", "0", "--table", "selective"]) == 0
    again = _columns(out / "sweep.csv", drop=())
    assert [(r["preset"], r["seed"]) for r in again] == [("selective-e5", "0"),
                                                          ("selective", "0")]
    assert again[1] == first[0]  # summarised from its files again: the same row
    (out / "selective-e5" / "seed0" / "summary.json").unlink()  # no longer a finished run
    legged_sweep.main(["--out", str(out), "--seeds", "0", "--table", "selective"])
    assert [r["preset"] for r in _columns(out / "sweep.csv", drop=())] == ["selective"]
