"""Landed-state detector: the simple rule, step by step."""
import pytest

from fcu.commander.landed import IN_AIR, LANDING, ON_GROUND, TAKEOFF, LandDetector
from fcu.commander.modes import NavState

HOVER = 4.0 * 9.81


def test_boot_and_disarmed_are_on_ground():
    d = LandDetector()
    assert d.update(0.0, False, NavState.AUTO_LOITER) == ON_GROUND  # no state yet
    assert d.update(0.1, False, NavState.AUTO_LOITER, z=-7.0, vz=3.0) == ON_GROUND  # disarmed, even moving
    assert d.z_ground == -7.0


@pytest.mark.parametrize("dz", [-0.25, +0.25])  # climbing, or dropping (free space after the clamp)
def test_liftoff_after_vertical_displacement(dz):
    d = LandDetector()
    d.update(0.0, False, NavState.AUTO_TAKEOFF, z=0.0, vz=0.0)
    assert d.update(0.1, True, NavState.AUTO_TAKEOFF, z=0.15 * dz / abs(dz), vz=0.5) == ON_GROUND
    assert d.update(0.2, True, NavState.AUTO_TAKEOFF, z=dz, vz=0.5) == TAKEOFF
    assert d.update(0.3, True, NavState.AUTO_LOITER, z=dz, vz=0.0, thrust=HOVER, hover_thrust=HOVER) == IN_AIR
    assert d.update(0.4, True, NavState.AUTO_LAND, z=dz, vz=0.5, thrust=HOVER, hover_thrust=HOVER) == LANDING


def airborne():
    d = LandDetector()
    d.update(0.0, False, NavState.AUTO_LOITER, z=0.0, vz=0.0)
    d.update(0.1, True, NavState.AUTO_LOITER, z=-3.0, vz=0.0)
    assert not d.landed
    return d


def test_touchdown_by_low_thrust_needs_half_a_second():
    d = airborne()
    t = 1.0
    while t < 1.49:
        assert d.update(t, True, NavState.AUTO_LOITER, z=-0.05, vz=0.05, thrust=0.5 * HOVER,
                        hover_thrust=HOVER) == IN_AIR
        t += 0.01
    assert d.update(1.5, True, NavState.AUTO_LOITER, z=-0.05, vz=0.0, thrust=0.5 * HOVER,
                    hover_thrust=HOVER) == ON_GROUND
    assert d.z_ground == -0.05


def test_interrupted_contact_restarts_the_timer():
    d = airborne()
    d.update(1.0, True, NavState.AUTO_LOITER, z=0.0, vz=0.0, thrust=0.5 * HOVER, hover_thrust=HOVER)
    d.update(1.3, True, NavState.AUTO_LOITER, z=0.0, vz=0.6, thrust=0.5 * HOVER, hover_thrust=HOVER)  # moving
    assert d.update(1.6, True, NavState.AUTO_LOITER, z=0.0, vz=0.0, thrust=0.5 * HOVER,
                    hover_thrust=HOVER) == IN_AIR
    assert d.update(2.1, True, NavState.AUTO_LOITER, z=0.0, vz=0.0, thrust=0.5 * HOVER,
                    hover_thrust=HOVER) == ON_GROUND


def test_land_reference_below_a_still_vehicle_is_contact_in_land_mode_only():
    d = airborne()
    for t in (1.0, 1.6):
        state = d.update(t, True, NavState.AUTO_LOITER, z=0.0, vz=0.0, ref_z=0.5)  # not LAND: no contact
    assert state == IN_AIR
    d.update(2.0, True, NavState.AUTO_LAND, z=0.0, vz=0.0, ref_z=0.5)
    assert d.update(2.6, True, NavState.AUTO_LAND, z=0.0, vz=0.0, ref_z=0.9) == ON_GROUND


def test_hover_and_descent_are_not_contact():
    d = airborne()
    for i in range(200):  # a hover at m̂g (or above: m̂ underestimates m) and a 0.7 m/s descent
        t = 1.0 + 0.01 * i
        assert d.update(t, True, NavState.AUTO_LOITER, z=-3.0, vz=0.0, thrust=1.1 * HOVER, hover_thrust=HOVER) == IN_AIR
        assert d.update(t, True, NavState.AUTO_LAND, z=-2.0, vz=0.7, thrust=0.6 * HOVER, hover_thrust=HOVER,
                        ref_z=-1.6) == LANDING


def test_free_space_is_airborne_while_armed():
    d = LandDetector(free_space=True)
    assert d.update(0.0, False, NavState.OFFBOARD, z=0.0, vz=0.0) == ON_GROUND
    assert d.update(0.002, True, NavState.OFFBOARD, z=0.0, vz=0.0) == IN_AIR  # at once, no displacement
    for i in range(400):  # low thrust, still: never "touchdown" without a ground
        state = d.update(0.01 * i, True, NavState.AUTO_LAND, z=0.0, vz=0.0, thrust=0.1 * HOVER, hover_thrust=HOVER,
                         ref_z=3.0)
    assert state == LANDING
    assert d.update(5.0, False, NavState.AUTO_LAND, z=0.0, vz=0.0) == ON_GROUND
