"""``daft-bench``: one results format, no overwrite, one-line errors, every registered benchmark importable."""

import importlib
import json

import numpy as np
import pytest

from benchmarks.cli import BENCHMARKS, main, markdown_table
from data.output import OutputLock

from helpers import assert_refused


@pytest.mark.parametrize("module", sorted({module for names in BENCHMARKS.values() for module, _ in names.values()}))
def test_every_benchmark_has_the_protocol(module):
    bench = importlib.import_module(module)
    assert callable(bench.add_arguments) and callable(bench.run), module


def test_run_writes_results_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "stacking"
    argv = ["speed", "stacking", "--blocks", "2", "--steps", "2", "--frames", "2", "--out", str(out)]
    assert main(argv) == 0
    record = json.loads((out / "results.json").read_text())
    assert record["benchmark"] == "speed stacking" and record["settings"]["blocks"] == [2]
    assert [row["blocks"] for row in record["rows"]] == [2] and record["rows"][0]["transitions_per_s"] > 0
    before = (out / "results.json").read_text()
    assert main(argv) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert (out / "results.json").read_text() == before
    assert main(["table", str(out / "results.json")]) == 0
    assert "| scene | blocks |" in capsys.readouterr().out


def test_table_of_a_wrong_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["table", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not a daft-bench results file" in err


ARGV = ["speed", "stacking", "--blocks", "2", "--steps", "2", "--frames", "2"]


@pytest.mark.parametrize("argv, match", [
    (["speed", "nothing"], "invalid choice: 'nothing'"),
    ([*ARGV, "--threads", "0"], "--threads must be at least 1"),
    ([*ARGV, "--out", "{file}"], "is a file; give the folder for results.json"),
    ([*ARGV, "--stepz", "2"], "unrecognized arguments: --stepz"),
])
def test_bad_input_is_one_line(argv, match, tmp_path, capfd):
    file = tmp_path / "results.json"
    file.write_text("{}")
    assert_refused(main, [a.format(file=file) for a in argv], capfd, inputs=[file], match=match)


def test_a_folder_in_use_is_refused(tmp_path, capfd):
    with OutputLock(tmp_path / "results.json"):
        assert_refused(main, [*ARGV, "--out", str(tmp_path)], capfd, match="is being written by another run")


def test_markdown_table_fills_missing_cells():
    table = markdown_table([{"a": 1, "b": 0.123456}, {"a": 2, "c": None}])
    assert table.splitlines() == ["| a | b | c |", "|---|---|---|", "| 1 | 0.1235 | - |", "| 2 | - | - |"]


def test_landing_scores_the_moved_block_apart_from_the_others(tmp_path):
    from benchmarks.worldmodel_landing import landing_rows, predicted_after, transitions
    from data.datasets import GenerationSettings, generate_dataset

    settings = GenerationSettings("daft/Stacking-v0", {"max_steps": 4, "num_blocks": 2, "image_size": 16}, 3, 4, 0)
    steps = transitions(str(generate_dataset(settings, tmp_path / "stacking.h5", progress=False)))
    moved = steps["before"][np.arange(len(steps["targets"])), steps["targets"]]
    assert (steps["targets"] >= 0).all() and len(moved) >= 6
    rows = landing_rows("nochange", predicted_after(None, steps), steps)
    assert [row["blocks"] for row in rows] == [2] and rows[0]["transitions"] == len(moved)
    assert rows[0]["moved_x"] + rows[0]["moved_y"] > 0.5 and rows[0]["others"] < 0.1  # the pick moves one block
