"""Capture-mission planners (roof, frontal, in-between), the mission model, the feasibility
check and the exporters. Imports only uvrsab_gcs's models (site, camera, geo).

* ``missions.plan.plan_mission(site, mode, buildings, camera, settings, vehicle)``: the entry
  point the CLI (``uvrsab plan``), the TUI and the synthetic world call;
* ``missions.settings``: one settings dataclass per mode (``settings_class(mode)``);
* ``missions.roof``, ``missions.frontal``, ``missions.inbetween``: the patterns;
* ``missions.feasibility``: ``VehicleProfile``/``VEHICLES``, ``check_mission``,
  ``check_saved_mission`` (before upload), duration and clearance;
* ``missions.coverage``: how many planned images see each point of the target surfaces;
* ``missions.export``: MAVLink items (what the link uploads), QGC ``.plan``, WPL 110, KML;
* ``missions.model``: ``Mission``/``Waypoint`` and ``mission.json``.
"""
