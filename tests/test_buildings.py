"""The buildings stage (plugins/buildings) on clouds made from a generated village: buildings of
different heights and roofs, a shed under 20 m2 and trees, the ground tilted; the cloud noisy,
thinner on the roofs than a dense stereo cloud, with strays. Scored against the village's exact
footprints and heights (the test's truth; the stage reads only the cloud). The rendered survey
with SfM is tests/test_buildings_flight.py."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
import shapely

from buildings_flights import truth_buildings, village_site_geojson
from uvrsab_gcs.artefacts.point_cloud import SfmCloud
from uvrsab_gcs.artefacts.site_detected import SiteDetected
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.errors import UserError
from uvrsab_gcs.site import load_site, site_from_geojson
from uvrsab_gcs.stages import discover_stages, run_stages

SLOPE = (0.01, -0.015)  # the ground's rise east and north (m/m)


def _ground_m(e, n):
    return SLOPE[0] * np.asarray(e) + SLOPE[1] * np.asarray(n)


def village_cloud(geo: dict, seed: int = 0, spacing_m: float = 0.4, noise_m: float = 0.06):
    """Points on the ground (grass green, paving grey), on every roof (at ``roof_height_at``), on the
    trees' crowns (green, rough), a few along the facades, and 0.5 % strays."""
    from simlogs.world import roof_height_at
    from uvrsab_gcs.site import site_from_geojson

    rng = np.random.default_rng(seed)
    site = site_from_geojson(geo)
    xy = rng.uniform(-55, 55, size=(int(110 * 110 / spacing_m ** 2), 2))
    z = _ground_m(xy[:, 0], xy[:, 1])
    rgb = np.where(rng.random((len(xy), 1)) < 0.6, [70, 140, 50], [130, 130, 125])
    for b in site.buildings.values():
        inside = shapely.contains_xy(b.footprint_enu, xy[:, 0], xy[:, 1])
        z[inside] += [roof_height_at(b, e, n) for e, n in xy[inside]]
        rgb[inside] = [150, 70, 55] if b.roof != "flat" else [175, 175, 170]
    for f in geo["features"]:
        if f["properties"].get("kind") == "tree":
            e, n, _ = site.frame.to_enu(f["geometry"]["coordinates"][1], f["geometry"]["coordinates"][0])
            r, h = f["properties"]["crown_radius_m"], f["properties"]["height_m"]
            d = np.hypot(xy[:, 0] - e, xy[:, 1] - n)
            crown = d < r
            z[crown] += h - r + np.sqrt(np.maximum(r ** 2 - d[crown] ** 2, 0)) * rng.uniform(0.3, 1.0, crown.sum())
            rgb[crown] = [60, 120, 40]
    z += rng.normal(0, noise_m, len(z))
    strays = rng.random(len(z)) < 0.005
    z[strays] += rng.normal(0, 6.0, strays.sum())
    return np.column_stack([xy, z]), rgb.astype(np.uint8), site


@functools.lru_cache(maxsize=4)
def _cloud_of_seed(seed: int):
    pts, rgb, _ = village_cloud(village_site_geojson(seed), seed)
    return pts, rgb


def _dataset(tmp_path, geo, with_cloud=True, site_geojson=None, seed=0):
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof", "site": site_geojson, "buildings": []})
    ds.write_json("frames.json", {"frames": []})
    from uvrsab_gcs.site import site_from_geojson

    frame = site_from_geojson(geo).frame
    ds.write_json("poses.json", {"frame": frame.as_dict(), "poses": []})
    if with_cloud:
        SfmCloud(*_cloud_of_seed(seed)).save(ds)
    return ds


def _score(detected, truth: dict, frame) -> dict:
    """Detection F1 over the buildings of 20 m2 and more, each true building's best IoU and height
    error, and the detections that are no building (a tree, the shed, open ground)."""
    from shapely.geometry import Polygon

    polys = []
    for f in detected.features:
        ring = np.asarray(f["geometry"]["coordinates"][0])
        e, n, _ = frame.to_enu(ring[:, 1], ring[:, 0])
        polys.append((Polygon(np.column_stack([e, n])), f["properties"]))
    big = {k: t for k, t in truth.items() if t["area_m2"] >= 20}
    matched, ious, dh = set(), {}, {}
    for name, t in big.items():
        best = max(((p.intersection(t["footprint_enu"]).area / p.union(t["footprint_enu"]).area, k)
                    for k, (p, _) in enumerate(polys)), default=(0.0, -1))
        if best[0] > 0.3:
            matched.add(best[1])
            ious[name] = best[0]
            dh[name] = polys[best[1]][1]["height_m"] - t["height_m"]
    false = [k for k in range(len(polys)) if k not in matched]
    tp = len(ious)
    f1 = 2 * tp / (len(big) + len(polys)) if big or polys else 1.0
    return {"f1": f1, "iou": ious, "dh": dh, "false": false, "polys": polys}


@pytest.mark.parametrize("seed", [0, 3])
def test_buildings_found_by_height_in_a_village_cloud(tmp_path, seed):
    geo = village_site_geojson(seed)
    ds = _dataset(tmp_path, geo, seed=seed)
    stages, _ = discover_stages()
    res = run_stages(ds, ["buildings"], stages=stages)
    assert res["stages"]["buildings"]["status"] == "ok", res["stages"]["buildings"]
    det = SiteDetected.load(ds)
    score = _score(det, truth_buildings(geo), site_from_geojson(geo).frame)
    assert score["f1"] >= 0.95, score
    assert not score["false"], [score["polys"][k][1] for k in score["false"]]
    assert min(score["iou"].values()) >= 0.85, score["iou"]
    assert max(abs(v) for v in score["dh"].values()) <= 0.5, score["dh"]
    kinds = {r["kind"] for r in det.rejected}
    assert "tree" in kinds, det.rejected  # the trees stand above 2.5 m: told apart, not ignored
    for f in det.features:
        assert f["properties"]["provenance"] == "measured"
        assert 0 < f["properties"]["height_sigma_m"] < 0.5


def test_site_detected_is_a_site_file_that_plans(tmp_path):
    """site_detected.geojson loads as a site (heights, roofs) and a roof mission plans on it."""
    from missions.plan import plan_mission

    geo = village_site_geojson(0)
    ds = _dataset(tmp_path, geo)
    run_stages(ds, ["buildings"], stages=discover_stages()[0])
    site = load_site(ds.path(SiteDetected.FILE))
    assert len(site.buildings) >= 5
    assert all(b.height_m > 2.5 for b in site.buildings.values())
    names = list(site.buildings)[:2]
    m = plan_mission(site, "roof", names, "sim_720p")
    assert len(m.waypoints) > 4


def test_a_site_file_names_the_buildings_but_the_outline_is_measured(tmp_path):
    """With a rough map (footprints shifted 1.5 m, grown 8 %, heights 2 m off) the site's names
    come through, the written outline and height are the detected ones (not the map's)."""
    from simlogs.gen_sites import rough_site_geojson

    geo = village_site_geojson(0)
    rough = rough_site_geojson(geo, shift_m=(1.5, 0.0), grow_pct=8.0, height_error_m=2.0)
    ds = _dataset(tmp_path, geo, site_geojson=rough)
    run_stages(ds, ["buildings"], stages=discover_stages()[0])
    det = SiteDetected.load(ds)
    truth = truth_buildings(geo)
    frame = site_from_geojson(geo).frame
    score = _score(det, truth, frame)
    names = {p["name"] for _, p in score["polys"]}
    assert {k for k, t in truth.items() if t["area_m2"] >= 20} <= names
    for poly, props in score["polys"]:
        t = truth[props["name"]]
        assert props["site_name"] == props["name"]
        assert abs(props["height_m"] - t["height_m"]) <= 0.5  # the map's is 2 m off
        assert poly.intersection(t["footprint_enu"]).area / poly.union(t["footprint_enu"]).area >= 0.85
    assert "SHED" in det.not_found  # under 20 m2: the map names it, nothing measured is written


def test_no_cloud_fails_saying_to_run_sfm_and_writes_nothing(tmp_path):
    geo = village_site_geojson(0)
    ds = _dataset(tmp_path, geo, with_cloud=False)
    res = run_stages(ds, ["buildings"], stages=discover_stages()[0])
    entry = res["stages"]["buildings"]
    assert entry["status"] == "failed"
    assert "no sfm cloud" in entry["error"] and "--stage sfm" in entry["fix"]
    assert not ds.has(SiteDetected.FILE)
    with pytest.raises(UserError, match="run the buildings stage"):
        SiteDetected.load(ds)


def test_a_cloud_of_a_few_points_fails_too(tmp_path):
    geo = village_site_geojson(0)
    ds = _dataset(tmp_path, geo, with_cloud=False)
    SfmCloud(np.random.default_rng(0).normal(size=(50, 3)), np.zeros((50, 3), np.uint8)).save(ds)
    entry = run_stages(ds, ["buildings"], stages=discover_stages()[0])["stages"]["buildings"]
    assert entry["status"] == "failed" and "50 usable points" in entry["error"], entry
    assert not ds.has(SiteDetected.FILE)
    assert ds.read_results()["stages"]["buildings"]["status"] == "failed"


def test_uvrsab_site_shows_the_detected_site(tmp_path, capsys):
    from uvrsab_gcs.cli import main

    geo = village_site_geojson(0)
    ds = _dataset(tmp_path, geo)
    run_stages(ds, ["buildings"], stages=discover_stages()[0])
    assert main(["site", str(ds.root), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    det = SiteDetected.load(ds)
    assert [b["name"] for b in shown["buildings"]] == det.building_names()
    for b, f in zip(shown["buildings"], det.features):
        assert b["height_m"] == pytest.approx(f["properties"]["height_m"], abs=0.01)
        assert b["provenance"] == "measured" and b["height_sigma_m"] == f["properties"]["height_sigma_m"]
    assert main(["site", str(tmp_path)]) == 2  # no dataset there: one line, exit 2
    assert "site_detected.geojson" in capsys.readouterr().err


def test_a_thin_cloud_gets_a_note_saying_to_densify(tmp_path):
    geo = village_site_geojson(0)
    ds = _dataset(tmp_path, geo, with_cloud=False)
    pts, rgb, _ = village_cloud(geo, 0, spacing_m=1.3)
    SfmCloud(pts, rgb).save(ds)
    entry = run_stages(ds, ["buildings"], stages=discover_stages()[0])["stages"]["buildings"]
    assert entry["status"] == "ok"
    assert any("sfm.densify=always" in n for n in entry["notes"]), entry["notes"]
    dense = _dataset(tmp_path / "dense", geo)
    assert not [n for n in run_stages(dense, ["buildings"], stages=discover_stages()[0])["stages"]["buildings"]["notes"]
                if "densify" in n]
