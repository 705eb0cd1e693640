"""The ablation-suite runner and the report, on a tiny budget (the CI smoke test)."""

import json

import pytest


def test_tiny_suite_runs_skips_done_runs_and_reports(tmp_path, capsys):
    from sparsewalk.cli import main

    out = tmp_path / "suite"
    args = ["experiment", "ablations", "--budget", "96", "--presets", "proposed,hmap_gt", "--out-dir", str(out),
            "--num-envs", "4", "--levels", "0", "--robots", "2", "--tiles", "1", "--variants", "1", "--eval-episode-s", "0.5", "--quiet"]
    assert main(args) == 0
    for p in ("proposed", "hmap_gt"):
        rows = json.loads((out / p / "crossing_report.json").read_text())["results"]
        assert {r["terrain"] for r in rows} == {"stepping_stones_low", "stepping_stones_high", "balance_beams",
                                                "stepping_beams", "gaps"}
        assert all(r["env_steps"] == 96 and "command" in r for r in rows)
    assert "mae_cm" in json.loads((out / "proposed" / "crossing_report.json").read_text())["results"][0]
    stamp = (out / "proposed" / "crossing_report.json").stat().st_mtime
    assert main(args) == 0  # everything done: skipped
    assert (out / "proposed" / "crossing_report.json").stat().st_mtime == stamp
    capsys.readouterr()
    assert main([*args[:3], "200", *args[4:]]) == 2  # other settings on the same suite dir
    assert "other settings" in capsys.readouterr().err

    rep = tmp_path / "report"
    assert main(["report", str(out / "proposed"), str(out / "hmap_gt"), "--out", str(rep), "--view-moments", "2",
                 "--view-every-s", "0.2", "--video-s", "0.4"]) == 0
    text = (rep / "index.md").read_text()
    for needle in ("## Provenance", "crossing.png", "## Edge violations", "## Reconstruction MAE", "rewards.png",
                   "sparsewalk experiment ablations --budget 96", "recon_views.png", "## Videos"):
        assert needle in text
    for f in ("crossing.png", "rewards.png", "recon_views.png"):
        assert (rep / f).stat().st_size > 1000, f
    from PIL import Image

    for t in ("stepping_stones_low", "balance_beams", "stepping_beams", "gaps"):
        gif = rep / f"video_{t}.gif"
        if gif.exists():  # a robot that falls at once gets a line instead of a clip
            assert Image.open(gif).n_frames >= 2
        else:
            assert f"**{t}**: no video" in text
    capsys.readouterr()
    assert main(["report", str(out / "proposed"), "--out", str(rep), "--video-s", "0"]) == 2
    assert "--video-s" in capsys.readouterr().err


@pytest.mark.parametrize("make, needle", [
    (lambda d: None, "not a training run"),
    (lambda d: ((d / "config.json").write_text("{}"), (d / "metrics.jsonl").write_text("")), "no eval results yet"),
])
def test_report_refuses_dirs_that_are_not_evaluated_runs(tmp_path, capsys, make, needle):
    from sparsewalk.cli import main

    d = tmp_path / "run"
    d.mkdir()
    make(d)
    assert main(["report", str(d), "--out", str(tmp_path / "r")]) == 2
    assert needle in capsys.readouterr().err


def test_unknown_presets_in_the_suite_are_refused(tmp_path, capsys):
    from sparsewalk.cli import main

    assert main(["experiment", "ablations", "--budget", "10", "--presets", "proposed,walker",
                 "--out-dir", str(tmp_path)]) == 2
    assert "walker" in capsys.readouterr().err
