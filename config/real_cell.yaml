# The real cell's hardware adapters (vtdp_ros/nodes/{ur_rtde,realsense,gripper,teleop}_node.py). SI units.
# Every node reads its own section (parameter `config`, default this file); a bad value is one error line
# naming the key, and exit 2. There is no hardware on the development machines: the tests run these nodes
# against fakes that speak the same API / protocol (tests/real/).
ur_rtde:
  robot_ip: 192.168.1.10            # the UR controller (RTDE on 30004, control script uploaded by ur-rtde)
  # TCP in tool0 (x, y, z m; rx, ry, rz axis-angle rad) set on the controller with setTcp: the same TCP as the
  # sim's gripper.tcp_offset_from_tool0_m (config/robot.yaml), between the two gel surfaces' centres.
  tcp_offset: [0.0, 0.0, 0.150, 0.0, 0.0, 0.0]
  control_hz: 125                   # speedL stream rate (the CB3 RTDE rate)
  speedl_acceleration_m_s2: 0.5     # speedL's tool acceleration
  state_publish_hz: 125             # /joint_states, TCP pose, wrench
  watchdog_min_hz: 10               # the control script stops the arm if no kick arrives this often (null: off)
  diagnostics_period_s: 0.5
realsense:
  serial: ""                        # "" = the first D415 found
  depth: {width: 640, height: 480, fps: 30}
  color: {width: 640, height: 480, fps: 30}
  publish_points: true              # /camera/camera/depth/color/points (x, y, z, rgb) in camera_depth_optical_frame
  max_depth_m: 2.0                  # points beyond this are dropped from the cloud (the image keeps them)
  frame_timeout_s: 5.0              # wait_for_frames timeout; past it the node reports ERROR on /diagnostics
gripper:
  host: 192.168.1.10                # the UR controller: the Robotiq URCap's gripper socket runs there
  port: 63352
  width_max_m: 0.085                # 2F-85 stroke
  position_open: 0                  # POS register at width_max_m (URCap-calibrated 2F-85: 0 = open)
  position_closed: 255              # POS register at width 0
  force_min_n: 20.0                 # 2F-85 grip force at FOR 0 .. FOR 255
  force_max_n: 235.0
  default_force_n: 20.0             # when a command carries no effort (the gentlest the 2F-85 grips)
  speed_min_m_s: 0.02               # 2F-85 closing speed at SPE 0 .. SPE 255
  speed_max_m_s: 0.15
  speed_m_s: 0.10                   # commanded finger speed (the sim's finger_speed_m_s)
  poll_hz: 20                       # GET POS rate -> /gripper/joint_states
  timeout_s: 1.0                    # per request; no answer -> connection lost (ERROR on /diagnostics)
  activate_timeout_s: 10.0          # SET ACT 1 until GET STA says 3 (activated)
teleop:
  device: keyboard                  # keyboard (stdin, no Enter needed on a terminal) | spacemouse (pyspacemouse)
  frame: base                       # keys / axes move the TCP along base axes (needs the TCP pose) | tool0
  rate_hz: 20                       # TwistStamped rate while a key is held / the SpaceMouse is deflected
  linear_speed_m_s: 0.05            # full deflection / one key
  angular_speed_rad_s: 0.3
  key_hold_s: 0.25                  # a key press moves for this long (terminal auto-repeat keeps it moving)
  gripper_step_m: 0.01              # per gripper key press (the SpaceMouse buttons: fully open / close)
  gripper_force_n: 20.0
  deadband: 0.1                     # SpaceMouse axes below this fraction of full deflection read as 0
