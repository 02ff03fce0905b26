"""The typed artefacts' shared contract: file name, schema tag, clear errors for missing,
older, foreign and incomplete files."""

import dataclasses
import json

import pytest

from uvrsab_gcs.artefacts import ArtefactError, JsonArtefact
from uvrsab_gcs.dataset import FlightDataset


@dataclasses.dataclass
class Sample(JsonArtefact):
    FILE = "sample/sample.json"
    KIND = "uvrsab.test-sample"
    SCHEMA = 2
    STAGE = "sample"

    gap_m: float
    notes: list = dataclasses.field(default_factory=list)


def test_save_and_load_round_trip_with_the_schema_tag(tmp_path):
    ds = FlightDataset.create(tmp_path / "ds")
    Sample(gap_m=4.2, notes=["n"]).save(ds)
    on_disk = json.loads((tmp_path / "ds" / Sample.FILE).read_text())
    assert on_disk == {"schema": "uvrsab.test-sample/2", "gap_m": 4.2, "notes": ["n"]}
    assert Sample.load(ds) == Sample(gap_m=4.2, notes=["n"])
    assert Sample.exists(ds)


@pytest.mark.parametrize("content, message", [
    (None, "no sample/sample.json in the dataset (run the sample stage)"),
    ({"gap_m": 1.0}, "written before its schema was versioned: run the sample stage again"),
    ({"schema": "uvrsab.test-sample/1", "gap_m": 1.0}, "schema version 1 of uvrsab.test-sample, this uvrsab reads 2"),
    ({"schema": "uvrsab.mosaic/1", "gap_m": 1.0}, "a 'uvrsab.mosaic/1' file where 'uvrsab.test-sample/2' was expected"),
    ({"schema": "uvrsab.test-sample/2"}, "uvrsab.test-sample file lacks gap_m"),
])
def test_a_missing_older_foreign_or_incomplete_file_is_a_clear_error(tmp_path, content, message):
    ds = FlightDataset.create(tmp_path / "ds")
    if content is not None:
        ds.write_json(Sample.FILE, content)
    with pytest.raises(ArtefactError) as err:
        Sample.load(ds)
    assert message in str(err.value)
    if content is not None:
        assert str(tmp_path / "ds" / Sample.FILE) in str(err.value)
