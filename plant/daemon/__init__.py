"""The plant daemon: serves plant.core.Plant to the fcu over MAVLink 2 / UDP (lockstep or free-running).

Modules: ``main`` (the ``plant`` command line), ``server`` (the loop; its docstring is the plant-link
protocol), ``lockstep`` (pure lockstep state machine, pacing, real-time-factor meter), ``peer`` (pure peer
locking and free-running command hold), ``telemetry`` (Zenoh publishing, a no-op when unavailable).
Never imports ``fcu`` or ``gcs_tools``.
"""
