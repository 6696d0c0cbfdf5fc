# geoadapt_msgs/msg/SimStatus: the simulator's progress. Topic geoadapt/<N>/plant/sim.

uint8 MESSAGE_VERSION=1
uint8 version            # always MESSAGE_VERSION; decoders reject any other value

uint64 timestamp          # [us] simulated time
uint64 steps              # [-] integration steps since start
uint64 lockstep_stalls    # [-] times lockstep waited longer than its timeout for an actuator command
float64 real_time_factor  # [-] simulated seconds per wall second over the last second
uint64 telemetry_dropped  # [-] telemetry samples dropped by the publisher queue since start
