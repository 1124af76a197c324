"""`hnrn evaluate --table` on a tiny budget: CSV, Markdown and JSON, every cell filled."""

import csv
import json

import pytest

from tools.cli import main
from tools.table import markdown_table, paper_markdown, replace_block


@pytest.mark.parametrize("workers", [pytest.param("1"), pytest.param("2", marks=pytest.mark.slow)])
def test_table_tiny_budget(tmp_path, capsys, workers):
    """workers=2 goes through the spawn pool (slow: each worker imports numba and the world)."""
    doc = tmp_path / "results.md"
    doc.write_text("intro\n\n<!-- table:tiny -->\nold\n<!-- /table:tiny -->\n\nafter\n")
    rc = main(["evaluate", "--table", "--episodes", "1", "--seed", "0", "--methods", "orca-paper,orca-tuned",
               "--scenarios", "circle-2,random-4", "--out-dir", str(tmp_path), "--name", "tiny", "--json",
               "--workers", workers, "--doc", str(doc)])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    rows = out["rows"]
    assert [(r["method"], r["scenario"]) for r in rows] == [
        ("orca-paper", "circle-2"), ("orca-paper", "random-4"), ("orca-tuned", "circle-2"), ("orca-tuned", "random-4")]
    for r in rows:
        assert r["status"] == "ok" and r["episodes"] == 1
        for k in ("success_rate", "collision_rate", "timeout_rate", "time_spent_s", "path_length_m", "extra_time_s",
                  "mean_speed_mps", "extra_distance_m"):
            assert isinstance(r[k], float), (r["method"], r["scenario"], k)
        assert r["success_rate"] == 1.0  # ORCA solves these small crossings
    with (tmp_path / "tiny.csv").open() as f:
        csv_rows = list(csv.DictReader(f))
    assert len(csv_rows) == 4 and all(c["time_spent_s"] != "" for c in csv_rows)
    md = (tmp_path / "tiny.md").read_text()
    assert "n/a" not in md and "missing" not in md
    assert md.count("| orca-tuned |") == 10  # one row per metric block (8) + two time-ratio rows
    assert "Extra time per robot (s)" in md and "Average speed (m/s)" in md and "Extra distance per robot (m)" in md
    text = doc.read_text()
    assert "old" not in text and text.startswith("intro") and text.rstrip().endswith("after") and "orca-paper" in text


def test_table_missing_weights_is_one_clear_error(tmp_path, capsys):
    args = ["evaluate", "--table", "--episodes", "1", "--methods", "supervised,orca-tuned", "--scenarios", "circle-2",
            "--weights-dir", str(tmp_path), "--out-dir", str(tmp_path), "--workers", "1"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "supervised" in err and "hnrn train supervised" in err and "Traceback" not in err
    assert main(args + ["--allow-missing", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert {r["method"]: r["status"] for r in rows} == {"supervised": "missing", "orca-tuned": "ok"}


def test_markdown_layout_and_ratios():
    rows = [
        {"method": "orca-paper", "scenario": "circle-2", "status": "ok", "success_rate": 1.0, "success_rate_std": 0.0,
         "collision_rate": 0.0, "collision_rate_std": 0.0, "timeout_rate": 0.0, "timeout_rate_std": 0.0,
         "time_spent_s": 10.0, "time_spent_s_std": 1.0, "path_length_m": 9.9, "path_length_m_std": 0.1},
        {"method": "hnrn", "scenario": "circle-2", "status": "ok", "success_rate": 0.5, "success_rate_std": 0.5,
         "collision_rate": 0.5, "collision_rate_std": 0.5, "timeout_rate": 0.0, "timeout_rate_std": 0.0,
         "time_spent_s": 8.0, "time_spent_s_std": 0.0, "path_length_m": 9.0, "path_length_m_std": 0.0},
    ]
    md = markdown_table(rows, ["orca-paper", "hnrn"], ["circle-2"])
    assert "| Success rate | orca-paper | 1.000/0.000 |" in md
    assert "| | hnrn | 0.800 |" in md  # 8 s / 10 s
    assert "| Time spent (s) | orca-paper | 10.000/1.000 |" in md
    paper = paper_markdown()
    assert "0.941" in paper and "| | HNRN | 0.863 |" in paper  # 2.087 / 2.419


def test_replace_block_appends_when_absent(tmp_path):
    doc = tmp_path / "d.md"
    doc.write_text("# title\n")
    replace_block(doc, "x", "| a |")
    replace_block(doc, "x", "| b |")
    text = doc.read_text()
    assert text.count("<!-- table:x -->") == 1 and "| b |" in text and "| a |" not in text


@pytest.mark.parametrize("bad", [["--methods", "nope"], ["--scenarios", "nowhere-3"]])
def test_table_bad_names(tmp_path, capsys, bad):
    assert main(["evaluate", "--table", "--episodes", "1", "--out-dir", str(tmp_path), *bad]) == 2
    assert "unknown" in capsys.readouterr().err


def test_table_merge_keeps_other_methods(tmp_path, capsys):
    base = ["evaluate", "--table", "--episodes", "1", "--seed", "3", "--scenarios", "circle-2", "--out-dir", str(tmp_path),
            "--workers", "1", "--json"]
    assert main(base + ["--methods", "orca-paper,orca-tuned"]) == 0
    first = {r["method"]: r for r in json.loads(capsys.readouterr().out)["rows"]}
    assert main(base + ["--methods", "orca-tuned", "--merge"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["method"] for r in rows] == ["orca-paper", "orca-tuned"]
    assert rows[0]["success_rate"] == first["orca-paper"]["success_rate"] and rows[0]["episodes"] == 1
    meta = json.loads((tmp_path / "table2.meta.json").read_text())
    assert len(meta["runs"]) == 2
    assert main(base[:3] + ["2"] + base[4:] + ["--methods", "orca-tuned", "--merge"]) == 0  # other episodes: dropped
    assert [r["method"] for r in json.loads(capsys.readouterr().out)["rows"]] == ["orca-tuned"]


def test_comparison_shows_the_paper_success_against_both_of_ours():
    from tools.table import PAPER_OF, PAPER_SCENARIOS, comparison_markdown

    rows = [{"method": m, "scenario": s, "status": "ok", "success_rate": "0.25", "robot_success_rate": "0.875",
             "collision_rate": "0.01", "time_spent_s": "10"} for m, _ in PAPER_OF for s in PAPER_SCENARIOS]
    md = comparison_markdown(rows).splitlines()
    every = next(i for i, l in enumerate(md) if l.startswith("| Success rate (ours: every robot arrived)"))
    per_robot = next(i for i, l in enumerate(md) if l.startswith("| Success rate (ours: per robot)"))
    assert "0.941 / 0.250" in md[every + len(PAPER_OF) - 1]  # HNRN row, N=20
    assert "0.941 / 0.875" in md[per_robot + len(PAPER_OF) - 1]


def test_headline_block_gives_hnrn_against_orca_tuned_and_the_paper():
    from tools.table import headline_markdown

    rows = [{"method": "hnrn", "scenario": "circle-8", "success_rate": 1.0, "time_spent_s": 12.0},
            {"method": "orca-tuned", "scenario": "circle-8", "success_rate": 1.0, "time_spent_s": 10.0},
            {"method": "hnrn", "scenario": "random-32", "success_rate": 0.5, "time_spent_s": float("nan")},
            {"method": "orca-tuned", "scenario": "random-32", "success_rate": 0.9, "time_spent_s": 17.0}]
    md = headline_markdown(rows, 100, 0)
    assert "| circle-8 | 1.00 / 12.0 | 1.00 / 10.0 | 1.20 | 1.00, 0.75 |" in md  # paper: 6.242 / 8.354
    assert "| random-32 | 0.50 / n/a | 0.90 / 17.0 | n/a | 0.84, 0.65 |" in md
    assert "circle-2" not in md  # scenarios without both rows are left out
