"""PX4 mode encodings (HEARTBEAT) and mode-request decoding (DO_SET_MODE / SET_MODE)."""
import math

import pytest
from pymavlink import mavutil

from fcu.commander import modes
from fcu.commander.modes import NavState

NAN = math.nan

# protocol-facts §2.2 (computed values)
DOCUMENTED_CUSTOM_MODES = {
    NavState.OFFBOARD: 393216,
    NavState.AUTO_LOITER: 50593792,
    NavState.AUTO_LAND: 100925440,
    NavState.AUTO_TAKEOFF: 33816576,
    NavState.POSCTL: 196608,
}


@pytest.mark.parametrize("nav, value", DOCUMENTED_CUSTOM_MODES.items())
def test_custom_mode_matches_protocol_facts(nav, value):
    assert modes.custom_mode(nav) == value
    assert modes.decode_custom_mode(value) == nav.main_sub


@pytest.mark.parametrize("nav", list(NavState))
def test_pymavlink_reads_our_heartbeat_as_the_mode(nav):
    # pymavlink's own PX4 decoder is an independent oracle for the encoding
    name = mavutil.interpret_px4_mode(modes.base_mode(nav, True), modes.custom_mode(nav))
    assert name == nav.label.split(".")[-1]


def test_base_mode_flags_as_px4():
    C, A, G, S, M, ARM = 1, 4, 8, 16, 64, 128
    assert modes.base_mode(NavState.AUTO_LOITER, False) == C | A | G | S == 29
    assert modes.base_mode(NavState.AUTO_LOITER, True) == C | A | G | S | ARM
    assert modes.base_mode(NavState.AUTO_LAND, True) == C | A | G | S | ARM
    assert modes.base_mode(NavState.AUTO_TAKEOFF, False) == 29
    assert modes.base_mode(NavState.POSCTL, False) == C | M | S == 81
    assert modes.base_mode(NavState.OFFBOARD, True, offboard_signal_seen=True) == C | S | ARM
    assert modes.base_mode(NavState.OFFBOARD, False, offboard_signal_seen=False) == C
    for nav in NavState:  # MAVSDK decodes the mode only with CUSTOM_MODE_ENABLED
        assert modes.base_mode(nav, False) & 1


def test_system_status():
    assert modes.system_status(False, False) == 3  # STANDBY
    assert modes.system_status(True, False) == 4  # ACTIVE
    assert modes.system_status(True, True) == 5  # CRITICAL
    assert modes.system_status(False, True) == 3
    assert modes.system_status(False, False, initialized=False) == 0  # UNINIT


@pytest.mark.parametrize("name, nav", [("OFFBOARD", NavState.OFFBOARD), ("LOITER", NavState.AUTO_LOITER),
                                       ("LAND", NavState.AUTO_LAND), ("TAKEOFF", NavState.AUTO_TAKEOFF),
                                       ("POSCTL", NavState.POSCTL)])
def test_pymavlink_set_mode_tuples_decode(name, nav):
    base, main, sub = mavutil.px4_map[name]
    req = modes.decode_do_set_mode(float(base), float(main), float(sub))
    assert req.nav_state == nav and req.error is None


def test_mavsdk_style_do_set_mode():
    # MAVSDK: param1 = 1 | 128 (armed), main/sub as floats, p4..p7 NaN (not even passed here)
    assert modes.decode_do_set_mode(1.0, 6.0, 0.0).nav_state == NavState.OFFBOARD
    assert modes.decode_do_set_mode(129.0, 4.0, 3.0).nav_state == NavState.AUTO_LOITER
    assert modes.decode_do_set_mode(1.0, 5.9999, 0.0001).nav_state == NavState.OFFBOARD  # rounded
    assert modes.decode_do_set_mode(1.0, 3.0, 1.0).nav_state == NavState.POSCTL  # ORBIT sub → Position


def test_unsupported_and_invalid_requests():
    rtl = modes.decode_do_set_mode(1.0, 4.0, 5.0)
    assert rtl.nav_state is None and rtl.rtl and rtl.label == "AUTO.RTL"
    bad_sub = modes.decode_do_set_mode(1.0, 4.0, 7.0)
    assert bad_sub.nav_state is None and bad_sub.error == "Unsupported auto mode"
    mission = modes.decode_do_set_mode(1.0, 4.0, 0.0)  # AUTO with sub 0 = MISSION in PX4
    assert mission.nav_state == NavState.AUTO_MISSION and mission.label == "AUTO.MISSION" and not mission.rtl
    assert modes.decode_do_set_mode(1.0, 4.0, 4.0).nav_state == NavState.AUTO_MISSION
    assert modes.custom_mode(NavState.AUTO_MISSION) == (4 << 16) | (4 << 24)
    manual = modes.decode_do_set_mode(1.0, 1.0, 0.0)
    assert manual.nav_state is None and "MANUAL" in manual.error
    assert modes.decode_do_set_mode(1.0, 42.0, 0.0).nav_state is None
    assert modes.decode_do_set_mode(NAN, 6.0, 0.0).error is not None
    assert modes.decode_do_set_mode(1.0, NAN, 0.0).error is not None
    assert modes.decode_do_set_mode(1.0, 300.0, 0.0).error is not None
    assert modes.decode_do_set_mode(0.0, 6.0, 0.0).nav_state is None  # no custom flag, no base flags


def test_base_mode_only_path():
    # PX4 without CUSTOM_MODE_ENABLED: MANUAL_INPUT + GUIDED → POSCTL; AUTO → MISSION
    assert modes.decode_do_set_mode(64.0 + 8.0, 0.0, 0.0).nav_state == NavState.POSCTL
    assert modes.decode_do_set_mode(4.0, 0.0, 0.0).nav_state == NavState.AUTO_MISSION
    assert modes.decode_do_set_mode(64.0 + 16.0, 0.0, 0.0).label == "STABILIZED"


def test_set_mode_message():
    assert modes.decode_set_mode(1, 393216).nav_state == NavState.OFFBOARD
    assert modes.decode_set_mode(157, 50593792).nav_state == NavState.AUTO_LOITER
    assert modes.decode_set_mode(1, modes.custom_mode(NavState.AUTO_LAND)).nav_state == NavState.AUTO_LAND
    assert modes.decode_set_mode(1, 84148224).rtl  # AUTO.RTL
