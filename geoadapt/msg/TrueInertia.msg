# geoadapt_msgs/msg/TrueInertia: the plant's true mass properties (changes at payload events).
# Topic geoadapt/<N>/plant/inertia. Body frame FRD, about the centre of mass.

uint8 MESSAGE_VERSION=1
uint8 version            # always MESSAGE_VERSION; decoders reject any other value

uint64 timestamp         # [us] vehicle (simulated) time

float64 mass             # [kg]
float64[6] j             # [kg m^2] Jxx, Jyy, Jzz, Jxy, Jxz, Jyz (matrix entries)
