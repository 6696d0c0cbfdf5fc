"""The fcu daemon: wires the control core and the commander to the plant link, the GCS links, the clock and Zenoh telemetry."""
