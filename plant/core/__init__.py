"""Pure plant dynamics: rigid body, rotors, payload events, wind, noise. NED/FRD, SI, quaternions w-x-y-z.

No sockets, clocks or globals here; the daemon (plant.daemon) wires `Plant` to links and time.
"""

from .environment import GroundPlane, StateNoise
from .payload import PayloadEvent, PayloadSchedule
from .plant import Plant
from .rigid_body import RigidBodyParams, RigidBodyState, derivative, rk4_step
from .rotors import QuadXAllocation, RotorBank, ThrustModel

__all__ = [
    "GroundPlane",
    "PayloadEvent",
    "PayloadSchedule",
    "Plant",
    "QuadXAllocation",
    "RigidBodyParams",
    "RigidBodyState",
    "RotorBank",
    "StateNoise",
    "ThrustModel",
    "derivative",
    "rk4_step",
]
