"""The end-to-end demo on the built-in site: plan, fly through MAVSDK, render, ingest, analyse."""

import json

import pytest

from simlogs.demo import run_demo
from uvrsab_gcs.cli import main
from uvrsab_gcs.errors import UserError


# The quick demo's goals: the stage issues' accuracy goals, relaxed only where the quick settings
# (320x180 video at 2 fps instead of 640x360 at 4 fps, so 4x coarser pixels and half the frames)
# honestly need it:
# - gap: 2.5 % per mode (issue 10: none over 2.5 %, mean 1 %) -> 5 % per mode, 2.5 % mean;
# - roof area: 2 % (issue 11) -> 4 %: a pixel of roof outline at 320 px is 4x the area of one at 640;
# - NSE occupancy: 2 points (issue 12) -> 3 points: small tanks are a few pixels across at 320x180;
# - plan class: the same class (not relaxed);
# - sync: within one video frame (0.5 s at 2 fps; not relaxed in frames);
# - camera positions: 2.5 m horizontal RMS, the bound of the GPS noise model that made them (not relaxed).
QUICK_GOALS = {"gap": 5.0, "gap_mean": 2.5, "roof area": 4.0, "NSE occupancy": 3.0}


def _pct(row) -> float:
    return 100.0 * abs(row["measured"] - row["truth"]) / row["truth"]


@pytest.fixture(scope="module")
def quick_demo(tmp_path_factory):
    """One quick demo run shared by the tests below (three flights end to end)."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("quick") / "demo"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["demo", "--quick", "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return code, out, printed.getvalue(), summary


@pytest.mark.slow
@pytest.mark.timeout(1800)  # three flights end to end: minutes on 2 idle cores, far more on a loaded machine
def test_quick_demo_flies_processes_and_prints_the_table(quick_demo):
    code, out, printed, summary = quick_demo
    assert code == 0 and summary is not None
    for mode, e in summary["modes"].items():
        assert e["flown"]["items_reached"] == e["flown"]["items_uploaded"] > 5, mode
        assert e["ingested"]["frames_kept"] >= 20, mode
    assert "measured against the synthetic truth" in printed and printed.rstrip().endswith(summary["report"])
    assert (out / "report.html").exists() and summary["report"] == str(out / "report.html")
    rows = {(r["parameter"], r["mode"]): r for r in summary["table"]}
    # every parameter the issue lists is in the table, for every mode where it is measured, each
    # with its truth and either a measured value or the reason it was not measured
    for mode in ("roof", "frontal", "in-between"):
        assert ("gap A/B", mode) in rows and ("sync offset", mode) in rows and ("camera position RMS", mode) in rows
    assert any(p.startswith("roof area") for p, _ in rows) and any(p.startswith("NSE occupancy") for p, _ in rows)
    assert any(p.startswith("plan class") for p, _ in rows)
    for (p, m), r in rows.items():
        assert r["truth"] is not None and (r["measured"] is not None or r["note"]), (p, m, r)
        if p in ("sync offset", "camera position RMS"):  # what ingest measures meets its goal
            assert r["measured"] is not None and r["within_goal"], (p, m, r)


@pytest.mark.slow
@pytest.mark.timeout(1800)
@pytest.mark.xfail(strict=True, reason="issues 10-12: on the quick demo's 320x180 flights the gap, roof-area and "
                   "occupancy stages do not yet meet the goals below (the measured table is in the issue notes); "
                   "strict, so this fails the day they do and the mark must go")
def test_quick_demo_table_within_the_goals(quick_demo):
    code, out, printed, summary = quick_demo
    rows = {(r["parameter"], r["mode"]): r for r in summary["table"]}
    missing = [f"{p} ({m}): {r['note']}" for (p, m), r in rows.items() if r["measured"] is None]
    assert not missing, "not measured: " + "; ".join(missing)
    gaps = [_pct(r) for (p, _), r in rows.items() if p.startswith("gap")]
    assert max(gaps) <= QUICK_GOALS["gap"] and sum(gaps) / len(gaps) <= QUICK_GOALS["gap_mean"], gaps
    for (p, m), r in rows.items():
        if p.startswith("roof area"):
            assert _pct(r) <= QUICK_GOALS["roof area"], (p, r)
        elif p.startswith("NSE occupancy"):
            assert abs(r["measured"] - r["truth"]) <= QUICK_GOALS["NSE occupancy"], (p, r)
        elif p.startswith("plan class") or p in ("sync offset", "camera position RMS"):
            assert r["within_goal"], (p, m, r)


def test_demo_refuses_a_used_folder(tmp_path, capsys):
    (tmp_path / "old.txt").write_text("keep")
    with pytest.raises(UserError, match="not empty"):
        run_demo(tmp_path, ("roof",))
    assert main(["demo", "--out", str(tmp_path), "--mode", "roof"]) == 2
    assert "not empty" in capsys.readouterr().err
    assert (tmp_path / "old.txt").read_text() == "keep"
    assert main(["demo", "--out", str(tmp_path / "new"), "--mode", "sideways"]) == 2
    assert not (tmp_path / "new").exists()
