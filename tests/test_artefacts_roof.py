"""The roof side's typed artefacts: the mosaic, the NSE objects, the occupancy and the roof masks
round-trip through the dataset (binary parts too), and an older or foreign file is a clear error."""

import json

import numpy as np
import pytest

from uvrsab_gcs.artefacts import ArtefactError, LayoutObject, Mosaic, NseObjects, Occupancy, RoofMaskFrame, RoofMasks
from uvrsab_gcs.dataset import FlightDataset
from uvrsab_gcs.stages import MeasurementUnavailable


def _mosaic(**over) -> Mosaic:
    kw = dict(anchored=True, units="m", gsd_m=0.0213, gsd_measured=True, m_per_px=0.0213, canvas_px=[40, 30],
              origin_enu_m=[10.0, -5.0], enu_from_canvas=[[0.0213, 0.0, 10.0], [0.0, -0.0213, -5.0]],
              frames_total=3, frames_used=2, frames_left_out=[2],
              mosaics=[{"image": "stitch/mosaic.png", "frames": [0, 1], "canvas_px": [40, 30], "units": "m",
                        "m_per_px": 0.0213}],
              breaks=[{"i": 1, "j": 2, "reason": "lk: 3 of 40 matches agree"}], rmse_px=0.61, gps_residual_m=0.4,
              pairs={"consecutive": 1, "lane_to_lane": 0}, timing={"placement_ms_median": 12.5}, notes=["n"],
              frames=[{"file": "f_000.png", "index": 0, "mosaic": 0, "canvas_from_frame": [[1, 0, 0], [0, 1, 0]]}],
              roof_source="roof_mask stage (per-frame masks warped and fused, 2 of 2 frames)", roof_measured=True,
              roof_mask=Mosaic.ROOF_MASK, roof_threshold=0.5)
    kw.update(over)
    return Mosaic(**kw)


def _occupancy() -> Occupancy:
    return Occupancy(occupancy_pct=4.0, occupancy_uncertainty_pct=0.3, nse_edge_sigma_px=1.2, roof_edge_sigma_px=0.9,
                     roof_area_m2=24.0, nse_area_m2=0.96, roof_px=9600, nse_px=384, nse_outside_roof_px=3,
                     m_per_px=0.05, anchored=True, roof_source="roof_mask stage", frames_used=12, mosaic_rmse_px=0.8,
                     objects=[LayoutObject(1, [4, 5, 16, 24], [12.0, 17.0], 384, 0.96, [11.6, -5.85], [0.8, 1.2]),
                              LayoutObject(2, [30, 2, 3, 3], [31.0, 3.0], 9, None, None)],
                     roof_area_stage_m2=23.5, roof_area_stage_buildings_m2={"A": 23.5})


def test_the_mosaic_round_trips_with_its_images_and_roof(tmp_path):
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    image = np.random.default_rng(0).integers(0, 255, (30, 40, 3), dtype=np.uint8)
    part = np.full((10, 12, 3), 7, np.uint8)
    roof = np.zeros((30, 40), bool)
    roof[5:25, 8:30] = True
    _mosaic().save(ds, images=[image, part], roof=roof)
    on_disk = json.loads((tmp_path / "ds" / "stitch" / "mosaic.json").read_text())
    assert on_disk["schema"] == "uvrsab.mosaic/1" and on_disk["roof_mask"] == "stitch/roof_mask.png"
    back = Mosaic.load(ds)
    assert back == _mosaic()
    assert np.array_equal(Mosaic.read_image(ds), image) and np.array_equal(Mosaic.read_image(ds, 1), part)
    assert ds.has("stitch/mosaic_part2.png")
    assert np.array_equal(back.measured_roof(ds, "nse"), roof)
    # a mosaic without a measured roof removes an earlier run's roof mask and says what to run
    _mosaic(roof_measured=False, roof_mask=None, roof_source="none: no masks").save(ds, images=[image])
    assert not ds.has(Mosaic.ROOF_MASK)
    with pytest.raises(MeasurementUnavailable) as err:
        Mosaic.load(ds).measured_roof(ds, "roof_layout")
    assert "none: no masks" in str(err.value) and "--stage roof_mask --stage stitch --stage roof_layout" in err.value.fix


def test_nse_objects_and_occupancy_round_trip(tmp_path):
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    mask = np.zeros((30, 40), bool)
    mask[3:9, 4:11] = True
    found = NseObjects(backend="classical", height_test=False, objects=1, nse_px=42, nse_boundary_px=22,
                       edge_sigma_px=1.25, roof_px=900, roof_boundary_px=120, nse_area_m2=0.0168)
    found.save(ds, mask=mask)
    assert NseObjects.load(ds) == found and np.array_equal(NseObjects.read_mask(ds), mask)
    _occupancy().save(ds)
    on_disk = json.loads((tmp_path / "ds" / "roof_layout.json").read_text())
    assert on_disk["schema"] == "uvrsab.occupancy/1"
    # the JSON keys stay as outside tools read them: no size_m where the mosaic gave none
    assert on_disk["objects"][0]["size_m"] == [0.8, 1.2] and "size_m" not in on_disk["objects"][1]
    back = Occupancy.load(ds)
    assert back == _occupancy() and isinstance(back.objects[0], LayoutObject)


def test_roof_masks_round_trip_with_their_masks(tmp_path):
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    frames = ds.write_frames([(f"f_{k}.png", np.zeros((20, 30, 3), np.uint8)) for k in range(2)])
    mask = np.zeros((20, 30), bool)
    mask[4:12, 5:20] = True
    with RoofMasks.writing_masks(ds) as masks:
        masks.write(frames[0], mask)
    record = RoofMasks({"backend": "classical"}, [RoofMaskFrame("f_0.png", "classical", False, False, 0.2, ["A"], "site"),
                                                  RoofMaskFrame("f_1.png", "classical", False, None, 0.0, [], "centre")])
    record.save(ds)
    assert RoofMasks.load(ds) == record
    assert RoofMasks.has_mask(ds, frames[0]) and not RoofMasks.has_mask(ds, frames[1])
    assert np.array_equal(RoofMasks.read_mask(ds, frames[0]), mask)


@pytest.mark.parametrize("kind", [Mosaic, NseObjects, Occupancy, RoofMasks])
def test_an_older_or_foreign_file_is_a_clear_error(tmp_path, kind):
    ds = FlightDataset.create(tmp_path / "ds", capture={"mode": "roof"})
    ds.write_json(kind.FILE, {"anchored": True, "backend": "classical", "frames": []})  # written before the tags
    with pytest.raises(ArtefactError) as err:
        kind.load(ds)
    assert f"run the {kind.STAGE} stage again" in str(err.value) and kind.FILE in str(err.value)
    ds.write_json(kind.FILE, {"schema": "uvrsab.gap/1", "gap_m": 3.0})
    with pytest.raises(ArtefactError, match=f"a 'uvrsab.gap/1' file where '{kind.schema_tag()}' was expected"):
        kind.load(ds)


def test_the_stages_name_their_artefacts_through_the_types():
    from plugins.nse import NseStage
    from plugins.roof_layout import RoofLayoutStage
    from plugins.roof_mask import RoofMaskStage
    from plugins.stitch import StitchStage

    assert {Mosaic.FILE, Mosaic.IMAGE} <= set(StitchStage.writes) and RoofMasks.MASKS in StitchStage.optional_reads
    assert {NseObjects.FILE, NseObjects.MASK} <= set(NseStage.writes) and Mosaic.FILE in NseStage.reads
    assert Occupancy.FILE in RoofLayoutStage.writes and NseObjects.FILE in RoofLayoutStage.optional_reads
    assert {RoofMasks.FILE, RoofMasks.MASKS} <= set(RoofMaskStage.writes)
