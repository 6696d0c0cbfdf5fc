# geoadapt_msgs/msg/ControlOutput: the controller's wrench and its allocation (seed eqs 17-18; mixer).
# Topic geoadapt/<N>/fcu/control. Thrust acts along -b3 = -R e3; moment in body FRD.

uint8 MESSAGE_VERSION=1
uint8 version            # always MESSAGE_VERSION; decoders reject any other value

uint64 timestamp         # [us] vehicle time

float64 thrust           # [N] collective thrust f (eq 17), >= 0
float64[3] moment        # [N m] M (eq 18), body FRD
float64[4] rotor_thrust  # [N] per-rotor thrust after allocation, PX4 quad-X order
float64[4] motor_command # [-] 0..1 normalised motor command, PX4 quad-X order
bool saturated           # at least one rotor hit its limit this tick
bool yaw_limited         # the yaw moment was reduced to keep thrust and roll/pitch
