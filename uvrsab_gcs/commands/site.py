"""``uvrsab site``: show a site file's buildings (any GeoJSON or KML site, or a flight dataset's
``site_detected.geojson``, the buildings the ``buildings`` stage found by their height), with each
height's source: measured (with its 1 sigma) or the map's."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ..errors import UserError
from .common import print_json


def site_rows(path: Path) -> tuple[Path, list[dict]]:
    """The site file to show (a dataset folder's ``site_detected.geojson``) and one row per
    building: name, height_m, height_sigma_m, roof, area_m2, provenance, centre lat/lon."""
    from ..artefacts.site_detected import SiteDetected
    from ..site import load_site

    if path.is_dir():
        if not (path / SiteDetected.FILE).is_file():
            raise UserError(f"no {SiteDetected.FILE} in the dataset (run: uvrsab analyze {path} --stage buildings)",
                            path)
        path = path / SiteDetected.FILE
    site = load_site(path)
    props = {}
    if path.suffix.lower() in (".geojson", ".json"):
        for f in json.loads(path.read_text()).get("features", []):
            p = f.get("properties") or {}
            props[str(p.get("name"))] = p
    rows = []
    for name, b in site.buildings.items():
        p = props.get(name, {})
        c = b.footprint_enu.centroid
        lat, lon, _ = site.frame.to_wgs84(c.x, c.y, 0.0)
        rows.append({"name": name, "height_m": round(b.height_m, 2), "height_sigma_m": p.get("height_sigma_m"),
                     "roof": b.roof, "area_m2": round(b.roof_area_m2, 1),
                     "provenance": p.get("provenance", "map"), "lat_deg": round(float(lat), 7),
                     "lon_deg": round(float(lon), 7)})
    return path, rows


def register(app: typer.Typer) -> None:
    @app.command()
    def site(
        path: Path = typer.Argument(..., metavar="SITE", help="site file (GeoJSON or KML), or a flight dataset "
                                    "folder (its site_detected.geojson)"),
        json_out: bool = typer.Option(False, "--json", help="Print the buildings as JSON."),
    ) -> None:
        """Show a site's buildings: footprint area, height (measured with its 1 sigma, or the map's), roof."""
        shown, rows = site_rows(path)
        if json_out:
            print_json({"site": str(shown), "buildings": rows})
            return
        print(f"{shown}: {len(rows)} building(s)")
        for r in rows:
            sigma = f" ± {r['height_sigma_m']:.2f}" if isinstance(r["height_sigma_m"], (int, float)) else ""
            print(f"  {r['name']:<10} {r['height_m']:7.2f}{sigma} m  {r['roof']:<6} {r['area_m2']:8.1f} m²  "
                  f"{r['provenance']:<9} {r['lat_deg']:.7f}, {r['lon_deg']:.7f}")
