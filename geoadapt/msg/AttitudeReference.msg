# geoadapt_msgs/msg/AttitudeReference: desired attitude and its derivatives (seed eqs 5-7; errata E1, E12).
# Topic geoadapt/<N>/fcu/attitude_reference. World NED, body FRD.

uint8 MESSAGE_VERSION=1
uint8 version            # always MESSAGE_VERSION; decoders reject any other value

uint64 timestamp         # [us] vehicle time

float64[3] b1d           # [-] desired heading direction, NED unit vector
float64[9] r_d           # [-] desired rotation R_d (body FRD -> NED), 3x3 row-major
float64[3] omega_d       # [rad/s] Omega_d = (R_d^T dR_d/dt)^vee, desired body frame
float64[3] omega_d_dot   # [rad/s^2] dOmega_d/dt
