"""Capture-mission planners (roof, frontal, in-between), the mission model, the feasibility
check and the exporters. Imports only uvrsab_gcs's models (site, camera, geo)."""
