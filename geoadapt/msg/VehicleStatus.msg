# geoadapt_msgs/msg/VehicleStatus: arming, mode and failsafe state as the fcu reports it over MAVLink.
# Topic geoadapt/<N>/fcu/status. Not px4_msgs/VehicleStatus (a much larger message); the values use PX4's numbering.

uint8 MESSAGE_VERSION=1
uint8 version            # always MESSAGE_VERSION; decoders reject any other value

uint64 timestamp         # [us] vehicle time

bool armed
uint8 nav_state          # PX4 vehicle_status nav_state (e.g. 14 = OFFBOARD, 4 = AUTO_LOITER, 18 = AUTO_LAND)
uint32 custom_mode       # PX4 custom mode as sent in HEARTBEAT.custom_mode
bool failsafe
uint32 failsafe_flags    # bitset of active failsafe reasons, as defined by the fcu mode logic (0 = none)
uint8 landed_state       # MAV_LANDED_STATE: 0 undefined, 1 on ground, 2 in air, 3 takeoff, 4 landing
