"""The type x level matrix of a crossing sweep: the PNG, its rebuild from a JSON report, the Markdown tables."""

import json

import imageio.v3 as iio
import pytest

from sparsewalk.eval.matrix import matrix_markdown, matrix_path, plot_matrix, plot_matrix_from_json

TYPES = ["stepping_stones_low", "gaps"]


def fake_rows(types=TYPES, levels=range(10), skip=()):
    rows = []
    for i, t in enumerate(types):
        for lv in levels:
            if (t, lv) in skip:
                continue
            s = round(max(0.0, 1.0 - 0.1 * lv - 0.3 * i), 4)
            rows.append({"terrain": t, "level": lv, "robots": 100, "tiles": 4, "vx": 0.8, "success_rate": s,
                         "traversal_rate": round(min(1.0, s + 0.05), 4), "traversal_std": 0.1, "mev": 0.05})
    return rows


def check_png(path):
    assert path.exists() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = iio.imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    h, w = img.shape[:2]
    assert 150 <= h <= 1500 and 600 <= w <= 3000 and w > h  # two panels side by side
    return img


@pytest.mark.parametrize("skip", [(), (("gaps", 4),)], ids=["full", "missing_cell"])
def test_plot_matrix_writes_a_png(tmp_path, skip):
    rows = fake_rows(skip=skip)
    out = plot_matrix(rows, tmp_path / "sub" / "crossing_report_matrix.png", "runs/x/policy.pt")
    assert out == tmp_path / "sub" / "crossing_report_matrix.png"
    check_png(out)


def test_matrix_markdown_has_every_value_and_marks_missing_cells():
    md = matrix_markdown(fake_rows(skip=(("gaps", 4),)))
    assert "**Success rate**" in md and "**Traversal rate**" in md and "100 robots x 4 tiles" in md
    assert "| terrain | 0 | 1 | 2 | 3 | 4 | 5 | 6 | 7 | 8 | 9 |" in md
    assert "| stepping_stones_low | 1.00 | 0.90 | 0.80 | 0.70 | 0.60 | 0.50 | 0.40 | 0.30 | 0.20 | 0.10 |" in md
    assert "| gaps | 0.70 | 0.60 | 0.50 | 0.40 | — | 0.20 | 0.10 | 0.00 | 0.00 | 0.00 |" in md  # success
    assert "| gaps | 0.75 | 0.65 | 0.55 | 0.45 | — | 0.25 | 0.15 | 0.05 | 0.05 | 0.05 |" in md  # traversal
    assert md.index("| stepping_stones_low |") < md.index("| gaps |")  # the order evaluated


def test_plot_matrix_from_json_rebuilds_next_to_the_report(tmp_path):
    jp = tmp_path / "crossing_levels.json"
    jp.write_text(json.dumps({"checkpoint": "checkpoints/x/policy.pt", "results": fake_rows()}))
    out = plot_matrix_from_json(jp)
    assert out == tmp_path / "crossing_levels_matrix.png" == matrix_path(jp)
    check_png(out)
    assert plot_matrix_from_json(jp, tmp_path / "other.png") == tmp_path / "other.png"


def test_plot_matrix_refuses_no_rows(tmp_path):
    with pytest.raises(ValueError, match="no rows"):
        plot_matrix([], tmp_path / "m.png", "t")


@pytest.mark.parametrize("terrain,level,png", [("all", "3", True), ("gaps", "-1", True), ("gaps", "3", False)])
def test_crossing_sweep_writes_the_matrix(tiny_run_policy, tmp_path, monkeypatch, capsys, terrain, level, png):
    import sparsewalk.eval.crossing as crossing
    from sparsewalk.cli import main

    def fake_eval(act, cfg, t, lv, **kw):  # the real eval takes minutes per cell; only the plumbing is tested
        return fake_rows(types=[t], levels=[lv])[0]

    def fake_sweep(act, cfg, cells, **kw):
        return [fake_rows(types=[t], levels=[lv])[0] for t, lv in cells]

    monkeypatch.setattr(crossing, "evaluate_crossing", fake_eval)
    monkeypatch.setattr(crossing, "evaluate_sweep", fake_sweep)
    prefix = tmp_path / "rep"
    assert main(["eval", "--checkpoint", tiny_run_policy, "--terrain", terrain, "--level", level, "--quiet",
                 "--out", str(prefix)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1].startswith("success_rate=")
    m = tmp_path / "rep_matrix.png"
    assert m.exists() == png and (f"wrote {m}" in lines) == png
    if png:
        check_png(m)


def test_sweep_summary_and_pit_split():
    from sparsewalk.eval.matrix import pit_split, sweep_summary

    rows = [{"terrain": "gaps", "level": lv, "success_rate": s, "traversal_rate": s, "robots": 10, "tiles": 2,
             "seed": 1, "per_tile": {"0": {"robots": 5, "success_rate": 1.0, "pit_depth": 0.65},
                                     "1": {"robots": 5, "success_rate": s, "pit_depth": 0.32}}}
            for lv, s in [(0, 0.6), (3, 0.2), (9, 0.0)]]
    assert sweep_summary(rows) == {"gaps": {"min_0_5": 0.2, "at_9": 0.0}}
    split = pit_split(rows)
    assert split["deep_success"] == 1.0 and split["deep_tiles"] == 2
    assert abs(split["shallow_success"] - 0.4) < 1e-9 and split["shallow_tiles"] == 2
    # a report without pit depths rebuilds the eval's tiles from its seed
    for r in rows:
        for v in r["per_tile"].values():
            del v["pit_depth"]
    rebuilt = pit_split(rows)
    assert rebuilt["shallow_tiles"] + rebuilt["deep_tiles"] <= 4


def test_report_paths_keep_dots_inside_the_prefix_and_the_matrix_sits_beside_them(tmp_path):
    from sparsewalk.eval.crossing import write_crossing
    from sparsewalk.eval.matrix import report_paths

    assert report_paths(tmp_path / "s1_gt0.3") == (tmp_path / "s1_gt0.3.json", tmp_path / "s1_gt0.3.md")
    assert report_paths(tmp_path / "sweep.json") == (tmp_path / "sweep.json", tmp_path / "sweep.md")
    assert report_paths(tmp_path / "sweep.md") == (tmp_path / "sweep.json", tmp_path / "sweep.md")
    rows = fake_rows()
    a, _ = write_crossing(rows, tmp_path / "run_gt0", "a.pt")
    b, _ = write_crossing(rows, tmp_path / "run_gt0.3", "b.pt")  # used to overwrite run_gt0.json
    assert a != b and json.loads(a.read_text())["checkpoint"] == "a.pt"
    assert matrix_path(b) == tmp_path / "run_gt0.3_matrix.png"
