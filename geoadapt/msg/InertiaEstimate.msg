# geoadapt_msgs/msg/InertiaEstimate: the adaptive law's estimate on P(4) (seed eqs 11, 30, 38, 40; errata E5, E8, E11).
# Topic geoadapt/<N>/fcu/estimate. Body frame FRD, about the centre of mass (h = 0).

uint8 MESSAGE_VERSION=1
uint8 version            # always MESSAGE_VERSION; decoders reject any other value

uint64 timestamp         # [us] vehicle time

float64 m_hat                 # [kg] mass estimate
float64[6] j_hat              # [kg m^2] inertia estimate J_hat as Jxx, Jyy, Jzz, Jxy, Jxz, Jyz (matrix entries)
float64[4] p_hat_eigenvalues  # eigenvalues of P_hat = [[Sigma_hat, 0], [0, m_hat]], ascending (kg m^2 and kg mixed)
float64[16] b                 # B (eq 38), 4x4 row-major
bool adaptation_enabled       # false when the law is frozen (disabled, disarmed or on the ground)
