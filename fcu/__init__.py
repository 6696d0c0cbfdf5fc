"""Flight controller: pure control core (fcu.core) and the daemon that wires it to links, clock and telemetry (fcu.daemon)."""
