"""Plant simulator: pure dynamics (plant.core) and the daemon that serves it over MAVLink (plant.daemon)."""
