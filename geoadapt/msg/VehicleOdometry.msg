# px4_msgs/msg/VehicleOdometry, mirrored field for field (PX4 v1.15+ layout, PX4 MESSAGE_VERSION 0).
# geoadapt conventions: world frame NED, body frame FRD, q = (w, x, y, z) rotating body FRD -> world NED.
# Topics: geoadapt/<N>/fcu/state (the state the fcu used this tick), geoadapt/<N>/plant/truth (ground truth).

uint32 MESSAGE_VERSION=0

uint64 timestamp         # [us] vehicle (simulated) time of publication
uint64 timestamp_sample  # [us] vehicle time at which the state was sampled

uint8 POSE_FRAME_UNKNOWN=0
uint8 POSE_FRAME_NED=1
uint8 POSE_FRAME_FRD=2
uint8 pose_frame         # frame of position and q; geoadapt always sends POSE_FRAME_NED

float32[3] position      # [m] NED position of the centre of mass
float32[4] q             # [-] w, x, y, z; Hamilton, body FRD -> world NED

uint8 VELOCITY_FRAME_UNKNOWN=0
uint8 VELOCITY_FRAME_NED=1
uint8 VELOCITY_FRAME_FRD=2
uint8 VELOCITY_FRAME_BODY_FRD=3
uint8 velocity_frame     # frame of velocity; geoadapt always sends VELOCITY_FRAME_NED

float32[3] velocity          # [m/s] in velocity_frame
float32[3] angular_velocity  # [rad/s] body FRD angular velocity Omega

float32[3] position_variance     # [m^2]
float32[3] orientation_variance  # [rad^2] body frame
float32[3] velocity_variance     # [m^2/s^2]

uint8 reset_counter      # [-] counts estimator resets
int8 quality             # [-] unused, 0
