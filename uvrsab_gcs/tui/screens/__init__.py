"""The ground station's screens: Site, Plan, Fly, and the help screen."""
