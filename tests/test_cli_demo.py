"""``reidmot demo`` end to end on a short simulated sequence (what ``make demo`` runs, shortened)."""

from __future__ import annotations

from reidmot.cli import main


def test_demo_prints_metrics_and_writes_the_video(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--frames", "12", "--scenario", "crossing"]) == 0
    text = capsys.readouterr().out
    for key in ("HOTA", "AssA", "MOTA", "IDSW", "IDF1", "geometry only", "2-step ReID"):
        assert key in text
    gifs = sorted(out.glob("demo_run*.gif"))
    assert len(gifs) == 2 and all(g.stat().st_size > 1000 for g in gifs)
    assert (out / "runs" / "run0" / "metrics.json").is_file()
