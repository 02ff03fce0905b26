"""uvrsab ground station: site and camera models, geodesy, the flight dataset and the stage runner."""

__version__ = "0.1.0"
