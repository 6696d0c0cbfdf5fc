# geoadapt_msgs/msg/Wind: the disturbance force the plant applies. Topic geoadapt/<N>/plant/wind.

uint8 MESSAGE_VERSION=1
uint8 version            # always MESSAGE_VERSION; decoders reject any other value

uint64 timestamp         # [us] vehicle (simulated) time

float64[3] force         # [N] force on the centre of mass, world NED
