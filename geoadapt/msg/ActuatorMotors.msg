# px4_msgs/msg/ActuatorMotors, mirrored field for field (PX4 v1.15+ layout, PX4 MESSAGE_VERSION 0).
# Topic geoadapt/<N>/fcu/actuator_motors: the normalised motor commands sent to the plant, PX4 quad-X order.

uint32 MESSAGE_VERSION=0

uint64 timestamp         # [us] vehicle time
uint64 timestamp_sample  # [us] vehicle time of the state this command answers

uint16 reversible_flags  # [-] bitset of reversible motors; geoadapt: 0

uint8 ACTUATOR_FUNCTION_MOTOR1=101
uint8 NUM_CONTROLS=12
float32[12] control      # [-] 0..1 normalised thrust for motors 1..4; NaN for unused outputs and when disarmed
