rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 15425228974
  starting_time:
    nanoseconds_since_epoch: 1798110590385684839
  message_count: 11231
  topics_with_message_count:
  - topic_metadata:
      name: /run_config
      type: std_msgs/msg/String
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
    message_count: 5
  - topic_metadata:
      name: /plant/config
      type: std_msgs/msg/String
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
    message_count: 5
  - topic_metadata:
      name: /jacobian_estimator/config
      type: std_msgs/msg/String
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
    message_count: 5
  - topic_metadata:
      name: /parameter_events
      type: rcl_interfaces/msg/ParameterEvent
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_043e627780fcad87a22d225bc2a037361dba713fca6a6b9f4b869a5aa0393204
    message_count: 59
  - topic_metadata:
      name: /controller/config
      type: std_msgs/msg/String
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
    message_count: 2
  - topic_metadata:
      name: /reference_path
      type: nav_msgs/msg/Path
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b
    message_count: 1
  - topic_metadata:
      name: /trajectory/config
      type: std_msgs/msg/String
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
    message_count: 2
  - topic_metadata:
      name: /joint_states
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 1152
  - topic_metadata:
      name: /tip
      type: geometry_msgs/msg/PointStamped
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
    message_count: 1152
  - topic_metadata:
      name: /clock
      type: rosgraph_msgs/msg/Clock
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
    message_count: 1152
  - topic_metadata:
      name: /ground_truth/tip
      type: geometry_msgs/msg/PointStamped
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
    message_count: 1152
  - topic_metadata:
      name: /ground_truth/joint_states
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 1152
  - topic_metadata:
      name: /backbone_load
      type: std_msgs/msg/Float64
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a
    message_count: 1152
  - topic_metadata:
      name: /backbone_shape
      type: nav_msgs/msg/Path
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b
    message_count: 116
  - topic_metadata:
      name: /command
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 1151
  - topic_metadata:
      name: /controller/status
      type: diagnostic_msgs/msg/DiagnosticArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
    message_count: 1152
  - topic_metadata:
      name: /controller/phase
      type: diagnostic_msgs/msg/DiagnosticArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
    message_count: 14
  - topic_metadata:
      name: /jacobian_estimator/status
      type: diagnostic_msgs/msg/DiagnosticArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
    message_count: 1152
  - topic_metadata:
      name: /reference
      type: geometry_msgs/msg/PointStamped
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
    message_count: 641
  - topic_metadata:
      name: /jacobian
      type: std_msgs/msg/Float64MultiArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
    message_count: 7
  - topic_metadata:
      name: /stiffness
      type: std_msgs/msg/Float64MultiArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
    message_count: 7
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - 20261224-110945_mechanics_lockstep_square_0.mcap
  files:
  - path: 20261224-110945_mechanics_lockstep_square_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1798110590385684839
    duration:
      nanoseconds: 15425228974
    message_count: 11231
  custom_data:
    run_config: "# continuum_control run configuration\nrun:\n  name: 20261224-110945_mechanics_lockstep_square\n\
      \  start_time: '2026-12-24T11:09:50.385Z'\n  start_time_ns: 1798110590385684839\n\
      \  package_version: 0.1.0\n  ros_distro: jazzy\n  host: vm\n  ros_domain_id:\
      \ 71\n  config_sources:\n    plant:\n    - rate\n    - timing\n    - measurement_timeout\n\
      \    - backbone_length\n    - task_space\n    - tendon_angles\n    - plant\n\
      \    - tau0\n    - surrogate_kx\n    - surrogate_ky\n    - plant_stiffness\n\
      \    - tendon_offset\n    - bending_stiffness\n    - axial_stiffness\n    -\
      \ tendon_stiffness\n    - stage_stiffness\n    - disks\n    - disk_mass\n  \
      \  - disk_radius\n    - torsional_stiffness\n    - bending_damping\n    - servo_stiffness\n\
      \    - servo_damping\n    - servo_time_constant\n    - stage_mass\n    - gravity\n\
      \    - gravity_direction\n    - sim_timestep\n    - tip_noise\n    - tension_noise\n\
      \    - delay_steps\n    - backlash\n    - wall_enabled\n    - wall_point\n \
      \   - wall_normal\n    - gain_step_time\n    - gain_step_factor\n    - seed\n\
      \    - hw_command_topic\n    - hw_joint_states_topic\n    - hw_tracker_topic\n\
      \    - hw_tension_topic\n    - hw_joint_names\n    - hw_position_scale\n   \
      \ - hw_effort_scale\n    - tracker_translation\n    - tracker_rotation\n   \
      \ - tip_offset\n    - tracker_frame\n    - hw_sample_age\n    - max_age\n  \
      \  - actuator_step_max\n    - shape_period\n    - task_frame\n    controller:\n\
      \    - lockstep_wait\n    - tau_min\n    - tau_max\n    - s_max\n    - lambda_x\n\
      \    - lambda_t\n    - lambda_y\n    - dy_max\n    - dy_min\n    - travel_min\n\
      \    - travel_max\n    - stiffness\n    - estimate_stiffness\n    - occlusion_max\n\
      \    - require_enable\n    - jacobian_init\n    - probe_delta\n    - probe_samples\n\
      \    - probe_settle\n    - probe_samples_noisy\n    - probe_noise_samples\n\
      \    - probe_max_delay\n    - probe_growth\n    - probe_delta_max\n    - measurement_delay\n\
      \    - tension_margin\n    - qp_eps\n    - qp_max_iter\n    - jacobian_max_age\n\
      \    - workspace_factor\n    - tip_jump_max\n    - tension_sensor_min\n    -\
      \ tension_sensor_max\n    - jacobian_gain_max\n    - jacobian_cond_max\n   \
      \ - stiffness_gain_max\n    - model_scale_factor\n    trajectory:\n    - max_steps\n\
      \    - path\n    - path_size\n    - path_center\n    - path_rotation\n    -\
      \ path_tilt\n    - helix_pitch\n    - ref_spacing\n    - laps\n    jacobian_estimator:\n\
      \    - alpha_j\n    - dj_max\n    - noise_floor\n    - alpha_k\n    - dk_max\n\
      \    - stiffness_noise_floor\n    - matrix_period\nconfig:\n  rate: 100.0\n\
      \  timing: lockstep\n  measurement_timeout: 0.5\n  lockstep_wait: true\n  max_steps:\
      \ 0\n  backbone_length: 0.28\n  task_space: planar\n  tendon_angles:\n  - 180.0\n\
      \  - 0.0\n  plant: mechanics\n  tau0:\n  - 1.65\n  - 1.65\n  - 1.65\n  surrogate_kx:\
      \ 20.0\n  surrogate_ky: 25.0\n  plant_stiffness:\n  - 90.0\n  - 400.0\n  - 400.0\n\
      \  tendon_offset: 0.005\n  bending_stiffness: 0.002945\n  axial_stiffness: 47000.0\n\
      \  tendon_stiffness: 50000.0\n  stage_stiffness: 15.0\n  disks: 20\n  disk_mass:\
      \ 0.001\n  disk_radius: 0.008\n  torsional_stiffness: 0.0022\n  bending_damping:\
      \ 0.0004\n  servo_stiffness: 50000.0\n  servo_damping: 0.0\n  servo_time_constant:\
      \ 0.002\n  stage_mass: 0.05\n  gravity: false\n  gravity_direction:\n  - 0.0\n\
      \  - 0.0\n  - -1.0\n  sim_timestep: 0.001\n  tip_noise: 5.0e-05\n  tension_noise:\
      \ 0.0\n  delay_steps: 0\n  backlash: 0.0\n  wall_enabled: false\n  wall_point:\n\
      \  - 0.06\n  - 0.0\n  wall_normal:\n  - -1.0\n  - 0.0\n  gain_step_time: -1.0\n\
      \  gain_step_factor: 1.0\n  seed: 0\n  hw_command_topic: /forward_position_controller/commands\n\
      \  hw_joint_states_topic: /joint_states\n  hw_tracker_topic: /tracker/pose\n\
      \  hw_tension_topic: ''\n  hw_joint_names: ''\n  hw_position_scale: 1.0\n  hw_effort_scale:\
      \ 1.0\n  tracker_translation:\n  - 0.0\n  - 0.0\n  - 0.0\n  tracker_rotation:\n\
      \  - 0.0\n  - 0.0\n  - 0.0\n  - 1.0\n  tip_offset:\n  - 0.0\n  - 0.0\n  - 0.0\n\
      \  tracker_frame: ''\n  hw_sample_age: 0.0\n  max_age: 0.05\n  actuator_step_max:\n\
      \  - 0.01\n  - 0.002\n  - 0.002\n  shape_period: 10\n  path: square\n  path_size:\
      \ 0.08\n  path_center:\n  - 0.0\n  - 0.0\n  path_rotation:\n  - 0.0\n  - 0.0\n\
      \  - 0.0\n  path_tilt: 30.0\n  helix_pitch: 0.02\n  ref_spacing: 0.0005\n  laps:\
      \ 1.0\n  tau_min: 0.3\n  tau_max: 3.0\n  s_max: 0.001\n  lambda_x: 1.0\n  lambda_t:\
      \ 0.01\n  lambda_y: 0.01\n  dy_max:\n  - 0.001\n  - 0.001\n  - 0.001\n  dy_min:\n\
      \  - -0.001\n  - -0.001\n  - -0.001\n  travel_min:\n  - -0.1\n  - -0.02\n  -\
      \ -0.02\n  travel_max:\n  - 0.1\n  - 0.02\n  - 0.02\n  stiffness:\n  - 90.0\n\
      \  - 400.0\n  - 400.0\n  estimate_stiffness: true\n  occlusion_max: 0.0\n  require_enable:\
      \ false\n  task_frame: task\n  jacobian_init: probe\n  probe_delta:\n  - 0.0005\n\
      \  - 2.0e-05\n  - 2.0e-05\n  probe_samples: 5\n  probe_settle: 0\n  probe_samples_noisy:\
      \ 40\n  probe_noise_samples: 20\n  probe_max_delay: 10\n  probe_growth: 2.0\n\
      \  probe_delta_max:\n  - 0.01\n  - 0.002\n  - 0.002\n  measurement_delay: -1\n\
      \  tension_margin: 3.0\n  qp_eps: 1.0e-06\n  qp_max_iter: 4000\n  jacobian_max_age:\
      \ 1.0\n  workspace_factor: 4.0\n  tip_jump_max: 0.25\n  tension_sensor_min:\
      \ -0.5\n  tension_sensor_max: 100.0\n  jacobian_gain_max: 1000.0\n  jacobian_cond_max:\
      \ 1000000.0\n  stiffness_gain_max: 100000000.0\n  model_scale_factor: 10.0\n\
      \  alpha_j: 0.15\n  dj_max: 0.035\n  noise_floor: 1.0e-05\n  alpha_k: 0.15\n\
      \  dk_max: 0.035\n  stiffness_noise_floor: 0.001\n  matrix_period: 1.0\n"
    run_name: 20261224-110945_mechanics_lockstep_square
    bringup_result: '{ok: true, reason: path complete, steps: 1151, total: 1151}'
  ros_distro: jazzy
