# geoadapt_msgs/msg/TrackingError: the geometric tracking errors (seed eqs 8-9, 25, 35; errata E7).
# Topic geoadapt/<N>/fcu/errors. Position/velocity errors in world NED, attitude errors in body FRD.

uint8 MESSAGE_VERSION=1
uint8 version            # always MESSAGE_VERSION; decoders reject any other value

uint64 timestamp         # [us] vehicle time

float64[3] e_x           # [m] x - x_d
float64[3] e_v           # [m/s] v - v_d
float64[3] e_r           # [-] e_R = 1/2 (R_d^T R - R^T R_d)^vee
float64[3] e_omega       # [rad/s] e_Omega = Omega - R^T R_d Omega_d
float64[3] e_1           # [m/s] e_1 = (c1/m0) e_x + e_v (errata E7)
float64[3] e_2           # [rad/s] e_2 = c2 e_R + e_Omega
