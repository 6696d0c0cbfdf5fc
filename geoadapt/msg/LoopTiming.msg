# geoadapt_msgs/msg/LoopTiming: the control loop's measured timing. Topic geoadapt/<N>/fcu/timing.

uint8 MESSAGE_VERSION=1
uint8 version            # always MESSAGE_VERSION; decoders reject any other value

uint64 timestamp         # [us] vehicle time

float64 period_s         # [s] measured period since the previous tick (wall clock in free-running, sim dt in lockstep)
float64 compute_s        # [s] wall time spent computing this tick
uint64 overruns          # [-] ticks that missed their deadline since start
uint64 steps             # [-] control steps since start
uint64 telemetry_dropped # [-] telemetry samples dropped by the publisher queue since start
