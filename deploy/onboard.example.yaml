# The onboard service of drone d1 (logicflight onboard --config onboard.yaml; --dump shows every default).
vehicle: d1                       # the mission's drone id
fleet: fleet
public_key: /etc/logicflight/groundstation.pub   # the ground station's key (logicflight keys)
private_key: /etc/logicflight/d1.key             # this drone's own key: its telemetry is signed (logicflight keys DIR --name d1)
connect: ["tls/192.168.1.10:7447"]               # the ground station's Zenoh router (tls/: TLS; tcp/: plain)
zenoh_security:                   # TLS with this drone's certificate (logicflight certs DIR --drone d1 --host ...)
  tls_root_ca: /etc/logicflight/pki/ca.pem
  tls_certificate: /etc/logicflight/pki/d1.pem    # its common name is the drone's id: the router's ACL matches it
  tls_private_key: /etc/logicflight/pki/d1.key
  mutual_tls: true
mavlink_url: serial:///dev/ttyAMA0:921600        # PX4 TELEM2; SITL: udpin://0.0.0.0:14540
sysid: 1                          # PX4's MAV_SYS_ID: the link refuses any other autopilot (null: the first one)
expected_params:                  # arming is refused unless PX4 has these (the failsafe behind the watchdog)
  COM_OF_LOSS_T: 1.0              # s of lost offboard setpoints before PX4 acts
  COM_OBL_RC_ACT: 5               # then: 5 hold (4 land, 3 RTL; 0, PX4's default, is Position mode: a pilot)
home_enu_m: [-1.5, -1.5, 0.0]     # where this drone stands, in the mission's ENU frame
estimator: vo                     # vo (downward camera frames on <fleet>/v/<id>/camera), lidar (sweeps on .../lidar) or autopilot
camera_height: autopilot          # the VO's distance to the ground: PX4's rangefinder, else its altitude (a real camera's frames carry none); frame: the frames' own
sensor_connect: ["tcp/127.0.0.1:7448"]           # the drone's local bus: logicflight camera /dev/video0 --vehicle d1 --listen tcp/127.0.0.1:7448 ...
contracts: /etc/logicflight/contracts.json       # from logicflight profile; or "published" (VO only)
controller: rampc                 # rampc | sampc | fixed:200
model: /etc/logicflight/model.json              # from logicflight identify: dead time, lag, drag and W per axis
forward_odometry: false           # true: also send each accepted VO estimate to PX4 as ODOMETRY (EKF2_EV_CTRL)
tick_offset_s: 0.0                # s into each period the loop runs (SITL staggers co-hosted drones)
opencv_threads: null              # the estimator process's OpenCV / kiss-icp threads (null: one per core)
control:
  period_s: 0.05
  horizon: 20
  a_max_mps2: [3.0, 3.0, 3.0]
  alpha: 1.0                      # per W: weight of the estimator's power in the setting choice
  core_power_w: 2.0               # a busy core's power, for tables that give CPU time and no power
failsafe:
  plan_loss: land
  link_loss: continue
  estimator_loss: hold
  estimator_timeout_s: 0.5
  estimator_gate_m: 0.5        # an estimate this far from the autopilot's is rejected
  autopilot_position_error_m: null  # m the autopilot's position may be off (mocap: 0.02); set, an estimate beyond its contract's error plus this is rejected
  estimator_reanchor_s: 0.2    # after a lost track or a gated estimate, restart the VO from the autopilot's pose (null: never)
  plan_wait_s: 30
  telemetry_max_age_s: 0.5     # autopilot telemetry older than this: hold, then land
  max_clock_offset_s: 0.1      # the clock may differ from the ground station's by this much (measured before take-off)
  watchdog_deadline_s: 0.2     # a setpoint older than this: the link's watchdog brakes, then holds, then lands
  watchdog_brake_mps2: 3.0     # its braking deceleration (0: a zero-velocity setpoint); a stall at v runs on v·deadline, then as far as stopping takes
log_path: /var/log/logicflight/onboard.jsonl
state_dir: /var/lib/logicflight   # the gate's memory: a restarted service flies no plan (and obeys no command) it accepted before
