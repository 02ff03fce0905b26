"""``uvrsab fly`` runs the feasibility check again before anything is sent."""

from missions.model import save_mission
from missions.plan import plan_mission
from simlogs.demo_site import demo_site_geojson
from uvrsab_gcs.cli import main
from uvrsab_gcs.site import site_from_geojson


def test_fly_refuses_an_infeasible_mission_before_connecting(tmp_path, capsys):
    site = site_from_geojson(demo_site_geojson())
    mission = plan_mission(site, "roof", ["A", "B"], "mavic_mini", {"max_alt_m": 20.0})
    assert any(v["code"] == "max_altitude" for v in mission.violations)
    path = tmp_path / "m.json"
    save_mission(mission, path)
    # nothing listens on this port: the refusal must come before any connection attempt
    assert main(["fly", str(path), "--connect", "udpin://127.0.0.1:9", "--connect-timeout-s", "1"]) == 2
    err = capsys.readouterr().err
    assert "refusing to upload" in err and "over the 20 m limit" in err and err.count("\n") == 1
    # with --force it goes on to connect, and fails there instead
    assert main(["fly", str(path), "--connect", "udpin://127.0.0.1:9", "--connect-timeout-s", "1",
                 "--force"]) == 2
    err = capsys.readouterr().err
    assert "refusing" not in err
    assert "uvrsab: error:" in err and "1 s" in err, err
