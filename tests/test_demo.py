"""The end-to-end demo on the built-in site: plan, fly through MAVSDK, render, ingest, analyse."""

import json

import pytest

from simlogs.demo import run_demo
from uvrsab_gcs.cli import main
from uvrsab_gcs.errors import UserError


# The quick demo's goals. The quick demo renders the same 640x360 frames as the full one at 3 video
# frames/s instead of 4 (the stages ingest 2 to 3 per second either way), so the stage issues' goals
# apply to it per flight:
# - gap: none over 2.5 % (issue 10) in any mode, not relaxed (the roof mode, edges found in the pixels
#   from 15 m above: -0.7 to +0.1 % over nine flights at 640x360); the mean of 1 % is over many
#   sites and modes (benchmarks/bench_distance.py); over this one site's three flights the mean is held
#   to 1.5 %;
# - roof area: 2 % (issue 11) is for nadir frames 30 to 100 m above a roof that holds the whole roof;
#   the demo's roof flight is a lawnmower 15 m above it where no frame does, and the area is fused
#   from partial frames placed by GPS poses (with the true poses the same masks give -0.8 %, with the
#   logged ones -0.5 to -2.9 % over six runs at 320x180 to 640x360): 4 %;
# - NSE occupancy: 2 points (issue 12), not relaxed;
# - plan class: the same class (not relaxed);
# - sync: within one video frame (not relaxed);
# - camera positions: 2.5 m horizontal RMS, the bound of the GPS noise model that made them (not relaxed).
QUICK_GOALS = {"gap": 2.5, "gap_mean": 1.5, "roof area": 4.0, "NSE occupancy": 2.0}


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
def test_quick_demo_table_within_the_goals(quick_demo):
    code, out, printed, summary = quick_demo
    rows = {(r["parameter"], r["mode"]): r for r in summary["table"]}
    missing = [f"{p} ({m}): {r['note']}" for (p, m), r in rows.items() if r["measured"] is None]
    assert not missing, "not measured: " + "; ".join(missing)
    gaps = {m: _pct(r) for (p, m), r in rows.items() if p.startswith("gap")}
    assert sorted(gaps) == ["frontal", "in-between", "roof"], gaps
    assert all(pct <= QUICK_GOALS["gap"] for pct in gaps.values()), gaps
    assert sum(gaps.values()) / len(gaps) <= QUICK_GOALS["gap_mean"], gaps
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
