# px4_msgs/msg/TrajectorySetpoint, mirrored field for field (PX4 v1.15+ layout, PX4 MESSAGE_VERSION 0).
# Topic geoadapt/<N>/fcu/reference: the reference x_d(t) and its derivatives the controller tracked this tick.
# World frame NED (+z down). NaN means "not controlled", as in PX4.

uint32 MESSAGE_VERSION=0

uint64 timestamp         # [us] vehicle time

float32[3] position      # [m] x_d, NED
float32[3] velocity      # [m/s] dx_d/dt
float32[3] acceleration  # [m/s^2] d2x_d/dt2
float32[3] jerk          # [m/s^3] d3x_d/dt3

float32 yaw              # [rad] heading psi_d, b1d = (cos psi_d, sin psi_d, 0)
float32 yawspeed         # [rad/s] dpsi_d/dt about the NED z axis
