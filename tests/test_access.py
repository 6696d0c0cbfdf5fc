"""Access control on the GCS links: with fcu.gcs.allowed_sysids set, other systems are ignored and counted."""
import pytest

from daemons import Daemons
from gcs_tools.flying.offboard_client import CommandError, OffboardClient, offboard_url

pytestmark = pytest.mark.integration


def test_commands_from_systems_not_allowed_are_ignored_and_counted():
    with Daemons(variant="adaptive", overrides=["fcu.gcs.allowed_sysids=[200]"]) as d:
        intruder = OffboardClient(offboard_url(d.instance), source_system=255)
        try:
            intruder.wait_vehicle(20)  # it still hears the vehicle: the fcu streams to the link
            intruder.wait_vehicle_time(0.5)
            with pytest.raises(CommandError) as e:
                intruder.arm()
            assert e.value.result is None  # no ACK at all: ignored, not refused
            assert not intruder.armed
        finally:
            intruder.close()
        friend = OffboardClient(offboard_url(d.instance), source_system=200)
        try:
            friend.wait_vehicle(20)
            friend.wait_vehicle_time(0.1)  # the plant feeds the fcu (its HEARTBEAT can come first under load)
            friend.arm()
            friend.pump(0.3)
            assert friend.armed
            friend.disarm(force=True)
        finally:
            friend.close()
        d.stop()
        log = d.log("fcu")
    final = [ln for ln in log.splitlines() if "exiting" in ln][-1]
    assert "sysid_not_allowed" in final
    assert "dropped malformed input" in log and "sysid_not_allowed" in log
